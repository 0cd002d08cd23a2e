"""Random scene generators for the three scene families of the CBF-INC-RRT experiments.

Conventions shared by all generators:

* The robot base stands at the world origin; the floor is the plane z = 0 (``Scene.floor``).
* Box centres are drawn uniformly in the axis-aligned range ``[center_low, center_high]``
  (default [-0.5, 0.5] x [-0.5, 0.5] x [0, 1] m). Boxes may therefore poke through the floor; that
  is part of the published distributions and is not corrected.
* Orientation: every box gets a yaw (rotation about the world z axis) drawn uniformly in
  [0, 2 pi), and no roll or pitch. The paper does not pin the orientation distribution down; a
  random yaw keeps boxes resting "upright" as in the paper's figures while still exercising
  non-axis-aligned geometry everywhere.
* Every generator takes a :class:`numpy.random.Generator` and draws from nothing else, so the
  result is a deterministic function of the generator's state and the keyword arguments.

Distributions:

* :func:`training_scene`: 4 boxes of half-extents (0.05, 0.05, 0.10) m.
* :func:`test_scene`: 8 boxes, half-extents uniform in [0.05, 0.25] m per axis; each box is, with
  probability 1/3 each, a full box, a "pad" (one random half-extent forced to 0.05 m) or a "stick"
  (two random half-extents forced to 0.05 m). A box crowds the robot base, and is redrawn, when its
  lowest point is below 0.3 m and its footprint (its projection on the xy plane) comes within
  0.1 m of the z axis (see :func:`crowds_base`).
* :func:`controller_scene`: 6 boxes of the test distribution; with ``moving=True`` box i moves at
  0.03 m/s in the +x, +y or +z direction for i mod 3 = 0, 1, 2.
* Optionally (``n_primitives`` of :func:`test_scene`, off by default): cylinders, spheres and
  capsules after the boxes (:func:`sample_primitives`), upright or lying, clear of the base.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cbfinc._checks import count, nonnegative, positive, real, vector
from cbfinc._checks import rng as check_rng
from cbfinc.errors import InvalidInputError
from cbfinc.scene.box import Box, FloatArray
from cbfinc.scene.primitives import Capsule, Cylinder, Primitive, Sphere
from cbfinc.scene.scene import Scene

DEFAULT_CENTER_LOW = (-0.5, -0.5, 0.0)
DEFAULT_CENTER_HIGH = (0.5, 0.5, 1.0)
TRAINING_HALF_EXTENTS = (0.05, 0.05, 0.10)

__all__ = [
    "controller_scene",
    "crowds_base",
    "footprint_distance_to_z_axis",
    "primitive_crowds_base",
    "sample_primitives",
    "test_scene",
    "training_scene",
]


# ----------------------------------------------------------------------------- validation helpers


def _check_center_range(low: Any, high: Any) -> tuple[FloatArray, FloatArray]:
    lo = vector(low, "center_low", 3)
    hi = vector(high, "center_high", 3)
    for i in range(3):
        if lo[i] > hi[i]:
            raise InvalidInputError(
                f"center_high[{i}]: must be >= center_low[{i}] = {lo[i]!r}, got {hi[i]!r}"
            )
    return lo, hi


def _check_extent_range(value: Any) -> tuple[float, float]:
    r = vector(value, "half_extent_range", 2)
    if not r[0] > 0.0:
        raise InvalidInputError(f"half_extent_range[0]: must be > 0 [m], got {r[0]!r}")
    if r[1] < r[0]:
        raise InvalidInputError(
            f"half_extent_range[1]: must be >= half_extent_range[0] = {r[0]!r}, got {r[1]!r}"
        )
    return float(r[0]), float(r[1])


# ----------------------------------------------------------------------------------- geometry


def _yaw_quat(yaw: float) -> FloatArray:
    """(4,) quaternion (w, x, y, z), w >= 0, of a rotation by ``yaw`` [rad] about world z."""
    w, z = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    # q and -q are the same rotation; w >= 0 just makes files easier to read.
    sign = -1.0 if w < 0.0 else 1.0
    return np.array([sign * w, 0.0, 0.0, sign * z])


def _convex_hull_2d(points: FloatArray) -> FloatArray:
    """(m, 2) counter-clockwise convex hull of ``points`` (n, 2) (Andrew's monotone chain)."""
    pts = sorted({(float(x), float(y)) for x, y in points})
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def footprint_distance_to_z_axis(box: Box) -> float:
    """Horizontal distance [m] from the world z axis to the box's footprint.

    The footprint is the projection of the (possibly rotated) box on the xy plane, a convex
    polygon; the result is 0.0 when the z axis passes through it.
    """
    hull = _convex_hull_2d(box.corners()[:, :2])
    n = len(hull)
    # Origin inside the counter-clockwise hull <=> on the left of (or on) every edge.
    edges = np.roll(hull, -1, axis=0) - hull
    side = edges[:, 0] * (-hull[:, 1]) - edges[:, 1] * (-hull[:, 0])
    if n >= 3 and np.all(side >= 0.0):
        return 0.0
    # Otherwise the nearest footprint point lies on an edge: clamp the origin's projection.
    best = math.inf
    for i in range(n):
        a, e = hull[i], edges[i]
        ee = float(e @ e)
        s = 0.0 if ee == 0.0 else min(max(float(-a @ e) / ee, 0.0), 1.0)
        best = min(best, float(np.linalg.norm(a + s * e)))
    return best


def crowds_base(box: Box, *, clearance: float = 0.1, height: float = 0.3) -> bool:
    """Whether ``box`` crowds the robot base column (the world z axis, base at the origin).

    A box crowds the base when its lowest point is below ``height`` [m] *and* its footprint comes
    closer than ``clearance`` [m] to the z axis (:func:`footprint_distance_to_z_axis`). A box at
    exactly ``clearance`` does not crowd it.
    """
    bottom = float(np.min(box.corners()[:, 2]))
    return bottom < height and footprint_distance_to_z_axis(box) < clearance


# --------------------------------------------------------------------------------- generators


def training_scene(
    rng: np.random.Generator,
    *,
    n_boxes: int = 4,
    half_extents: ArrayLike = TRAINING_HALF_EXTENTS,
    center_low: ArrayLike = DEFAULT_CENTER_LOW,
    center_high: ArrayLike = DEFAULT_CENTER_HIGH,
    floor: bool = True,
) -> Scene:
    """A random training scene: ``n_boxes`` equal boxes with random centres and yaws.

    Args:
        rng: the only source of randomness.
        n_boxes: number of boxes.
        half_extents: (3,) half-extents of every box [m], all > 0.
        center_low, center_high: (3,) corners of the box-centre sampling range [m].
        floor: whether the scene has the floor plane z = 0.

    Draw order per box: centre (3 uniforms), yaw. No base-clearance rejection (as in the paper).
    """
    rng = check_rng(rng)
    n = count(n_boxes, "n_boxes", 0)
    half = Box._check_half_extents(half_extents)
    lo, hi = _check_center_range(center_low, center_high)
    boxes = []
    for _ in range(n):
        center = rng.uniform(lo, hi)
        yaw = rng.uniform(0.0, 2.0 * math.pi)
        boxes.append(Box.from_quat(center, half, _yaw_quat(yaw)))
    return Scene(tuple(boxes), floor=floor)


def _sample_test_boxes(
    rng: np.random.Generator,
    n: int,
    half_extent_range: Any,
    thin_half_extent: Any,
    center_low: Any,
    center_high: Any,
    base_clearance: Any,
    base_clearance_height: Any,
    max_attempts: Any,
) -> list[Box]:
    """``n`` static boxes of the test-scene distribution (see the module docstring)."""
    h_lo, h_hi = _check_extent_range(half_extent_range)
    thin = positive(thin_half_extent, "thin_half_extent")
    lo, hi = _check_center_range(center_low, center_high)
    clearance = nonnegative(base_clearance, "base_clearance")
    height = real(base_clearance_height, "base_clearance_height")
    attempts = count(max_attempts, "max_attempts", 1)

    boxes: list[Box] = []
    for i in range(n):
        # Redrawing only the offending box gives the same distribution as redrawing the whole
        # layout (boxes are independent and the rule is per box) at a fraction of the cost.
        for _ in range(attempts):
            kind = int(rng.integers(3))  # 0: full box, 1: pad, 2: stick
            half = rng.uniform(h_lo, h_hi, size=3)
            if kind == 1:
                half[int(rng.integers(3))] = thin
            elif kind == 2:
                half[rng.choice(3, size=2, replace=False)] = thin
            center = rng.uniform(lo, hi)
            yaw = rng.uniform(0.0, 2.0 * math.pi)
            box = Box.from_quat(center, half, _yaw_quat(yaw))
            if not crowds_base(box, clearance=clearance, height=height):
                boxes.append(box)
                break
        else:
            raise InvalidInputError(
                f"test_scene: box {i} still crowded the robot base after max_attempts = {attempts} "
                "draws; widen center_low/center_high or reduce base_clearance / "
                "base_clearance_height"
            )
    return boxes


def test_scene(
    rng: np.random.Generator,
    *,
    n_boxes: int = 8,
    half_extent_range: tuple[float, float] = (0.05, 0.25),
    thin_half_extent: float = 0.05,
    center_low: ArrayLike = DEFAULT_CENTER_LOW,
    center_high: ArrayLike = DEFAULT_CENTER_HIGH,
    base_clearance: float = 0.1,
    base_clearance_height: float = 0.3,
    max_attempts: int = 1000,
    floor: bool = True,
    n_primitives: int = 0,
    primitive_radius_range: tuple[float, float] = (0.03, 0.12),
    primitive_length_range: tuple[float, float] = (0.1, 0.5),
) -> Scene:
    """A random test scene of full boxes, pads and sticks, clear of the robot base.

    Args:
        rng: the only source of randomness.
        n_boxes: number of boxes.
        half_extent_range: (low, high) range of each half-extent [m], 0 < low <= high.
        thin_half_extent: the half-extent forced on one axis of a pad, two of a stick [m].
        center_low, center_high: (3,) corners of the box-centre sampling range [m].
        base_clearance: a box whose bottom is below ``base_clearance_height`` must keep its
            footprint at least this far from the z axis [m].
        base_clearance_height: see ``base_clearance`` [m].
        max_attempts: draws allowed per box before giving up.
        floor: whether the scene has the floor plane z = 0.
        n_primitives: cylinders, spheres and capsules to add after the boxes (0 by default:
            the shipped scenes and problem sets hold boxes only), drawn by
            :func:`sample_primitives` from the same generator after every box.
        primitive_radius_range, primitive_length_range: their (low, high) radius and length
            ranges [m].

    Raises:
        InvalidInputError: a bad argument, or a box that could not be placed within
            ``max_attempts`` draws.

    Draw order per attempt: kind, 3 half-extents, the forced axis (pad) or axes (stick), centre,
    yaw; then the primitives. With ``n_primitives = 0`` nothing more is drawn, so the boxes are
    those of before the option existed.
    """
    rng = check_rng(rng)
    n = count(n_boxes, "n_boxes", 0)
    boxes = _sample_test_boxes(
        rng, n, half_extent_range, thin_half_extent, center_low, center_high,
        base_clearance, base_clearance_height, max_attempts,
    )
    shapes = sample_primitives(
        rng, count(n_primitives, "n_primitives", 0), radius_range=primitive_radius_range,
        length_range=primitive_length_range, center_low=center_low, center_high=center_high,
        base_clearance=base_clearance, base_clearance_height=base_clearance_height,
        max_attempts=max_attempts)
    return Scene(tuple(boxes), floor=floor, shapes=tuple(shapes))


#: Directions in the xy plane at which a primitive's footprint is measured (its support
#: function; the distance they give is a lower bound, so the base rule never lets one crowd it).
_FOOTPRINT_DIRECTIONS = 720


def primitive_crowds_base(shape: Primitive, *, clearance: float = 0.1, height: float = 0.3
                          ) -> bool:
    """:func:`crowds_base` for a cylinder, sphere or capsule: its lowest point below ``height``
    [m] and its footprint closer than ``clearance`` [m] to the z axis. Both from its support
    function: the lowest point exactly; the footprint's distance as the largest gap of its
    supporting lines over :data:`_FOOTPRINT_DIRECTIONS` directions (at most the true distance)."""
    bottom = float(shape.support(np.array([[0.0, 0.0, -1.0]]))[0, 2])
    if bottom >= height:
        return False
    a = np.linspace(0.0, 2.0 * math.pi, _FOOTPRINT_DIRECTIONS, endpoint=False)
    u = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    reach = np.einsum("ij,ij->i", shape.support(u), u)  # h(u): the supporting line's offset
    return max(0.0, float(np.max(-reach))) < clearance


def sample_primitives(
    rng: np.random.Generator,
    n: int,
    *,
    radius_range: tuple[float, float] = (0.03, 0.12),
    length_range: tuple[float, float] = (0.1, 0.5),
    center_low: ArrayLike = DEFAULT_CENTER_LOW,
    center_high: ArrayLike = DEFAULT_CENTER_HIGH,
    base_clearance: float = 0.1,
    base_clearance_height: float = 0.3,
    max_attempts: int = 1000,
) -> list[Primitive]:
    """``n`` static cylinders, spheres and capsules, clear of the robot base.

    Per attempt: the kind (uniform over cylinder, sphere, capsule), the radius, the length
    (uniform in their ranges [m]; a sphere draws one too, unused, so every attempt draws the
    same count), the centre (uniform in [center_low, center_high]), whether the axis stands
    upright or lies flat (probability 1/2), and a yaw; redrawn while it crowds the base
    (:func:`primitive_crowds_base`).
    """
    r_lo, r_hi = _check_range(radius_range, "radius_range")
    l_lo, l_hi = _check_range(length_range, "length_range")
    lo, hi = _check_center_range(center_low, center_high)
    clearance = nonnegative(base_clearance, "base_clearance")
    height = real(base_clearance_height, "base_clearance_height")
    attempts = count(max_attempts, "max_attempts", 1)
    kinds = (Cylinder, Sphere, Capsule)
    out: list[Primitive] = []
    for i in range(n):
        for _ in range(attempts):
            cls = kinds[int(rng.integers(3))]
            radius, length = rng.uniform(r_lo, r_hi), rng.uniform(l_lo, l_hi)
            center = rng.uniform(lo, hi)
            lying = bool(rng.integers(2))
            yaw = rng.uniform(0.0, 2.0 * math.pi)
            # a yaw, then (lying) a quarter turn about the new x axis: the axis horizontal
            q = _yaw_quat(yaw)
            if lying:
                c = math.sqrt(0.5)
                w, x, y, z = q
                q = np.array([c * (w - x), c * (w + x), c * (y + z), c * (z - y)])
            dims = {"radius": radius} if cls is Sphere else {"radius": radius, "length": length}
            shape = cls.from_quat(center, q, **dims)
            if not primitive_crowds_base(shape, clearance=clearance, height=height):
                out.append(shape)
                break
        else:
            raise InvalidInputError(
                f"test_scene: primitive {i} still crowded the robot base after max_attempts = "
                f"{attempts} draws; widen center_low/center_high or reduce base_clearance")
    return out


def _check_range(value: Any, name: str) -> tuple[float, float]:
    r = vector(value, name, 2)
    if not r[0] > 0.0:
        raise InvalidInputError(f"{name}[0]: must be > 0 [m], got {r[0]!r}")
    if r[1] < r[0]:
        raise InvalidInputError(f"{name}[1]: must be >= {name}[0] = {r[0]!r}, got {r[1]!r}")
    return float(r[0]), float(r[1])


# The name starts with "test": keep pytest from collecting it wherever it is imported.
test_scene.__test__ = False  # type: ignore[attr-defined]


def controller_scene(
    rng: np.random.Generator,
    moving: bool = False,
    *,
    n_boxes: int = 6,
    speed: float = 0.03,
    **distribution: Any,
) -> Scene:
    """A random scene for controller-only experiments, static or with moving boxes.

    The boxes follow the :func:`test_scene` distribution; ``distribution`` takes the same
    keyword arguments as :func:`test_scene` (``half_extent_range``, ``center_low``,
    ``base_clearance``, ``floor``...; the base clearance is checked at t = 0 only). With
    ``moving=True``, box i gets velocity ``speed`` [m/s] along the positive world axis i mod 3
    (x, y, z). ``moving`` draws nothing extra from ``rng``, so the static and moving scenes from
    equal generator states hold the same boxes at t = 0.
    """
    v = nonnegative(speed, "speed")
    static = test_scene(rng, n_boxes=n_boxes, **distribution)
    boxes = list(static.boxes)
    if moving:
        moved = []
        for i, b in enumerate(boxes):
            velocity = np.zeros(3)
            velocity[i % 3] = v
            moved.append(Box.from_quat(b.center, b.half_extents, b.quat_wxyz, velocity))
        boxes = moved
    return Scene(tuple(boxes), floor=static.floor, shapes=static.shapes)
