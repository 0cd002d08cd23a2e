"""A robot arm: kinematics from pinocchio, collision geometry as coal convex shapes.

One loader (:meth:`Robot.from_urdf`) builds every robot: the Panda, the Magician and any URDF
(+ SRDF) a user passes. Mesh collision geometry is replaced by its convex hull (coal's
``buildConvexHull``): raw meshes give wrong penetration depths and are ~40x slower;
primitives (box, cylinder, sphere, capsule) are kept as they are, since coal handles them exactly.

Each collision geometry carries a bounding sphere in its parent joint's frame. The geometry module
uses those spheres to cull far pairs before calling coal; the bound is exact (a convex body inside a
sphere is never closer to an obstacle than the sphere), so culling never changes a distance.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from cbfinc._checks import as_real_array
from cbfinc.errors import InvalidInputError, RobotModelError
from cbfinc.files import read_text
from cbfinc.robots.collision_pairs import (
    _level_joints,
    _self_pairs,
    _srdf_disabled_pairs,
    check_srdf_links,
)
from cbfinc.robots.urdf_checks import check_urdf_axes, check_urdf_model, quiet_build


@dataclass(frozen=True)
class CollisionBody:
    """One convex collision geometry attached to a joint of the robot.

    Attributes:
        name: pinocchio geometry name (e.g. ``panda_link3_0``).
        link: name of the URDF link the geometry belongs to.
        joint: pinocchio joint index the geometry moves with (0 = fixed to the world).
        shape: coal convex shape (convex hull or primitive) in the geometry frame.
        placement: (4, 4) pose of the geometry frame in the joint frame.
        sphere_center: (3,) centre of a sphere enclosing the shape, in the joint frame [m].
        sphere_radius: radius of that sphere [m].
        points: (P, 3) points of the shape's hull (vertices, or corners of a box enclosing a
            primitive) in the joint frame [m]; used to bound how far the body can move.
    """

    name: str
    link: str
    joint: int
    shape: coal.CollisionGeometry
    placement: np.ndarray
    sphere_center: np.ndarray
    sphere_radius: float
    points: np.ndarray


def _shape_points(shape: coal.CollisionGeometry) -> np.ndarray:
    """(P, 3) points whose convex hull contains ``shape``, in the shape's own frame."""
    if isinstance(shape, coal.ConvexBase):
        return np.array(shape.points(), dtype=float).reshape(-1, 3)
    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide, dtype=float)
    elif isinstance(shape, coal.Sphere):
        h = np.full(3, shape.radius)
    elif isinstance(shape, coal.Cylinder):
        h = np.array([shape.radius, shape.radius, shape.halfLength])
    elif isinstance(shape, coal.Capsule):
        h = np.array([shape.radius, shape.radius, shape.halfLength + shape.radius])
    else:
        raise RobotModelError(
            f"unsupported collision shape {type(shape).__name__}; use meshes, boxes, cylinders, "
            "spheres or capsules"
        )
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return signs * h


def _convexify(geometry: coal.CollisionGeometry) -> coal.CollisionGeometry:
    """Return a convex shape for ``geometry``: the convex hull of a mesh, a primitive unchanged."""
    if isinstance(geometry, coal.BVHModelBase):
        geometry.buildConvexHull(True, "Qt")
        return geometry.convex
    return geometry


def _bounding_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """A sphere enclosing (P, 3) ``points``: bounding-box centre, radius to the farthest."""
    center = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = float(np.max(np.linalg.norm(points - center, axis=1)))
    return center, radius


def _package_share_dirs() -> list[str]:
    """Folders that hold ``example-robot-data`` (cmeel installs it under site-packages)."""
    import site

    dirs = []
    for sp in [*site.getsitepackages(), site.getusersitepackages()]:
        share = os.path.join(sp, "cmeel.prefix", "share")
        if os.path.isdir(share):
            dirs.append(share)
    return dirs


