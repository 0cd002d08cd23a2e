"""Scene files: the versioned JSON format ``cbfinc.scene`` (documented in docs/formats.md).

Example (version 1)::

    {
      "format": "cbfinc.scene",
      "version": 1,
      "floor": true,
      "boxes": [
        {"center": [0.3, -0.2, 0.5], "half_extents": [0.05, 0.05, 0.1],
         "quat_wxyz": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0]}
      ]
    }

Version 2 adds round primitives after the boxes (a scene with none is still written as version
1, byte for byte as before)::

      "shapes": [
        {"kind": "cylinder", "center": [0.4, 0.0, 0.3], "quat_wxyz": [1.0, 0.0, 0.0, 0.0],
         "radius": 0.05, "length": 0.4, "velocity": [0.0, 0.0, 0.0]},
        {"kind": "sphere", ..., "radius": 0.1}, {"kind": "capsule", ..., "radius", "length"}
      ]

Lengths are in metres, velocities in m/s; ``quat_wxyz`` is the world-from-box rotation, scalar
first. Floats are written with ``repr`` precision, so save -> load gives back an equal scene, bit
for bit. Reading is strict: anything malformed, physically meaningless or beyond the scene limits
(:data:`~cbfinc.scene.scene.MAX_BOXES` boxes, :data:`~cbfinc.scene.box.MAX_COORDINATE`,
:data:`~cbfinc.scene.box.MAX_HALF_EXTENT`, :data:`~cbfinc.scene.box.MAX_SPEED`) raises
:class:`~cbfinc.errors.FileFormatError` whose message starts with the path of the offending field,
e.g. ``boxes[2].half_extents[1]: must be > 0, got -0.1``. Files are read and written through
:mod:`cbfinc.files`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import CbfincError, FileFormatError, InvalidInputError
from cbfinc.scene.box import ROTATION_TOLERANCE, Box
from cbfinc.scene.primitives import PRIMITIVES, Primitive
from cbfinc.scene.scene import MAX_BOXES, Scene

FORMAT_NAME = "cbfinc.scene"
#: The version written for a scene of boxes only (every shipped file); :data:`SHAPES_VERSION`
#: for one with primitives.
FORMAT_VERSION = 1
SHAPES_VERSION = 2
SUPPORTED_VERSIONS = (1, 2)

_TOP_REQUIRED = ("format", "version", "floor", "boxes")
_TOP_REQUIRED_V2 = (*_TOP_REQUIRED, "shapes")
_BOX_REQUIRED = ("center", "half_extents", "quat_wxyz")
_BOX_OPTIONAL = ("velocity",)
_SHAPE_REQUIRED = ("kind", "center", "quat_wxyz")


# ------------------------------------------------------------------------------------ writing


def _shape_to_dict(s: Primitive) -> dict[str, Any]:
    return {"kind": s.kind, "center": s.center.tolist(), "quat_wxyz": s.quat_wxyz.tolist(),
            **s.dimensions(), "velocity": s.velocity.tolist()}


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The JSON-ready ``cbfinc.scene`` dictionary of ``scene`` (plain lists, floats, bools):
    version 1 for a scene of boxes only, version 2 (with ``shapes``) otherwise.

    Every obstacle is written with its velocity, even when zero, so files are explicit.
    """
    if not isinstance(scene, Scene):
        raise InvalidInputError(f"scene: must be a Scene, got {type(scene).__name__}")
    data = _boxes_to_dict(scene)
    if scene.shapes:
        data["version"] = SHAPES_VERSION
        data["shapes"] = [_shape_to_dict(s) for s in scene.shapes]
    return data


def _boxes_to_dict(scene: Scene) -> dict[str, Any]:
    """The version-1 dictionary of the scene's floor and boxes."""
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "floor": scene.floor,
        "boxes": [
            {
                "center": b.center.tolist(),
                "half_extents": b.half_extents.tolist(),
                "quat_wxyz": b.quat_wxyz.tolist(),
                "velocity": b.velocity.tolist(),
            }
            for b in scene.boxes
        ],
    }


