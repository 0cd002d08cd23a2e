"""The array table of an ``.npz`` file format, checked in one place for every such format.

A format names each array with its dtype kind and its shape in symbols: ``"f"`` (float), ``"i"``
(signed or unsigned integer whose values fit int64) or ``"U"`` (unicode), and a shape whose
entries are fixed sizes (``3``) or symbols shared between arrays (``"P"`` problems, ``"n"``
joints...). :func:`check_arrays` refuses a missing or unknown array, a wrong kind, a wrong
number of dimensions, a size that disagrees with the first array that set its symbol, and a
non-finite float, each as one :class:`~cbfinc.errors.FileFormatError` line
``"{path}: array '{name}': ..."``; it returns the size of every symbol. Used by the problem
sets (:mod:`cbfinc.planning.problem`) and the controller problem sets
(:mod:`cbfinc.experiments.controller_problems`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cbfinc.errors import FileFormatError

#: A format's array table: name -> (dtype kind, shape of sizes and symbols).
ArrayTable = Mapping[str, tuple[str, tuple[str | int, ...]]]


def _fail(path: Any, name: str, message: str) -> FileFormatError:
    return FileFormatError(f"{path}: array '{name}': {message}")


def check_arrays(path: Any, arrays: Mapping[str, np.ndarray], table: ArrayTable
                 ) -> dict[str, int]:
    """Check that ``arrays`` (read from the file ``path``) are exactly the arrays of ``table``,
    each of its kind and shape; return ``{symbol: size}``.

    Raises:
        FileFormatError: the first array (in the table's order) that breaks a rule.
    """
    missing = [name for name in table if name not in arrays]
    if missing:
        raise _fail(path, missing[0], "is missing")
    unknown = sorted(set(arrays) - set(table))
    if unknown:
        raise _fail(path, unknown[0], "is not part of the format")
    shared: dict[str, tuple[int, str]] = {}
    for name, (kind, shape) in table.items():
        _check_array(path, name, arrays[name], kind, shape, shared)
    return {sym: size for sym, (size, _) in shared.items()}


def _check_array(path: Any, name: str, arr: np.ndarray, kind: str,
                 shape: tuple[str | int, ...], dims: dict[str, tuple[int, str]]) -> None:
    """Check dtype kind, shape (sizes shared through ``dims``: symbol -> (size, first array))
    and finiteness of one array."""
    if kind == "i":
        ok = arr.dtype.kind in "iu"
        # unsigned only where every value fits int64, the format's integer type
        if arr.dtype.kind == "u" and arr.size and int(arr.max()) > np.iinfo(np.int64).max:
            raise _fail(path, name, f"holds {int(arr.max())}, above 2**63 - 1")
    elif kind == "f":
        ok = arr.dtype.kind == "f"
    else:
        ok = arr.dtype.kind == "U"
    if not ok:
        raise _fail(path, name, f"wrong dtype {arr.dtype} (expected kind '{kind}')")
    if arr.ndim != len(shape):
        raise _fail(path, name,
                    f"shape {arr.shape} has {arr.ndim} dimensions, expected {len(shape)} "
                    f"({', '.join(map(str, shape)) or 'a scalar'})")
    for axis, (size, sym) in enumerate(zip(arr.shape, shape, strict=True)):
        if isinstance(sym, int):
            expected, source = sym, ""
        elif sym in dims:
            expected, other = dims[sym]
            source = f" (as in array '{other}')"
        else:
            dims[sym] = (size, name)
            continue
        if size != expected:
            raise _fail(path, name,
                        f"shape {arr.shape}: axis {axis} ({sym}) is {size}, expected "
                        f"{expected}{source}")
    if kind == "f" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise _fail(path, name, f"holds a non-finite value at index {bad}")
