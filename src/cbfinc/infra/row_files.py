"""Reading and validating a benchmark's rows file: the pieces every row format shares.

A benchmark (Table I, :mod:`cbfinc.experiments.table1_rows`; the controller-only run,
:mod:`cbfinc.experiments.controller_bench`) stores one JSON object per finished trial, one per
line of ``rows.jsonl``. Each format has its own fields and its own ``check_row``; what they
share is here, so that every format refuses a bad row with the same one-line message
(``<where>: <field>: must be …, got …``) and reads a file the same way (a torn last line
ignored, a repeated trial keeping its first row, rows sorted by trial so that nothing depends on
the order the trials finished in).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar

from cbfinc.errors import FileFormatError

K = TypeVar("K")


def bad_field(where: str, name: str, must: str, value: Any) -> FileFormatError:
    """The error of a bad row field: ``<where>: <name>: must be <must>, got <value!r>``."""
    return FileFormatError(f"{where}: {name}: must be {must}, got {value!r}")


def check_row_header(row: Any, where: str, fmt: str, version: int) -> None:
    """Check that a decoded row is a JSON object of format ``fmt`` and the integer ``version``
    (``true`` or ``1.0`` equal 1 in Python but are not versions).

    Raises:
        FileFormatError: via :func:`bad_field`, for the first of ``row``, ``format``,
            ``version`` that is wrong.
    """
    if not isinstance(row, dict):
        raise bad_field(where, "row", f"a {fmt} JSON object", type(row).__name__)
    if row.get("format") != fmt:
        raise bad_field(where, "format", repr(fmt), row.get("format"))
    v = row.get("version")
    if type(v) is not int or v != version:
        raise bad_field(where, "version", f"the integer {version}", v)


def checked_rows(lines: Iterable[tuple[int, Any]], where: str,
                 check_row: Callable[[Any, str], None],
                 trial_key: Callable[[Mapping[str, Any]], K],
                 row_order: Callable[[K], Any]) -> list[dict[str, Any]]:
    """The rows of a decoded rows file, each checked, one per trial, sorted by trial.

    Args:
        lines: ``(line number, decoded JSON value)`` of each complete line (as
            :func:`cbfinc.files.read_jsonl` gives them).
        where: how the file is named in messages (``"rows file <path>"``); a bad row is
            reported as ``<where>: line <n>: …``.
        check_row: ``check_row(row, where)`` raises FileFormatError for a bad row.
        trial_key: the trial a checked row belongs to (hashable).
        row_order: the sort key of a trial.

    Returns:
        The rows sorted by ``row_order(trial_key(row))``; of rows of the same trial, the first.

    Raises:
        FileFormatError: a row that ``check_row`` refuses.
    """
    rows: dict[K, dict[str, Any]] = {}
    for lineno, row in lines:
        check_row(row, f"{where}: line {lineno}")
        rows.setdefault(trial_key(row), row)
    return [rows[k] for k in sorted(rows, key=row_order)]
