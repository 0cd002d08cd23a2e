"""Round convex obstacles: cylinders, spheres and capsules, beside the scene's boxes.

Each primitive is a solid with a pose (centre, world-from-primitive rotation, canonicalised
through its unit quaternion exactly as a :class:`~cbfinc.scene.box.Box`'s), a constant linear
velocity (primitives translate, never spin) and its dimensions in metres. The round ones have
their axis along their own z (coal's convention): a cylinder or a capsule of ``length`` L spans
z in [-L/2, L/2] (a capsule's hemispherical caps add ``radius`` beyond each end).

Every primitive answers the same questions, so that the geometry, the observations and the
viewer treat all kinds alike (no test of the kind outside this module):

* :meth:`~Primitive.local_half_extents`: the half extents of its bounding box in its frame (the
  exact geometry uses it only to *cull*: a distance to the box bounds the solid's from below);
* :meth:`~Primitive.local_support`: the support point along each of N directions;
* :meth:`~Primitive.local_signed_distance` and :meth:`~Primitive.local_normal`;
* :meth:`~Primitive.ray_interval`: the exact interval of a ray inside the solid;
* :meth:`~Primitive.sample_local`: points uniform by area on the surface, with outward normals;
* :meth:`~Primitive.coal_shape`: the exact coal shape (never its bounding box).

A :class:`~cbfinc.scene.box.Box` keeps its own module (its file format and sampling predate
these); it offers the same names where the geometry needs them
(:attr:`~cbfinc.scene.box.Box.local_half_extents`, :meth:`~cbfinc.scene.box.Box.coal_shape`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from cbfinc._checks import is_real_number
from cbfinc.errors import InvalidInputError
from cbfinc.scene._round import (
    _disc_interval,
    _on_sphere,
    _side_samples,
    _slab_interval,
    _sphere_interval,
    _unit_rows,
    lathe,
)
from cbfinc.scene.box import (
    MAX_HALF_EXTENT,
    FloatArray,
    Moving,
    _check_center,
    _check_points,
    _check_quat,
    _check_rotation,
    _check_time,
    _check_velocity,
    _known_quat,
    _matrix_to_quat,
    _pack_rotation,
    _quat_to_matrix,
    _readonly,
)

_INF = math.inf


def _dimension(value: Any, name: str, limit: float) -> float:
    """A dimension [m] in (0, limit], else one clear line naming it."""
    if not is_real_number(value):  # not a bool, a string or a complex (float() takes some)
        raise InvalidInputError(f"{name}: must be a number [m], got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError) as e:
        raise InvalidInputError(f"{name}: must be a number [m], got {value!r}") from e
    if not math.isfinite(x):
        raise InvalidInputError(f"{name}: must be finite, got {x}")
    if not x > 0.0:
        raise InvalidInputError(f"{name}: must be > 0 [m], got {x!r}")
    if x > limit:
        raise InvalidInputError(f"{name}: must be <= {limit:g} m, got {x!r}")
    return x


@dataclass(frozen=True, eq=False)
class Primitive(Moving):
    """A solid round obstacle (abstract): pose, velocity and the kind's dimensions.

    Attributes:
        center: (3,) centre in the world frame [m], each coordinate within
            ±:data:`~cbfinc.scene.box.MAX_COORDINATE`.
        rotation: (3, 3) world-from-primitive rotation (its z column is the axis of a cylinder
            or capsule), canonicalised through its unit quaternion as a box's.
        velocity: (3,) constant velocity [m/s], speed at most
            :data:`~cbfinc.scene.box.MAX_SPEED`.

    Build one with its class's constructor (dimensions as keywords) or :meth:`from_quat`.
    """

    #: the kind's name in scene files (docs/formats.md, version 2)
    kind: ClassVar[str] = ""
    #: the dimensions' names, in the order of the constructor's arguments
    DIMENSIONS: ClassVar[tuple[str, ...]] = ()

    def _set_pose(self, center: Any, rotation: Any, velocity: Any, quat: Any = None) -> None:
        """Validate and store the pose (read-only arrays; quaternion and matrix an exact pair)."""
        c = _check_center(center)
        v = _check_velocity(velocity)
        q: FloatArray | None  # a rotation's quaternion may be unknown until computed
        if quat is not None:
            q = _check_quat(quat, "quat_wxyz")
            R = _quat_to_matrix(q)
        else:
            R = _check_rotation(rotation, "rotation")
            q = _known_quat(rotation)
            if q is None:
                q = _matrix_to_quat(R)
                R = _quat_to_matrix(q)
        q_view, R_view = _pack_rotation(q, R)
        object.__setattr__(self, "center", _readonly(c))
        object.__setattr__(self, "rotation", R_view)
        object.__setattr__(self, "velocity", _readonly(v))
        object.__setattr__(self, "_quat", q_view)

    @classmethod
    def from_quat(cls, center: ArrayLike, quat_wxyz: ArrayLike = (1.0, 0.0, 0.0, 0.0),
                  velocity: ArrayLike = (0.0, 0.0, 0.0), **dimensions: float) -> Primitive:
        """A primitive of this kind from a world-from-primitive unit quaternion (w, x, y, z)
        and its dimensions [m] as keywords (:attr:`DIMENSIONS`)."""
        missing = [n for n in cls.DIMENSIONS if n not in dimensions]
        unknown = [n for n in dimensions if n not in cls.DIMENSIONS]
        if missing or unknown:
            raise InvalidInputError(f"{cls.kind}: needs the dimensions "
                                    f"{', '.join(cls.DIMENSIONS)}, got {', '.join(dimensions)}")
        new = object.__new__(cls)
        new._set_dimensions(**dimensions)
        new._set_pose(center, None, velocity, quat_wxyz)
        return new

    # ------------------------------------------------------------------ shared
    def dimensions(self) -> dict[str, float]:
        """The dimensions [m] by name (:attr:`DIMENSIONS`)."""
        return {n: getattr(self, n) for n in self.DIMENSIONS}

    def at(self, t: float) -> Primitive:
        """This primitive at time ``t`` [s]: centre advanced by ``velocity * t``."""
        tf = _check_time(t)
        new = object.__new__(type(self))
        for name in self.DIMENSIONS:
            object.__setattr__(new, name, getattr(self, name))
        object.__setattr__(new, "center", _readonly(self.center + self.velocity * tf))
        for name in ("rotation", "velocity", "_quat"):
            object.__setattr__(new, name, getattr(self, name))
        return new

    def to_local(self, points: ArrayLike) -> FloatArray:
        """(N, 3) coordinates in the primitive's frame [m] of world points (N, 3) [m]."""
        return (_check_points(points) - self.center) @ self.rotation

    def signed_distance(self, points: ArrayLike) -> FloatArray:
        """(N,) exact signed distance [m] from world points (N, 3) to the solid (negative
        inside)."""
        return self.local_signed_distance(self.to_local(points))

    def contains(self, points: ArrayLike) -> np.ndarray:
        """(N,) True where a world point lies in the closed solid."""
        return self.signed_distance(points) <= 0.0

    def support(self, directions: ArrayLike) -> FloatArray:
        """(N, 3) world points of the solid farthest along world ``directions`` (N, 3)."""
        d = _check_points(directions)
        return self.center + self.local_support(d @ self.rotation) @ self.rotation.T

    def bounding_box(self) -> tuple[FloatArray, FloatArray]:
        """(lo, hi) (3,) corners of the world axis-aligned box around the solid [m]."""
        reach = np.abs(self.rotation) @ self.local_half_extents
        return self.center - reach, self.center + reach

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Primitive):
            return NotImplemented
        return (type(self) is type(other) and self.dimensions() == other.dimensions()
                and np.array_equal(self.center, other.center)
                and np.array_equal(self.rotation, other.rotation)
                and np.array_equal(self.velocity, other.velocity))

    def __hash__(self) -> int:
        return hash((self.kind, tuple(self.dimensions().items()), tuple(self.center.tolist()),
                     tuple(self.rotation.ravel().tolist()), tuple(self.velocity.tolist())))

    def __repr__(self) -> str:
        dims = ", ".join(f"{k}={v!r}" for k, v in self.dimensions().items())
        return (f"{type(self).__name__}({dims}, center={self.center.tolist()}, "
                f"quat_wxyz={self.quat_wxyz.tolist()}, velocity={self.velocity.tolist()})")

    def ray_hit(self, origins: FloatArray, directions: FloatArray, max_range: float
                ) -> tuple[FloatArray, FloatArray]:
        """Where world rays (N, 3) origins + t unit directions first meet the solid's surface:
        (t (N,) [m], inf where not within [0, max_range]; world outward normals (N, 3), 0 where
        none). A ray that starts inside reports where it leaves (normal along the ray), one on
        the surface hits at t = 0 (the convention of the box ray cast)."""
        o = (origins - self.center) @ self.rotation
        d = directions @ self.rotation
        t_in, t_out = self.ray_interval(o, d)
        t = np.where(t_in >= 0.0, t_in, t_out)
        hit = (t_in <= t_out) & (t_out >= 0.0) & (t <= max_range)
        t = np.where(hit, t, _INF)
        normals = np.zeros_like(o)
        if hit.any():
            p = o[hit] + t[hit, None] * d[hit]
            normals[hit] = self.local_normal(p) @ self.rotation.T
        return t, normals

    def local_mesh(self, segments: int = 32) -> tuple[FloatArray, np.ndarray]:
        """A triangle mesh of the surface for drawing, in the primitive's frame: (V, 3)
        vertices [m] on the surface and (F, 3) int faces, counter-clockwise seen from outside
        (:func:`._round.lathe` of the :meth:`profile`, ``segments`` steps about the axis)."""
        return lathe(self.profile(segments), segments)

    # ------------------------------------------------------------------ per kind
    def profile(self, segments: int) -> FloatArray:
        """(P, 2) the outline (ρ, z) [m] of the solid of revolution about z, from the bottom
        pole (ρ = 0) to the top one; ``segments``: the resolution of a curved outline."""
        raise NotImplementedError

    # gradual: each kind narrows it to its own keywords (DIMENSIONS, checked by from_quat)
    def _set_dimensions(self, *args: Any, **dimensions: Any) -> None:
        raise NotImplementedError

    @property
    def local_half_extents(self) -> FloatArray:
        """(3,) half extents [m] of the bounding box in the primitive's frame."""
        raise NotImplementedError

    @property
    def surface_area(self) -> float:
        """Area of the surface [m²]."""
        raise NotImplementedError

    @property
    def volume(self) -> float:
        """Volume [m³]."""
        raise NotImplementedError

    def local_support(self, d: FloatArray) -> FloatArray:
        """(N, 3) support points in the primitive's frame along local directions (N, 3)."""
        raise NotImplementedError

    def local_signed_distance(self, p: FloatArray) -> FloatArray:
        """(N,) signed distance [m] of local points (N, 3) (negative inside)."""
        raise NotImplementedError

    def local_normal(self, p: FloatArray) -> FloatArray:
        """(N, 3) outward unit normals at local points on (or near) the surface."""
        raise NotImplementedError

    def ray_interval(self, o: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(t_in, t_out) (N,) of local rays o + t d inside the solid (t_in > t_out: none)."""
        raise NotImplementedError

    def sample_local(self, n: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        """(n, 3) points uniform by area on the surface and their outward normals, local."""
        raise NotImplementedError

    def coal_shape(self) -> Any:
        """The exact coal shape in the primitive's frame."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False, repr=False, init=False)
class Sphere(Primitive):
    """A solid ball of ``radius`` [m]."""

    kind: ClassVar[str] = "sphere"
    DIMENSIONS: ClassVar[tuple[str, ...]] = ("radius",)
    radius: float

    def __init__(self, center: ArrayLike, radius: float, rotation: ArrayLike | None = None,
                 velocity: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        self._set_dimensions(radius=radius)
        self._set_pose(center, np.eye(3) if rotation is None else rotation, velocity)

    def _set_dimensions(self, *, radius: float) -> None:
        object.__setattr__(self, "radius", _dimension(radius, "radius", MAX_HALF_EXTENT))

    @property
    def local_half_extents(self) -> FloatArray:
        return np.full(3, self.radius)

    @property
    def surface_area(self) -> float:
        return 4.0 * math.pi * self.radius ** 2

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * math.pi * self.radius ** 3

    def local_support(self, d: FloatArray) -> FloatArray:
        return self.radius * _unit_rows(np.asarray(d, dtype=float))[0]

    def local_signed_distance(self, p: FloatArray) -> FloatArray:
        return np.linalg.norm(p, axis=1) - self.radius

    def local_normal(self, p: FloatArray) -> FloatArray:
        return _unit_rows(p)[0]

    def ray_interval(self, o: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        return _sphere_interval(o, d, self.radius)

    def sample_local(self, n: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        normals = _on_sphere(n, rng)
        return self.radius * normals, normals

    def profile(self, segments: int) -> FloatArray:
        phi = np.linspace(0.0, math.pi, max(segments // 2, 2) + 1)
        out = np.column_stack([self.radius * np.sin(phi), -self.radius * np.cos(phi)])
        out[[0, -1], 0] = 0.0
        return out

    def coal_shape(self) -> Any:
        import coal

        return coal.Sphere(self.radius)


class _Axial(Primitive):
    """A round primitive along its z axis: a cylinder or a capsule (``radius``, ``length``)."""

    DIMENSIONS: ClassVar[tuple[str, ...]] = ("radius", "length")
    radius: float
    length: float

    def __init__(self, center: ArrayLike, radius: float, length: float,
                 rotation: ArrayLike | None = None,
                 velocity: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        self._set_dimensions(radius=radius, length=length)
        self._set_pose(center, np.eye(3) if rotation is None else rotation, velocity)

    def _set_dimensions(self, *, radius: float, length: float) -> None:
        object.__setattr__(self, "radius", _dimension(radius, "radius", MAX_HALF_EXTENT))
        object.__setattr__(self, "length", _dimension(length, "length", 2.0 * MAX_HALF_EXTENT))

    @property
    def half_length(self) -> float:
        """Half the length along z [m]."""
        return 0.5 * self.length


@dataclass(frozen=True, eq=False, repr=False, init=False)
class Cylinder(_Axial):
    """A solid cylinder of ``radius`` and ``length`` [m] along its own z axis (flat caps)."""

    kind: ClassVar[str] = "cylinder"

    @property
    def local_half_extents(self) -> FloatArray:
        return np.array([self.radius, self.radius, self.half_length])

    @property
    def surface_area(self) -> float:
        r = self.radius
        return 2.0 * math.pi * r * self.length + 2.0 * math.pi * r * r

    @property
    def volume(self) -> float:
        return math.pi * self.radius ** 2 * self.length

    def local_support(self, d: FloatArray) -> FloatArray:
        d = np.asarray(d, dtype=float)
        rho = np.hypot(d[:, 0], d[:, 1])
        scale = np.where(rho > 0.0, self.radius / np.where(rho > 0.0, rho, 1.0), 0.0)
        z = np.where(d[:, 2] >= 0.0, self.half_length, -self.half_length)
        return np.column_stack([d[:, 0] * scale, d[:, 1] * scale, z])

    def _excess(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.hypot(p[:, 0], p[:, 1]) - self.radius, np.abs(p[:, 2]) - self.half_length

    def local_signed_distance(self, p: FloatArray) -> FloatArray:
        er, ez = self._excess(p)
        return np.hypot(np.maximum(er, 0.0), np.maximum(ez, 0.0)) + np.minimum(
            np.maximum(er, ez), 0.0)

    def local_normal(self, p: FloatArray) -> FloatArray:
        er, ez = self._excess(p)
        radial = np.column_stack([p[:, 0], p[:, 1], np.zeros(len(p))])
        radial = _unit_rows(radial)[0]
        cap = np.column_stack([np.zeros(len(p)), np.zeros(len(p)), np.sign(p[:, 2])])
        # the surface the point is nearest to (beyond): on an edge either normal is valid
        return np.where((er >= ez)[:, None], radial, cap)

    def ray_interval(self, o: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        a_in, a_out = _disc_interval(o, d, self.radius)
        b_in, b_out = _slab_interval(o, d, self.half_length)
        return np.maximum(a_in, b_in), np.minimum(a_out, b_out)

    def sample_local(self, n: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        r, h = self.radius, self.half_length
        side_area = 2.0 * math.pi * r * self.length
        on_side = rng.uniform(0.0, self.surface_area, n) < side_area
        points, normals = np.empty((n, 3)), np.empty((n, 3))
        ns = int(on_side.sum())
        points[on_side], normals[on_side] = _side_samples(ns, r, h, rng)
        nc = n - ns
        rho = r * np.sqrt(rng.uniform(0.0, 1.0, nc))  # uniform on the disc: density ∝ rho
        theta = rng.uniform(0.0, 2.0 * math.pi, nc)
        sign = np.where(rng.uniform(0.0, 1.0, nc) < 0.5, -1.0, 1.0)
        points[~on_side] = np.column_stack([rho * np.cos(theta), rho * np.sin(theta), sign * h])
        normals[~on_side] = np.column_stack([np.zeros(nc), np.zeros(nc), sign])
        return points, normals

    def profile(self, segments: int) -> FloatArray:
        r, h = self.radius, self.half_length
        return np.array([[0.0, -h], [r, -h], [r, h], [0.0, h]])

    def coal_shape(self) -> Any:
        import coal

        return coal.Cylinder(self.radius, self.length)


@dataclass(frozen=True, eq=False, repr=False, init=False)
class Capsule(_Axial):
    """A solid capsule: the points within ``radius`` [m] of the segment of ``length`` [m] on its
    own z axis (a cylinder with hemispherical caps)."""

    kind: ClassVar[str] = "capsule"

    @property
    def local_half_extents(self) -> FloatArray:
        return np.array([self.radius, self.radius, self.half_length + self.radius])

    @property
    def surface_area(self) -> float:
        r = self.radius
        return 2.0 * math.pi * r * self.length + 4.0 * math.pi * r * r

    @property
    def volume(self) -> float:
        r = self.radius
        return math.pi * r * r * self.length + 4.0 / 3.0 * math.pi * r ** 3

    def _axis_offset(self, p: FloatArray) -> FloatArray:
        """(N, 3) local points minus their nearest point on the axis segment."""
        off = np.array(p, dtype=float, copy=True)
        off[:, 2] -= np.clip(p[:, 2], -self.half_length, self.half_length)
        return off

    def local_support(self, d: FloatArray) -> FloatArray:
        d = np.asarray(d, dtype=float)
        out = self.radius * _unit_rows(d)[0]
        out[:, 2] += np.where(d[:, 2] >= 0.0, self.half_length, -self.half_length)
        return out

    def local_signed_distance(self, p: FloatArray) -> FloatArray:
        return np.linalg.norm(self._axis_offset(p), axis=1) - self.radius

    def local_normal(self, p: FloatArray) -> FloatArray:
        return _unit_rows(self._axis_offset(p))[0]

    def ray_interval(self, o: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        # the union of the side cylinder and the two end balls: a convex solid, so the ray's
        # interval in it is the hull of the pieces' intervals
        a_in, a_out = _disc_interval(o, d, self.radius)
        b_in, b_out = _slab_interval(o, d, self.half_length)
        c_in, c_out = np.maximum(a_in, b_in), np.minimum(a_out, b_out)
        t_in, t_out = np.where(c_in <= c_out, c_in, _INF), np.where(c_in <= c_out, c_out, -_INF)
        for z in (-self.half_length, self.half_length):
            s_in, s_out = _sphere_interval(o - np.array([0.0, 0.0, z]), d, self.radius)
            t_in, t_out = np.minimum(t_in, s_in), np.maximum(t_out, s_out)
        return t_in, t_out

    def sample_local(self, n: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        r, h = self.radius, self.half_length
        side_area = 2.0 * math.pi * r * self.length
        on_side = rng.uniform(0.0, self.surface_area, n) < side_area
        points, normals = np.empty((n, 3)), np.empty((n, 3))
        ns = int(on_side.sum())
        points[on_side], normals[on_side] = _side_samples(ns, r, h, rng)
        # the two hemispheres make one sphere's area: a uniform point on a sphere, moved to
        # the end its side faces
        u = _on_sphere(n - ns, rng)
        p = r * u
        p[:, 2] += np.where(u[:, 2] >= 0.0, h, -h)
        points[~on_side], normals[~on_side] = p, u
        return points, normals

    def profile(self, segments: int) -> FloatArray:
        r, h = self.radius, self.half_length
        phi = np.linspace(0.0, 0.5 * math.pi, max(segments // 4, 1) + 1)
        low = np.column_stack([r * np.sin(phi), -h - r * np.cos(phi)])
        high = np.column_stack([r * np.cos(phi), h + r * np.sin(phi)])
        out = np.concatenate([low, high])
        out[[0, -1], 0] = 0.0
        return out

    def coal_shape(self) -> Any:
        import coal

        return coal.Capsule(self.radius, self.length)


#: The primitives by their kind's name in scene files.
PRIMITIVES: dict[str, type[Primitive]] = {c.kind: c for c in (Cylinder, Sphere, Capsule)}
