"""The trial key of a row: a ``NamedTuple`` of the row's key fields, read by field name.

Each row format (Table I, the arena, the controller bench, MBM) keys its rows by a
``NamedTuple`` of str / int fields; :func:`row_key` makes the :attr:`RowSchema.key
<cbfinc.infra.row_schema.RowSchema.key>` function of such a type once, instead of a hand-written
``Trial(str(row["robot"]), int(row["index"]), ...)`` per format.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar, get_type_hints

K = TypeVar("K", bound=tuple)


def row_key(key_type: type[K]) -> Callable[[Mapping[str, Any]], K]:
    """The function that reads the ``key_type`` (a ``NamedTuple`` whose fields are all
    annotated ``str`` or ``int``) of a validated row: each field converted by its type,
    ``key_type(str(row["robot"]), int(row["index"]), ...)``."""
    hints = get_type_hints(key_type)
    fields: tuple[str, ...] = key_type._fields  # type: ignore[attr-defined]
    kinds = tuple(hints[name] for name in fields)
    if any(kind not in (str, int) for kind in kinds):
        raise TypeError(f"{key_type.__name__}: key fields must be str or int, got {kinds}")

    def key(row: Mapping[str, Any]) -> K:
        return key_type(*(kind(row[name]) for name, kind in zip(fields, kinds, strict=True)))

    key.__doc__ = f"The :class:`{key_type.__name__}` a (validated) row belongs to."
    return key
