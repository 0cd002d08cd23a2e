"""Private checks shared across cbfinc's modules: scalar/vector validators and metadata parsing.

The scalar and vector validators raise :class:`~cbfinc.errors.InvalidInputError` with a message
of the form ``"<name>: must be ..., got <value>"``; :func:`parse_json_meta` raises
:class:`~cbfinc.errors.FileFormatError` naming the file. Nothing here is public API.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from cbfinc.errors import FileFormatError, InvalidInputError


# ---------------------------------------------------------------------------- type predicates
def is_real_number(value: Any) -> bool:
    """Whether ``value`` is a Python or NumPy real scalar (int or float), bool excluded.

    bool is an int subclass; True as a time step or a count is always a bug.
    """
    return not isinstance(value, bool) and isinstance(
        value, int | float | np.integer | np.floating
    )


def is_integer(value: Any) -> bool:
    """Whether ``value`` is a Python or NumPy integer scalar, bool excluded."""
    return not isinstance(value, bool) and isinstance(value, int | np.integer)


# ---------------------------------------------------------------------------- validators
def real(value: Any, name: str, unit: str = "") -> float:
    """Return ``value`` as a finite float, else raise naming ``name``.

    ``unit`` (e.g. ``" [s]"``) is inserted after "must be a real number" / "must be finite".
    """
    if not is_real_number(value):
        raise InvalidInputError(f"{name}: must be a real number{unit}, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise InvalidInputError(f"{name}: must be finite{unit}, got {out!r}")
    return out


def positive(value: Any, name: str) -> float:
    """Return ``value`` as a finite float > 0, else raise naming ``name``."""
    out = real(value, name)
    if out <= 0.0:
        raise InvalidInputError(f"{name}: must be > 0, got {out!r}")
    return out


def count(value: Any, name: str, minimum: int = 1) -> int:
    """Return ``value`` as an int >= ``minimum``, else raise naming ``name``."""
    if not is_integer(value):
        raise InvalidInputError(f"{name}: must be an integer, got {value!r}")
    if value < minimum:
        raise InvalidInputError(f"{name}: must be >= {minimum}, got {value}")
    return int(value)


def vector(value: Any, name: str, n: int) -> np.ndarray:
    """Return ``value`` as a finite (n,) float64 array (not copied if it already is one)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise InvalidInputError(f"{name}: must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name}: must be finite, got {arr.tolist()}")
    return arr


# ---------------------------------------------------------------------------- file metadata
def parse_json_meta(
    text: str,
    *,
    where: str,
    label: str,
    fmt: str,
    version: int,
    error_detail: str = " ({exc})",
) -> dict[str, Any]:
    """Decode a file's JSON metadata object and check its ``format`` and ``version`` fields.

    Args:
        text: the JSON text.
        where: message prefix naming the file, e.g. ``"checkpoint /a/m.pt"``.
        label: how the metadata is named in messages, e.g. ``"'meta'"``.
        fmt: the required value of ``meta["format"]``.
        version: the required value of ``meta["version"]``.
        error_detail: appended to "... is not valid JSON"; ``{exc}`` is the decoder's error.

    Raises:
        FileFormatError: invalid JSON, not an object, or the wrong format or version.
    """
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(
            f"{where}: {label} is not valid JSON" + error_detail.format(exc=exc)
        ) from exc
    if not isinstance(meta, dict):
        raise FileFormatError(f"{where}: {label} must hold a JSON object")
    if meta.get("format") != fmt:
        raise FileFormatError(
            f"{where}: meta 'format' is {meta.get('format')!r}, expected {fmt!r}"
        )
    if meta.get("version") != version:
        raise FileFormatError(
            f"{where}: meta 'version' is {meta.get('version')!r}, "
            f"this cbfinc reads version {version}"
        )
    return meta


# ---------------------------------------------------------------------------- choices
def choice(value: Any, name: str, options: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of the strings ``options``, else raise naming ``name``."""
    if not isinstance(value, str) or value not in options:
        raise InvalidInputError(f"{name}: must be one of {', '.join(options)}, got {value!r}")
    return value