def _dumps(data: dict[str, Any]) -> str:
    """Serialise a scene dictionary with one box per line (readable diffs, compact files).

    ``json`` writes floats with ``float.__repr__``, the shortest string that reads back to the
    same double, which is what makes the round trip exact.
    """
    head = [f"  {json.dumps(k)}: {json.dumps(data[k], allow_nan=False)}" for k in _TOP_REQUIRED[:3]]
    boxes = [f"    {json.dumps(b, allow_nan=False)}" for b in data["boxes"]]
    body = '  "boxes": [\n' + ",\n".join(boxes) + "\n  ]" if boxes else '  "boxes": []'
    parts = [*head, body]
    if "shapes" in data:
        shapes = [f"    {json.dumps(s, allow_nan=False)}" for s in data["shapes"]]
        parts.append('  "shapes": [\n' + ",\n".join(shapes) + "\n  ]")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def save_scene(scene: Scene, path: str | os.PathLike[str]) -> None:
    """Write ``scene`` to ``path`` as a ``cbfinc.scene`` JSON file (v1 for boxes only, else v2),
    atomically.

    Goes through :func:`cbfinc.files.write_text`: readers see either the old file or the
    complete new one, parent folders are created, and a target that is not a regular file (a
    device, a FIFO, a folder) is refused rather than replaced.

    Raises:
        InvalidInputError: ``scene`` is not a :class:`Scene`, or ``path`` is not a writable
            target.
        CbfincError: the file could not be written (permissions, disk full...).
    """
    text = _dumps(scene_to_dict(scene))
    try:
        files.write_text(path, text, name="scene")
    except OSError as e:
        raise CbfincError(f"{path}: cannot write scene file: {e.strerror or e}") from e


# ------------------------------------------------------------------------------------ reading


def _fail(field: str, message: str) -> FileFormatError:
    return FileFormatError(f"{field}: {message}")


