"""The partial observation: two simulated LiDARs on the arm, exact ray casting, fixed-size output.

Sensors (as the authors): one at the frame origin of the last joint's link, one at that of the link
of joint ``n // 2`` counted from 0 (the authors' PyBullet link index), i.e. pinocchio joints n and
n // 2 + 1: the Panda's ``panda_link7`` and ``panda_link4``, the Magician's links 4 and 3 (the
``lidar_mounts`` of their profiles; a robot folder's profile names its own links). Rays are
fixed in each sensor's frame (the authors' were fixed in the world): each sensor casts the same
deterministic Fibonacci-sphere set of directions, the rays split evenly between the sensors (the
first takes any remainder; the authors split at random per call). Range 1 m. Rays see boxes,
cylinders, spheres, capsules and the floor, not the robot itself. Ray casting is exact
(:mod:`cbfinc.compiled.obs_kernels` for boxes and the floor, :func:`cast_primitives`).

Fixed size (docs/architecture.md, "Observations"): the cloud has one slot per ray, in ray order. A
ray that hit gives its hit point and the outward normal of the face hit (``valid`` True). A ray
that missed takes a copy of a hit, cyclically: the k-th missed slot copies the (k mod H)-th hit of
the H hits in ray order (``valid`` False). Copies leave a max-pooled PointNet feature unchanged (a
set with duplicates has the same maximum); the authors copied each sensor's first hit, which
crashed when a sensor saw nothing. When no ray hits anything, every slot holds its ray's end point
at full range with the normal facing the sensor (a virtual surface meaning "free up to the range";
``valid`` False, obstacle -2); ``PointCloud.is_empty`` is the explicit flag."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc._checks import count, positive, real
from cbfinc.compiled import obs_kernels as _obs_kernels
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_frames import LinkCloudBuilder, LinkClouds, LinkCloudSettings, PointCloud
from cbfinc.geometry.observation import ObservationSpec
from cbfinc.geometry.point_cloud import fibonacci_sphere
from cbfinc.robots.robot import Robot
from cbfinc.scene.scene import Scene

#: Most rays in total; 1024 is the paper's, far more would only slow the controller.
MAX_RAYS = 1 << 16


@dataclass(frozen=True)
class LidarSettings:
    """The simulated LiDARs.

    Attributes:
        n_rays: rays in total over the sensors (1024 as the paper), at most :data:`MAX_RAYS`.
        max_range: range [m] (1 m as the paper).
        sensor_joints: pinocchio joint indices whose frames carry a sensor; None: the joints
            of the profile's ``lidar_mounts`` links, for a robot without a profile the last
            joint's and joint n // 2 + 1 (module docstring).
    """

    n_rays: int = 1024
    max_range: float = 1.0
    sensor_joints: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        count(self.n_rays, "n_rays")
        if self.n_rays > MAX_RAYS:
            raise InvalidInputError(f"n_rays: must be <= {MAX_RAYS}, got {self.n_rays}")
        positive(self.max_range, "max_range")
        if self.sensor_joints is not None:
            if not isinstance(self.sensor_joints, tuple) or not self.sensor_joints:
                raise InvalidInputError(
                    f"sensor_joints: must be a non-empty tuple of joint indices or None, got "
                    f"{self.sensor_joints!r}"
                )
            for i, j in enumerate(self.sensor_joints):
                count(j, f"sensor_joints[{i}]")
            if self.n_rays < len(self.sensor_joints):
                raise InvalidInputError(
                    f"n_rays: must be >= the number of sensors ({len(self.sensor_joints)}), "
                    f"got {self.n_rays}"
                )


def _profile_sensor_joints(robot: Robot) -> tuple[int, ...] | None:
    """The joints that move the LiDAR links of ``robot``'s profile (``lidar_mounts``; the
    Panda's and Magician's are the links of joints n and n // 2 + 1), or None without a
    profile. A sensor sits at the origin of that joint's frame (the link's own frame where the
    URDF puts it at the joint, as for every moving link).

    Raises:
        InvalidInputError: a mount that is not a link of the robot, or one fixed to the world.
    """
    from cbfinc.robots.robot_profile import profile_of

    profile = profile_of(robot)
    if profile is None:
        return None
    joints = []
    for link in profile.lidar_links:
        if not robot.model.existFrame(link):
            raise InvalidInputError(f"lidar_mounts: {link!r} is not a link of robot "
                                    f"'{robot.name}'")
        j = robot.model.frames[robot.model.getFrameId(link)].parentJoint
        if j == 0:
            raise InvalidInputError(f"lidar_mounts: link {link!r} of robot '{robot.name}' is "
                                    "fixed to the world; mount the LiDARs on moving links")
        joints.append(int(j))
    return tuple(joints)


def cast_primitives(ray_origins: np.ndarray, directions: np.ndarray, t_hit: np.ndarray,
                    normals: np.ndarray, obstacle: np.ndarray, scene: Scene, t: float,
                    max_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hits of a box-and-floor cast (``t_hit`` (R,) [m], ``normals`` (R, 3), ``obstacle``
    (R,)) updated with the scene's cylinders, spheres and capsules at time ``t`` [s]: each ray
    (``ray_origins``, unit ``directions`` (R, 3), world) keeps its nearest crossing, exact
    (:meth:`~cbfinc.scene.primitives.Primitive.ray_hit`: a quadratic per curved surface, the cap
    planes of a cylinder). Ties keep the earlier hit (a box, or the floor), as the box cast
    keeps the lower index; obstacle ids of the primitives follow the boxes'."""
    t_hit, normals, obstacle = t_hit.copy(), normals.copy(), obstacle.copy()
    first = len(scene.boxes)
    for j, shape in enumerate(scene.shapes):
        ts, ns = (shape.at(t) if t != 0.0 else shape).ray_hit(ray_origins, directions,
                                                               max_range)
        closer = ts < t_hit
        t_hit[closer], normals[closer], obstacle[closer] = ts[closer], ns[closer], first + j
    return t_hit, normals, obstacle


