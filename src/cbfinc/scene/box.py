"""Oriented cuboid obstacles.

A :class:`Box` is a solid cuboid given by its centre, its half-extents along its own axes, the
rotation from the box frame to the world frame, and a constant linear velocity (boxes never spin).
All quantities are in metres, seconds and radians; every array is float64 and read-only.

Rotations are canonicalised through a unit quaternion: the matrix a box stores is the one rebuilt
from the (normalised) quaternion of the matrix it was given. For an exact rotation this changes the
matrix by at most a few ulps; for a slightly non-orthonormal one (accepted within 1e-6) it
re-orthonormalises it. The point is that the box's quaternion and matrix are then in exact
correspondence, so a scene file (which stores quaternions) round-trips bit for bit. Passing a box's
own ``rotation`` array to a new box (``Box(c, h, box.rotation)``, ``dataclasses.replace``) reuses
that exact pair, so the matrix is not changed again; a *copy* of it may move by an ulp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import product
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cbfinc._checks import real
from cbfinc.errors import InvalidInputError

FloatArray = NDArray[np.float64]

#: Largest accepted deviation from orthonormality / det +1 of a rotation matrix, and from norm 1 of
#: a quaternion.
ROTATION_TOLERANCE = 1e-6

# Limits of a box as given (docs/formats.md, "Limits"). The arms reach about 1 m; beyond these
# values a box is a typo or an attack, and 1e10 m/s boxes make the certified motion validator
# subdivide forever. A moving box's later positions (Box.at) may leave the workspace.
#: Largest |coordinate| of a box centre [m].
MAX_COORDINATE = 100.0
#: Largest half-extent [m].
MAX_HALF_EXTENT = 100.0
#: Largest box speed (norm of the velocity) [m/s].
MAX_SPEED = 10.0

# A quaternion whose norm is this close to 1 is kept as given (not renormalised): dividing by a norm
# that is 1 up to rounding could flip last bits and break the exact file round trip, while the
# scale-invariant matrix formula below is unaffected by such a tiny error anyway.
_EXACT_NORM_SLACK = 1e-12

# (8, 3) signs of the corners in the box frame, in itertools.product order (x slowest).
_CORNER_SIGNS = np.array(list(product((-1.0, 1.0), repeat=3)), dtype=np.float64)


def _readonly(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


def _pack_rotation(q: FloatArray, R: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Read-only (4,) quaternion and (3, 3) matrix views of one shared (13,) buffer.

    Quaternion -> matrix -> quaternion is not bit-exact in floating point, so a box keeps the
    quaternion its matrix was built from. Storing both in one buffer lets a later box that is given
    this very matrix array find the quaternion again (see :func:`_known_quat`).
    """
    buf = np.empty(13, dtype=np.float64)
    buf[:4] = q
    buf[4:] = R.ravel()
    buf.flags.writeable = False
    return buf[:4], buf[4:].reshape(3, 3)


def _known_quat(value: Any) -> FloatArray | None:
    """The quaternion packed with ``value`` by :func:`_pack_rotation`, if ``value`` is such a view.

    The candidate is verified (its matrix must equal ``value`` bit for bit), so an unrelated array
    that happens to have a (13,) base can never be given a wrong quaternion.
    """
    base = getattr(value, "base", None)
    if not (
        isinstance(value, np.ndarray)
        and value.shape == (3, 3)
        and isinstance(base, np.ndarray)
        and base.shape == (13,)
        and base.dtype == np.float64
        and value.dtype == np.float64
    ):
        return None
    q = base[:4].copy()
    if not np.all(np.isfinite(q)) or not np.any(q != 0.0):
        return None
    return q if np.array_equal(_quat_to_matrix(q), value) else None