def _kind(value: Any) -> str:
    """The JSON name of a parsed value's type, for error messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, Mapping):
        return "an object"
    return type(value).__name__


def _number(value: Any, field: str) -> float:
    # bool is an int subclass in Python, but `true` is not a number in a scene file.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(field, f"must be a number, got {_kind(value)} {json.dumps(value, default=str)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise _fail(field, f"must be finite, got {x}")
    return x


def _vector(value: Any, field: str, size: int) -> list[float]:
    if not isinstance(value, list):
        raise _fail(field, f"must be an array of {size} numbers, got {_kind(value)}")
    if len(value) != size:
        raise _fail(field, f"must have {size} entries, got {len(value)}")
    return [_number(x, f"{field}[{i}]") for i, x in enumerate(value)]


def _check_keys(obj: Mapping[str, Any], field: str, required: tuple[str, ...],
                optional: tuple[str, ...] = ()) -> None:
    allowed = required + optional
    for key in obj:
        if key not in allowed:
            raise _fail(field, f"unknown key {key!r} (allowed: {', '.join(allowed)})")
    for key in required:
        if key not in obj:
            raise _fail(f"{field}.{key}" if field != "<root>" else key, "missing required field")


def _box_from_dict(obj: Any, field: str) -> Box:
    if not isinstance(obj, Mapping):
        raise _fail(field, f"must be an object, got {_kind(obj)}")
    _check_keys(obj, field, _BOX_REQUIRED, _BOX_OPTIONAL)
    center = _vector(obj["center"], f"{field}.center", 3)
    half = _vector(obj["half_extents"], f"{field}.half_extents", 3)
    for i, h in enumerate(half):
        if not h > 0.0:
            raise _fail(f"{field}.half_extents[{i}]", f"must be > 0, got {h!r}")
    quat = _quaternion(obj["quat_wxyz"], f"{field}.quat_wxyz")
    velocity = _vector(obj["velocity"], f"{field}.velocity", 3) if "velocity" in obj else [0.0] * 3
    try:
        return Box.from_quat(center, half, quat, velocity)
    except InvalidInputError as e:  # the workspace limits; Box names the member
        raise FileFormatError(f"{field}.{e}") from e


def _quaternion(value: Any, field: str) -> list[float]:
    """A (w, x, y, z) quaternion of norm within :data:`ROTATION_TOLERANCE` of 1."""
    quat = _vector(value, field, 4)
    with np.errstate(over="ignore"):  # an overflowing norm (inf) is refused below
        norm = float(np.linalg.norm(quat))
    if norm == 0.0:
        raise _fail(field, "must be a unit quaternion, got the zero quaternion")
    if abs(norm - 1.0) > ROTATION_TOLERANCE:
        raise _fail(
            field,
            f"must be a unit quaternion (norm within {ROTATION_TOLERANCE:g} of 1), "
            f"got norm {norm!r}",
        )
    return quat


def _shape_from_dict(obj: Any, field: str) -> Primitive:
    if not isinstance(obj, Mapping):
        raise _fail(field, f"must be an object, got {_kind(obj)}")
    if "kind" not in obj:
        raise _fail(f"{field}.kind", f"missing required field (one of {', '.join(PRIMITIVES)})")
    kind = obj["kind"]
    cls = PRIMITIVES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise _fail(f"{field}.kind", f"must be one of {', '.join(PRIMITIVES)}, got "
                                     f"{json.dumps(kind, default=str)}")
    _check_keys(obj, field, (*_SHAPE_REQUIRED, *cls.DIMENSIONS), _BOX_OPTIONAL)
    center = _vector(obj["center"], f"{field}.center", 3)
    dims = {}
    for name in cls.DIMENSIONS:
        x = _number(obj[name], f"{field}.{name}")
        if not x > 0.0:
            raise _fail(f"{field}.{name}", f"must be > 0, got {x!r}")
        dims[name] = x
    quat = _quaternion(obj["quat_wxyz"], f"{field}.quat_wxyz")
    velocity = _vector(obj["velocity"], f"{field}.velocity", 3) if "velocity" in obj else [0.0] * 3
    try:
        return cls.from_quat(center, quat, velocity, **dims)
    except InvalidInputError as e:  # the workspace limits; the primitive names the member
        raise FileFormatError(f"{field}.{e}") from e


def scene_from_dict(data: Any) -> Scene:
    """Build a :class:`Scene` from a parsed ``cbfinc.scene`` dictionary, validating every field.

    Quaternions within 1e-6 of unit norm are normalised; ``velocity`` defaults to zero.

    Raises:
        FileFormatError: naming the offending field path, e.g. ``boxes[0].center[2]``.
    """
    if not isinstance(data, Mapping):
        raise _fail("<root>", f"must be a JSON object, got {_kind(data)}")
    # Identify the format and version before anything else, so that a file of another kind or a
    # newer version is reported as such rather than as a list of unknown keys.
    if "format" not in data:
        raise _fail("format", f"missing required field (expected {FORMAT_NAME!r})")
    if data["format"] != FORMAT_NAME:
        raise _fail("format", f"must be {FORMAT_NAME!r}, got {json.dumps(data['format'])}")
    if "version" not in data:
        raise _fail("version", "missing required field")
    version = data["version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise _fail("version", f"must be an integer, got {_kind(version)} {json.dumps(version)}")
    if version not in SUPPORTED_VERSIONS:
        supported = ", ".join(map(str, SUPPORTED_VERSIONS))
        raise _fail("version", f"unsupported version {version} (supported: {supported})")
    _check_keys(data, "<root>", _TOP_REQUIRED if version == 1 else _TOP_REQUIRED_V2)
    floor = data["floor"]
    if not isinstance(floor, bool):
        raise _fail("floor", f"must be true or false, got {_kind(floor)}")
    boxes = data["boxes"]
    if not isinstance(boxes, list):
        raise _fail("boxes", f"must be an array, got {_kind(boxes)}")
    if len(boxes) > MAX_BOXES:  # before building any: a huge scene is refused at once
        raise _fail("boxes", f"must hold at most {MAX_BOXES} boxes, got {len(boxes)}")
    shapes = data.get("shapes", [])
    if not isinstance(shapes, list):
        raise _fail("shapes", f"must be an array, got {_kind(shapes)}")
    if len(shapes) > MAX_BOXES:
        raise _fail("shapes", f"must hold at most {MAX_BOXES} primitives, got {len(shapes)}")
    return Scene(tuple(_box_from_dict(b, f"boxes[{i}]") for i, b in enumerate(boxes)), floor,
                 tuple(_shape_from_dict(s, f"shapes[{i}]") for i, s in enumerate(shapes)))


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read a ``cbfinc.scene`` JSON file (any supported version).

    The file must be a regular file of at most :data:`cbfinc.files.MAX_JSON_BYTES` (a FIFO or
    ``/dev/zero`` is refused before it is opened); JSON is decoded strictly (no duplicate key,
    no nesting beyond :data:`cbfinc.files.MAX_JSON_DEPTH`, no integer beyond Python's digit
    limit). ``NaN``/``Infinity`` tokens are parsed, so that the field holding one is named.

    Raises:
        FileFormatError: the file cannot be read, is not UTF-8 JSON, or breaks the format; the
            message is ``"<path>: <field path>: <problem>"``.
    """
    p = Path(path)
    data = files.loads_json(files.read_bytes(p, "scene"), str(p), allow_nan=True)
    try:
        return scene_from_dict(data)
    except FileFormatError as e:
        raise FileFormatError(f"{p}: {e}") from e
