"""Collision verdicts of many robot states in one compiled call; coal only where bounds fail.

A motion check examines a handful of states per roll-out step, each with
:meth:`~cbfinc.geometry.world.CollisionWorld.in_collision`: pinocchio kinematics, the sphere
bounds, and coal's exact test on every pair that the spheres do not separate, at ~10 µs of
Python per state. Near obstacles (where a learned roll-out spends its time) the spheres
separate too little. Here one ``numba`` kernel takes all the states of a check and, per state:

1. runs the forward kinematics of the (revolute or prismatic) chain (:mod:`.chain_kinematics`:
   the joint poses in pinocchio's layout, equal to pinocchio's to round-off);
2. tests every pair with the body's bounding sphere (the bound of :mod:`.bound_kernels`), then,
   where that cannot separate it, with an oriented box enclosing the body's hull
   (:func:`body_boxes`) by the separating-axis test (:mod:`.box_separation`) against the
   obstacle box grown by the margin (a box around the margin's rounded box), against the
   floor by the box's lowest corner, and against another body's box for the self pairs;
3. stops at the first state with a pair that no bound separates by more than :data:`SLACK`
   and returns that state and those pairs. The caller asks coal about exactly those pairs,
   after pinocchio's kinematics of that state, as ``in_collision`` does.

Exactness: a pair is skipped only where a bound proves its distance >= margin + SLACK (scene)
or > SLACK (self), i.e. where coal's test could only say "free"; every other pair gets coal's
test. So each state's verdict is ``in_collision``'s (tests check this on states near contact).
SLACK (1 µm) covers the round-off between these kinematics and pinocchio's and the containment
of the hull's vertices in its box.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin

from cbfinc._numba import numba_enabled
from cbfinc.compiled import gjk as _gjk
from cbfinc.compiled.chain_kinematics import PRISMATIC, REVOLUTE

#: True when the kernel is compiled (numba installed and not disabled by ``CBFINC_KERNELS``).
USE_NUMBA = numba_enabled()

#: Distance [m] by which a bound must separate a pair before the pair is skipped.
SLACK = 1e-6

#: The smallest float above SLACK: GJK's ``stop_above`` for the test ``lower > SLACK``.
ABOVE_SLACK = float(np.nextafter(SLACK, np.inf))



def chain_constants(model: pin.Model) -> tuple[np.ndarray, ...] | None:
    """The kinematic chain as arrays for the kernel, or None where a joint is neither a
    1-DoF revolute nor a prismatic joint (then the caller keeps the per-state path).

    Returns ``parent`` (J,), ``idx_q`` (J,), ``kind`` (J,), ``axis`` (J, 3) in the joint frame,
    ``placement`` (J, 12) in pinocchio's pose layout; joint 0 is the world.
    """
    J = model.njoints
    parent = np.zeros(J, dtype=np.int64)
    idx_q = np.zeros(J, dtype=np.int64)
    kind = np.zeros(J, dtype=np.int64)
    axis = np.zeros((J, 3))
    placement = np.zeros((J, 12))
    placement[0, [0, 4, 8]] = 1.0
    data = model.createData()
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    for j in range(1, J):
        joint = model.joints[j]
        if joint.nq != 1 or joint.nv != 1:
            return None
        # the joint's motion in its own frame: [v; ω] for a unit joint velocity
        col = pin.getJointJacobian(model, data, j, pin.LOCAL)[:, joint.idx_v]
        v, w = col[:3], col[3:]
        if np.allclose(v, 0.0, atol=1e-12) and abs(np.linalg.norm(w) - 1.0) < 1e-12:
            kind[j], axis[j] = REVOLUTE, w
        elif np.allclose(w, 0.0, atol=1e-12) and abs(np.linalg.norm(v) - 1.0) < 1e-12:
            kind[j], axis[j] = PRISMATIC, v
        else:
            return None
        parent[j], idx_q[j] = model.parents[j], joint.idx_q
        M = model.jointPlacements[j]
        placement[j, :9] = M.rotation.T.ravel()  # column by column
        placement[j, 9:] = M.translation
    return parent, idx_q, kind, axis, placement


def body_boxes(points: list[np.ndarray], frames: list[np.ndarray]) -> np.ndarray:
    """Per body, an oriented box enclosing its hull, in its joint's frame: (B, 15) rows of the
    centre (3), the axes' rotation column by column (9) and the half extents (3) [m].

    ``points[b]`` (P, 3): the hull's points in the joint frame; ``frames[b]`` (3, 3): the
    geometry frame's rotation in the joint frame (a box or cylinder's own axes). Of two
    candidate frames, the geometry frame and the principal axes of the points, the one with the
    smaller box is kept; the box contains every point, hence the hull.
    """
    out = np.zeros((len(points), 15))
    for b, (P, frame) in enumerate(zip(points, frames, strict=True)):
        P = np.asarray(P, dtype=float)
        centred = P - P.mean(axis=0)
        _, vecs = np.linalg.eigh(centred.T @ centred)
        best = None
        for R in (np.asarray(frame, dtype=float), vecs):
            local = P @ R  # coordinates along the candidate axes
            lo, hi = local.min(axis=0), local.max(axis=0)
            half = 0.5 * (hi - lo)
            volume = float(np.prod(2.0 * half + 1e-9))
            if best is None or volume < best[0]:
                best = (volume, R @ (0.5 * (hi + lo)), R, half)
        assert best is not None  # two candidates were compared
        _, centre, R, half = best
        out[b, 0:3] = centre
        out[b, 3:12] = R.T.ravel()
        out[b, 12:15] = half
    return out


def geometry_frames(robot) -> list[np.ndarray]:
    """(3, 3) rotation of each body's geometry frame in its joint frame."""
    return [np.asarray(b.placement, dtype=float)[:3, :3] for b in robot.bodies]