def _as_float_array(value: Any, name: str, shape: tuple[int, ...]) -> FloatArray:
    """Copy ``value`` to a finite float64 array of exactly ``shape``; raise naming ``name``."""
    if np.iscomplexobj(value):  # numpy would drop the imaginary part with a warning
        raise InvalidInputError(f"{name}: must be an array of real numbers, got complex values")
    try:
        a = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(f"{name}: must be an array of numbers, got {value!r}") from e
    if a.shape != shape:
        raise InvalidInputError(f"{name}: must have shape {shape}, got shape {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        idx = "".join(f"[{i}]" for i in bad[0])
        raise InvalidInputError(f"{name}{idx}: must be finite, got {a[tuple(bad[0])]}")
    return a


def _check_center(value: Any) -> FloatArray:
    c = _as_float_array(value, "center", (3,))
    for i, x in enumerate(c):
        if abs(x) > MAX_COORDINATE:
            raise InvalidInputError(
                f"center[{i}]: must be in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] m, "
                f"got {float(x)!r}"
            )
    return c


def _check_velocity(value: Any) -> FloatArray:
    v = _as_float_array(value, "velocity", (3,))
    with np.errstate(over="ignore"):  # a 1e308 component: the speed is inf, refused below
        speed = float(np.linalg.norm(v))
    if speed > MAX_SPEED:
        raise InvalidInputError(
            f"velocity: must have a speed <= {MAX_SPEED:g} m/s, got {speed:g} m/s"
        )
    return v


def _check_quat(value: Any, name: str) -> FloatArray:
    """Validate a (w, x, y, z) quaternion and return it as a unit (4,) float64 array."""
    q = _as_float_array(value, name, (4,))
    with np.errstate(over="ignore"):  # an overflowing norm is refused below
        norm = float(np.linalg.norm(q))
    if norm == 0.0:
        raise InvalidInputError(f"{name}: must be a unit quaternion, got the zero quaternion")
    if abs(norm - 1.0) > ROTATION_TOLERANCE:
        raise InvalidInputError(
            f"{name}: must be a unit quaternion (norm within {ROTATION_TOLERANCE:g} of 1), "
            f"got norm {norm!r}"
        )
    if abs(norm - 1.0) > _EXACT_NORM_SLACK:
        q = q / norm
    return q


def _quat_to_matrix(q: FloatArray) -> FloatArray:
    """World-from-box rotation matrix (3, 3) of a (w, x, y, z) quaternion of norm ~1.

    Uses s = 2 / |q|^2 so that a quaternion whose norm is 1 only up to rounding still yields a
    matrix that is orthonormal up to rounding.
    """
    w, x, y, z = (float(c) for c in q)
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return np.array(
        [
            [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def _matrix_to_quat(R: FloatArray) -> FloatArray:
    """Unit (w, x, y, z) quaternion with w >= 0 of a rotation matrix (3, 3) (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    # Branch on the largest of w^2, x^2, y^2, z^2 (times 4) to avoid dividing by a small number.
    i = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if i == 0:
        r = math.sqrt(1.0 + tr) * 2.0
        q = [0.25 * r, (R[2, 1] - R[1, 2]) / r, (R[0, 2] - R[2, 0]) / r, (R[1, 0] - R[0, 1]) / r]
    elif i == 1:
        r = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        q = [(R[2, 1] - R[1, 2]) / r, 0.25 * r, (R[0, 1] + R[1, 0]) / r, (R[0, 2] + R[2, 0]) / r]
    elif i == 2:
        r = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        q = [(R[0, 2] - R[2, 0]) / r, (R[0, 1] + R[1, 0]) / r, 0.25 * r, (R[1, 2] + R[2, 1]) / r]
    else:
        r = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        q = [(R[1, 0] - R[0, 1]) / r, (R[0, 2] + R[2, 0]) / r, (R[1, 2] + R[2, 1]) / r, 0.25 * r]
    qa = np.array(q, dtype=np.float64)
    if qa[0] < 0.0:
        qa = -qa
    return qa / np.linalg.norm(qa)


def _check_rotation(value: Any, name: str) -> FloatArray:
    """Validate a proper rotation matrix (3, 3) within :data:`ROTATION_TOLERANCE`."""
    R = _as_float_array(value, name, (3, 3))
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > ROTATION_TOLERANCE:
        raise InvalidInputError(
            f"{name}: must be orthonormal (max |R^T R - I| <= {ROTATION_TOLERANCE:g}), got {err:g}"
        )
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > ROTATION_TOLERANCE:
        raise InvalidInputError(f"{name}: must have determinant +1 (no reflection), got {det:g}")
    return R


def _check_points(points: Any) -> FloatArray:
    """Validate query points as a finite (N, 3) float64 array."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(
            f"points: must be an (N, 3) array of numbers, got {points!r}"
        ) from e
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"points: must have shape (N, 3), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InvalidInputError("points: must be finite, got NaN or inf")
    return p


def _check_time(t: Any) -> float:
    return real(t, "t", unit=" [s]")


class Moving:
    """The rotation and motion read-outs every obstacle kind shares (a :class:`Box`, a
    :class:`~cbfinc.scene.primitives.Primitive`): it holds ``velocity`` and ``_quat``."""

    # Every kind's pose and motion, declared for the type checker only: a plain class's
    # annotations make no dataclass fields of its subclasses (each kind sets its own).
    center: FloatArray  # (3,) [m]
    rotation: FloatArray  # (3, 3) world-from-obstacle
    velocity: FloatArray  # (3,) [m/s]
    _quat: FloatArray  # (4,) (w, x, y, z)

    @property
    def quat_wxyz(self) -> FloatArray:
        """(4,) world-from-obstacle rotation as a unit quaternion (w, x, y, z), read-only."""
        return self._quat

    @property
    def is_moving(self) -> bool:
        """True when the velocity is not exactly zero."""
        return bool(np.any(self.velocity != 0.0))

    @property
    def speed(self) -> float:
        """Norm of the velocity [m/s]."""
        return float(np.linalg.norm(self.velocity))


@dataclass(frozen=True, eq=False)
class Box(Moving):
    """A solid oriented cuboid obstacle moving at constant velocity.

    Attributes:
        center: (3,) box centre in the world frame [m], each coordinate within
            ±:data:`MAX_COORDINATE`.
        half_extents: (3,) half side lengths along the box's own x, y, z axes [m], all in
            (0, :data:`MAX_HALF_EXTENT`].
        rotation: (3, 3) world-from-box rotation: column j is the box's j-th axis in world
            coordinates, so ``world = center + rotation @ local``. Canonicalised through its unit
            quaternion (see the module docstring). Default: identity (axis-aligned).
        velocity: (3,) constant linear velocity of the centre in the world frame [m/s], of norm
            at most :data:`MAX_SPEED`.
            Default: zero (static).

    All arrays are float64 copies of the inputs and are read-only, so a box is truly immutable.
    Equality is exact (bitwise up to the sign of zero) on all four arrays; boxes are hashable.
    """

    #: the kind's name (as :attr:`cbfinc.scene.primitives.Primitive.kind`)
    kind: ClassVar[str] = "box"

    center: FloatArray
    half_extents: FloatArray
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    velocity: FloatArray = field(default_factory=lambda: np.zeros(3))
    # (4,) unit quaternion (w, x, y, z) whose matrix is exactly ``rotation``.
    _quat: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        center = _check_center(self.center)
        half = self._check_half_extents(self.half_extents)
        R = _check_rotation(self.rotation, "rotation")
        velocity = _check_velocity(self.velocity)
        q = _known_quat(self.rotation)
        if q is None:
            q = _matrix_to_quat(R)
            R = _quat_to_matrix(q)
        self._set(center, half, R, velocity, q)

    @staticmethod
    def _check_half_extents(value: Any) -> FloatArray:
        half = _as_float_array(value, "half_extents", (3,))
        for i, h in enumerate(half):
            if not h > 0.0:
                raise InvalidInputError(f"half_extents[{i}]: must be > 0 [m], got {h!r}")
            if h > MAX_HALF_EXTENT:
                raise InvalidInputError(
                    f"half_extents[{i}]: must be <= {MAX_HALF_EXTENT:g} m, got {float(h)!r}"
                )
        return half

    def _set(
        self, center: FloatArray, half: FloatArray, R: FloatArray, v: FloatArray, q: FloatArray
    ) -> None:
        # Bypass the frozen __setattr__ once, at construction, with already validated arrays.
        q_view, R_view = _pack_rotation(q, R)
        object.__setattr__(self, "center", _readonly(center))
        object.__setattr__(self, "half_extents", _readonly(half))
        object.__setattr__(self, "rotation", R_view)
        object.__setattr__(self, "velocity", _readonly(v))
        object.__setattr__(self, "_quat", q_view)

    @classmethod
    def _from_valid(
        cls, center: FloatArray, half: FloatArray, R: FloatArray, v: FloatArray, q: FloatArray
    ) -> Box:
        # Build without re-canonicalising the rotation, so that (q, R) stay an exact pair.
        box = object.__new__(cls)
        box._set(center, half, R, v, q)
        return box

    @classmethod
    def from_quat(
        cls,
        center: ArrayLike,
        half_extents: ArrayLike,
        quat_wxyz: ArrayLike = (1.0, 0.0, 0.0, 0.0),
        velocity: ArrayLike = (0.0, 0.0, 0.0),
    ) -> Box:
        """Build a box from a world-from-box unit quaternion.

        Args:
            center: (3,) box centre in the world frame [m], within ±:data:`MAX_COORDINATE`.
            half_extents: (3,) half side lengths along the box axes [m], in
                (0, :data:`MAX_HALF_EXTENT`].
            quat_wxyz: (4,) world-from-box rotation as a quaternion, scalar first (w, x, y, z).
                Its norm must be within 1e-6 of 1; small errors are normalised away.
            velocity: (3,) constant velocity of the centre [m/s], speed <= :data:`MAX_SPEED`.

        Raises:
            InvalidInputError: naming the offending argument.
        """
        c = _check_center(center)
        half = cls._check_half_extents(half_extents)
        q = _check_quat(quat_wxyz, "quat_wxyz")
        v = _check_velocity(velocity)
        return cls._from_valid(c, half, _quat_to_matrix(q), v, q)

    @property
    def local_half_extents(self) -> FloatArray:
        """(3,) half extents of the bounding box in the box's own frame: the box's own (the
        name every obstacle kind shares, :mod:`cbfinc.scene.primitives`)."""
        return self.half_extents

    def coal_shape(self) -> Any:
        """The exact coal shape in the box's frame."""
        import coal

        return coal.Box(*(2.0 * self.half_extents))

    @property
    def surface_area(self) -> float:
        """Total area of the six faces [m^2]."""
        hx, hy, hz = self.half_extents
        return float(8.0 * (hx * hy + hy * hz + hx * hz))

    @property
    def volume(self) -> float:
        """Volume [m^3]."""
        return float(8.0 * np.prod(self.half_extents))

    def at(self, t: float) -> Box:
        """This box at time ``t`` [s]: centre advanced by ``velocity * t``, all else unchanged.

        ``t`` may be negative (the box's past position). The centre may leave the workspace
        limit (only a box as given is held to it).
        """
        tf = _check_time(t)
        c = self.center + self.velocity * tf
        # Read-only arrays can safely be shared between boxes; only the centre is new.
        return Box._from_valid(c, self.half_extents, self.rotation, self.velocity, self._quat)

    def corners(self) -> FloatArray:
        """(8, 3) corner positions in the world frame [m].

        Corner k has box-frame signs ``itertools.product((-1, 1), repeat=3)[k]`` (x slowest).
        """
        local = _CORNER_SIGNS * self.half_extents
        return self.center + local @ self.rotation.T

    def to_local(self, points: ArrayLike) -> FloatArray:
        """(N, 3) coordinates in the box frame [m] of world points ``points`` (N, 3) [m]."""
        p = _check_points(points)
        # Row-vector form of R^T (p - c).
        return (p - self.center) @ self.rotation

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """(N,) True where a world point of ``points`` (N, 3) [m] lies in the closed box."""
        local = self.to_local(points)
        return np.all(np.abs(local) <= self.half_extents, axis=1)

    def signed_distance(self, points: ArrayLike) -> FloatArray:
        """(N,) exact Euclidean signed distance [m] from world points (N, 3) [m] to the box.

        Positive outside (distance to the nearest surface point), negative inside (minus the
        distance to the nearest face), zero on the surface.
        """
        q = np.abs(self.to_local(points)) - self.half_extents
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(np.max(q, axis=1), 0.0)
        return outside + inside

    def equals(self, other: object) -> bool:
        """Exact equality of centre, half-extents, rotation and velocity (same as ``==``)."""
        return self == other

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Box):
            return NotImplemented
        return (
            np.array_equal(self.center, other.center)
            and np.array_equal(self.half_extents, other.half_extents)
            and np.array_equal(self.rotation, other.rotation)
            and np.array_equal(self.velocity, other.velocity)
        )

    def __hash__(self) -> int:
        # Hash the float values, not the bytes, so that 0.0 and -0.0 (equal) hash alike.
        return hash(
            (
                tuple(self.center.tolist()),
                tuple(self.half_extents.tolist()),
                tuple(self.rotation.ravel().tolist()),
                tuple(self.velocity.tolist()),
            )
        )
