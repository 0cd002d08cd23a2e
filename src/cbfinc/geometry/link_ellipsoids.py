"""Ellipsoids bounding a robot's links, and their scaling factors to a scene's obstacles.

The hand-crafted CBF (hCBF) baseline wraps links in ellipsoids. :func:`fit_link_ellipsoids`
fits one per group of links, once, deterministically: the minimum-volume ellipsoid enclosing
the hull vertices of the group's collision bodies (:func:`cbfinc.compiled.ellipsoid_scaling.
fit_ellipsoid`), so every collision body of the group lies inside its ellipsoid. For the Panda the
groups are the paper's: links 3, 4, 5, 6, 7 and the hand (with both fingers, which move with it).

:class:`EllipsoidScalings` evaluates, at a configuration, the minimum uniform scaling factor α
of every ellipsoid against every box and the floor, with the exact ∂α/∂q (see
:mod:`cbfinc.compiled.ellipsoid_scaling` for the program and the envelope-theorem gradient).
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cbfinc.compiled.ellipsoid_scaling import all_scalings, ellipsoid_volume, fit_ellipsoid
from cbfinc.errors import InvalidInputError
from cbfinc.robots.robot import Robot
from cbfinc.robots.robot_profile import profile_of
from cbfinc.scene.scene import Scene

# The default fit per robot object: fitting takes ~2 s and every controller built for a new scene
# needs the same shapes.
_DEFAULT_FITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True)
class LinkEllipsoid:
    """An ellipsoid {x : (x − c)ᵀA(x − c) <= 1} rigidly attached to a joint.

    Attributes:
        name: the group's name (e.g. ``link3``).
        links: the URDF links whose collision bodies it encloses.
        joint: pinocchio joint index it moves with.
        A: (3, 3) shape matrix in the joint frame [1/m²], symmetric positive definite.
        center: (3,) centre c in the joint frame [m].
        volume: its volume [m³].
        hull_volume: volume of the convex hull of the enclosed bodies' points [m³];
            ``volume / hull_volume`` is the over-approximation.
        floor: whether it is checked against the floor (no enclosed link is floor-exempt).
    """

    name: str
    links: tuple[str, ...]
    joint: int
    A: np.ndarray
    center: np.ndarray
    volume: float
    hull_volume: float
    floor: bool


def default_link_groups(robot: Robot) -> Mapping[str, tuple[str, ...]]:
    """The hCBF link groups of ``robot``'s profile (ellipsoid name -> links it bounds).

    Raises:
        InvalidInputError: the robot's profile defines none (or it has no profile).
    """
    profile = profile_of(robot)
    if profile is None or profile.hcbf_links is None:
        raise InvalidInputError(f"robot: {robot.name!r} has no hCBF link groups in its profile "
                                "(hcbf_links); pass groups")
    return profile.hcbf_links


def fit_link_ellipsoids(robot: Robot, groups: Mapping[str, Sequence[str]] | None = None
                        ) -> tuple[LinkEllipsoid, ...]:
    """One bounding ellipsoid per group of links (default: the ``hcbf_links`` of the robot's
    profile, for the Panda the paper's (FACTS.md, "Baselines"); fitted once per robot object
    and reused).

    Args:
        robot: the robot; its collision bodies' hull points are the data.
        groups: ellipsoid name -> links; all bodies of a group must move with one joint.

    Raises:
        InvalidInputError: a link is not a collision link of ``robot``, or a group spans joints,
            or no groups are given and the robot's profile has none.
    """
    if groups is None:
        if robot not in _DEFAULT_FITS:
            _DEFAULT_FITS[robot] = fit_link_ellipsoids(robot, default_link_groups(robot))
        return _DEFAULT_FITS[robot]
    exempt = {robot.bodies[i].link for i in robot.floor_exempt}
    out = []
    for name, links in groups.items():
        links = tuple(links)
        bodies = [b for b in robot.bodies if b.link in links]
        missing = set(links) - {b.link for b in bodies}
        if not links or missing:
            raise InvalidInputError(
                f"groups[{name!r}]: must name collision links of robot '{robot.name}', got "
                f"unknown {sorted(missing) if missing else 'empty group'}"
            )
        joints = {b.joint for b in bodies}
        if len(joints) != 1:
            raise InvalidInputError(
                f"groups[{name!r}]: links must move with one joint, got joints {sorted(joints)}"
            )
        pts = np.concatenate([b.points for b in bodies])
        from scipy.spatial import ConvexHull  # 0.25 s to import: only where fitted

        hull = ConvexHull(pts)
        A, c = fit_ellipsoid(pts[hull.vertices])
        for a in (A, c):
            a.flags.writeable = False
        out.append(LinkEllipsoid(name, links, joints.pop(), A, c, ellipsoid_volume(A),
                                 float(hull.volume), not (set(links) & exempt)))
    return tuple(out)


@dataclass(frozen=True)
class ScalingEvaluation:
    """Every ellipsoid-obstacle scaling factor at one configuration (E ellipsoids, K boxes).

    Attributes:
        alpha: (E, K + 1) α (column K: the floor; inf where not checked) [-]; α > 1 separated.
        grad: (E, K + 1, n) ∂α/∂q [1/rad] (0 where α is 0 or inf).
        dalpha_dt: (E, K + 1) ∂α/∂t from the boxes' velocities [1/s] (0 for static boxes).
        points: (E, K + 1, 3) the minimisers x* (the obstacle's point nearest in the
            ellipsoid's metric) [m].
    """

    alpha: np.ndarray
    grad: np.ndarray
    dalpha_dt: np.ndarray
    points: np.ndarray


class _SceneArrays:
    """A scene's boxes laid out for the kernel: rotations, centres, half extents, velocities."""

    def __init__(self, scene: Scene) -> None:
        if scene.shapes:  # the ellipsoid-box barrier has no form for a round primitive
            raise InvalidInputError("scene: the hCBF barrier handles boxes only, and this "
                                    f"scene has {len(scene.shapes)} cylinders/spheres/capsules")
        K = len(scene)
        self.scene = scene
        self.R = np.ascontiguousarray(scene.rotations.reshape(K, 3, 3), dtype=np.float64)
        self.b = np.ascontiguousarray(scene.centers.reshape(K, 3), dtype=np.float64)
        self.h = np.ascontiguousarray(scene.half_extents.reshape(K, 3), dtype=np.float64)
        # the floor does not move: its column gets zero velocity
        self.v = np.zeros((K + 1, 3))
        self.v[:K] = scene.velocities.reshape(K, 3)
        self.moving = bool(np.any(self.v != 0.0))


class EllipsoidScalings:
    """α and ∂α/∂q of a robot's link ellipsoids against a scene's boxes (and floor).

    Args:
        robot: the robot (its pinocchio model gives the kinematics and Jacobians).
        ellipsoids: the shapes; default :func:`fit_link_ellipsoids` for the robot.
    """

    def __init__(self, robot: Robot, ellipsoids: Sequence[LinkEllipsoid] | None = None) -> None:
        self.robot = robot
        self.ellipsoids = tuple(fit_link_ellipsoids(robot) if ellipsoids is None
                                else ellipsoids)
        if not self.ellipsoids:
            raise InvalidInputError("ellipsoids: must hold at least one LinkEllipsoid, got 0")
        E = len(self.ellipsoids)
        self._model = robot.model
        self._data = robot.model.createData()  # own data: the robot's is shared with others
        self._joint = np.array([e.joint for e in self.ellipsoids], dtype=np.int64)
        self._c = np.array([e.center for e in self.ellipsoids])
        self._A = np.array([e.A for e in self.ellipsoids])
        self._Ainv = np.array([np.linalg.inv(e.A) for e in self.ellipsoids])
        self._floor = np.array([e.floor for e in self.ellipsoids])
        self._joints = sorted(set(self._joint.tolist()))
        self._C = np.empty((E, 3))
        self._scene: _SceneArrays | None = None

    def _scene_arrays(self, scene: Scene) -> _SceneArrays:
        # rebuilt only when another scene object comes in (the planner passes the same one)
        if self._scene is None or self._scene.scene is not scene:
            if not isinstance(scene, Scene):
                raise InvalidInputError(f"scene: must be a Scene, got {type(scene).__name__}")
            self._scene = _SceneArrays(scene)
        return self._scene

    def evaluate(self, q: np.ndarray, scene: Scene, *, gradient: bool = True
                 ) -> ScalingEvaluation:
        """All scaling factors (and their derivatives) at (n,) joint angles ``q`` [rad].

        Args:
            q: (n,) configuration [rad], finite.
            scene: the obstacles; the floor column is inf when ``scene.floor`` is False.
            gradient: compute ``grad`` and ``dalpha_dt`` (else they are zeros).
        """
        q = self.robot.check_configuration(q)
        S = self._scene_arrays(scene)
        E, K, n = len(self.ellipsoids), len(S.b), self.robot.n_dof
        model, data = self._model, self._data
        if gradient:
            pin.computeJointJacobians(model, data, q)
        else:
            pin.forwardKinematics(model, data, q)
        H = np.concatenate([M.homogeneous[:3] for M in data.oMi.tolist()])
        P = np.ascontiguousarray(H.reshape(-1, 3, 4).transpose(0, 2, 1).reshape(-1, 12))
        alpha = np.empty((E, K + 1))
        X = np.empty((E, K + 1, 3))
        W = np.empty((E, K + 1, 3))
        all_scalings(P, self._joint, self._c, self._A, self._Ainv, S.R, S.b, S.h,
                     self._floor & scene.floor, alpha, X, W, self._C)
        grad = np.zeros((E, K + 1, n))
        dadt = np.zeros((E, K + 1))
        if gradient:
            finite = np.isfinite(alpha) & (alpha > 0.0)
            inv = np.where(finite, 1.0 / np.where(finite, alpha, 1.0), 0.0)
            for j in self._joints:
                if j == 0:
                    continue  # fixed to the world: no dependence on q
                rows = self._joint == j
                J = pin.getJointJacobian(model, data, j, pin.LOCAL_WORLD_ALIGNED)  # (6, n)
                w = W[rows]
                r = X[rows] - P[j, 9:12]
                # wᵀ v(x*) = wᵀ v_j + ω·(r × w): one (.., 6) row against the joint Jacobian
                six = np.concatenate([w, np.cross(r, w)], axis=-1)
                grad[rows] = -(six @ J) * inv[rows][..., None]
            if S.moving:
                dadt = np.einsum("ekd,kd->ek", W, S.v) * inv
        return ScalingEvaluation(alpha, grad, dadt, X)
