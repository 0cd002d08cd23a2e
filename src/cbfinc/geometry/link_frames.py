"""Every link's view of a point cloud: p' = Rᵀ(p − o), n' = Rᵀn, and its exact derivative in q.

The world cloud every observation hands over (:class:`PointCloud`: the boxes' surface samples of
:mod:`cbfinc.geometry.point_cloud`, the LiDAR's hits of :mod:`cbfinc.geometry.lidar`) is defined
here, below both of them.

The links are the frames of the robot's actuated joints (pinocchio joints 1..n: 7 for the Panda,
4 for the Magician, as the authors' "every revolute joint's link"); a body fixed to the last joint
(the Panda's hand and fingers) belongs to the last link. R, o are the joint frame's world rotation
and origin.

Per link, the cloud is either every slot of the observation (``"all"``), K slots drawn uniformly
with replacement (``"uniform"``, the authors' choice), or the K slots nearest the link
(``"nearest"``: smallest distance to spheres covering the link's collision bodies, see
:func:`covering_spheres`). When
the scene has a floor, the floor point nearest the link's origin is appended to each link's cloud:
p_f = (o_x, o_y, 0), n = +z, i.e. p' = −o_z·n' with n' = Rᵀe_z. A plane is fixed by one point and
its normal, so this single point gives each link the floor exactly.

Derivatives (``LinkClouds.pullback``, ``LinkClouds.feature_jacobian``). With pinocchio's LOCAL
joint Jacobian J = [v; ω] (the origin's velocity v = Rᵀȯ and the angular velocity ω = Rᵀω_world,
both in the link frame), a point fixed in the world has

    ∂p'/∂q_j = −ω_j × p' − v_j,        ∂n'/∂q_j = −ω_j × n',

and the floor point, which slides with the link along the floor, has ∂p'/∂q_j = −ω_j × p' −
n'(n'·v_j) (only the origin's motion normal to the floor moves it). Cloud points are held fixed
in the world: exact for the full cloud; for LiDAR hits it is the authors' convention (the hits
are samples of surfaces that do not move with q; docs/architecture.md, "Observations").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from cbfinc._checks import count
from cbfinc.compiled import LinkCloudSpec, NotCompiled, not_overridden
from cbfinc.compiled import obs_kernels as _obs_kernels
from cbfinc.errors import InvalidInputError
from cbfinc.robots.robot import Robot

#: Per-link selection rules (see the module docstring).
SELECTIONS = ("all", "uniform", "nearest")

#: Features per point: p' (3) then n' (3).
POINT_FEATURES = 6


@dataclass(frozen=True)
class PointCloud:
    """A fixed-size set of surface points with outward normals, in the world frame.

    Attributes:
        points: (N, 3) positions [m].
        normals: (N, 3) outward unit normals of the surface at each point.
        valid: (N,) True where the slot holds a real surface point. Slots that are False hold a
            copy of a real one (LiDAR padding: ``obstacle`` >= -1) or, when nothing was seen at
            all, a sentinel far point (``obstacle`` = -2); see docs/architecture.md, "Observations".
        obstacle: (N,) index of the obstacle the point lies on (the boxes, then the primitives:
            ``Scene.obstacles``), -1 for the floor, -2 for a sentinel.
        velocities: (N, 3) world velocity of each point [m/s] when the observation knows it (the
            full observation of a scene with moving boxes), else None (static, or not observed:
            a LiDAR sees positions only).
    """

    points: np.ndarray
    normals: np.ndarray
    valid: np.ndarray
    obstacle: np.ndarray
    velocities: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)

    @property
    def n_valid(self) -> int:
        """Number of real surface points (LiDAR: rays that hit something)."""
        return int(np.count_nonzero(self.valid))

    @property
    def is_empty(self) -> bool:
        """True when nothing was seen: every slot is a sentinel."""
        return not bool(np.any(self.valid))


@dataclass(frozen=True)
class LinkCloudSettings:
    """How each link's cloud is formed from the observation's N slots.

    Attributes:
        selection: ``"all"`` (every slot), ``"uniform"`` (``points_per_link`` slots drawn with
            replacement, fresh at every call) or ``"nearest"`` (the ``points_per_link`` slots
            nearest the link). Slots marked invalid (LiDAR padding) are never drawn unless the
            cloud has no valid slot at all.
        points_per_link: K; required by ``"uniform"`` and ``"nearest"``, None for ``"all"``.
        floor_point: append the floor point nearest each link when the scene has a floor.
    """

    selection: Literal["all", "uniform", "nearest"] = "all"
    points_per_link: int | None = None
    floor_point: bool = True

    def __post_init__(self) -> None:
        if self.selection not in SELECTIONS:
            raise InvalidInputError(
                f"selection: must be one of {', '.join(SELECTIONS)}, got {self.selection!r}"
            )
        if self.selection == "all":
            if self.points_per_link is not None:
                raise InvalidInputError(
                    "points_per_link: must be None with selection 'all' (every slot is used), "
                    f"got {self.points_per_link!r}"
                )
        else:
            count(self.points_per_link, "points_per_link")
        if not isinstance(self.floor_point, bool):
            raise InvalidInputError(f"floor_point: must be a bool, got {self.floor_point!r}")


#: Longest piece [m] of a body along its main axis in :func:`covering_spheres`, and most pieces.
SPHERE_PIECE = 0.06
MAX_SPHERES_PER_BODY = 12


def covering_spheres(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, 3) centres and (S,) radii [m] of spheres that together cover the hull of ``points``.

    The "nearest" selection ranks cloud points by their distance to the link, and one bounding
    sphere per body is a poor proxy for a long link (the Magician's upper arm: 0.28 m radius;
    the points nearest its centre need not be the ones nearest its surface). The body is cut
    along its principal axis into pieces of at most :data:`SPHERE_PIECE` (at most
    :data:`MAX_SPHERES_PER_BODY`); each piece's box (the piece's length × the body's full extent
    across, in the principal frame) is enclosed by one sphere. The spheres cover the hull, since
    every hull point lies in one piece's box.

    Args:
        points: (P, 3) points whose convex hull is the body (its hull vertices) [m].
    """
    pts = np.asarray(points, dtype=float)
    mean = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
    local = (pts - mean) @ vt.T  # principal frame: axis 0 is the longest
    lo, hi = local.min(axis=0), local.max(axis=0)
    n = int(min(MAX_SPHERES_PER_BODY, max(1, np.ceil((hi[0] - lo[0]) / SPHERE_PIECE))))
    edges = np.linspace(lo[0], hi[0], n + 1)
    across = 0.5 * (hi[1:] - lo[1:])
    centres = np.empty((n, 3))
    centres[:, 0] = 0.5 * (edges[:-1] + edges[1:])
    centres[:, 1:] = 0.5 * (hi[1:] + lo[1:])
    half_len = 0.5 * (edges[1] - edges[0])
    radius = float(np.sqrt(half_len ** 2 + across @ across))
    return centres @ vt + mean, np.full(n, radius)


