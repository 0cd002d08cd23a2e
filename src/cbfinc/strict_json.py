"""Strict JSON: one decoder for every JSON text cbfinc reads, and the format/version checks.

Every way a text can fail (bad UTF-8, bad syntax, nesting too deep, integers beyond Python's
digit limit, NaN or a float overflowing to infinity where the format forbids it, duplicate keys)
becomes a one-line :class:`~cbfinc.errors.FileFormatError` starting with the caller's ``where``
(the file and the entry). The file readers of :mod:`cbfinc.files` decode through here.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from typing import Any, TypeGuard

from cbfinc.errors import FileFormatError

#: Deepest nesting of arrays/objects accepted in JSON (the formats need fewer than 8 levels).
MAX_JSON_DEPTH = 32


def decode_text(data: bytes, where: str) -> str:
    """``data`` decoded as UTF-8, else a FileFormatError naming the first bad byte."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{where}: not UTF-8 text (bad byte at offset {exc.start})") from None


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _finite_float(text: str) -> float:
    """A JSON number as a float, refusing one that overflows to infinity (``1e400``): a value
    that json.dumps could never have written."""
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:30]} is out of a float's range")
    return value


def _depth_ok(obj: Any, limit: int) -> bool:
    """Whether ``obj`` nests at most ``limit`` containers deep (iterative: no recursion)."""
    stack = [(obj, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children: Iterable[Any] = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        if depth > limit:
            return False
        stack.extend((child, depth + 1) for child in children)
    return True


def loads_json(text: str | bytes, where: str, *, allow_nan: bool = False,
               max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Decode JSON strictly; every failure is one FileFormatError line starting with ``where``.

    Refused: invalid syntax, duplicate object keys, ``NaN``/``Infinity`` (unless
    ``allow_nan``), integers longer than Python's digit limit, and nesting deeper than
    ``max_depth``.
    """
    if isinstance(text, bytes):
        text = decode_text(text, where)
    try:
        obj = json.loads(
            text,
            object_pairs_hook=_no_duplicates,
            parse_constant=None if allow_nan else _reject_constant,
            parse_float=None if allow_nan else _finite_float,
        )
    except RecursionError:
        raise FileFormatError(f"{where}: JSON nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise FileFormatError(
            f"{where}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except ValueError as exc:  # the digit limit, a rejected constant, a duplicate key
        raise FileFormatError(f"{where}: not valid JSON ({str(exc).splitlines()[0]})") from None
    if not _depth_ok(obj, max_depth):
        raise FileFormatError(f"{where}: JSON nested deeper than {max_depth} levels")
    return obj


def parse_json_meta(text: str | bytes, *, where: str, fmt: str, version: int) -> dict[str, Any]:
    """Decode a file's JSON metadata object and check its ``format`` and ``version`` fields.

    ``version`` must be exactly that integer: ``true`` and ``1.0`` equal 1 in Python but are
    not versions.

    Raises:
        FileFormatError: invalid JSON, not an object, or the wrong format or version.
    """
    meta = loads_json(text, where)
    if not isinstance(meta, dict):
        raise FileFormatError(f"{where}: metadata must be a JSON object, got {type(meta).__name__}")
    check_format(meta, where=where, fmt=fmt, version=version)
    return meta


def check_format(meta: dict[str, Any], *, where: str, fmt: str, version: int) -> None:
    """Check ``meta["format"] == fmt`` and ``meta["version"]`` is the integer ``version``."""
    if meta.get("format") != fmt:
        raise FileFormatError(f"{where}: format: must be {fmt!r}, got {meta.get('format')!r}")
    v = meta.get("version")
    if type(v) is not int or v != version:
        raise FileFormatError(
            f"{where}: version: must be the integer {version} (this cbfinc reads version "
            f"{version}), got {v!r}"
        )


def checkpoint_meta(raw: object, path: str | os.PathLike[str], *, fmt: str, version: int
                    ) -> dict[str, Any]:
    """The ``meta`` entry of a checkpoint (a JSON string) as a dict, its format and version
    checked. NaN is allowed: a training summary may hold a NaN loss, and the writers keep it.

    Raises:
        FileFormatError: not a JSON string, not a JSON object, or another format / version.
    """
    if not isinstance(raw, str):
        raise FileFormatError(f"checkpoint {path}: 'meta' must be a JSON string")
    where = f"checkpoint {path}: 'meta'"
    meta = loads_json(raw, where, allow_nan=True)
    if not isinstance(meta, dict):
        raise FileFormatError(f"{where}: must be a JSON object, got {type(meta).__name__}")
    check_format(meta, where=where, fmt=fmt, version=version)
    return meta


def finite_number(value: Any) -> TypeGuard[int | float]:
    """Whether a decoded JSON value is a finite int or float (bool excluded)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return math.isfinite(value)