class LidarObservation:
    """Two (or more) LiDARs on the arm; ``observe(q, t)`` returns every link's view of the hits.

    Args:
        robot: the robot carrying the sensors.
        scene: the boxes (placed at time t) and the floor flag.
        settings: rays, range, sensor placement.
        link_settings: how each link's cloud is selected (default: every link sees all slots).
        seed: seeds the per-link ``"uniform"`` draws (the rays themselves are deterministic).
    """

    def __init__(self, robot: Robot, scene: Scene, settings: LidarSettings | None = None, *,
                 link_settings: LinkCloudSettings | None = None, seed: int = 0) -> None:
        self.robot = robot
        self.scene = scene
        self.settings = s = settings or LidarSettings()
        n = robot.n_dof
        joints = s.sensor_joints or _profile_sensor_joints(robot) or (n, n // 2 + 1)
        for j in joints:
            if not 1 <= j <= n:
                raise InvalidInputError(
                    f"sensor_joints: must be joint indices in [1, {n}] of robot "
                    f"'{robot.name}', got {j}"
                )
        self.sensor_joints = tuple(joints)
        base, extra = divmod(s.n_rays, len(joints))
        self.rays_per_sensor = tuple(base + (1 if i < extra else 0) for i in range(len(joints)))
        #: per sensor, (r_s, 3) unit directions in the sensor frame
        self.local_directions = tuple(fibonacci_sphere(r) for r in self.rays_per_sensor)
        self._starts = np.concatenate([[0], np.cumsum(self.rays_per_sensor)]).astype(np.int64)
        self._local_dirs = np.concatenate(self.local_directions)
        self._sensor_link = np.array(joints, dtype=np.int64) - 1
        #: (R,) index of the sensor that casts each ray (and fills each slot)
        self.ray_sensor = np.repeat(np.arange(len(joints)), self.rays_per_sensor)
        self._box_rot = np.ascontiguousarray(scene.rotations, dtype=float).reshape(-1, 3, 3)
        self._box_half = np.ascontiguousarray(scene.half_extents, dtype=float).reshape(-1, 3)
        self._box_c0 = np.ascontiguousarray(scene.centers, dtype=float).reshape(-1, 3)
        self._box_vel = np.ascontiguousarray(scene.velocities, dtype=float).reshape(-1, 3)
        self.links = LinkCloudBuilder(robot, link_settings or LinkCloudSettings(),
                                       floor=scene.floor, rng=np.random.default_rng(seed))
        self.spec = ObservationSpec(kind="link_clouds",
                                    shape=self.links.output_shape(s.n_rays))

    def rays(self, R: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(S, 3) sensor origins and (R, 3) world unit ray directions, sensor after sensor,
        given the link frames (L, 3, 3), (L, 3)."""
        dirs = np.concatenate([d @ R[j - 1].T for j, d in
                               zip(self.sensor_joints, self.local_directions, strict=True)])
        return o[self._sensor_link], dirs

    def _cast(self, R: np.ndarray, o: np.ndarray, t: float) -> PointCloud:
        origins = o[self._sensor_link]
        centres = self._box_c0 + self._box_vel * t if t != 0.0 else self._box_c0
        th, normals, obstacle, dirs = _obs_kernels.CAST(
            origins, R[self._sensor_link], self._starts, self._local_dirs, self._box_rot,
            centres, self._box_half, self.scene.floor, self.settings.max_range)
        if self.scene.shapes:
            th, normals, obstacle = cast_primitives(
                np.repeat(origins, np.diff(self._starts), axis=0), dirs, th, normals, obstacle,
                self.scene, t, self.settings.max_range)
        points, normals, valid, obstacle = _obs_kernels.PAD(
            origins, self._starts, dirs, th, normals, obstacle, self.settings.max_range)
        return PointCloud(points=points, normals=normals, valid=valid, obstacle=obstacle)

    def cloud(self, q: np.ndarray, t: float = 0.0) -> PointCloud:
        """The padded world cloud of the hits at (n,) ``q``, time ``t`` [s]: one slot per ray."""
        q = self.robot.check_configuration(q)
        R, o, _ = self.links.frames(q)
        return self._cast(R, o, real(t, "t", " [s]"))

    def observe(self, q: np.ndarray, t: float = 0.0) -> LinkClouds:
        """Every link's view of the hits at (n,) ``q``, time ``t`` [s]: features (L, M, 6).

        The derivatives of the returned :class:`LinkClouds` hold the hits fixed in the world.
        """
        q = self.robot.check_configuration(q)
        t = real(t, "t", " [s]")
        links = self.links
        R, o, J = links.frames(q)
        cloud = self._cast(R, o, t)
        idx = links.select(R, o, cloud)
        return LinkClouds(features=links.transform(R, o, cloud, idx), rotations=R, origins=o,
                          jacobians=J, floor_slot=links.floor, indices=idx, cloud=cloud)

    def observe_batch(self, Q: np.ndarray, t: float = 0.0) -> list[LinkClouds]:
        """:meth:`observe` at each row of (B, n) ``Q`` (each has its own cloud)."""
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2:
            raise InvalidInputError(
                f"Q: must be a (B, {self.robot.n_dof}) array of configurations, got shape "
                f"{Q.shape}"
            )
        return [self.observe(q, t) for q in Q]