def shape_is_supported(shape: coal.CollisionGeometry) -> bool:
    """Whether the body's points bound the shape (true of every shape ``Robot`` accepts)."""
    return isinstance(shape, (coal.ConvexBase, coal.Box, coal.Sphere, coal.Cylinder,
                              coal.Capsule))


def pack_geometry(bodies) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The robot bodies' shapes for :func:`.scene_search.scene_clearance_numba` and the GJK
    certificates of :func:`pairs_to_decide_numba`, or None where one is not modelled:
    ``(geo_i, geo_f, verts, adj)``: ``geo_i`` (B, 9) int64 the kind, vertex span and axis
    start vertices, ``geo_f`` (B, 15) the parameters and the geometry frame's placement in the
    joint frame (rotation column by column, translation); see :func:`.gjk.pack_shapes`."""
    packed = _gjk.pack_shapes([b.shape for b in bodies])
    if packed is None:
        return None
    kinds, params, spans, verts, adj = packed
    geo_i = np.ascontiguousarray(np.column_stack([kinds, spans]), dtype=np.int64)
    geo_f = np.zeros((len(bodies), 15))
    geo_f[:, 0:3] = params
    for b, body in enumerate(bodies):
        M = np.asarray(body.placement, dtype=float)
        geo_f[b, 3:12] = M[:3, :3].T.ravel()  # column by column
        geo_f[b, 12:15] = M[:3, 3]
    return geo_i, geo_f, verts, adj


class WorldConstants(NamedTuple):
    """A world's constants as the compiled kernels take them (:func:`pack_constants`), in the
    order of :func:`pairs_to_decide_numba`'s arguments: pass them as ``*constants``.

    Attributes:
        chain_i: (3, J) int: each joint's parent, q index and kind.
        chain_f: (J, 15): each joint's axis and placement.
        body_joint: (B,) int: the joint each body hangs on.
        body_f: (B, 20): sphere centre, radius, floor flag, oriented box (15).
        box_f: (K, 22): scene obstacles' centre at t = 0, velocity, rotation (column by
            column), bounding-box half extents, GJK kind and parameters
            (:func:`obstacle_shapes`).
        scene_pid: (B * n_cols,) int: the pair id of each (body, obstacle) slot, -1: none.
        self_i: (S, 3) int: self pairs' bodies and pair id.
        self_rsum: (S,): their bounding spheres' radii summed [m].
        geo_i, geo_f, verts, adj: the bodies' shapes (:func:`pack_geometry`).
    """

    chain_i: np.ndarray
    chain_f: np.ndarray
    body_joint: np.ndarray
    body_f: np.ndarray
    box_f: np.ndarray
    scene_pid: np.ndarray
    self_i: np.ndarray
    self_rsum: np.ndarray
    geo_i: np.ndarray
    geo_f: np.ndarray
    verts: np.ndarray
    adj: np.ndarray

    def scene_search(self) -> tuple[np.ndarray, ...]:
        """The constants of :func:`.scene_search.scene_clearance_numba` (no self pairs)."""
        return (self.chain_i, self.chain_f, self.body_joint, self.body_f, self.box_f,
                self.scene_pid, self.geo_i, self.geo_f, self.verts, self.adj)


def obstacle_shapes(shapes: list) -> np.ndarray | None:
    """(K, 4) per scene obstacle (a coal box, cylinder, sphere or capsule) its GJK kind and
    three parameters (:func:`._gjk.shape_constants`), or None where one is not modelled."""
    out = np.zeros((len(shapes), 4))
    for k, shape in enumerate(shapes):
        c = _gjk.shape_constants(shape)
        if c is None or c[0] == _gjk.POINTS:
            return None
        out[k, 0], out[k, 1:4] = c[0], c[1]
    return out


def pack_constants(chain: tuple[np.ndarray, ...], body_f: np.ndarray, body_joint: np.ndarray,
                   boxes: np.ndarray, box_c0: np.ndarray, box_vel: np.ndarray,
                   box_rot: np.ndarray, box_half: np.ndarray, scene_pid: np.ndarray,
                   self_ab: np.ndarray, self_pid: np.ndarray, self_rsum: np.ndarray,
                   geometry: tuple[np.ndarray, ...], obstacles: np.ndarray | None = None
                   ) -> WorldConstants:
    """The constant arguments of :func:`pairs_to_decide_numba`, in its order (fewer, larger
    arrays: numba's call overhead grows with the number of arguments).

    ``chain``: :func:`chain_constants`; ``body_f`` (B, 5) and ``body_joint`` (B,): the sphere
    constants of :mod:`.bound_kernels`; ``boxes`` (B, 15): :func:`body_boxes`; the scene boxes'
    centres at t = 0 (K, 3), velocities (K, 3), rotations (K, 3, 3) and half extents (K, 3);
    the pair ids of the scene slots (B * n_cols,), the self pairs' bodies (S, 2), ids (S,) and
    radius sums (S,); ``geometry``: :func:`pack_geometry`; ``obstacles`` (K, 4): the
    obstacles' exact shapes (:func:`obstacle_shapes`; None: boxes of half extents ``box_half``).
    """
    parent, idx_q, kind, axis, placement = chain
    K = len(box_c0)
    box_f = np.zeros((K, 22))
    box_f[:, 0:3], box_f[:, 3:6], box_f[:, 15:18] = box_c0, box_vel, box_half
    box_f[:, 6:15] = np.transpose(box_rot, (0, 2, 1)).reshape(K, 9)  # column by column
    if obstacles is None:
        box_f[:, 18], box_f[:, 19:22] = _gjk.BOX, box_half
    else:
        box_f[:, 18:22] = obstacles
    return WorldConstants(
        np.ascontiguousarray(np.stack([parent, idx_q, kind]), dtype=np.int64),
        np.ascontiguousarray(np.column_stack([axis, placement])),
        np.ascontiguousarray(body_joint, dtype=np.int64),
        np.ascontiguousarray(np.column_stack([body_f, boxes])),
        box_f,
        np.ascontiguousarray(scene_pid, dtype=np.int64),
        np.ascontiguousarray(np.column_stack([self_ab, self_pid]), dtype=np.int64).reshape(-1, 3),
        np.ascontiguousarray(self_rsum, dtype=float),
        *geometry)


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.box_separation import _body_box_world, _boxes_separated
    from cbfinc.compiled.chain_kinematics import _joint_poses, world_axis
    from cbfinc.compiled.gjk import (
        FLOAT_ROWS,
        INT_SIZE,
        OVERLAP,
        SEPARATED,
        gjk_distance,
        set_body,
        set_box,
        support,
    )

    @_jit
    def _state_pairs(q, t, do_scene, do_self, margin, chain_i, chain_f, body_joint, body_f,
                     box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj, P, C, W,
                     have, out, at, R3, A3, v3, bc, grown, F, I):
        """The pairs of the state (q, t) that no bound separates, into ``out[at:]``, scene
        pairs first; returns (their number, the scene pairs' number, hit): hit means one of
        them certainly collides (GJK's certified depth >= :data:`SLACK`, or a distance below
        margin − SLACK: coal could only agree), which the compiled roll-out decides without
        coal. ``P``, ``C``, ``W``,
        ``have``: scratch for the joint poses, sphere centres, body boxes and which boxes are
        made; ``R3``, ``A3`` (3, 3), ``v3``, ``bc``, ``grown`` (3,): scratch; ``F``, ``I``:
        GJK's work arrays (:func:`.gjk.scratch`; see :func:`pairs_to_decide_numba` for the
        constants)."""
        B = body_joint.shape[0]
        K = box_f.shape[0]
        n_cols = scene_pid.shape[0] // B if B else 0
        gap_scene = margin + SLACK
        _joint_poses(q, chain_i[0], chain_i[1], chain_i[2], chain_f[:, 0:3], chain_f[:, 3:15],
                     P, R3, v3, A3)
        for b in range(B):
            j = body_joint[b]
            have[b] = False
            for a in range(3):
                C[b, a] = (P[j, a] * body_f[b, 0] + P[j, 3 + a] * body_f[b, 1]
                           + P[j, 6 + a] * body_f[b, 2] + P[j, 9 + a])
        n = at
        hit = False
        if do_scene:
            for k in range(K):
                for a in range(3):
                    bc[a] = box_f[k, a] + box_f[k, 3 + a] * t
                    grown[a] = box_f[k, 15 + a] + margin
                Ub = box_f[k, 6:15].reshape(3, 3).T
                # the box's world-aligned bounding box: a first test without square roots
                hx = (abs(Ub[0, 0]) * box_f[k, 15] + abs(Ub[0, 1]) * box_f[k, 16]
                      + abs(Ub[0, 2]) * box_f[k, 17] + gap_scene)
                hy = (abs(Ub[1, 0]) * box_f[k, 15] + abs(Ub[1, 1]) * box_f[k, 16]
                      + abs(Ub[1, 2]) * box_f[k, 17] + gap_scene)
                hz = (abs(Ub[2, 0]) * box_f[k, 15] + abs(Ub[2, 1]) * box_f[k, 16]
                      + abs(Ub[2, 2]) * box_f[k, 17] + gap_scene)
                for b in range(B):
                    pid = scene_pid[b * n_cols + k]
                    r = body_f[b, 3]
                    if (pid < 0 or abs(C[b, 0] - bc[0]) >= hx + r
                            or abs(C[b, 1] - bc[1]) >= hy + r or abs(C[b, 2] - bc[2]) >= hz + r):
                        continue
                    # sphere bound: centre in the box frame, point-to-box signed distance
                    dx, dy, dz = C[b, 0] - bc[0], C[b, 1] - bc[1], C[b, 2] - bc[2]
                    ex = abs(dx * Ub[0, 0] + dy * Ub[1, 0] + dz * Ub[2, 0]) - box_f[k, 15]
                    ey = abs(dx * Ub[0, 1] + dy * Ub[1, 1] + dz * Ub[2, 1]) - box_f[k, 16]
                    ez = abs(dx * Ub[0, 2] + dy * Ub[1, 2] + dz * Ub[2, 2]) - box_f[k, 17]
                    px, py, pz = max(ex, 0.0), max(ey, 0.0), max(ez, 0.0)
                    lb = (math.sqrt(px * px + py * py + pz * pz)
                          + min(max(max(ex, ey), ez), 0.0) - body_f[b, 3])
                    if lb >= gap_scene:
                        continue
                    if not have[b]:
                        _body_box_world(P, body_joint[b], body_f[b, 5:17], W[b])
                        have[b] = True
                    if _boxes_separated(W[b, 0:3], W[b, 3:12].reshape(3, 3).T,
                                        body_f[b, 17:20], bc, Ub, grown, SLACK, R3, A3, v3):
                        continue
                    # GJK's separating plane: a certified lower bound on the exact distance
                    set_body(F, I, 0, geo_i, geo_f, b, P, body_joint[b])
                    set_box(F, I, 1, box_f, k, t)
                    status, d, lower = gjk_distance(F, I, verts, adj, gap_scene)
                    if lower >= gap_scene:
                        continue
                    # and a certain violation: a certified depth, or a distance below margin
                    if ((status == OVERLAP and d <= -SLACK)
                            or (status == SEPARATED and d < margin - SLACK)):
                        hit = True
                    out[n] = pid
                    n += 1
            if n_cols > K:
                for b in range(B):
                    pid = scene_pid[b * n_cols + K]
                    if pid < 0 or C[b, 2] - body_f[b, 3] >= gap_scene:
                        continue
                    if not have[b]:
                        _body_box_world(P, body_joint[b], body_f[b, 5:17], W[b])
                        have[b] = True
                    low = W[b, 2]  # the box's lowest corner
                    for c in range(3):
                        low -= abs(W[b, 3 + 3 * c + 2]) * body_f[b, 17 + c]
                    if low >= gap_scene:
                        continue
                    # the body's lowest point, exactly
                    set_body(F, I, 0, geo_i, geo_f, b, P, body_joint[b])
                    _, _, low, _ = support(F, I, 0, verts, adj, 0.0, 0.0, -1.0, -1)
                    if low >= gap_scene:
                        continue
                    if low < margin - SLACK:
                        hit = True
                    out[n] = pid
                    n += 1
        n_scene = n - at
        if do_self:
            for m in range(self_i.shape[0]):
                a, b = self_i[m, 0], self_i[m, 1]
                dx = C[a, 0] - C[b, 0]
                dy = C[a, 1] - C[b, 1]
                dz = C[a, 2] - C[b, 2]
                if math.sqrt(dx * dx + dy * dy + dz * dz) - self_rsum[m] > SLACK:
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
                    hit = True
                out[n] = self_i[m, 2]
                n += 1
        return n - at, n_scene, hit

    @_jit
    def pair_workspace(chain_i, body_joint, n_ids):
        """The scratch arrays of :func:`_state_pairs`, in its order: (P, C, W, have, pids, R3,
        A3, v3, bc, grown, F, I) for the chain ``chain_i`` and bodies ``body_joint`` of
        :func:`pack_constants`, with room for ``n_ids`` pair ids in ``pids``."""
        B = body_joint.shape[0]
        return (np.empty((chain_i.shape[1], 12)), np.empty((B, 3)), np.empty((B, 12)),
                np.zeros(B, dtype=np.bool_), np.empty(n_ids, dtype=np.int64),
                np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3),
                np.zeros((FLOAT_ROWS, 3)), np.full(INT_SIZE, -1, dtype=np.int64))

    @_jit
    def pairs_to_decide_numba(X, tx, skip_scene, do_scene, do_self, margin, chain_i, chain_f,
                              body_joint, body_f, box_f, scene_pid, self_i, self_rsum, geo_i,
                              geo_f, verts, adj):
        """For each of the (M, n) states ``X`` (times ``tx`` [s]), the pairs no bound
        separates: returns ``counts`` (M, 2) — per state the number of its pairs and of its
        scene pairs — and their ids, state after state (scene pairs first), in ``pids``.

        ``skip_scene`` (M,): states whose scene part the caller has proved (left out);
        ``do_scene`` / ``do_self``: whether scene / self pairs are examined at all; margin [m]:
        the scene clearance required. Constants (laid out by :func:`pack_constants`):
        ``chain_i`` (3, J) parent, q index, kind; ``chain_f`` (J, 15) axis, placement;
        ``body_joint`` (B,); ``body_f`` (B, 20) sphere centre, radius, floor flag, box (15);
        ``box_f`` (K, 22) centre at t = 0, velocity, rotation (column by column), bounding half
        extents, GJK kind and parameters;
        ``scene_pid`` (B * n_cols,); ``self_i`` (S, 3) bodies, pair id; ``self_rsum`` (S,);
        the bodies' shapes ``geo_i``, ``geo_f``, ``verts``, ``adj`` (:func:`pack_geometry`).
        """
        M = X.shape[0]
        per_state = scene_pid.shape[0] + self_i.shape[0]
        P, C, W, have, pids, R3, A3, v3, bc, grown, F, I = pair_workspace(
            chain_i, body_joint, M * per_state)
        counts = np.zeros((M, 2), dtype=np.int64)
        at = 0
        for i in range(M):
            scene_i = do_scene and not skip_scene[i]  # (numba: no control flow in a call)
            n, n_scene, _ = _state_pairs(X[i], tx[i], scene_i, do_self,
                                      margin, chain_i, chain_f, body_joint, body_f, box_f,
                                      scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj,
                                      P, C, W, have, pids, at, R3, A3, v3, bc, grown, F, I)
            counts[i, 0], counts[i, 1] = n, n_scene
            at += n
        return counts, pids[:at]

    from cbfinc.compiled.piece_kernels import examined_states_numba

    @_jit
    def piece_pairs_numba(states, times, resolution, reach, v_max, scene_free, do_scene,
                          do_self, margin, chain_i, chain_f, body_joint, body_f, box_f,
                          scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj):
        """The states a discrete check examines along one roll-out piece (see
        :func:`.piece_kernels.examined_states_numba`) and, in the same call, their pairs that
        no bound separates (:func:`pairs_to_decide_numba`; the scene part left out where the
        sweep is <= ``scene_free``). Returns (ok, X, tx, step_of, sweep, counts, pids); ok is
        False (and the rest empty) where the examined states need the NumPy version."""
        ok, X, tx, step_of, sweep = examined_states_numba(states, times, resolution, reach,
                                                          v_max)
        if not ok:
            return (ok, X, tx, step_of, sweep, np.zeros((0, 2), dtype=np.int64),
                    np.zeros(0, dtype=np.int64))
        skip = sweep <= scene_free
        counts, pids = pairs_to_decide_numba(X, tx, skip, do_scene, do_self, margin, chain_i,
                                             chain_f, body_joint, body_f, box_f, scene_pid,
                                             self_i, self_rsum, geo_i, geo_f, verts, adj)
        return ok, X, tx, step_of, sweep, counts, pids

    @_jit
    def normal_gradient_into(P, chain_i, chain_f, joint, px, py, pz, nx, ny, nz, out, at):
        """Writes nᵀ J_p into ``out[at:at + n_dof]`` for the point (px, py, pz) [m] on joint
        ``joint``'s body and the unit vector (nx, ny, nz), from the joint poses ``P`` (J, 12):
        per ancestor joint i (world axis a_i, origin o_i), n·(a_i × (p − o_i)) if revolute,
        n·a_i if prismatic; the other entries are left alone (zero them first)."""
        i = joint
        while i > 0:
            ax, ay, az = world_axis(P, chain_f, i)
            if chain_i[2, i] == 0:
                rx, ry, rz = px - P[i, 9], py - P[i, 10], pz - P[i, 11]
                out[at + chain_i[1, i]] = (nx * (ay * rz - az * ry) + ny * (az * rx - ax * rz)
                                           + nz * (ax * ry - ay * rx))
            else:
                out[at + chain_i[1, i]] = nx * ax + ny * ay + nz * az
            i = chain_i[0, i]

    @_jit
    def normal_gradient_numba(P, chain_i, chain_f, joint, point, normal, n_dof):
        """nᵀ J_p (n_dof,): the rate of n·p per joint velocity for a point ``point`` (3,) [m]
        on joint ``joint``'s body, from the joint poses ``P`` (J, 12)
        (:func:`normal_gradient_into`). The same numbers as pinocchio's world-aligned
        Jacobian product, to round-off."""
        out = np.zeros(n_dof)
        normal_gradient_into(P, chain_i, chain_f, joint, point[0], point[1], point[2],
                             normal[0], normal[1], normal[2], out, 0)
        return out
