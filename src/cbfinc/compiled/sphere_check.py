"""A compiled state check with a sphere-cover broad phase, the exact hull GJK as the final word.

:func:`.state_kernels.pairs_to_decide_numba` hands coal every pair no bound separates, so a
check needs Python per state. This module decides a state inside compiled code, pair by pair,
cheapest proof first:

1. (scene pairs) the body's bounding sphere against the obstacle's world-aligned box and its
   own frame's box (the tests of :func:`.state_kernels._state_pairs`);
2. the body's *cover spheres* (:mod:`cbfinc.geometry.sphere_cover`: a union of balls that
   contains the body) against the obstacle's exact shape: the point-to-solid signed distance
   of a box, cylinder, sphere or capsule (:func:`point_obstacle_distance`), minus the radius.
   Every ball at least margin + :data:`SLACK` away proves the pair free (the body is inside
   the union);
3. the oriented box around the hull (separating-axis test), as the many-state kernel does;
4. GJK on the exact shapes (:func:`.gjk.gjk_distance`): its separating plane proves the pair
   free, a certified depth (or a distance below margin − SLACK) proves a collision.

A pair that none of these decides (the exact distance within :data:`SLACK` = 1 µm of the
margin, or a contact shallower than 1 µm) makes the state *undecided*: the caller asks coal
(:meth:`~cbfinc.geometry.world.CollisionWorld.in_collision`), or, in a planner, counts the
state as a collision (conservative). Every decided verdict is the one coal gives: the proofs
are those of :mod:`.state_kernels` plus the cover, which can only prove "free" where the body
is free. Floor pairs are the many-state kernel's tests (sphere, box, exact support); self pairs
its tests too (bounding spheres, boxes, GJK), with the two covers tested ball against ball after
the bounding spheres (two bodies whose covers are apart are apart).

Verdicts: :data:`FREE`, :data:`HIT`, :data:`UNDECIDED`.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc._numba import numba_enabled
from cbfinc.compiled.state_kernels import ABOVE_SLACK, SLACK

#: True when the kernels are compiled.
USE_NUMBA = numba_enabled()

#: Verdicts of :func:`state_verdict`.
FREE, HIT, UNDECIDED = 0, 1, 2


def pack_cover(centers: np.ndarray, radii: np.ndarray, body_start: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """The cover as the kernels take it: ``cover_f`` (N, 4) sphere centre in its body's joint
    frame [m] and radius [m]; ``cover_start`` (B + 1,) int64: body b's spheres are rows
    ``cover_start[b]:cover_start[b + 1]``."""
    cover_f = np.ascontiguousarray(np.column_stack([centers, radii]), dtype=np.float64)
    return cover_f, np.array(body_start, dtype=np.int64)  # a writable copy: one kernel type


def point_obstacle_distance_py(p: np.ndarray, row: np.ndarray, t: float = 0.0) -> float:
    """NumPy reference of :func:`point_obstacle_distance`: signed distance [m] from point
    ``p`` (3,) to the obstacle of ``box_f`` row ``row`` (22,) at time ``t`` [s]."""
    c = row[0:3] + row[3:6] * t
    R = row[6:15].reshape(3, 3).T  # columns: the obstacle's axes
    local = R.T @ (np.asarray(p, dtype=float) - c)
    kind, prm = int(row[18]), row[19:22]
    from cbfinc.compiled import gjk as _gjk

    def box(e: np.ndarray) -> float:
        return float(np.linalg.norm(np.maximum(e, 0.0)) + min(e.max(), 0.0))

    if kind == _gjk.BOX:
        return box(np.abs(local) - prm)
    if kind == _gjk.SPHERE:
        return float(np.linalg.norm(local) - prm[0])
    if kind == _gjk.CAPSULE:
        z = min(max(local[2], -prm[1]), prm[1])
        return float(np.linalg.norm(local - [0.0, 0.0, z]) - prm[0])
    # a cylinder on z: a 2-d box in (radial, axial)
    return box(np.array([math.hypot(local[0], local[1]) - prm[0], abs(local[2]) - prm[1]]))


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.box_separation import _body_box_world, _boxes_separated
    from cbfinc.compiled.chain_kinematics import _joint_poses
    from cbfinc.compiled.gjk import (
        BOX,
        CAPSULE,
        FLOAT_ROWS,
        INT_SIZE,
        OVERLAP,
        SEPARATED,
        SPHERE,
        gjk_distance,
        set_body,
        set_box,
        support,
    )

    @_jit
    def point_obstacle_distance(x, y, z, box_f, k, t):
        """Signed distance [m] from the point (x, y, z) to scene obstacle ``k`` (a row of
        ``box_f``: :func:`.state_kernels.pack_constants`) at time ``t`` [s]: exact for a box,
        sphere, capsule or cylinder (on its z axis), negative inside."""
        dx = x - (box_f[k, 0] + box_f[k, 3] * t)
        dy = y - (box_f[k, 1] + box_f[k, 4] * t)
        dz = z - (box_f[k, 2] + box_f[k, 5] * t)
        lx = dx * box_f[k, 6] + dy * box_f[k, 7] + dz * box_f[k, 8]
        ly = dx * box_f[k, 9] + dy * box_f[k, 10] + dz * box_f[k, 11]
        lz = dx * box_f[k, 12] + dy * box_f[k, 13] + dz * box_f[k, 14]
        kind = int(box_f[k, 18])
        if kind == BOX:
            ex = abs(lx) - box_f[k, 19]
            ey = abs(ly) - box_f[k, 20]
            ez = abs(lz) - box_f[k, 21]
            px, py, pz = max(ex, 0.0), max(ey, 0.0), max(ez, 0.0)
            return math.sqrt(px * px + py * py + pz * pz) + min(max(max(ex, ey), ez), 0.0)
        if kind == SPHERE:
            return math.sqrt(lx * lx + ly * ly + lz * lz) - box_f[k, 19]
        if kind == CAPSULE:
            h = box_f[k, 20]
            cz = lz - min(max(lz, -h), h)
            return math.sqrt(lx * lx + ly * ly + cz * cz) - box_f[k, 19]
        er = math.sqrt(lx * lx + ly * ly) - box_f[k, 19]
        ez = abs(lz) - box_f[k, 20]
        pr, pz = max(er, 0.0), max(ez, 0.0)
        return math.sqrt(pr * pr + pz * pz) + min(max(er, ez), 0.0)

    @_jit
    def _cover_world(P, j, cover_f, i0, i1, S):
        """World centres of cover spheres ``i0:i1`` (on joint ``j``) into rows of ``S``."""
        for i in range(i0, i1):
            cx, cy, cz = cover_f[i, 0], cover_f[i, 1], cover_f[i, 2]
            for a in range(3):
                S[i, a] = P[j, a] * cx + P[j, 3 + a] * cy + P[j, 6 + a] * cz + P[j, 9 + a]

    @_jit
    def _covers_apart(P, body_joint, body_f, cover_f, cover_start, C, S, have, a, b):
        """Whether every cover ball of body ``a`` is more than :data:`SLACK` from every cover
        ball of body ``b`` (each ball of a first against b's bounding sphere); makes the
        world centres of both covers (``S``, flags ``have[B + body]``) if needed."""
        B = body_joint.shape[0]
        for e in (a, b):
            if not have[B + e]:
                _cover_world(P, body_joint[e], cover_f, cover_start[e], cover_start[e + 1], S)
                have[B + e] = True
        rb = body_f[b, 3]
        for i in range(cover_start[a], cover_start[a + 1]):
            dx, dy, dz = S[i, 0] - C[b, 0], S[i, 1] - C[b, 1], S[i, 2] - C[b, 2]
            reach = cover_f[i, 3] + rb + SLACK
            if dx * dx + dy * dy + dz * dz > reach * reach:
                continue
            for j in range(cover_start[b], cover_start[b + 1]):
                dx, dy, dz = S[i, 0] - S[j, 0], S[i, 1] - S[j, 1], S[i, 2] - S[j, 2]
                reach = cover_f[i, 3] + cover_f[j, 3] + SLACK
                if dx * dx + dy * dy + dz * dz <= reach * reach:
                    return False
        return True

    @_jit(inline="always")
    def state_verdict(q, t, margin, chain_i, chain_f, body_joint, body_f, box_f, scene_pid,
                      self_i, self_rsum, geo_i, geo_f, verts, adj, cover_f, cover_start, work,
                      F, I, have):
        """The verdict (:data:`FREE`, :data:`HIT` or :data:`UNDECIDED`) of the state (q, t):
        whether a scene pair is closer than ``margin`` [m] or a self pair in contact, as
        ``CollisionWorld.in_collision`` would say (see the module docstring); stops at the
        first certain hit.

        Constants: :class:`.state_kernels.WorldConstants` and :func:`pack_cover`. Scratch:
        ``work``: the float arrays of :func:`scratch_for`, ``F``, ``I``: GJK's
        (:func:`.gjk.scratch`), ``have`` (2 B,) bools."""
        B = body_joint.shape[0]
        K = box_f.shape[0]
        n_cols = scene_pid.shape[0] // B if B else 0
        gap = margin + SLACK
        P, C, W, S, R3, A3, v3, bc, grown = work
        _joint_poses(q, chain_i[0], chain_i[1], chain_i[2], chain_f[:, 0:3], chain_f[:, 3:15],
                     P, R3, v3, A3)
        for b in range(B):
            j = body_joint[b]
            have[b] = False  # body box made
            have[B + b] = False  # cover centres made
            for a in range(3):
                C[b, a] = (P[j, a] * body_f[b, 0] + P[j, 3 + a] * body_f[b, 1]
                           + P[j, 6 + a] * body_f[b, 2] + P[j, 9 + a])
        undecided = False
        for k in range(K):
            for a in range(3):
                bc[a] = box_f[k, a] + box_f[k, 3 + a] * t
                grown[a] = box_f[k, 15 + a] + margin
            Ub = box_f[k, 6:15].reshape(3, 3).T
            hx = (abs(Ub[0, 0]) * box_f[k, 15] + abs(Ub[0, 1]) * box_f[k, 16]
                  + abs(Ub[0, 2]) * box_f[k, 17] + gap)
            hy = (abs(Ub[1, 0]) * box_f[k, 15] + abs(Ub[1, 1]) * box_f[k, 16]
                  + abs(Ub[1, 2]) * box_f[k, 17] + gap)
            hz = (abs(Ub[2, 0]) * box_f[k, 15] + abs(Ub[2, 1]) * box_f[k, 16]
                  + abs(Ub[2, 2]) * box_f[k, 17] + gap)
            for b in range(B):
                pid = scene_pid[b * n_cols + k]
                r = body_f[b, 3]
                if (pid < 0 or abs(C[b, 0] - bc[0]) >= hx + r
                        or abs(C[b, 1] - bc[1]) >= hy + r or abs(C[b, 2] - bc[2]) >= hz + r):
                    continue
                # the bounding sphere against the obstacle's exact shape
                if point_obstacle_distance(C[b, 0], C[b, 1], C[b, 2], box_f, k, t) - r >= gap:
                    continue
                # the cover: every ball clear of the obstacle proves the body clear
                i0, i1 = cover_start[b], cover_start[b + 1]
                if not have[B + b]:
                    _cover_world(P, body_joint[b], cover_f, i0, i1, S)
                    have[B + b] = True
                clear = True
                for i in range(i0, i1):
                    if point_obstacle_distance(S[i, 0], S[i, 1], S[i, 2], box_f, k,
                                               t) - cover_f[i, 3] < gap:
                        clear = False
                        break
                if clear:
                    continue
                if not have[b]:
                    _body_box_world(P, body_joint[b], body_f[b, 5:17], W[b])
                    have[b] = True
                if _boxes_separated(W[b, 0:3], W[b, 3:12].reshape(3, 3).T, body_f[b, 17:20],
                                    bc, Ub, grown, SLACK, R3, A3, v3):
                    continue
                set_body(F, I, 0, geo_i, geo_f, b, P, body_joint[b])
                set_box(F, I, 1, box_f, k, t)
                status, d, lower = gjk_distance(F, I, verts, adj, gap)
                if lower >= gap:
                    continue
                if ((status == OVERLAP and d <= -SLACK)
                        or (status == SEPARATED and d < margin - SLACK)):
                    return HIT
                undecided = True
        if n_cols > K:
            for b in range(B):
                pid = scene_pid[b * n_cols + K]
                if pid < 0 or C[b, 2] - body_f[b, 3] >= gap:
                    continue
                if not have[b]:
                    _body_box_world(P, body_joint[b], body_f[b, 5:17], W[b])
                    have[b] = True
                low = W[b, 2]  # the box's lowest corner
                for c in range(3):
                    low -= abs(W[b, 3 + 3 * c + 2]) * body_f[b, 17 + c]
                if low >= gap:
                    continue
                set_body(F, I, 0, geo_i, geo_f, b, P, body_joint[b])
                _, _, low, _ = support(F, I, 0, verts, adj, 0.0, 0.0, -1.0, -1)
                if low >= gap:
                    continue
                if low < margin - SLACK:
                    return HIT
                undecided = True
        for m in range(self_i.shape[0]):
            a, b = self_i[m, 0], self_i[m, 1]
            dx = C[a, 0] - C[b, 0]
            dy = C[a, 1] - C[b, 1]
            dz = C[a, 2] - C[b, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) - self_rsum[m] > SLACK:
                continue
            # the covers: no ball of a meeting a ball of b proves the pair apart
            if _covers_apart(P, body_joint, body_f, cover_f, cover_start, C, S, have, a, b):
                continue
            for e in (a, b):
                if not have[e]:
                    _body_box_world(P, body_joint[e], body_f[e, 5:17], W[e])
                    have[e] = True
            if _boxes_separated(W[a, 0:3], W[a, 3:12].reshape(3, 3).T, body_f[a, 17:20],
                                W[b, 0:3], W[b, 3:12].reshape(3, 3).T, body_f[b, 17:20],
                                SLACK, R3, A3, v3):
                continue
            set_body(F, I, 0, geo_i, geo_f, a, P, body_joint[a])
            set_body(F, I, 1, geo_i, geo_f, b, P, body_joint[b])
            status, d, lower = gjk_distance(F, I, verts, adj, ABOVE_SLACK)
            if lower > SLACK:
                continue
            if status == OVERLAP and d <= -SLACK:
                return HIT
            undecided = True
        return UNDECIDED if undecided else FREE

    @_jit
    def check_states_numba(Q, t, margin, chain_i, chain_f, body_joint, body_f, box_f,
                           scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj, cover_f,
                           cover_start):
        """(M,) int8 verdicts of the (M, n) configurations ``Q`` at time ``t`` [s]
        (:func:`state_verdict`), in one call."""
        work, F, I, have = scratch_for(chain_i, body_joint, cover_f)
        out = np.empty(Q.shape[0], dtype=np.int8)
        for m in range(Q.shape[0]):
            out[m] = state_verdict(Q[m], t, margin, chain_i, chain_f, body_joint, body_f,
                                   box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts,
                                   adj, cover_f, cover_start, work, F, I, have)
        return out

    @_jit
    def scratch_for(chain_i, body_joint, cover_f):
        """The scratch arrays of :func:`state_verdict`: (work, F, I, have); ``work`` holds the
        joint poses, body centres, body boxes, cover centres and small vectors."""
        B = body_joint.shape[0]
        work = (np.zeros((chain_i.shape[1], 12)), np.zeros((B, 3)), np.zeros((B, 12)),
                np.zeros((cover_f.shape[0], 3)), np.zeros((3, 3)), np.zeros((3, 3)),
                np.zeros(3), np.zeros(3), np.zeros(3))
        return (work, np.zeros((FLOAT_ROWS, 3)),
                np.full(INT_SIZE, -1, dtype=np.int64), np.zeros(2 * B, dtype=np.bool_))

    @_jit
    def bisection_fill(n, out):
        """Writes k = 1..n-1 into ``out[:n - 1]`` in OMPL's bisection order (midpoint of the
        largest unchecked interval first, breadth first: :func:`.piece_kernels.
        bisection_order` × n); ``out`` needs 3 n entries: the queue of the n - 1 intervals
        (a, b) lives in its tail."""
        if n < 2:
            return
        qa = out[n:]
        head, tail, w = 0, 2, 0
        qa[0], qa[1] = 1, n - 1
        while head < tail:
            a, b = qa[head], qa[head + 1]
            head += 2
            mid = (a + b) // 2
            out[w] = mid
            w += 1
            if a < mid:
                qa[tail], qa[tail + 1] = a, mid - 1
                tail += 2
            if mid < b:
                qa[tail], qa[tail + 1] = mid + 1, b
                tail += 2
