"""The state that the parts of :class:`~cbfinc.geometry.world.CollisionWorld` share, declared once.

:class:`~cbfinc.geometry.world.CollisionWorld` is assembled from three mixins
(:class:`~cbfinc.geometry.world_setup.WorldSetup`,
:class:`~cbfinc.geometry.world_distance.WorldDistances`,
:class:`~cbfinc.geometry.world_checks.WorldChecks`); each reads attributes that another part or
``CollisionWorld.__init__`` sets, and calls methods another part defines. :class:`WorldState`, the
base of all three, names those attributes with their types and, for the type checker only, the
signatures of the methods they call across parts, so that each mixin is checked against one list
instead of three partial copies. It adds nothing at run time: annotations without values make no
class attributes, and the method declarations are under ``TYPE_CHECKING``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from cbfinc.robots.robot import Robot

if TYPE_CHECKING:
    from cbfinc.compiled.state_kernels import WorldConstants
    from cbfinc.geometry.clearance import Clearance


class WorldState:
    """The attributes and methods the parts of a CollisionWorld use across parts (shapes: B
    bodies, K obstacles, n_cols = K (+1 for the floor), S self pairs, J joints)."""

    # ------------------------------------------------ set by CollisionWorld.__init__ (world.py)
    robot: Robot
    _model: Any  # pinocchio.Model (pinocchio ships no types)
    _data: Any  # pinocchio.Data
    _gm: Any  # pinocchio.GeometryModel: the bodies, the obstacles and the floor
    _gd: Any  # pinocchio.GeometryData
    _links: list[str]  # (B,) URDF link of each body
    _n_dof: int
    _t: float  # scene time [s] at which the boxes are placed (nan: none yet)
    _P: np.ndarray | None  # (J, 12) joint-pose view into _data, or None: copy the poses
    _memo: tuple[bytes, float | None, float] | None  # last scene distance: (q bytes, t, d [m])
    _box_c: np.ndarray  # (K, 3) obstacle centres at time _t [m]

    # ------------------------------------------------ set by WorldSetup (world_setup.py)
    _n_cols: int
    _self_pair_index: np.ndarray  # (S,) pair id of each self pair
    _body_joint: np.ndarray  # (B,) int64
    _body_joint_list: list[int]
    _body_f: np.ndarray  # (B, 5) bound-kernel body constants
    _box_f: np.ndarray  # (K, 15) bound-kernel box constants
    _self_ab: np.ndarray  # (S, 2) int64
    _self_rsum: np.ndarray  # (S,) [m]
    _self_pid: np.ndarray  # (S,) int64
    _pairs_flat: np.ndarray  # (B * n_cols,) pair id of each slot, -1: none
    _scene_pid: np.ndarray  # (B * n_cols,) int64
    _no_pid: np.ndarray  # (0,) int64
    _lb: np.ndarray  # kernel outputs: bounds, candidates (see WorldSetup._allocate_outputs)
    _cand_pid: np.ndarray
    _cand_lb: np.ndarray
    _self_lb: np.ndarray
    _self_cand_pid: np.ndarray
    _self_cand_lb: np.ndarray
    _hit_pid: np.ndarray
    _pid_body: list[int]  # pair id -> robot body
    _pid_other: list[int]  # pair id -> obstacle column (FLOOR for the floor) or other body
    _batch: WorldConstants | None
    _search_constants: tuple | None
    _world_constants: WorldConstants | None
    _k_scene: Callable[..., tuple[int, float]]  # bound kernels (cbfinc.compiled.bound_kernels)
    _k_self: Callable[..., tuple[int, float]]
    _k_hit: Callable[..., tuple[int, int]]

    if TYPE_CHECKING:
        # defined by CollisionWorld (world.py)
        def set_time(self, t: float) -> None: ...
        def _checked_q(self, q: Any) -> np.ndarray: ...
        def _checked_batch(self, Q: Any) -> np.ndarray: ...
        def _place(self, q: np.ndarray, t: float | None, jacobians: bool,
                   geometry: bool = True) -> np.ndarray: ...
        def _scene_candidates(self, P: np.ndarray) -> tuple[int, float]: ...
        def _self_candidates(self, P: np.ndarray) -> tuple[int, float]: ...

        # defined by WorldDistances (world_distance.py)
        def distance(self, q: np.ndarray, t: float | None = None) -> float: ...
        def clearance(self, q: np.ndarray, t: float | None = None, *,
                      gradient: bool = True) -> Clearance: ...
        def min_distance(self, q: np.ndarray, t: float | None = None) -> float: ...
        def recalled_scene_distance(self, q: np.ndarray,
                                    t: float | None = None) -> float | None: ...
        def _coal_min_distance(self, q: np.ndarray, t: float | None,
                               recalled: float | None) -> float: ...
