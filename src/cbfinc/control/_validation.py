"""Private input checks shared by the control modules.

Every check raises :class:`~cbfinc.errors.InvalidInputError` with a message that names the field,
so a user mistake surfaces as one readable line instead of a NumPy broadcasting error deep inside
a rollout.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cbfinc._checks import is_integer, is_real_number
from cbfinc.errors import InvalidInputError


def _as_float(value: Any, name: str) -> float:
    """Return a real scalar ``value`` as a float (maybe inf or nan), else raise naming ``name``."""
    if not is_real_number(value):
        raise InvalidInputError(f"{name} must be a real number, got {type(value).__name__}")
    return float(value)


def positive_float(value: Any, name: str) -> float:
    """Return ``value`` as a finite float > 0, else raise naming ``name``."""
    out = _as_float(value, name)
    if not math.isfinite(out) or out <= 0.0:
        raise InvalidInputError(f"{name} must be finite and > 0, got {out!r}")
    return out


def finite_float(value: Any, name: str) -> float:
    """Return ``value`` as a finite float, else raise naming ``name``."""
    out = _as_float(value, name)
    if not math.isfinite(out):
        raise InvalidInputError(f"{name} must be finite, got {out!r}")
    return out


def positive_int(value: Any, name: str) -> int:
    """Return ``value`` as an int >= 1, else raise naming ``name``."""
    if not is_integer(value):
        raise InvalidInputError(f"{name} must be an integer, got {type(value).__name__}")
    if value < 1:
        raise InvalidInputError(f"{name} must be >= 1, got {value}")
    return int(value)


def float_array(value: Any, name: str, ndim: int, n: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite float64 array with ``ndim`` dims (last dim ``n`` if given).

    Args:
        value: array-like input.
        name: field name used in error messages.
        ndim: required number of dimensions (1 for a vector, 2 for a batch).
        n: required size of the last dimension, or None for any.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a numeric array: {exc}") from None
    if arr.ndim != ndim:
        raise InvalidInputError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if n is not None and arr.shape[-1] != n:
        raise InvalidInputError(f"{name} must have last dimension {n}, got shape {arr.shape}")
    # A single sum is ~2x cheaper than isfinite().all() and propagates nan/inf; only an overflow
    # of huge finite entries can make it non-finite spuriously, so re-check exactly in that case.
    if not math.isfinite(float(arr.sum())) and not np.isfinite(arr).all():
        raise InvalidInputError(f"{name} must contain only finite values")
    return arr


def bound_vector(value: Any, name: str, n: int | None = None) -> np.ndarray:
    """Return a per-joint bound as a (n,) float64 array of finite entries > 0.

    A scalar is broadcast to ``n`` entries when ``n`` is given.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a numeric array: {exc}") from None
    if arr.ndim == 0 and n is not None:
        arr = np.full(n, float(arr))
    arr = float_array(arr, name, 1, n)
    if arr.size == 0:
        raise InvalidInputError(f"{name} must not be empty")
    if not (arr.min() > 0.0):
        raise InvalidInputError(f"{name} entries must all be > 0, got min {arr.min()!r}")
    return arr
