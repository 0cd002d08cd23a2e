"""Exact signed distances and collision checks between a robot and a scene of boxes and a floor.

:class:`CollisionWorld` puts the robot's convex bodies and the scene's obstacles into one pinocchio
``GeometryModel`` and answers queries with coal's GJK/EPA on the pairs that matter.

Why it is fast: an all-pairs coal call for the Panda (17 bodies × 9 obstacles) takes ~136 µs, most
of it on pairs that are far apart. Each body has a bounding sphere (see
:class:`cbfinc.robots.robot.CollisionBody`); the signed distance from that sphere to a box or the
floor is a *lower bound* on the body's signed distance (a convex body inside a sphere is never
closer, nor deeper, than the sphere). Pairs are evaluated exactly in increasing order of their
bound, and the search stops as soon as the next bound exceeds the best exact distance found. The
answer is therefore identical to the all-pairs minimum (tests check this on random configurations).

Centres, bounds and ordered candidate pairs come from one fused kernel (:mod:`._kernels`) that
reads the joint poses in place (:mod:`._poses`); only kinematics and coal calls cross the bindings.
Collision checks of many states (:meth:`CollisionWorld.first_collision`, the motion checks) go
further: one kernel runs the kinematics of all of them and separates pairs with spheres and
oriented boxes, so that coal sees only the pairs no bound decides (:mod:`._state_kernels`).
Where the compiled kinematics apply, the distance queries (:meth:`CollisionWorld.distance`,
``self_distance``, ``min_distance``, ``clearance``) run the same search in one numba call with
our own GJK on the same shapes (:mod:`._scene_search`), and coal answers only pairs in contact
or penetrating (EPA's depth).
"""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from cbfinc._checks import as_real_array, shown
from cbfinc.compiled import NotCompiled, WorldSpec
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import _kernels, _scene_search, _state_kernels
from cbfinc.geometry._piece_kernels import examined_states
from cbfinc.geometry._poses import joint_pose_view
from cbfinc.geometry.clearance import FLOOR, Clearance, ClearanceBatch, _clearance
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene

#: Largest norm of a configuration a query takes [rad]: no joint turns a million radians, and
#: beyond it (or at nan or inf) the kinematics are garbage that would still give a distance.
_MAX_Q_NORM = 1e6

_INF = math.inf