def _skew(x: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices [x]× of (..., 3) vectors."""
    S = np.zeros((*x.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -x[..., 2], x[..., 1]
    S[..., 1, 0], S[..., 1, 2] = x[..., 2], -x[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -x[..., 1], x[..., 0]
    return S


@dataclass(frozen=True)
class LinkClouds:
    """The observation in every link's frame, with what the exact Lie derivative needs.

    Attributes:
        features: (L, M, 6) per link and point, [p' (m), n' (unit)] in the link frame; with a
            floor point, it is the last point of every link.
        rotations: (L, 3, 3) world-from-link rotations R.
        origins: (L, 3) link origins o in the world [m].
        jacobians: (L, 6, n) LOCAL joint Jacobians [v; ω] of the link frames [m/rad, 1].
        floor_slot: whether ``features[:, -1]`` is the floor point.
        indices: (L, K) cloud slots each link took, or None when every link took all N.
        cloud: the world cloud the features came from.
    """

    features: np.ndarray
    rotations: np.ndarray
    origins: np.ndarray
    jacobians: np.ndarray
    floor_slot: bool
    indices: np.ndarray | None
    cloud: PointCloud

    @property
    def n_links(self) -> int:
        return len(self.features)

    def with_one_hot(self) -> np.ndarray:
        """(L, M, 6 + L): the features with the one-hot link index appended (the paper's input)."""
        L, M, _ = self.features.shape
        hot = np.broadcast_to(np.eye(L)[:, None, :], (L, M, L))
        return np.concatenate([self.features, hot], axis=2)

    def pullback(self, grad: np.ndarray) -> np.ndarray:
        """(n,) ∂h/∂q through the transforms, from (L, M, 6) ``grad`` = ∂h/∂features.

        Cloud points held fixed in the world, the floor point sliding (module docstring); the
        direct dependence of h on q (the head's q input) is not included.
        """
        grad = np.asarray(grad, dtype=float)
        if grad.shape != self.features.shape:
            raise InvalidInputError(
                f"grad: must have shape {self.features.shape}, got shape {grad.shape}"
            )
        return _obs_kernels.PULLBACK(self.features, grad, self.jacobians, self.floor_slot)

    def feature_jacobian(self) -> np.ndarray:
        """(L, M, 6, n) ∂features/∂q, dense (tests, small clouds; ``pullback`` is cheaper)."""
        p, nrm = self.features[..., :3], self.features[..., 3:]
        V, W = self.jacobians[:, None, :3], self.jacobians[:, None, 3:]
        # −ω × x = [x]× ω
        dp = _skew(p) @ W - V
        if self.floor_slot:
            nf = nrm[:, -1]
            dp[:, -1] += V[:, 0] - np.einsum("li,lk,lkj->lij", nf, nf, V[:, 0])
        dn = _skew(nrm) @ W
        return np.concatenate([dp, dn], axis=2)


@dataclass(frozen=True)
class LinkCloudBatch:
    """:class:`LinkClouds` of B configurations in one cloud, stacked along a leading axis.

    Attributes:
        features: (B, L, M, 6); rotations: (B, L, 3, 3); origins: (B, L, 3);
        jacobians: (B, L, 6, n); floor_slot: as :class:`LinkClouds`; cloud: the world cloud.
    """

    features: np.ndarray
    rotations: np.ndarray
    origins: np.ndarray
    jacobians: np.ndarray
    floor_slot: bool
    cloud: PointCloud


class LinkCloudBuilder:
    """Forms :class:`LinkClouds` of a robot; holds its own pinocchio data (not thread-safe).

    Args:
        robot: the robot.
        settings: the per-link selection.
        floor: whether the scene has a floor (a floor point is added when settings allow).
        rng: the generator of ``"uniform"`` draws.
    """

    def __init__(self, robot: Robot, settings: LinkCloudSettings, *, floor: bool,
                 rng: np.random.Generator) -> None:
        self.robot = robot
        self.settings = settings
        self.rng = rng
        self.floor = bool(floor) and settings.floor_point
        self._model = robot.model
        self._data = robot.model.createData()
        self.joints = tuple(range(1, robot.model.njoints))
        # spheres covering each link's bodies (the frame origin for a link with none): link l
        # has spheres _sphere_start[l]:_sphere_start[l + 1]
        centres: list[np.ndarray] = []
        radii: list[float] = []
        starts: list[int] = []
        for j in self.joints:
            starts.append(len(centres))
            for b in robot.bodies:
                if b.joint == j:
                    c, r = covering_spheres(b.points)
                    centres += list(c)
                    radii += list(r)
            if len(centres) == starts[-1]:
                centres.append(np.zeros(3))
                radii.append(0.0)
        self._sphere_c = np.array(centres)
        self._sphere_r = np.array(radii)
        self._sphere_start = np.array([*starts, len(centres)], dtype=np.int64)

    def output_shape(self, n_slots: int) -> tuple[int, int, int]:
        """(L, M, 6) of the features for a cloud of ``n_slots`` slots."""
        k = n_slots if self.settings.selection == "all" else self.settings.points_per_link
        assert k is not None  # points_per_link is required unless "all" (LinkCloudSettings)
        return (len(self.joints), k + int(self.floor), POINT_FEATURES)

    def frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L, 3, 3) rotations, (L, 3) origins and (L, 6, n) LOCAL Jacobians at (n,) ``q``."""
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q)
        R = np.empty((len(self.joints), 3, 3))
        o = np.empty((len(self.joints), 3))
        J = np.empty((len(self.joints), 6, model.nv))
        for i, j in enumerate(self.joints):
            M = data.oMi[j]
            R[i] = M.rotation
            o[i] = M.translation
            J[i] = pin.getJointJacobian(model, data, j, pin.LOCAL)
        return R, o, J

    def select(self, R: np.ndarray, o: np.ndarray, cloud: PointCloud) -> np.ndarray | None:
        """(L, K) slots per link, or None for ``"all"``."""
        s = self.settings
        if s.selection == "all":
            return None
        K = s.points_per_link
        assert K is not None  # required unless "all" (LinkCloudSettings)
        L = len(self.joints)
        cand = np.flatnonzero(cloud.valid)
        if not len(cand):
            cand = np.arange(len(cloud))
        if s.selection == "uniform":
            return cand[self.rng.integers(0, len(cand), size=(L, K))]
        d = _obs_kernels.LINK_DISTANCE(cloud.points, cand, R, o, self._sphere_c, self._sphere_r,
                                       self._sphere_start)
        if len(cand) > K:
            near = np.argpartition(d, K - 1, axis=1)[:, :K]
        else:
            # fewer candidates than K: all of them, repeated in order of distance
            near = np.argsort(d, axis=1, kind="stable")[:, np.arange(K) % len(cand)]
        return cand[near]

    def transform(self, R: np.ndarray, o: np.ndarray, cloud: PointCloud,
                  indices: np.ndarray | None) -> np.ndarray:
        """(L, M, 6) features of ``cloud`` in the frames (R, o) (module docstring)."""
        idx = _obs_kernels.EVERY if indices is None else indices
        return _obs_kernels.TRANSFORM(cloud.points, cloud.normals, idx, R, o, self.floor)

    def compiled_spec(self, cloud: PointCloud) -> LinkCloudSpec | NotCompiled:
        """What the compiled observation needs to form :meth:`build`'s features of the static
        ``cloud`` (:class:`~cbfinc.compiled.LinkCloudSpec`; its grid index built here), or a
        :class:`NotCompiled` (numba off, a selection other than ``"nearest"``, a chain the
        compiled kinematics do not model, a subclass that redefines a method)."""
        from cbfinc.compiled import cloud_index as _cloud_index
        from cbfinc.compiled import state_kernels as _state_kernels

        refused = not_overridden(self, LinkCloudBuilder, "observation")
        if refused is not None:
            return refused
        if not _cloud_index.USE_NUMBA:
            return NotCompiled("kernels", "numba is off (CBFINC_KERNELS=numpy)")
        if self.settings.selection != "nearest":
            return NotCompiled("observation", f"the per-link selection "
                                              f"'{self.settings.selection}': the compiled "
                                              "observation takes the nearest points")
        chain = _state_kernels.chain_constants(self._model)
        if chain is None:
            return NotCompiled("observation", f"robot '{self.robot.name}' has a joint the "
                                              "compiled kinematics do not model")
        parent, idx_q, kind, axis, placement = chain
        cand = np.flatnonzero(cloud.valid)
        if not len(cand):
            cand = np.arange(len(cloud))
        points = np.ascontiguousarray(cloud.points, dtype=np.float64)
        return LinkCloudSpec(
            points, np.ascontiguousarray(cloud.normals, dtype=np.float64),
            _cloud_index.build_grid(points, cand), int(self.settings.points_per_link or 0),
            self.floor, np.ascontiguousarray(self._sphere_c, dtype=np.float64),
            np.ascontiguousarray(self._sphere_r, dtype=np.float64), self._sphere_start,
            np.ascontiguousarray(np.stack([parent, idx_q, kind]), dtype=np.int64),
            np.ascontiguousarray(np.column_stack([axis, placement]), dtype=np.float64))

    def build(self, q: np.ndarray, cloud: PointCloud) -> LinkClouds:
        """The :class:`LinkClouds` of ``cloud`` at (n,) configuration ``q``."""
        R, o, J = self.frames(q)
        idx = self.select(R, o, cloud)
        return LinkClouds(features=self.transform(R, o, cloud, idx), rotations=R, origins=o,
                          jacobians=J, floor_slot=self.floor, indices=idx, cloud=cloud)

    def build_batch(self, Q: np.ndarray, cloud: PointCloud) -> LinkCloudBatch:
        """:class:`LinkCloudBatch` of ``cloud`` at (B, n) configurations ``Q``.

        Memory: B·L·M·6 doubles (the Panda with M = 1025: 344 kB per configuration).
        """
        Q = np.asarray(Q, dtype=float)
        n = self.robot.n_dof
        if Q.ndim != 2 or Q.shape[1] != n or not np.all(np.isfinite(Q)):
            raise InvalidInputError(
                f"Q: must be a finite (B, {n}) array of configurations, got shape {Q.shape}"
            )
        items = [self.build(q, cloud) for q in Q]
        L, M, F = self.output_shape(len(cloud))
        if not items:
            return LinkCloudBatch(features=np.zeros((0, L, M, F)),
                                  rotations=np.zeros((0, L, 3, 3)), origins=np.zeros((0, L, 3)),
                                  jacobians=np.zeros((0, L, 6, n)), floor_slot=self.floor,
                                  cloud=cloud)
        return LinkCloudBatch(
            features=np.stack([c.features for c in items]),
            rotations=np.stack([c.rotations for c in items]),
            origins=np.stack([c.origins for c in items]),
            jacobians=np.stack([c.jacobians for c in items]),
            floor_slot=self.floor, cloud=cloud,
        )
