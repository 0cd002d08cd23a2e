"""A scene: cuboid obstacles and round primitives (cylinders, spheres, capsules), optionally above a
floor plane.

Obstacles are numbered boxes first, then the primitives (:attr:`Scene.obstacles`): obstacle k of
a box-only scene is its box k, as before the primitives existed.

The floor, when present, is the plane z = 0 of the world frame; free space is z >= 0. The robot base
sits at the world origin (see :mod:`cbfinc.scene.generate`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from cbfinc.errors import InvalidInputError
from cbfinc.scene.box import Box, FloatArray, _check_time
from cbfinc.scene.primitives import Primitive

#: Most boxes in a scene (and, separately, most primitives). CollisionWorld construction grows
#: faster than linearly with the box count (7.9 s at 2000 boxes, >900 s at 20,000); the paper's
#: scenes have at most 8.
MAX_BOXES = 256


def _stack(arrays: list[FloatArray], shape: tuple[int, ...]) -> FloatArray:
    """Read-only stack of ``arrays`` (each of ``shape``); (0, *shape) when there are none."""
    out = np.stack(arrays) if arrays else np.zeros((0, *shape), dtype=np.float64)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Scene:
    """An immutable set of obstacles: boxes and round primitives.

    Attributes:
        boxes: the box obstacles, in a fixed order (any iterable of :class:`Box` is accepted and
            stored as a tuple), at most :data:`MAX_BOXES` (the limits on centres, sizes and
            speeds apply when a :class:`Box` is built).
        floor: whether the floor plane z = 0 is an obstacle too.
        shapes: the cylinders, spheres and capsules (:mod:`cbfinc.scene.primitives`), at most
            :data:`MAX_BOXES`, numbered after the boxes.

    Equality and hashing compare the boxes and shapes exactly, in order, and the floor flag.
    """

    boxes: tuple[Box, ...] = ()
    floor: bool = True
    shapes: tuple[Primitive, ...] = ()

    def __post_init__(self) -> None:
        boxes = self.boxes
        if isinstance(boxes, Box) or not isinstance(boxes, Iterable):
            raise InvalidInputError(f"boxes: must be a sequence of Box, got {type(boxes).__name__}")
        boxes = tuple(boxes)
        if len(boxes) > MAX_BOXES:
            raise InvalidInputError(
                f"boxes: must hold at most {MAX_BOXES} boxes, got {len(boxes)}"
            )
        for i, b in enumerate(boxes):
            if not isinstance(b, Box):
                raise InvalidInputError(f"boxes[{i}]: must be a Box, got {type(b).__name__}")
        if not isinstance(self.floor, bool | np.bool_):
            raise InvalidInputError(f"floor: must be a bool, got {self.floor!r}")
        shapes = self.shapes
        if isinstance(shapes, Primitive) or not isinstance(shapes, Iterable):
            raise InvalidInputError(
                f"shapes: must be a sequence of primitives, got {type(shapes).__name__}")
        shapes = tuple(shapes)
        if len(shapes) > MAX_BOXES:
            raise InvalidInputError(
                f"shapes: must hold at most {MAX_BOXES} primitives, got {len(shapes)}")
        for i, s in enumerate(shapes):
            if not isinstance(s, Primitive) or not s.kind:
                raise InvalidInputError(f"shapes[{i}]: must be a Cylinder, Sphere or Capsule, "
                                        f"got {type(s).__name__}")
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "floor", bool(self.floor))
        object.__setattr__(self, "shapes", shapes)

    def __len__(self) -> int:
        """Number of obstacles, boxes and primitives (the floor is not counted)."""
        return len(self.boxes) + len(self.shapes)

    @property
    def obstacles(self) -> tuple[Box | Primitive, ...]:
        """Every obstacle in index order: the boxes, then the primitives."""
        return self.boxes + self.shapes

    @property
    def boxes_only(self) -> bool:
        """True when the scene has no primitive besides its boxes (a version-1 scene)."""
        return not self.shapes

    def at(self, t: float) -> Scene:
        """The scene at time ``t`` [s]: every obstacle advanced by its own velocity."""
        tf = _check_time(t)
        return Scene(tuple(b.at(tf) for b in self.boxes), self.floor,
                     tuple(s.at(tf) for s in self.shapes))

    @property
    def is_static(self) -> bool:
        """True when no obstacle moves."""
        return not any(b.is_moving for b in self.obstacles)

    @property
    def max_speed(self) -> float:
        """Largest obstacle speed [m/s]; 0.0 for a static or empty scene."""
        return max((b.speed for b in self.obstacles), default=0.0)

    # The stacked arrays are computed once per (immutable) scene; cached_property writes to the
    # instance __dict__ directly, which a frozen dataclass permits.
    @cached_property
    def centers(self) -> FloatArray:
        """(k, 3) box centres in the world frame [m], read-only."""
        return _stack([b.center for b in self.boxes], (3,))

    @cached_property
    def half_extents(self) -> FloatArray:
        """(k, 3) box half-extents along each box's own axes [m], read-only."""
        return _stack([b.half_extents for b in self.boxes], (3,))

    @cached_property
    def rotations(self) -> FloatArray:
        """(k, 3, 3) world-from-box rotation matrices, read-only."""
        return _stack([b.rotation for b in self.boxes], (3, 3))

    @cached_property
    def velocities(self) -> FloatArray:
        """(k, 3) box velocities in the world frame [m/s], read-only."""
        return _stack([b.velocity for b in self.boxes], (3,))