def _is_revolute(shortname: str) -> bool:
    """Whether a pinocchio joint short name (e.g. ``JointModelRZ``) is a bounded revolute."""
    return "RevoluteUnaligned" in shortname or shortname.endswith(("RX", "RY", "RZ"))


def _is_prismatic(shortname: str) -> bool:
    """Whether a pinocchio joint short name (e.g. ``JointModelPZ``) is prismatic."""
    return "PrismaticUnaligned" in shortname or shortname.endswith(("PX", "PY", "PZ"))


def _check_joints(model: pin.Model, name: str) -> None:
    """Refuse a model with any joint other than revolute or prismatic (RobotModelError)."""
    if model.nq != model.nv:
        raise RobotModelError(
            f"robot '{name}' has joints with nq != nv (continuous/spherical/floating); "
            "only revolute and prismatic joints are supported"
        )
    for j in range(1, model.njoints):
        shortname = model.joints[j].shortname()
        if not (_is_revolute(shortname) or _is_prismatic(shortname)):
            raise RobotModelError(
                f"joint '{model.names[j]}' of robot '{name}' has type {shortname}; only "
                "revolute and prismatic joints are supported"
            )


def _velocity_bounds(u_max: np.ndarray, n_dof: int, name: str) -> np.ndarray:
    """``u_max`` as an (n_dof,) float array of positive velocity bounds [rad/s or m/s]."""
    u = np.asarray(u_max, dtype=float)
    if u.shape != (n_dof,) or not np.all(u > 0):
        raise RobotModelError(
            f"robot '{name}': velocity bounds must be {n_dof} positive numbers, "
            f"got {u.tolist()}"
        )
    return u


def _acceleration_bounds(a_max: np.ndarray | None, n_dof: int, name: str) -> np.ndarray | None:
    """``a_max`` as a read-only (n_dof,) array of finite positive acceleration bounds
    [rad/s^2 or m/s^2], or None where none are given."""
    if a_max is None:
        return None
    a = np.asarray(a_max, dtype=float)
    if a.shape != (n_dof,) or not np.all(np.isfinite(a)) or not np.all(a > 0):
        raise RobotModelError(
            f"robot '{name}': acceleration bounds must be {n_dof} finite positive "
            f"numbers, got {np.ravel(a).tolist()}"
        )
    a.flags.writeable = False
    return a


def _collision_bodies(model: pin.Model, collision_model: pin.GeometryModel,
                      name: str) -> tuple[CollisionBody, ...]:
    """The convex collision bodies of ``collision_model``, in its geometry order, with their
    points and bounding spheres in their joint's frame (RobotModelError where there are none)."""
    bodies = []
    for go in collision_model.geometryObjects:
        shape = _convexify(go.geometry)
        local_pts = _shape_points(shape)
        M = go.placement.homogeneous
        pts = local_pts @ M[:3, :3].T + M[:3, 3]
        center, radius = _bounding_sphere(pts)
        link = model.frames[go.parentFrame].name
        bodies.append(
            CollisionBody(
                name=go.name,
                link=link,
                joint=int(go.parentJoint),
                shape=shape,
                placement=M.copy(),
                sphere_center=center,
                sphere_radius=radius,
                points=pts,
            )
        )
    if not bodies:
        raise RobotModelError(f"robot '{name}' has no collision geometry")
    return tuple(bodies)


