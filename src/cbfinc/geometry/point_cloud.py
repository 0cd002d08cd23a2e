"""Point clouds of a scene's obstacles (boxes, cylinders, spheres, capsules): area-weighted surface
samples with outward normals.

The full observation of oCBF-INF (FACTS.md, "Observations") is N points drawn uniformly *by area*
on the boxes' surfaces, each with its outward normal, (p, n) ∈ R⁶ in the world frame. The samples
are drawn once, in each box's own frame, so that a moving box carries its points: the world points
at time t are the box pose at t applied to them (boxes translate, never spin).

The floor is not sampled here: it is infinite, so no finite sample of it is faithful, and at the
boxes' density a patch under the arm would take most of the budget. Instead every link gets the
floor point nearest to its frame origin, with normal +z, in :mod:`cbfinc.geometry.link_frames`:
one point and its normal determine the plane exactly (docs/architecture.md, "Observations").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc._checks import count, positive, real
from cbfinc.compiled import LinkCloudSpec, NotCompiled, not_overridden
from cbfinc.compiled.obs_kernels import NO_OBSTACLE
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_frames import (
    LinkCloudBatch,
    LinkCloudBuilder,
    LinkClouds,
    LinkCloudSettings,
    PointCloud,
)
from cbfinc.geometry.observation import ObservationSpec
from cbfinc.robots.robot import Robot
from cbfinc.scene.scene import Scene


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread near-uniformly on the sphere (a Fibonacci lattice).

    Deterministic: point i has height z = 1 - (2i + 1)/n and longitude i times the golden angle.
    """
    n = count(n, "n")
    i = np.arange(n, dtype=float)
    z = 1.0 - (2.0 * i + 1.0) / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * (np.pi * (3.0 - np.sqrt(5.0)))
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def empty_cloud(n: int, center: np.ndarray, radius: float, directions: np.ndarray | None = None
                ) -> PointCloud:
    """The representation of "nothing seen": n sentinel points on a sphere, normals inward.

    Each slot says "free space up to ``radius`` in this direction": the point is ``center +
    radius·d`` with normal ``-d`` (a virtual surface facing the centre), ``valid`` False and
    ``obstacle`` :data:`NO_OBSTACLE`. ``directions`` (n, 3) defaults to a Fibonacci sphere.
    """
    d = fibonacci_sphere(n) if directions is None else directions
    return PointCloud(points=center + radius * d, normals=-d, valid=np.zeros(n, dtype=bool),
                      obstacle=np.full(n, NO_OBSTACLE, dtype=np.int64))


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the obstacles' surfaces, in each obstacle's own frame.

    Attributes:
        local_points: (N, 3) positions in the frame of obstacle ``box[i]`` [m].
        local_normals: (N, 3) outward unit normals in that frame (± a box axis on a box).
        box: (N,) index of the obstacle in the scene (boxes first, then the primitives:
            :attr:`~cbfinc.scene.scene.Scene.obstacles`).
    """

    local_points: np.ndarray
    local_normals: np.ndarray
    box: np.ndarray


def sample_surfaces(scene: Scene, n_points: int, rng: np.random.Generator) -> SurfaceSamples:
    """Draw ``n_points`` i.i.d. points uniformly by area on the surfaces of the scene's
    obstacles: its boxes and its cylinders, spheres and capsules.

    A patch is drawn with probability proportional to its area (the 6 faces of every box, the
    whole surface of every primitive), then a point uniformly on it (a primitive's own
    :meth:`~cbfinc.scene.primitives.Primitive.sample_local`). The authors drew a box, then a
    face, uniformly, which over-samples small faces and small boxes. A scene of boxes only
    draws exactly the numbers it drew before primitives existed.

    Raises:
        InvalidInputError: the scene has no obstacles, or ``n_points`` < 1.
    """
    n_points = count(n_points, "n_points")
    if not len(scene):
        raise InvalidInputError("scene: must hold at least one box or primitive to sample, "
                                "got none")
    h = np.asarray(scene.half_extents).reshape(-1, 3)
    n_box_faces = 6 * len(h)
    # face f = 2 a + s of box k: axis a, side s (0: -, 1: +); area 4 h_b h_c over the other axes
    area_axis = 4.0 * np.column_stack([h[:, 1] * h[:, 2], h[:, 0] * h[:, 2], h[:, 0] * h[:, 1]])
    area = np.concatenate([np.repeat(area_axis, 2, axis=1).ravel(),
                           np.array([s.surface_area for s in scene.shapes], dtype=float)])
    patch = rng.choice(area.size, size=n_points, p=area / area.sum())
    on_box = patch < n_box_faces
    box, f = np.divmod(patch[on_box], 6)
    axis, side = np.divmod(f, 2)
    hk = h[box]
    n_box = len(box)
    local = np.empty((n_points, 3))
    normals = np.zeros((n_points, 3))
    box_local = rng.uniform(-1.0, 1.0, size=(n_box, 3)) * hk
    rows = np.arange(n_box)
    sign = 2.0 * side - 1.0
    box_local[rows, axis] = sign * hk[rows, axis]
    box_normals = np.zeros((n_box, 3))
    box_normals[rows, axis] = sign
    local[on_box], normals[on_box] = box_local, box_normals
    obstacle = np.empty(n_points, dtype=np.int64)
    obstacle[on_box] = box
    for j, shape in enumerate(scene.shapes):
        where = np.flatnonzero(patch == n_box_faces + j)
        local[where], normals[where] = shape.sample_local(len(where), rng)
        obstacle[where] = len(h) + j
    return SurfaceSamples(local_points=local, local_normals=normals, box=obstacle)


class FullCloudObservation:
    """The full observation: N area-weighted box surface points, seen from every link.

    ``observe(q, t)`` places the samples at the boxes' poses at time t and returns them in every
    link's frame (:class:`~cbfinc.geometry.link_frames.LinkClouds`, with the world cloud as
    ``.cloud``), the floor point nearest each link added when the scene has a floor.

    Args:
        robot: the robot whose links see the cloud.
        scene: the boxes (static or moving) and the floor flag.
        n_points: N, surface samples (1024 as the paper).
        seed: seeds the surface samples and the per-link resampling.
        link_settings: how each link's cloud is selected (default: every link sees all N).
        empty_radius: radius [m] of the sentinel sphere around the base that stands for the
            boxes of a scene that has none (beyond either arm's reach by default).
    """

    def __init__(self, robot: Robot, scene: Scene, *, n_points: int = 1024, seed: int = 0,
                 link_settings: LinkCloudSettings | None = None, empty_radius: float = 2.0
                 ) -> None:
        self.robot = robot
        self.scene = scene
        self.n_points = count(n_points, "n_points")
        rng = np.random.default_rng(seed)
        empty_radius = positive(empty_radius, "empty_radius")
        if len(scene):
            s = sample_surfaces(scene, self.n_points, rng)
            obstacles = scene.obstacles
            R = np.stack([o.rotation for o in obstacles])[s.box]
            # world pose at t = 0, and each point's (constant) velocity
            self._points0 = (np.einsum("nij,nj->ni", R, s.local_points)
                             + np.stack([o.center for o in obstacles])[s.box])
            self._velocity = np.stack([o.velocity for o in obstacles])[s.box]
            moving = bool(np.any(self._velocity != 0.0))
            normals = np.einsum("nij,nj->ni", R, s.local_normals)
            self._template = PointCloud(points=self._points0, normals=normals,
                                        valid=np.ones(self.n_points, dtype=bool),
                                        obstacle=s.box,
                                        velocities=self._velocity if moving else None)
            self.samples: SurfaceSamples | None = s
        else:
            self._template = empty_cloud(self.n_points, np.zeros(3), empty_radius)
            self._points0 = self._template.points
            self._velocity = np.zeros((self.n_points, 3))
            self.samples = None
        # the template is handed out as it is (static scenes, t = 0): nobody may write to it
        for a in (self._template.points, self._template.normals, self._template.valid,
                  self._template.obstacle, self._velocity):
            a.flags.writeable = False
        self._moving = bool(np.any(self._velocity != 0.0))
        self.links = LinkCloudBuilder(robot, link_settings or LinkCloudSettings(),
                                       floor=scene.floor, rng=rng)
        self.spec = ObservationSpec(kind="link_clouds",
                                    shape=self.links.output_shape(self.n_points))

    def compiled_spec(self) -> LinkCloudSpec | NotCompiled:
        """The compiled form of :meth:`observe` (the cloud, its grid index built once, the
        links' spheres and the robot's chain: :class:`~cbfinc.compiled.LinkCloudSpec`), or a
        :class:`NotCompiled`: numba off, moving boxes (the index is per static cloud), a
        per-link selection other than ``"nearest"``, a robot whose chain the compiled
        kinematics do not model, or a subclass that redefines what the kernels replace."""
        refused = not_overridden(self, FullCloudObservation, "observation")
        if refused is not None:
            return refused
        if self._moving:
            return NotCompiled("observation", "FullCloudObservation of moving boxes: the "
                                              "compiled cloud index is built per static scene")
        spec = getattr(self, "_spec", None)
        if spec is None:
            spec = self._spec = self.links.compiled_spec(self._template)
        return spec

    def cloud(self, t: float = 0.0) -> PointCloud:
        """The world cloud at time ``t`` [s]: (N, 3) points and normals (and, in a scene with
        moving boxes, the points' velocities)."""
        t = real(t, "t", " [s]")
        if not self._moving or t == 0.0:
            return self._template
        return PointCloud(points=self._points0 + self._velocity * t,
                          normals=self._template.normals, valid=self._template.valid,
                          obstacle=self._template.obstacle, velocities=self._velocity)

    def observe(self, q: np.ndarray, t: float = 0.0) -> LinkClouds:
        """The cloud at time ``t`` in every link's frame at configuration (n,) ``q``.

        Returns:
            :class:`~cbfinc.geometry.link_frames.LinkClouds` with features (L, M, 6).
        """
        q = self.robot.check_configuration(q)
        return self.links.build(q, self.cloud(t))

    def observe_batch(self, Q: np.ndarray, t: float = 0.0) -> LinkCloudBatch:
        """As :meth:`observe` for (B, n) configurations in one scene at one time.

        Returns:
            :class:`~cbfinc.geometry.link_frames.LinkCloudBatch` with features (B, L, M, 6).
        """
        return self.links.build_batch(Q, self.cloud(t))
