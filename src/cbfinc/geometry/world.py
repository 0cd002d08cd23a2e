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

The class is assembled from three parts by concept: construction and packing
(:mod:`.world_setup`), distance queries (:mod:`.world_distance`) and boolean checks of states and
motions (:mod:`.world_checks`); this module keeps the state (time, kinematics, placements).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from cbfinc._checks import as_real_array, real
from cbfinc.compiled import bound_kernels as _kernels
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.clearance import FLOOR, Clearance, ClearanceBatch
from cbfinc.geometry.world_checks import WorldChecks
from cbfinc.geometry.world_distance import WorldDistances
from cbfinc.geometry.world_setup import WorldSetup, _check_world_args
from cbfinc.robots.robot import Robot

#: Largest norm of a configuration a query takes [rad]: no joint turns a million radians, and
#: beyond it (or at nan or inf) the kinematics are garbage that would still give a distance.
_MAX_Q_NORM = 1e6

__all__ = ["FLOOR", "Clearance", "ClearanceBatch", "CollisionWorld"]


class CollisionWorld(WorldSetup, WorldDistances, WorldChecks):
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


    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Scene time [s] at which the boxes are currently placed."""
        return self._t

    def set_time(self, t: float) -> None:
        """Place moving boxes at their position at time ``t`` [s] (no-op for a static scene)."""
        if t == self._t:
            return
        if type(t) is not float or not math.isfinite(t):
            # a time the kinematics cannot take (nan, a list...): one clear line, here where
            # every query that names a new time passes
            t = real(t, "t", " [s]")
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

    def _checked_batch(self, Q) -> np.ndarray:
        """Q as a C-contiguous float64 (N, n) array of finite joint values (each row's norm at
        most :data:`_MAX_Q_NORM`), else one clear InvalidInputError."""
        arr = Q if type(Q) is np.ndarray and Q.dtype == np.float64 else as_real_array(Q, "Q")
        if arr.shape == (self._n_dof,):  # one configuration: a batch of one
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != self._n_dof:
            raise InvalidInputError(
                f"Q: robot '{self.robot.name}' needs an (N, {self._n_dof}) array of "
                f"configurations, got shape {arr.shape}")
        # every entry finite and at most the bound (no overflow below), then the row norms;
        # nan fails both comparisons
        if arr.size and not (np.abs(arr).max() <= _MAX_Q_NORM
                             and np.einsum("ij,ij->i", arr, arr).max() <= _MAX_Q_NORM ** 2):
            with np.errstate(over="ignore", invalid="ignore"):
                norms = np.sqrt(np.einsum("ij,ij->i", arr, arr))
            i = int(np.flatnonzero(~(norms <= _MAX_Q_NORM))[0])
            raise InvalidInputError(f"Q[{i}]: must be finite joint values [rad] of norm at "
                                    f"most {_MAX_Q_NORM:g}, got {arr[i].tolist()}")
        return np.ascontiguousarray(arr)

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