class Robot:
    """A fixed-base serial arm with joint limits, velocity bounds and convex collision bodies.

    Build it with :meth:`from_urdf` (or :func:`cbfinc.robots.panda` / :func:`magician`).

    Attributes:
        name: short robot name (``panda``, ``magician``, or the URDF's name).
        n_dof: number of actuated joints n.
        joint_names: the n joint names, in configuration order.
        lower, upper: (n,) joint limits [rad or m].
        u_max: (n,) joint velocity bounds [rad/s or m/s].
        a_max: (n,) joint acceleration bounds [rad/s² or m/s²], or None when the robot data
            give none (then a trajectory can only be timed at the velocity bounds; the
            post-processing of :mod:`cbfinc.planning.postprocess` needs them).
        bodies: the collision bodies (convex), in pinocchio geometry order.
        floor_exempt: indices of bodies that are never checked against the floor: every body
            whose height no configuration changes (fixed to the world, or moved only by
            joints about vertical axes, such as a first link turning about the base's z) and
            those of ``floor_exempt_links``.
        self_pairs: (P, 2) body index pairs checked for self-collision (all pairs of bodies on
            different links, minus those the SRDF disables and those on the same joint).
        reach: (n,) bound on how far any point of any body moves per unit motion of each joint
            [m/rad]: the distance from joint i's origin to the farthest point downstream of it.
    """

    def __init__(
        self,
        *,
        name: str,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        disabled_link_pairs: set[frozenset[str]],
        floor_exempt_links: Iterable[str],
        u_max: np.ndarray,
        a_max: np.ndarray | None = None,
    ) -> None:
        self.name = name
        #: the URDF text and ``package://`` folders (set by :meth:`from_urdf`), for the
        #: visual meshes of :mod:`cbfinc.view.meshes`; None for a robot built otherwise
        self.urdf_xml: str | None = None
        self.package_dirs: tuple[str, ...] = ()
        self.model = model
        self.data = model.createData()
        self.n_dof = model.nq
        _check_joints(model, name)
        self.joint_names = tuple(model.names[j] for j in range(1, model.njoints))
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))):
            raise RobotModelError(f"robot '{name}' has unbounded joints; give every joint limits")
        self.u_max = _velocity_bounds(u_max, self.n_dof, name)
        self.a_max: np.ndarray | None = _acceleration_bounds(a_max, self.n_dof, name)

        self.bodies: tuple[CollisionBody, ...] = _collision_bodies(model, collision_model, name)
        bodies = self.bodies
        link_names = {b.link for b in bodies}
        exempt = set(floor_exempt_links)
        unknown = exempt - link_names
        if unknown:
            raise InvalidInputError(
                f"floor-exempt links {sorted(unknown)} are not links of robot '{name}' "
                f"(links: {sorted(link_names)})"
            )
        # bodies whose height no motion changes (fixed to the world, or moved only by joints
        # turning about vertical axes) keep one floor distance: a base resting on the floor
        # would refuse every configuration, a first link next to it would be BOUNDARY in every
        # sample, and neither says anything about the motion
        level = _level_joints(model)
        self.floor_exempt = tuple(i for i, b in enumerate(bodies)
                                  if b.link in exempt or b.joint in level)
        self.link_names = tuple(dict.fromkeys(b.link for b in bodies))

        self.self_pairs = _self_pairs(bodies, disabled_link_pairs)
        self.reach = self._reach_bound()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        urdf: str | os.PathLike,
        srdf: str | os.PathLike | None = None,
        *,
        name: str | None = None,
        package_dirs: Sequence[str | os.PathLike] = (),
        locked_joints: Mapping[str, float] | None = None,
        floor_exempt_links: Iterable[str] = (),
        u_max: Sequence[float] | None = None,
        a_max: Sequence[float] | None = None,
    ) -> Robot:
        """Load a robot from a URDF file (and optionally an SRDF of pairs that never collide).

        Args:
            urdf: path to the URDF file.
            srdf: path to an SRDF file whose ``<disable_collisions>`` pairs are not checked.
            name: robot name (default: the URDF's ``<robot name>``).
            package_dirs: folders in which ``package://`` URIs are resolved (the installed
                ``example-robot-data`` share folder is always added).
            locked_joints: joints held fixed at the given value (e.g. the Panda's fingers) and
                removed from the configuration.
            floor_exempt_links: links never checked against the floor, besides those whose
                height no configuration changes (always exempt: fixed to the world, or moved
                only by joints about vertical axes).
            u_max: (n,) velocity bounds; default: the URDF's ``<limit velocity>``.
            a_max: (n,) acceleration bounds [rad/s²]; default None (URDF has no field for them).
        """
        urdf_path = Path(urdf)
        if not urdf_path.is_file():
            raise RobotModelError(f"URDF file not found: {urdf_path}")
        # read here first: size-capped, UTF-8 (pinocchio would read a 5 GiB file to its end)
        urdf_xml = read_text(urdf_path, "URDF")
        dirs = [str(p) for p in package_dirs] + _package_share_dirs() + [str(urdf_path.parent)]
        model, cmodel = quiet_build(lambda: pin.buildModelsFromUrdf(
            str(urdf_path), package_dirs=dirs, geometry_types=[pin.COLLISION]
        ), str(urdf_path))  # visual meshes (the Panda's: 10 MB of COLLADA, 0.5 s) only where drawn
        check_urdf_model(model, cmodel, str(urdf_path))
        check_urdf_axes(urdf_xml, str(urdf_path))
        locked = dict(locked_joints or {})
        if locked:
            q_ref = pin.neutral(model)
            ids = []
            for jname, value in locked.items():
                if not model.existJointName(jname):
                    raise RobotModelError(f"locked joint '{jname}' is not in {urdf_path.name}")
                jid = model.getJointId(jname)
                q_ref[model.joints[jid].idx_q] = value
                ids.append(jid)
            model, (cmodel,) = pin.buildReducedModel(model, [cmodel], ids, q_ref)
        disabled: set[frozenset[str]] = set()
        if srdf is not None:
            srdf_path = Path(srdf)
            if not srdf_path.is_file():
                raise RobotModelError(f"SRDF file not found: {srdf_path}")
            where = f"SRDF {srdf_path}"
            disabled = _srdf_disabled_pairs(read_text(srdf_path, "SRDF"), where)
            check_srdf_links(disabled, (f.name for f in model.frames), where)
        if u_max is None:
            u_max_arr = np.array(model.velocityLimit, dtype=float)
        else:
            u_max_arr = np.asarray(u_max, dtype=float)
        robot = cls(
            name=name or model.name,
            model=model,
            collision_model=cmodel,
            disabled_link_pairs=disabled,
            floor_exempt_links=floor_exempt_links,
            u_max=u_max_arr,
            a_max=None if a_max is None else np.asarray(a_max, dtype=float),
        )
        # for drawing: the visual geometry is loaded from these only where it is drawn
        robot.urdf_xml = urdf_xml
        robot.package_dirs = tuple(dirs)
        return robot

    @classmethod
    def from_urdf_string(cls, urdf_text: str, srdf_text: str | None = None, **kwargs) -> Robot:
        """Like :meth:`from_urdf`, from URDF (and SRDF) text: written to a temporary folder."""
        with tempfile.TemporaryDirectory() as tmp:
            up = Path(tmp) / "robot.urdf"
            up.write_text(urdf_text)
            sp = None
            if srdf_text is not None:
                sp = Path(tmp) / "robot.srdf"
                sp.write_text(srdf_text)
            return cls.from_urdf(up, sp, **kwargs)

    def _reach_bound(self) -> np.ndarray:
        """(n,) bound on point speed per unit joint speed [m/rad]; see :attr:`reach`.

        A point at distance ρ from a revolute axis moves at most ρ·|Δq| when the joint turns by
        Δq (arc ≥ chord), and ρ ≤ its distance to the joint origin. That distance is bounded
        by the chain of joint-origin offsets down to the point's joint plus the point's own
        offset in that joint's frame, whatever the configuration. Prismatic joints move every
        downstream point by exactly |Δq|.
        """
        model = self.model
        n = self.n_dof
        reach = np.zeros(n)
        # farthest body point from each joint's own origin, in that joint's frame
        own = np.zeros(model.njoints)
        for b in self.bodies:
            own[b.joint] = max(own[b.joint], float(np.max(np.linalg.norm(b.points, axis=1))))
        offset = np.array([np.linalg.norm(model.jointPlacements[j].translation)
                           for j in range(model.njoints)])
        # a prismatic joint downstream lengthens the lever arm by up to its largest travel
        for j in range(1, model.njoints):
            if _is_prismatic(model.joints[j].shortname()):
                i = model.joints[j].idx_q
                offset[j] += max(abs(self.lower[i]), abs(self.upper[i]))
        for j in range(1, model.njoints):
            idx = model.joints[j].idx_q
            if _is_prismatic(model.joints[j].shortname()):
                reach[idx] = 1.0
                continue
            best = 0.0
            # walk every descendant joint k, summing offsets from j to k
            for k in range(j, model.njoints):
                path_len, m, ok = 0.0, k, False
                while m > 0:
                    if m == j:
                        ok = True
                        break
                    path_len += offset[m]
                    m = model.parents[m]
                if ok:
                    best = max(best, path_len + own[k])
            reach[idx] = best
        return reach

    # ------------------------------------------------------------------ queries
    def check_configuration(self, q: Sequence[float] | np.ndarray, what: str = "q") -> np.ndarray:
        """Return ``q`` as a float (n,) array, or raise InvalidInputError naming ``what``."""
        arr = as_real_array(q, what)  # complex and unconvertible values: one line
        if arr.shape != (self.n_dof,):
            raise InvalidInputError(
                f"{what}: robot '{self.name}' needs {self.n_dof} joint values, got shape "
                f"{arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"{what}: joint values must be finite, got {arr.tolist()}")
        return arr

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether (n,) ``q`` lies inside the joint limits (within ``tol``)."""
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def sample_uniform(self, rng: np.random.Generator, size: int | None = None) -> np.ndarray:
        """Configurations uniform in the joint-limit box: (n,) or (size, n)."""
        shape = (self.n_dof,) if size is None else (size, self.n_dof)
        return rng.uniform(self.lower, self.upper, size=shape)

    def joint_poses(self, q: np.ndarray) -> np.ndarray:
        """(njoints, 4, 4) world poses of every pinocchio joint frame (index 0 = world)."""
        pin.forwardKinematics(self.model, self.data, q)
        return np.array([M.homogeneous for M in self.data.oMi.tolist()])

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """World (4, 4) pose of each collision link's frame at configuration q."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        out = {}
        for link in self.link_names:
            fid = self.model.getFrameId(link)
            out[link] = self.data.oMf[fid].homogeneous.copy()
        return out

    def body_poses(self, q: np.ndarray) -> np.ndarray:
        """(B, 4, 4) world poses of every collision body's geometry frame."""
        H = self.joint_poses(q)
        return np.array([H[b.joint] @ b.placement for b in self.bodies])

    def point_jacobian(self, q: np.ndarray, joint: int, point: np.ndarray) -> np.ndarray:
        """(3, n) linear Jacobian of a point rigidly attached to ``joint``, given in world coords.

        Args:
            q: (n,) configuration.
            joint: pinocchio joint index the point moves with.
            point: (3,) the point's current world position [m].
        """
        pin.computeJointJacobians(self.model, self.data, q)
        return self.point_jacobian_from_data(self.data, joint, point)

    def point_jacobian_from_data(self, data: pin.Data, joint: int, point: np.ndarray
                                 ) -> np.ndarray:
        """Point Jacobian (3, n) from ``data`` on which ``computeJointJacobians`` already ran."""
        if joint == 0:
            return np.zeros((3, self.n_dof))
        J = pin.getJointJacobian(self.model, data, joint, pin.LOCAL_WORLD_ALIGNED)
        r = point - data.oMi[joint].translation
        # v_point = v_joint + ω × r  =>  J_p = J_v − [r]× J_ω (cross product written out:
        # np.cross costs ~15 µs of overhead here)
        w = J[3:]
        return J[:3] + np.array([w[1] * r[2] - w[2] * r[1],
                                 w[2] * r[0] - w[0] * r[2],
                                 w[0] * r[1] - w[1] * r[0]])

    def __repr__(self) -> str:
        return f"Robot(name={self.name!r}, n_dof={self.n_dof}, bodies={len(self.bodies)})"