class CollisionWorld:
    """A robot and a scene, ready for many distance and collision queries.

    Args:
        robot: the robot.
        scene: the scene (boxes, optional floor at z = 0, optional constant box velocities).
        t: the scene time [s] at which boxes are placed; change it with :meth:`set_time` or the
            ``t`` argument of each query.

    The object caches pinocchio data; it is not safe to share one instance between threads.
    """

    def __init__(self, robot: Robot, scene, t: float = 0.0) -> None:
        _check_world_args(robot, scene)
        self.robot = robot
        self.scene = scene
        self._model = robot.model
        self._data = robot.model.createData()
        self._gm = self._geometry_model(robot, scene)
        self._gd = pin.GeometryData(self._gm)
        self._set_requests()
        self._pack_bodies(robot)
        self._allocate_outputs()
        self._index_pairs()
        self._links = [b.link for b in robot.bodies]
        self._n_dof = robot.n_dof
        self._use_kernels(_kernels.KERNELS)
        self._set_compiled_constants()
        self._P = self._checked_pose_view()
        self._t = math.nan  # no time yet (equal to none): set_time below places the boxes
        self._memo: tuple[bytes, float | None, float] | None = None
        self._box_c = self._box_c0.copy()
        self._update_box_offsets()
        self.set_time(t)
        _kernels.warm_up_once(self)

    def _geometry_model(self, robot: Robot, scene) -> pin.GeometryModel:
        """The robot's bodies, the scene's boxes and floor and the pairs to check, as one
        pinocchio ``GeometryModel``; sets the box arrays, ``_scene_pair`` (B, n_cols) (the
        pair id of each (body, obstacle column), -1: none; column n_boxes is the floor) and
        ``_self_pair_index`` (S,)."""
        n_bodies = len(robot.bodies)
        gm = pin.GeometryModel()
        for b in robot.bodies:
            gm.addGeometryObject(
                pin.GeometryObject(b.name, b.joint, pin.SE3(b.placement), b.shape)
            )
        self._n_boxes = len(scene.boxes)
        self._box_half = np.array(scene.half_extents, dtype=float).reshape(-1, 3)
        self._box_rot = np.array(scene.rotations, dtype=float).reshape(-1, 3, 3)
        self._box_c0 = np.array(scene.centers, dtype=float).reshape(-1, 3)
        self._box_vel = np.array(scene.velocities, dtype=float).reshape(-1, 3)
        self._moving = bool(np.any(self._box_vel != 0.0))
        self._box_geom = []
        for k in range(self._n_boxes):
            shape = coal.Box(*(2.0 * self._box_half[k]))
            gid = gm.addGeometryObject(
                pin.GeometryObject(
                    f"box{k}", 0, pin.SE3(self._box_rot[k], self._box_c0[k]), shape
                )
            )
            self._box_geom.append(gid)
        self._has_floor = bool(scene.floor)
        floor_gid = -1
        if self._has_floor:
            floor_gid = gm.addGeometryObject(
                pin.GeometryObject(
                    "floor", 0, pin.SE3.Identity(), coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
                )
            )
        # scene pairs: (body, obstacle column); column n_boxes is the floor
        n_cols = self._n_boxes + (1 if self._has_floor else 0)
        self._scene_pair = -np.ones((n_bodies, n_cols), dtype=int)
        for i in range(n_bodies):
            for k in range(n_cols):
                if k == self._n_boxes:
                    if i in robot.floor_exempt:
                        continue
                    gid = floor_gid
                else:
                    gid = self._box_geom[k]
                gm.addCollisionPair(pin.CollisionPair(i, gid))
                self._scene_pair[i, k] = len(gm.collisionPairs) - 1
        self._self_pair_index = np.array(
            [len(gm.collisionPairs) + m for m in range(len(robot.self_pairs))], dtype=int
        )
        for a, b in robot.self_pairs:
            gm.addCollisionPair(pin.CollisionPair(int(a), int(b)))
        self._n_cols = n_cols
        return gm

    def _set_requests(self) -> None:
        """coal's distance and collision requests, set for answers that depend on the query
        only."""
        # A tight GJK tolerance: with coal's default (1e-6 relative) and pinocchio's warm start
        # from the previous query, distances depended on call history by ~1e-6 m and one
        # stale guess hid a 4 mm self-overlap; 1e-9 fixes both at no measurable cost. And no
        # warm start at all: even at 1e-9 a cached guess from an earlier query changed the
        # verdict on a 4 µm penetration (tests/test_geometry.py), so an answer depended on
        # which queries came before it; from the default guess every query is a function of
        # its own configuration only (measured: no noticeable cost).
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # the flag's deprecation note
            for req in [*self._gd.distanceRequests, *self._gd.collisionRequests]:
                req.gjk_tolerance = 1e-9
                req.enable_cached_gjk_guess = False
                req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
        for req in self._gd.distanceRequests:
            req.enable_signed_distance = True
        # Contacts on: with them off (pinocchio's default request) coal's boolean test stops at
        # GJK's "touching within tolerance" and called a 50 µm penetration free (Panda link 2
        # in a box, panda-hard-000178; tests/test_geometry.py); with them on, an overlap goes
        # through EPA and the verdict agrees with the signed distance. EPA runs only on
        # overlapping pairs, so free queries cost the same.
        for req in self._gd.collisionRequests:
            req.enable_contact = True

    def _pack_bodies(self, robot: Robot) -> None:
        """The bodies' joints, bounding spheres and self pairs, and the boxes' constants, as
        the kernels of :mod:`._kernels` take them."""
        n_bodies = len(robot.bodies)
        self._body_joint = np.array([b.joint for b in robot.bodies], dtype=np.int64)
        self._body_joint_list = self._body_joint.tolist()
        self._body_center = np.array([b.sphere_center for b in robot.bodies], dtype=float)
        self._body_radius = np.array([b.sphere_radius for b in robot.bodies], dtype=float)
        self._floor_ok = np.ones(n_bodies, dtype=bool)
        self._floor_ok[list(robot.floor_exempt)] = False
        # kernel constants (see cbfinc.geometry._kernels): per body [centre, radius, 0 or inf]
        self._body_f = np.ascontiguousarray(np.column_stack(
            [self._body_center, self._body_radius, np.where(self._floor_ok, 0.0, np.inf)]))
        self._self_a = robot.self_pairs[:, 0].copy()
        self._self_b = robot.self_pairs[:, 1].copy()
        self._self_ab = np.ascontiguousarray(robot.self_pairs, dtype=np.int64).reshape(-1, 2)
        self._self_rsum = self._body_radius[self._self_a] + self._body_radius[self._self_b]
        self._self_pid = self._self_pair_index.astype(np.int64)
        self._pairs_flat = self._scene_pair.ravel()
        self._scene_pid = self._pairs_flat.astype(np.int64)
        self._no_pid = np.empty(0, dtype=np.int64)
        # per box: rotation (row by row), centre in the box frame (set by _update_box_offsets),
        # half extents
        self._box_f = np.zeros((self._n_boxes, 15))
        self._box_f[:, 0:9] = self._box_rot.reshape(-1, 9)
        self._box_f[:, 12:15] = self._box_half

    def _allocate_outputs(self) -> None:
        """The preallocated outputs of the bound-and-candidate kernels."""
        n_slots = len(self._body_joint) * self._n_cols
        self._lb = np.empty(n_slots)
        self._cand_pid = np.empty(n_slots, dtype=np.int64)
        self._cand_lb = np.empty(n_slots)
        n_self = len(self._self_pid)
        self._self_lb = np.empty(n_self)
        self._self_cand_pid = np.empty(n_self, dtype=np.int64)
        self._self_cand_lb = np.empty(n_self)
        self._hit_pid = np.empty(n_slots + n_self, dtype=np.int64)

    def _index_pairs(self) -> None:
        """pair id -> (robot body, obstacle or other body) of the Clearance it would give."""
        n_pairs = len(self._gm.collisionPairs)
        self._pid_body = [0] * n_pairs
        self._pid_other = [0] * n_pairs
        for i in range(len(self._body_joint)):
            for k in range(self._n_cols):
                pid = int(self._scene_pair[i, k])
                if pid >= 0:
                    self._pid_body[pid] = i
                    self._pid_other[pid] = FLOOR if k == self._n_boxes else k
        for pid, a, b in zip(self._self_pid.tolist(), self._self_a.tolist(),
                             self._self_b.tolist(), strict=True):
            self._pid_body[pid], self._pid_other[pid] = a, b

    def _set_compiled_constants(self) -> None:
        """The constants of the compiled kernels (see :meth:`compiled_spec`)."""
        self._batch = self._batch_constants()
        self._search_constants = self._scene_search_constants()
        #: the constants of the compiled distance searches
        #: (:func:`._scene_search.min_clearance_numba`, :mod:`._certified_kernels`), or None
        #: where coal searches
        self._world_constants = None if self._search_constants is None else self._batch
        self._spec: WorldSpec | None = None  # compiled_spec's, made on first use

    def _use_kernels(self, kernels) -> None:
        """Bind the bound-and-candidate kernels (``_kernels.NUMBA`` or ``_kernels.NUMPY``)."""
        self._k_scene = kernels.scene_candidates
        self._k_self = kernels.self_candidates
        self._k_hit = kernels.hit_candidates

    def _batch_constants(self) -> _state_kernels.WorldConstants | None:
        """The constant arguments of :func:`._state_kernels.pairs_to_decide_numba`, or None
        where that kernel is not used (numba off, or a joint or shape it does not model): then
        every state is checked on its own."""
        if not _state_kernels.USE_NUMBA:
            return None
        chain = _state_kernels.chain_constants(self._model)
        if chain is None or not all(_state_kernels.shape_is_supported(b.shape)
                                    for b in self.robot.bodies):
            return None
        geometry = _state_kernels.pack_geometry(self.robot.bodies)
        if geometry is None:
            return None
        boxes = _state_kernels.body_boxes([b.points for b in self.robot.bodies],
                                          _state_kernels.geometry_frames(self.robot))
        return _state_kernels.pack_constants(
            chain, self._body_f, self._body_joint, boxes, self._box_c0, self._box_vel,
            self._box_rot, self._box_half, self._scene_pid, self._self_ab, self._self_pid,
            self._self_rsum, geometry)

    def _scene_search_constants(self) -> tuple | None:
        """The constant arguments of :func:`._scene_search.scene_clearance_numba` after q and
        t, or None where :meth:`clearance` keeps coal's search (no compiled kinematics)."""
        if self._batch is None or not _scene_search.USE_NUMBA:
            return None
        return self._batch.scene_search()

    def compiled_spec(self) -> WorldSpec | NotCompiled:
        """The world's constants as the compiled searches and checks take them
        (:mod:`._state_kernels`, :mod:`._scene_search`, :mod:`._certified_kernels`), or a
        :class:`NotCompiled` saying why there are none (numba off, or a joint or body shape
        the compiled kinematics and GJK do not model): then coal answers every query."""
        consts = self._world_constants
        if consts is None:
            return NotCompiled("world", self._not_compiled_reason())
        spec = self._spec
        if spec is None or spec.constants is not consts:
            spec = self._spec = WorldSpec(consts, self._n_cols > 0, len(self._self_pid) > 0)
        return spec

    def _not_compiled_reason(self) -> str:
        """Why :attr:`_world_constants` is None (see :meth:`_batch_constants`)."""
        if not (_state_kernels.USE_NUMBA and _scene_search.USE_NUMBA):
            return "numba is off (CBFINC_KERNELS=numpy)"
        if self._batch is not None:
            return "its compiled searches are switched off"
        if _state_kernels.chain_constants(self._model) is None:
            return f"robot '{self.robot.name}' has a joint the compiled kinematics do not model"
        return f"robot '{self.robot.name}' has a body shape the compiled GJK does not model"

    def note_scene_distance(self, q: np.ndarray, t: float, d: float) -> None:
        """Leave the world as a scene query at (n,) q and time t [s] that found the distance
        d [m] would: boxes placed at t, d remembered (:meth:`recalled_scene_distance`). For
        compiled code that ran the search itself (the fused roll-out's observations)."""
        self.set_time(t)
        self._remember_scene_distance(q, d)

    def _checked_pose_view(self) -> np.ndarray | None:
        """:func:`joint_pose_view` of this world's data, if it matches the copied poses after
        kinematics at two configurations; None (copy the poses on every query) otherwise."""
        view = joint_pose_view(self._data, self._model.njoints)
        if view is None:
            return None
        q0 = pin.neutral(self._model)
        for q in (q0, pin.integrate(self._model, q0, np.full(self._model.nv, 0.3))):
            pin.forwardKinematics(self._model, self._data, q)
            if not np.array_equal(view, self._copy_poses()):
                return None
        return view

    def _copy_poses(self) -> np.ndarray:
        """(J, 12) joint poses copied from ``data.oMi`` (rotation column by column, then the
        translation): the layout of :func:`joint_pose_view`, without relying on memory."""
        H = np.concatenate([M.homogeneous[:3] for M in self._data.oMi.tolist()])  # (3J, 4)
        P = np.ascontiguousarray(H.reshape(-1, 3, 4).transpose(0, 2, 1).reshape(-1, 12))
        P.flags.writeable = False  # one array type for the kernels, view or copy
        return P

    def __deepcopy__(self, memo: dict) -> CollisionWorld:
        # the pose view points into this world's pinocchio data: remake it on the copy's
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            if key != "_P":
                new.__dict__[key] = copy.deepcopy(value, memo)
        new._P = new._checked_pose_view()
        return new

    def _update_box_offsets(self) -> None:
        """Box centres in their own frames (``centre @ R``), into the kernels' box constants."""
        self._box_f[:, 9:12] = np.einsum("ki,kij->kj", self._box_c, self._box_rot)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Scene time [s] at which the boxes are currently placed."""
        return self._t

    def set_time(self, t: float) -> None:
        """Place moving boxes at their position at time ``t`` [s] (no-op for a static scene)."""
        if t == self._t:
            return
        self._t = t
        if not self._moving:
            return
        self._box_c = self._box_c0 + self._box_vel * t
        self._update_box_offsets()
        for k, gid in enumerate(self._box_geom):
            self._gm.geometryObjects[gid].placement = pin.SE3(self._box_rot[k], self._box_c[k])

    def _checked_q(self, q) -> np.ndarray:
        """q as a finite float64 (n,) array (a no-op for the planner's own arrays), else one
        clear InvalidInputError: pinocchio's own error would be a C++ message, and a nan or
        huge angle would give a distance of garbage kinematics."""
        # one cheap test, without numpy's overflow warning: false for nan, inf and huge angles
        if (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self._n_dof,)
                and math.hypot(*q.tolist()) <= _MAX_Q_NORM):
            return q
        arr = as_real_array(q, "q")
        if arr.shape != (self._n_dof,):
            raise InvalidInputError(
                f"q: robot '{self.robot.name}' needs {self._n_dof} joint values, got shape "
                f"{arr.shape}"
            )
        if not math.hypot(*arr.tolist()) <= _MAX_Q_NORM:
            raise InvalidInputError(f"q: must be finite joint values [rad] of norm at most "
                                    f"{_MAX_Q_NORM:g}, got {arr.tolist()}")
        return arr

    def _place(self, q: np.ndarray, t: float | None, jacobians: bool,
               geometry: bool = True) -> np.ndarray:
        """Run kinematics for q (and place the geometry); return the (J, 12) joint poses."""
        if t is not None and t != self._t:
            self.set_time(t)
        if jacobians:
            pin.computeJointJacobians(self._model, self._data, q)
        else:
            pin.forwardKinematics(self._model, self._data, q)
        if geometry:
            pin.updateGeometryPlacements(self._model, self._data, self._gm, self._gd)
        P = self._P
        return self._copy_poses() if P is None else P

    def _scene_candidates(self, P: np.ndarray) -> tuple[int, float]:
        """Scene bounds into ``_lb`` and the pairs with bound <= T, sorted, into
        ``_cand_pid``/``_cand_lb``; returns (their number, T)."""
        return self._k_scene(P, self._body_f, self._body_joint, self._box_f, self._scene_pid,
                             self._lb, self._cand_pid, self._cand_lb)

    def _self_candidates(self, P: np.ndarray) -> tuple[int, float]:
        """As :meth:`_scene_candidates` for the self pairs (``_self_lb``, ``_self_cand_*``)."""
        return self._k_self(P, self._body_f, self._body_joint, self._self_ab, self._self_rsum,
                            self._self_pid, self._self_lb, self._self_cand_pid,
                            self._self_cand_lb)

    # ------------------------------------------------------------------ exact search
    def _search(self, n: int, T: float, lb: np.ndarray, pids: np.ndarray, cand_pid: np.ndarray,
                cand_lb: np.ndarray):
        """Exact minimum over pairs visited in increasing bound order; (distance, pair id,
        coal result), or (inf, -1, None) if no pair has a finite bound.

        ``lb``: every pair's bound, ``pids``: their pair ids; ``cand_pid[:n]``/``cand_lb[:n]``:
        the pairs with bound <= T sorted by (bound, slot), from a kernel. Only pairs whose bound
        is below the best distance found can matter, so the search stops at the first bound >=
        best. T is an upper bound on the minimum, so the list is complete unless coal's best
        distance ends above T (within GJK's tolerance); then the pairs with T < bound < best
        follow, in the order a full sort would have visited them.
        """
        gm, gd = self._gm, self._gd
        compute = pin.computeDistance
        best, best_pid, best_res = _INF, -1, None
        for pid, bound in zip(cand_pid[:n].tolist(), cand_lb[:n].tolist(), strict=True):
            if bound >= best:
                return best, best_pid, best_res
            res = compute(gm, gd, pid)
            d = res.min_distance
            if d < best:
                best, best_pid, best_res = d, pid, res
        if best > T:
            rest = np.flatnonzero((lb > T) & (lb < best))
            rest = rest[np.argsort(lb[rest], kind="stable")]
            for pid, bound in zip(pids[rest].tolist(), lb[rest].tolist(), strict=True):
                if bound >= best:
                    break
                res = compute(gm, gd, pid)
                d = res.min_distance
                if d < best:
                    best, best_pid, best_res = d, pid, res
        return best, best_pid, best_res

    def distance(self, q: np.ndarray, t: float | None = None) -> float:
        """Minimum signed distance [m] from the robot at (n,) q to the scene (boxes + floor)."""
        q = self._checked_q(q)
        if self._n_cols == 0:
            return _INF
        d = self._compiled_clearance(q, t, True, False)
        if d is None:
            P = self._place(q, t, False)
            n, T = self._k_scene(P, self._body_f, self._body_joint, self._box_f,
                                 self._scene_pid, self._lb, self._cand_pid, self._cand_lb)
            d = self._search(n, T, self._lb, self._scene_pid, self._cand_pid, self._cand_lb)[0]
        self._remember_scene_distance(q, d)
        return d

    def _compiled_clearance(self, q: np.ndarray, t: float | None, scene: bool,
                            self_pairs: bool) -> float | None:
        """The least distance [m] at (n,) q over the scene pairs (if ``scene``) and the self
        pairs (if ``self_pairs``), inf if none, from one compiled search
        (:func:`._scene_search.min_clearance_numba`: GJK on the same shapes); None where coal
        must answer (no compiled kernels, or a visited pair in contact or penetrating: EPA's
        depth is coal's)."""
        consts = self._world_constants
        if consts is None:
            return None
        if t is not None and t != self._t:
            self.set_time(t)
        status, d = _scene_search.min_clearance_numba(
            q, self._t, scene and self._n_cols > 0, self_pairs and len(self._self_pid) > 0,
            0.0, *consts)
        return d if status == _scene_search.FOUND else None

    def _remember_scene_distance(self, q: np.ndarray, d: float) -> None:
        """Keep the last scene distance: a motion check of the state a controller has just
        observed (the usual order in a roll-out) then needs only the self distance."""
        self._memo = (q.tobytes(), self._t, d)

    def recalled_scene_distance(self, q: np.ndarray, t: float | None = None) -> float | None:
        """The scene distance [m] of the last :meth:`distance` or :meth:`clearance` query if it
        was at (n,) ``q`` (bit for bit) and time ``t`` (None: any), else None. A roll-out's
        motion check uses it as the certificate its observation already computed."""
        memo = self._memo
        if memo is not None and (t is None or t == memo[1]) and memo[1] == self._t \
                and memo[0] == q.tobytes():
            return memo[2]
        return None

    def clearance(self, q: np.ndarray, t: float | None = None, *, gradient: bool = True
                  ) -> Clearance:
        """The closest robot-scene pair at (n,) q, with witness points, normal and ∂d/∂q.

        Searched in one compiled call (GJK, :mod:`._scene_search`) where the kernels apply and
        every pair it visits is apart; with coal otherwise (contact, penetration). Both give
        the same answer to GJK's tolerance (~1e-9 m).
        """
        q = self._checked_q(q)
        if self._n_cols == 0:
            raise InvalidInputError("the scene has no obstacles and no floor: no clearance")
        consts = self._search_constants
        if consts is not None:
            if t is not None and t != self._t:
                self.set_time(t)
            out = np.empty(10 + self._n_dof)
            status, pid, body, _ = _scene_search.scene_clearance_numba(q, self._t, *consts, out)
            if status == _scene_search.FOUND:
                d = float(out[0])
                self._remember_scene_distance(q, d)
                return _clearance(d, body, self._links[body], self._pid_other[pid], False,
                                  out[1:4], out[4:7], out[7:10],
                                  out[10:] if gradient else None)
        # with the compiled gradient the kinematics suffice; pinocchio's Jacobians otherwise
        P = self._place(q, t, gradient and self._batch is None)
        n, T = self._k_scene(P, self._body_f, self._body_joint, self._box_f, self._scene_pid,
                             self._lb, self._cand_pid, self._cand_lb)
        d, pid, res = self._search(n, T, self._lb, self._scene_pid, self._cand_pid,
                                   self._cand_lb)
        if res is None:
            raise InvalidInputError("no robot body is checked against any obstacle")
        body = self._pid_body[pid]
        # getNearestPoint1/2 return fresh arrays; ``normal`` is a view into the result, which
        # the next query of this pair overwrites: negating it copies it. coal's normal points
        # from the robot to the obstacle.
        p_robot = res.getNearestPoint1()
        normal = -res.normal
        grad = self._normal_gradient(self._body_joint_list[body], p_robot, normal, P) \
            if gradient else None
        self._remember_scene_distance(q, d)
        return _clearance(d, body, self._links[body], self._pid_other[pid], False, p_robot,
                          res.getNearestPoint2(), normal, grad)

    def _normal_gradient(self, joint: int, point: np.ndarray, normal: np.ndarray,
                         P: np.ndarray) -> np.ndarray:
        """nᵀ J_p (n,) for a point on ``joint``; ``P``: the (J, 12) joint poses. Compiled from
        the poses where the chain kernel is in use, else from pinocchio's Jacobian (after
        ``computeJointJacobians`` ran).

        With v_p = v_j + ω × r (r = p − o_j): n·v_p = n·v_j + (r × n)·ω, so the gradient is
        one product of the 6-vector [n; r × n] with the joint's 6×n world-aligned Jacobian.
        """
        if joint == 0:
            return np.zeros(self._n_dof)
        if self._batch is not None:  # compiled (see _state_kernels.normal_gradient_numba)
            return _state_kernels.normal_gradient_numba(P, self._batch.chain_i,
                                                        self._batch.chain_f,
                                                        joint, point, normal, self._n_dof)
        J = pin.getJointJacobian(self._model, self._data, joint, pin.LOCAL_WORLD_ALIGNED)
        p0, p1, p2 = point.tolist()
        o0, o1, o2 = P[joint, 9:12].tolist()
        r0, r1, r2 = p0 - o0, p1 - o1, p2 - o2
        n0, n1, n2 = normal.tolist()
        w = np.array([n0, n1, n2, r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0])
        return w @ J

    def self_distance(self, q: np.ndarray) -> float:
        """Minimum signed distance [m] between robot bodies that may collide (inf if none)."""
        q = self._checked_q(q)
        if len(self._self_pid) == 0:
            return _INF
        compiled = self._compiled_clearance(q, None, False, True)
        if compiled is not None:
            return compiled
        P = self._place(q, None, False)
        n, T = self._self_candidates(P)
        return self._search(n, T, self._self_lb, self._self_pid, self._self_cand_pid,
                            self._self_cand_lb)[0]

    def self_clearance(self, q: np.ndarray, *, gradient: bool = True) -> Clearance | None:
        """The closest pair of robot bodies at (n,) q; None if the robot has no self pairs."""
        q = self._checked_q(q)
        if len(self._self_pid) == 0:
            return None
        P = self._place(q, None, gradient and self._batch is None)
        n, T = self._self_candidates(P)
        d, pid, res = self._search(n, T, self._self_lb, self._self_pid, self._self_cand_pid,
                                   self._self_cand_lb)
        a, b = self._pid_body[pid], self._pid_other[pid]
        pa, pb = res.getNearestPoint1(), res.getNearestPoint2()
        normal = -res.normal
        grad = None
        if gradient:
            grad = (self._normal_gradient(self._body_joint_list[a], pa, normal, P)
                    - self._normal_gradient(self._body_joint_list[b], pb, normal, P))
        return _clearance(d, a, self._links[a], b, True, pa, pb, normal, grad)

    def min_distance(self, q: np.ndarray, t: float | None = None) -> float:
        """min(scene distance, self distance) [m]: the clearance that certifies motion."""
        q = self._checked_q(q)
        recalled = self.recalled_scene_distance(q, t)
        # one search over the scene and self pairs: it does not leave the scene distance
        # itself, so nothing new is remembered
        compiled = self._compiled_clearance(q, t, recalled is None, True)
        if compiled is not None:
            return compiled if recalled is None else min(recalled, compiled)
        P = self._place(q, t, False)
        best = _INF
        if recalled is not None:
            best = recalled
        elif self._n_cols:
            n, T = self._scene_candidates(P)
            best = self._search(n, T, self._lb, self._scene_pid, self._cand_pid,
                                self._cand_lb)[0]
            self._remember_scene_distance(q, best)
        if len(self._self_pid):
            n, T = self._self_candidates(P)
            best = min(best, self._search(n, T, self._self_lb, self._self_pid,
                                          self._self_cand_pid, self._self_cand_lb)[0])
        return best

    # ------------------------------------------------------------------ boolean checks
    def _any_hit(self, P: np.ndarray, margin: float, scene: bool, self_pairs: bool) -> bool:
        """Whether a scene pair (if ``scene``) has distance < margin or a self pair (if
        ``self_pairs``) is in contact, after the kinematics (not the geometry placements) for
        the query ran. Pairs are tried in slot order, scene first; margin 0: coal's exact
        collision test."""
        n, n_all = self._k_hit(P, self._body_f, self._body_joint, self._box_f,
                               self._scene_pid if scene else self._no_pid, margin, self._self_ab,
                               self._self_rsum, self._self_pid, self_pairs, self._hit_pid)
        if n_all == 0:
            return False  # no bound is small enough: the geometry need not even be placed
        pin.updateGeometryPlacements(self._model, self._data, self._gm, self._gd)
        return self._coal_verdict(self._hit_pid[:n_all].tolist(), n, margin)

    def _coal_verdict(self, pids: list[int], n: int, margin: float) -> bool:
        """Whether one of the pairs ``pids`` hits, with the geometry placed: the first ``n``
        are scene pairs (distance < margin; contact for margin 0), the rest self pairs
        (contact)."""
        gm, gd = self._gm, self._gd
        collide = pin.computeCollision
        if margin == 0.0:
            for pid in pids[:n]:
                if collide(gm, gd, pid):
                    return True
        else:
            compute = pin.computeDistance
            for pid in pids[:n]:
                if compute(gm, gd, pid).min_distance < margin:
                    return True
        return any(collide(gm, gd, pid) for pid in pids[n:])

    def in_collision(self, q: np.ndarray, t: float | None = None, *, margin: float = 0.0,
                     self_collision: bool = True, scene: bool = True) -> bool:
        """Whether the robot at (n,) q is closer than ``margin`` [m] to the scene or self-collides.

        ``margin`` applies to the scene only; self-collision means actual contact.
        ``scene=False`` / ``self_collision=False`` leave out the scene / the self pairs (for a
        caller that has proved them free otherwise).
        """
        q = self._checked_q(q)
        # one state: pinocchio's kinematics and the sphere bounds are cheaper than a call of
        # the many-state kernel of first_collision (same verdict either way)
        P = self._place(q, t, False, geometry=False)
        return self._any_hit(P, float(margin), bool(scene) and self._n_cols > 0,
                             bool(self_collision))

    def first_collision(self, states: np.ndarray, times: np.ndarray, *, margin: float = 0.0,
                        sweep: np.ndarray | None = None, scene_free: float = -_INF,
                        scene: bool = True, self_collision: bool = True) -> int:
        """Index of the first of (M, n) ``states`` (times (M,) [s]) that :meth:`in_collision`
        reports, M if none: the verdicts of M calls, stopping at the first collision.

        ``sweep`` (M,) and ``scene_free`` [m]: a caller's certificate — where ``sweep[i] <=
        scene_free`` the scene part of state i is taken as proved free and not examined.

        With numba, one compiled call finds, for every state, the pairs that no bound
        separates (see :mod:`._state_kernels`), and coal is asked about those only, state
        after state; else the states are checked one by one. The verdicts are the same.
        """
        M = len(states)
        margin = float(margin)
        scene = bool(scene) and self._n_cols > 0
        self_collision = bool(self_collision) and len(self._self_pid) > 0
        proved = np.zeros(M, dtype=bool) if sweep is None else sweep <= scene_free
        if self._batch is None:
            for i in range(M):
                if self.in_collision(states[i], float(times[i]), margin=margin,
                                     scene=scene and not proved[i],
                                     self_collision=self_collision):
                    return i
            return M
        counts, pids = _state_kernels.pairs_to_decide_numba(
            states, times, proved, scene, self_collision, margin, *self._batch)
        return self._decide(states, times, counts, pids, margin)

    def _decide(self, states: np.ndarray, times: np.ndarray, counts: np.ndarray,
                pids: np.ndarray, margin: float) -> int:
        """coal's verdicts, state after state, on the pairs a kernel left undecided (``counts``
        (M, 2), ``pids``: see :func:`._state_kernels.pairs_to_decide_numba`); the index of the
        first state that hits, M if none."""
        M = len(counts)
        if not len(pids):
            return M  # every pair of every state separated by a bound
        ends = np.cumsum(counts[:, 0]).tolist()
        n_scene = counts[:, 1].tolist()
        pid_list = pids.tolist()
        start = 0
        for i, end in enumerate(ends):
            if end > start:
                # coal decides, on pinocchio's kinematics of state i
                self._place(states[i], float(times[i]), False)
                if self._coal_verdict(pid_list[start:end], n_scene[i], margin):
                    return i
            start = end
        return M

    def piece_first_collision(self, states: np.ndarray, times: np.ndarray, resolution: float,
                              reach: np.ndarray, v_max: float, *, margin: float = 0.0,
                              scene_free: float = -_INF
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The discrete check of one straight roll-out piece ((T, n) ``states``, times (T,)):
        the states it examines (:func:`._piece_kernels.examined_states` with ``resolution``
        [rad], ``reach`` (n,) [m/rad], ``v_max`` [m/s]) and the first of them in collision.

        Returns (X (M, n), step_of (M,), sweep (M,), i): the examined states, the sim step
        each belongs to, their sweeps [m], and the index of the first colliding one (M if
        none), as :meth:`first_collision` of X with ``scene_free`` would give; with numba
        both in one compiled call.
        """
        margin = float(margin)
        if self._batch is not None:
            ok, X, tx, step_of, sweep, counts, pids = _state_kernels.piece_pairs_numba(
                states, times, resolution, reach, v_max, scene_free, self._n_cols > 0,
                len(self._self_pid) > 0, margin, *self._batch)
            if ok:
                return X, step_of, sweep, self._decide(X, tx, counts, pids, margin)
        X, tx, step_of, sweep = examined_states(states, times, resolution, reach, v_max)
        i = self.first_collision(X, tx, margin=margin, sweep=sweep, scene_free=scene_free)
        return X, step_of, sweep, i

    def in_self_collision(self, q: np.ndarray) -> bool:
        """Whether two robot bodies that may collide are in contact at (n,) q."""
        q = self._checked_q(q)
        if len(self._self_pid) == 0:
            return False
        P = self._place(q, None, False, geometry=False)
        return self._any_hit(P, 0.0, False, True)

    # ------------------------------------------------------------------ batched forms
    def clearance_batch(self, Q: np.ndarray, t: float | None = None) -> ClearanceBatch:
        """Scene clearance of (N, n) configurations: distances (N,) and gradients (N, n)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.robot.n_dof)
        N = len(Q)
        dist = np.empty(N)
        grad = np.empty((N, self.robot.n_dof))
        body = np.empty(N, dtype=int)
        obst = np.empty(N, dtype=int)
        for i, q in enumerate(Q):
            c = self.clearance(q, t)
            dist[i], grad[i], body[i], obst[i] = c.distance, c.grad_q, c.body, c.obstacle
        return ClearanceBatch(dist, grad, body, obst)

    def distance_batch(self, Q: np.ndarray, t: float | None = None) -> np.ndarray:
        """(N,) scene signed distances of (N, n) configurations [m]."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.robot.n_dof)
        return np.array([self.distance(q, t) for q in Q])

    def in_collision_batch(self, Q: np.ndarray, t: float | None = None, *, margin: float = 0.0
                           ) -> np.ndarray:
        """(N,) collision flags of (N, n) configurations (see :meth:`in_collision`)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.robot.n_dof)
        return np.array([self.in_collision(q, t, margin=margin) for q in Q], dtype=bool)

    # ------------------------------------------------------------------ references (tests)
    def distance_all_pairs(self, q: np.ndarray, t: float | None = None) -> float:
        """Reference: scene distance from every body-obstacle pair, no culling (slow)."""
        self._place(q, t, jacobians=False)
        pids = self._pairs_flat[self._pairs_flat >= 0]
        return min(pin.computeDistance(self._gm, self._gd, int(p)).min_distance for p in pids)

    def self_distance_all_pairs(self, q: np.ndarray) -> float:
        """Reference: self distance from every enabled pair, no culling (slow)."""
        self._place(q, None, jacobians=False)
        return min(
            (pin.computeDistance(self._gm, self._gd, int(p)).min_distance
             for p in self._self_pair_index),
            default=np.inf,
        )


def _check_world_args(robot: Any, scene: Any) -> None:
    """The arguments of :class:`~cbfinc.geometry.CollisionWorld`: a Robot (not its name) and a
    Scene, else one line (they once failed deep inside with an AttributeError)."""
    if not isinstance(robot, Robot):
        hint = " (load it with cbfinc.robots.load_robot)" if isinstance(robot, str) else ""
        raise InvalidInputError(f"robot: must be a Robot{hint}, got {shown(robot)}")
    if not isinstance(scene, Scene):
        raise InvalidInputError(f"scene: must be a cbfinc.scene.Scene, got "
                                f"{type(scene).__name__}")
