"""Closest pairs of one configuration in one compiled call: the learned steer's observation and
the certified validator's clearance.

:meth:`~cbfinc.geometry.world.CollisionWorld.clearance` with coal costs pinocchio's kinematics
and geometry placements, a bound kernel, and ~5 coal distance calls with their result objects:
~30-40 µs of a Panda control step, most of it crossing the bindings. Here one ``numba`` kernel
does the same search: the compiled kinematics (:mod:`.state_kernels`), the sphere bound of
every pair, exact distances by GJK (:mod:`.gjk`) visited in increasing order of bound until
the next bound exceeds the best distance (the search of ``CollisionWorld``), the floor exactly
(the body's lowest point), and, for the observation, the gradient nᵀJ of the winning pair.
The same best-first search runs over the self pairs and over scene and self pairs together
(:func:`min_clearance_numba`: ``distance``, ``self_distance`` and ``min_distance``, the
clearances of the certified validator, :mod:`.certified_kernels`).

It answers only where every pair it visits is separated by more than :data:`.gjk.CONTACT`;
otherwise (contact or penetration: EPA's depth is coal's) the caller runs coal's search. The
answer equals coal's to GJK's tolerance (~1e-9 m; tests/test_scene_search.py): the same pair,
unless two pairs are that close to a tie, and the same gradient where the witness point is
unique (for parallel faces any point of the touching patch is a witness; coal and this kernel
may pick different ones). A certified check needs no more: a state is a collision when its
clearance is below the contact tolerance (1 mm), far above that agreement.

Obstacles are boxes, cylinders, spheres or capsules: the sphere and box bounds use each one's
bounding box (a lower bound on the distance to the solid), GJK its exact shape (the kind code of
its ``box_f`` row, :func:`._gjk.set_box`).
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc.compiled import gjk as _gjk
from cbfinc.compiled import state_kernels as _state_kernels

#: True when the kernel is compiled.
USE_NUMBA = _state_kernels.USE_NUMBA and _gjk.USE_NUMBA

#: Statuses of :func:`scene_clearance_numba`.
FOUND, ASK_COAL, NO_PAIR = 0, 1, 2


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.box_separation import _body_box_world, boxes_gap
    from cbfinc.compiled.chain_kinematics import _joint_poses
    from cbfinc.compiled.gjk import (
        ABOVE,
        FLOAT_ROWS,
        INT_SIZE,
        OVERLAP,
        WITNESS_A,
        WITNESS_B,
        gjk_distance,
        set_body,
        set_box,
        support,
    )
    from cbfinc.compiled.state_kernels import (
        normal_gradient_into,
    )

    @_jit
    def _poses_and_centres(q, chain_i, chain_f, body_joint, body_f):
        """The compiled kinematics at (n,) ``q``: joint poses P (J, 12) and every body's
        bounding-sphere centre C (B, 3) in the world."""
        B = body_joint.shape[0]
        P = np.empty((chain_i.shape[1], 12))
        R3, A3, v3 = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
        _joint_poses(q, chain_i[0], chain_i[1], chain_i[2], chain_f[:, 0:3], chain_f[:, 3:15],
                     P, R3, v3, A3)
        C = np.empty((B, 3))
        for b in range(B):
            j = body_joint[b]
            for a in range(3):
                C[b, a] = (P[j, a] * body_f[b, 0] + P[j, 3 + a] * body_f[b, 1]
                           + P[j, 6 + a] * body_f[b, 2] + P[j, 9 + a])
        return P, C

    @_jit
    def _closest_pair(P, C, t, do_scene, do_self, margin, body_joint, body_f, box_f, scene_pid,
                      self_i, self_rsum, geo_i, geo_f, verts, adj, best_pa, best_pb):
        """The pair of least clearance after the kinematics (P, C of
        :func:`_poses_and_centres`), among the (body, obstacle) pairs if ``do_scene`` (their
        clearance: distance − ``margin`` [m]) and the pairs of robot bodies that may collide
        if ``do_self`` (``self_i`` (S, 3) bodies a, b and pair id; ``self_rsum`` (S,) their
        spheres' radii summed; clearance: the distance).

        One best-first search over both: every pair's sphere bound, the smallest visited
        first, tightened lazily by the gap of the bodies' oriented boxes, GJK until the next
        bound exceeds the best clearance. Returns (status, clearance [m], slot): slot
        b * n_cols + k for a scene pair, B * n_cols + m for self pair m; ``best_pa`` /
        ``best_pb`` (3,) get a scene pair's witness points.
        """
        B = body_joint.shape[0]
        F, I = np.zeros((FLOAT_ROWS, 3)), np.full(INT_SIZE, -1, dtype=np.int64)  # GJK's
        W = np.empty((B, 12))  # the bodies' oriented boxes in the world, made as needed
        have = np.zeros(B, dtype=np.bool_)
        K = box_f.shape[0]
        n_cols = scene_pid.shape[0] // B if B else 0
        n_scene = B * n_cols if do_scene else 0
        S = self_i.shape[0] if do_self else 0
        first_self = B * n_cols
        slots = first_self + S
        lb = np.full(slots, math.inf)
        bc = np.empty((max(K, 1), 3))
        for k in range(K):
            for a in range(3):
                bc[k, a] = box_f[k, a] + box_f[k, 3 + a] * t
        # every scene pair's sphere bound (the bound of .bound_kernels), slot order b * n_cols + k
        for b in range(B if n_scene else 0):
            r = body_f[b, 3] + margin
            for k in range(n_cols):
                if scene_pid[b * n_cols + k] < 0:
                    continue
                if k == K:  # the floor
                    lb[b * n_cols + k] = C[b, 2] - r
                    continue
                dx, dy, dz = C[b, 0] - bc[k, 0], C[b, 1] - bc[k, 1], C[b, 2] - bc[k, 2]
                f = box_f[k]
                ex = abs(dx * f[6] + dy * f[7] + dz * f[8]) - f[15]
                ey = abs(dx * f[9] + dy * f[10] + dz * f[11]) - f[16]
                ez = abs(dx * f[12] + dy * f[13] + dz * f[14]) - f[17]
                px, py, pz = max(ex, 0.0), max(ey, 0.0), max(ez, 0.0)
                lb[b * n_cols + k] = (math.sqrt(px * px + py * py + pz * pz)
                                      + min(max(max(ex, ey), ez), 0.0) - r)
        for m in range(S):
            a, b = self_i[m, 0], self_i[m, 1]
            dx, dy, dz = C[a, 0] - C[b, 0], C[a, 1] - C[b, 1], C[a, 2] - C[b, 2]
            lb[first_self + m] = math.sqrt(dx * dx + dy * dy + dz * dz) - self_rsum[m]
        # exact clearances in increasing bound order (ties: lower slot), until bound >= best
        pa, pb = np.empty(3), np.empty(3)
        best = math.inf
        best_slot = -1
        done = np.zeros(slots, dtype=np.bool_)
        # the sphere bound is tightened lazily, pair by pair as the search reaches it, by the
        # gap between the oriented boxes (another lower bound): a pair whose box gap puts it
        # behind another goes back into the queue without a GJK call
        tight = np.zeros(slots, dtype=np.bool_)
        Ub = np.empty((3, 3))
        while True:
            slot = -1
            low = math.inf
            for s in range(slots):
                if not done[s] and lb[s] < low:
                    low, slot = lb[s], s
            if slot < 0 or low >= best:
                break
            if slot >= first_self:  # a self pair
                m = slot - first_self
                a, b = self_i[m, 0], self_i[m, 1]
                if not tight[slot]:
                    tight[slot] = True
                    for e in (a, b):
                        if not have[e]:
                            _body_box_world(P, body_joint[e], body_f[e, 5:17], W[e])
                            have[e] = True
                    gap = boxes_gap(W[a, 0:3], W[a, 3:12].reshape(3, 3).T, body_f[a, 17:20],
                                    W[b, 0:3], W[b, 3:12].reshape(3, 3).T, body_f[b, 17:20])
                    if gap > low:
                        lb[slot] = gap
                        continue  # back into the queue at its tighter bound
                done[slot] = True
                set_body(F, I, 0, geo_i, geo_f, a, P, body_joint[a])
                set_body(F, I, 1, geo_i, geo_f, b, P, body_joint[b])
                status, d, _ = gjk_distance(F, I, verts, adj, best)
                if status == OVERLAP:
                    return ASK_COAL, math.nan, -1
                if status == ABOVE:
                    continue
                if d < best:
                    best, best_slot = d, slot
                continue
            b, k = slot // n_cols, slot % n_cols
            if k < K and not tight[slot]:
                tight[slot] = True
                if not have[b]:
                    _body_box_world(P, body_joint[b], body_f[b, 5:17], W[b])
                    have[b] = True
                for r in range(3):
                    for c in range(3):
                        Ub[r, c] = box_f[k, 6 + 3 * c + r]
                gap = boxes_gap(W[b, 0:3], W[b, 3:12].reshape(3, 3).T, body_f[b, 17:20],
                                bc[k], Ub, box_f[k, 15:18]) - margin
                if gap > low:
                    lb[slot] = gap
                    continue  # back into the queue at its tighter bound
            done[slot] = True
            set_body(F, I, 0, geo_i, geo_f, b, P, body_joint[b])
            if k == K:  # the floor: the body's lowest point, exactly (negative if below)
                pa[0], pa[1], pa[2], _ = support(F, I, 0, verts, adj, 0.0, 0.0, -1.0, -1)
                d = pa[2]
                pb[0], pb[1], pb[2] = pa[0], pa[1], 0.0
            else:
                set_box(F, I, 1, box_f, k, t)
                # a pair whose separating plane puts it at >= best cannot win: stop there
                status, d, _ = gjk_distance(F, I, verts, adj, best + margin)
                if status == OVERLAP:
                    return ASK_COAL, math.nan, -1
                if status == ABOVE:
                    continue
                for r in range(3):
                    pa[r], pb[r] = F[WITNESS_A, r], F[WITNESS_B, r]
            if d - margin < best:
                best, best_slot = d - margin, slot
                for r in range(3):
                    best_pa[r], best_pb[r] = pa[r], pb[r]
        if best_slot < 0:
            return NO_PAIR, math.inf, -1
        return FOUND, best, best_slot

    @_jit
    def scene_clearance_numba(q, t, chain_i, chain_f, body_joint, body_f, box_f, scene_pid,
                              geo_i, geo_f, verts, adj, out):
        """The closest (body, obstacle) pair at (n,) ``q``, boxes at time ``t`` [s].

        Constants: the first six of :func:`.state_kernels.pairs_to_decide_numba` and its
        geometry (:func:`.state_kernels.pack_geometry`). Fills ``out`` (10 + n,) with
        [distance, p_robot (3), p_other (3), normal (3, from the obstacle toward the robot),
        ∂d/∂q (n)] and returns (status, pair id, body, obstacle column): status :data:`FOUND`,
        :data:`ASK_COAL` (a visited pair is in contact or penetrating: ``out`` is not filled)
        or :data:`NO_PAIR`.
        """
        B = body_joint.shape[0]
        K = box_f.shape[0]
        n_cols = scene_pid.shape[0] // B if B else 0
        n = q.shape[0]
        P, C = _poses_and_centres(q, chain_i, chain_f, body_joint, body_f)
        best_pa, best_pb = np.empty(3), np.empty(3)
        status, best, best_slot = _closest_pair(P, C, t, True, False, 0.0, body_joint, body_f,
                                                box_f, scene_pid, np.empty((0, 3), dtype=np.int64),
                                                np.empty(0), geo_i, geo_f, verts, adj, best_pa,
                                                best_pb)
        if status != FOUND:
            return status, -1, -1, -1
        b, k = best_slot // n_cols, best_slot % n_cols
        out[0] = best
        for r in range(3):
            out[1 + r], out[4 + r] = best_pa[r], best_pb[r]
        if k == K:
            out[7], out[8], out[9] = 0.0, 0.0, 1.0
        else:
            for r in range(3):
                out[7 + r] = (best_pa[r] - best_pb[r]) / best
        # ∂d/∂q = nᵀ J(p_robot)
        for i in range(n):
            out[10 + i] = 0.0
        normal_gradient_into(P, chain_i, chain_f, body_joint[b], best_pa[0], best_pa[1],
                             best_pa[2], out[7], out[8], out[9], out, 10)
        return FOUND, scene_pid[best_slot], b, k

    @_jit
    def min_clearance_numba(q, t, do_scene, do_self, margin, chain_i, chain_f, body_joint,
                            body_f, box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts,
                            adj):
        """The least clearance at (n,) ``q``, boxes at time ``t`` [s], over the scene pairs
        (distance − ``margin`` [m]) if ``do_scene`` and the self pairs (distance) if
        ``do_self``: returns (status, clearance [m]), inf where no pair is asked for. Status
        :data:`ASK_COAL` (a visited pair in contact or penetrating: the caller asks coal) or
        :data:`FOUND` (:data:`NO_PAIR` is reported as FOUND with inf). Constants: the first
        twelve of :func:`.state_kernels.pack_constants`.
        """
        P, C = _poses_and_centres(q, chain_i, chain_f, body_joint, body_f)
        pa, pb = np.empty(3), np.empty(3)
        status, best, _ = _closest_pair(P, C, t, do_scene, do_self, margin, body_joint, body_f,
                                        box_f, scene_pid, self_i, self_rsum, geo_i, geo_f,
                                        verts, adj, pa, pb)
        if status == ASK_COAL:
            return ASK_COAL, math.nan
        return FOUND, best
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    scene_clearance_numba = min_clearance_numba = None
