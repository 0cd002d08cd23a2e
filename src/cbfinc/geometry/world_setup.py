"""How a :class:`~cbfinc.geometry.world.CollisionWorld` is built: coal's geometry model, the
packed constants of the bound kernels and of the compiled searches, and the joint-pose view.
"""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from cbfinc._checks import shown
from cbfinc.compiled import NotCompiled, WorldSpec
from cbfinc.compiled import scene_search as _scene_search
from cbfinc.compiled import state_kernels as _state_kernels
from cbfinc.errors import InvalidInputError
from cbfinc.geometry._poses import joint_pose_view
from cbfinc.geometry.clearance import FLOOR
from cbfinc.geometry.world_state import WorldState
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene

_INF = math.inf


class WorldSetup(WorldState):
    """The construction and packing part of :class:`~cbfinc.geometry.world.CollisionWorld`."""

    def _geometry_model(self, robot: Robot, scene) -> pin.GeometryModel:
        """The robot's bodies, the scene's obstacles and floor and the pairs to check, as one
        pinocchio ``GeometryModel``; sets the box arrays, ``_scene_pair`` (B, n_cols) (the
        pair id of each (body, obstacle column), -1: none; column n_boxes is the floor) and
        ``_self_pair_index`` (S,)."""
        n_bodies = len(robot.bodies)
        gm = pin.GeometryModel()
        for b in robot.bodies:
            gm.addGeometryObject(
                pin.GeometryObject(b.name, b.joint, pin.SE3(b.placement), b.shape)
            )
        # Every obstacle, the boxes then the primitives (cylinders, spheres, capsules): the bound
        # kernels see each through its bounding box in its own frame (``_box_half``: a box's own
        # half extents; the distance to it is a lower bound on the distance to the solid), coal
        # and the compiled GJK through its exact shape (``_box_shape``).
        obstacles = scene.obstacles
        self._n_boxes = len(obstacles)
        self._box_half = np.array([o.local_half_extents for o in obstacles],
                                  dtype=float).reshape(-1, 3)
        self._box_rot = np.array([o.rotation for o in obstacles], dtype=float).reshape(-1, 3, 3)
        self._box_c0 = np.array([o.center for o in obstacles], dtype=float).reshape(-1, 3)
        self._box_vel = np.array([o.velocity for o in obstacles], dtype=float).reshape(-1, 3)
        self._box_shape = [o.coal_shape() for o in obstacles]
        self._moving = bool(np.any(self._box_vel != 0.0))
        self._box_geom = []
        for k in range(self._n_boxes):
            shape = self._box_shape[k]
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
        # kernel constants (see cbfinc.compiled.bound_kernels): per body [centre, radius, 0 or inf]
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
        obstacles = _state_kernels.obstacle_shapes(self._box_shape)
        if obstacles is None:
            return None
        return _state_kernels.pack_constants(
            chain, self._body_f, self._body_joint, boxes, self._box_c0, self._box_vel,
            self._box_rot, self._box_half, self._scene_pid, self._self_ab, self._self_pid,
            self._self_rsum, geometry, obstacles)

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

    def __deepcopy__(self, memo: dict) -> WorldSetup:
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


def _check_world_args(robot: Any, scene: Any) -> None:
    """The arguments of :class:`~cbfinc.geometry.CollisionWorld`: a Robot (not its name) and a
    Scene, else one line (they once failed deep inside with an AttributeError)."""
    if not isinstance(robot, Robot):
        hint = " (load it with cbfinc.robots.load_robot)" if isinstance(robot, str) else ""
        raise InvalidInputError(f"robot: must be a Robot{hint}, got {shown(robot)}")
    if not isinstance(scene, Scene):
        raise InvalidInputError(f"scene: must be a cbfinc.scene.Scene, got "
                                f"{type(scene).__name__}")
