"""Private checks shared across cbfinc's modules: scalar, vector and range validators.

The validators raise :class:`~cbfinc.errors.InvalidInputError` with a message of the form
``"<name>: must be ..., got <value>"``. File metadata is checked by :mod:`cbfinc.files`
(``parse_json_meta``, ``check_format``). Nothing here is public API.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cbfinc.errors import InvalidInputError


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


def count(value: Any, name: str, minimum: int = 1, maximum: int | None = None) -> int:
    """Return ``value`` as an int in [``minimum``, ``maximum``] (no upper bound if None), else
    raise naming ``name``."""
    if not is_integer(value):
        raise InvalidInputError(f"{name}: must be an integer, got {value!r}")
    if value < minimum:
        raise InvalidInputError(f"{name}: must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise InvalidInputError(f"{name}: must be an integer in [{minimum}, {maximum}], got "
                                f"{value}")
    return int(value)


def shown(value: Any, limit: int = 80) -> str:
    """A one-line ``repr`` of ``value`` of at most ``limit`` characters (an object array's
    repr spans many lines)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[:limit] + "..."


def as_real_array(value: Any, name: str) -> np.ndarray:
    """``value`` as a float64 array; complex numbers, bools and text (``"1"`` among numbers
    too) refused, and an object array that does not convert, on one line (numpy would drop an
    imaginary part with only a warning, parse a numeric string, and quote an object array over
    many lines in its message)."""
    if isinstance(value, list | tuple) and any(isinstance(x, bool) for x in value):
        # numpy would take [1.5, false] as [1.5, 0.0]
        raise InvalidInputError(f"{name}: must be numbers, got a bool in {shown(value)}")
    try:
        probe = value if isinstance(value, np.ndarray) else np.asarray(value)
    except (TypeError, ValueError):  # a ragged nesting
        raise InvalidInputError(f"{name}: must be numbers, got {shown(value)}") from None
    if probe.dtype.kind == "c":
        raise InvalidInputError(f"{name}: must be real numbers, got complex {shown(value)}")
    if probe.dtype.kind not in "iufO":
        raise InvalidInputError(f"{name}: must be numbers, got {probe.dtype.name} values "
                                f"{shown(value)}")
    try:
        return np.asarray(probe, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: must be numbers, got {shown(value)}") from None


def vector(value: Any, name: str, n: int) -> np.ndarray:
    """Return ``value`` as a finite (n,) float64 array (not copied if it already is one)."""
    # fast path for the planner's own arrays: v·v is finite iff every entry is, unless an
    # entry beyond ~1e154 overflows it, which then takes the full check below
    if (type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (n,)
            and math.isfinite(float(value @ value))):
        return value
    arr = as_real_array(value, name)
    if arr.shape != (n,):
        raise InvalidInputError(f"{name}: must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name}: must be finite, got {arr.tolist()}")
    return arr


# ---------------------------------------------------------------------------- ranges
#: Largest seed accepted by cbfinc's settings: fits the int64 seed arrays of the file formats and
#: :func:`torch.manual_seed`; :func:`numpy.random.default_rng` refuses negative seeds.
MAX_SEED = 2**63 - 1


def seed(value: Any, name: str = "seed", maximum: int = MAX_SEED) -> int:
    """Return ``value`` as an int in [0, ``maximum``] (default :data:`MAX_SEED`), else raise
    naming ``name``."""
    if not is_integer(value) or not 0 <= value <= maximum:
        shown = "2**63 - 1" if maximum == MAX_SEED else str(maximum)
        raise InvalidInputError(f"{name}: must be an integer in [0, {shown}], got {value!r}")
    return int(value)


def in_range(value: Any, name: str, low: float, high: float, *, low_open: bool = False,
             suffix: str = "") -> float:
    """Return ``value`` as a finite float in [low, high] ((low, high] if ``low_open``).

    ``suffix`` (e.g. ``" rad"``) follows the interval in the message:
    ``"fd_step: must be in (0, 0.1] rad, got 1e+300"``.
    """
    x = real(value, name)
    if not ((low < x if low_open else low <= x) and x <= high):
        bracket = "(" if low_open else "["
        raise InvalidInputError(
            f"{name}: must be in {bracket}{low:g}, {high:g}]{suffix}, got {x!r}"
        )
    return x


# ---------------------------------------------------------------------------- arrays
def array(value: Any, name: str, ndim: int, n: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite float64 array of ``ndim`` dims, last dim ``n`` if given.

    Not copied if it already is one. Finiteness is tested by one sum (~2x cheaper than
    ``isfinite().all()``; nan/inf propagate), re-checked exactly only when the sum overflows.
    """
    arr = as_real_array(value, name)
    if arr.ndim != ndim:
        raise InvalidInputError(f"{name}: must have {ndim} dimension(s), got shape {arr.shape}")
    if n is not None and arr.shape[-1] != n:
        raise InvalidInputError(f"{name}: must have last dimension {n}, got shape {arr.shape}")
    if not math.isfinite(float(arr.sum())) and not np.isfinite(arr).all():
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InvalidInputError(f"{name}: must be finite, got {bad} non-finite entries")
    return arr


def bounds(value: Any, name: str, n: int | None = None) -> np.ndarray:
    """Return a per-joint bound as a finite, non-empty (n,) float64 array of entries > 0.

    A scalar is broadcast to ``n`` entries when ``n`` is given.
    """
    if n is not None and is_real_number(value):
        value = np.full(n, float(value))
    arr = array(value, name, 1, n)
    if arr.size == 0:
        raise InvalidInputError(f"{name}: must not be empty, got shape {arr.shape}")
    if not arr.min() > 0.0:
        raise InvalidInputError(f"{name}: must have entries > 0, got min {float(arr.min())!r}")
    return arr


# ---------------------------------------------------------------------------- choices
def choice(value: Any, name: str, options: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of the strings ``options``, else raise naming ``name``."""
    if not isinstance(value, str) or value not in options:
        raise InvalidInputError(f"{name}: must be one of {', '.join(options)}, got {value!r}")
    return value


def rng(value: Any, name: str = "rng") -> np.random.Generator:
    """Return ``value`` if it is a NumPy Generator (every random choice flows from one)."""
    if not isinstance(value, np.random.Generator):
        raise InvalidInputError(
            f"{name}: must be a numpy.random.Generator (e.g. numpy.random.default_rng(seed)), "
            f"got {type(value).__name__}"
        )
    return value


def nonnegative(value: Any, name: str) -> float:
    """Return ``value`` as a finite float >= 0, else raise naming ``name``."""
    out = real(value, name)
    if out < 0.0:
        raise InvalidInputError(f"{name}: must be >= 0, got {out!r}")
    return out


def instance(value: Any, cls: type, name: str, default: Any = None) -> Any:
    """Return ``value`` if it is a ``cls`` (``default()`` if it is None and ``default`` is
    given), else raise naming ``name`` and the type it got."""
    if value is None and default is not None:
        return default()
    if not isinstance(value, cls):
        raise InvalidInputError(f"{name}: must be a {cls.__name__}, got {type(value).__name__}")
    return value


def seed_list(value: Any, name: str = "seeds") -> tuple[int, ...]:
    """One or more distinct integer seeds >= 0 (an int is one seed), as a tuple of ints."""
    try:
        seeds = (value,) if is_integer(value) else tuple(value)
    except TypeError:
        raise InvalidInputError(f"{name}: must be integers >= 0, got {value!r}") from None
    if not seeds:
        raise InvalidInputError(f"{name}: must name at least one, got none")
    for s in seeds:
        if not is_integer(s) or s < 0:
            raise InvalidInputError(f"{name}: each must be an integer >= 0, got {s!r}")
    if len(set(seeds)) != len(seeds):
        raise InvalidInputError(f"{name}: must not repeat a value, got {list(seeds)}")
    return tuple(int(s) for s in seeds)


def optional_count(value: Any, name: str) -> int | None:
    """None, or an integer >= 1."""
    if value is not None and (not is_integer(value) or value < 1):
        raise InvalidInputError(f"{name}: must be None or an integer >= 1, got {value!r}")
    return None if value is None else int(value)


def name_list(value: Any, name: str, choices: Sequence[str]) -> tuple[str, ...]:
    """``value`` (one name, or a sequence of them) as a tuple of distinct names of ``choices``.

    Raises:
        InvalidInputError: ``name: give at least one``, ``name: unknown value 'x'; choose
            from …`` or ``name: values must be unique, got […]``.
    """
    items = (value,) if isinstance(value, str) else tuple(value)
    if not items:
        raise InvalidInputError(f"{name}: give at least one")
    for item in items:
        if item not in choices:
            raise InvalidInputError(
                f"{name}: unknown value {item!r}; choose from {', '.join(choices)}")
    if len(set(items)) != len(items):
        raise InvalidInputError(f"{name}: values must be unique, got {list(items)}")
    return items
