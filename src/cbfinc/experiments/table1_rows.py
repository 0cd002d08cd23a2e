"""Table I rows (``cbfinc.table1_row`` v1): the trial key, reading and validating ``rows.jsonl``.

One row per finished trial, one JSON object per line (see docs/formats.md). :func:`read_rows`
checks every field a report or a resume uses and refuses a bad complete line with
``<file>: line N: <field>: must be …, got …``; a torn last line (a write cut short) is ignored.
Rows are returned sorted by trial key (:func:`row_order`), so what a run leaves never depends
on the order its trials finished in.
"""

from __future__ import annotations

import gzip
import io
import os
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

from cbfinc import files
from cbfinc.errors import FileFormatError
from cbfinc.infra.row_files import bad_field, check_row_header, checked_rows
from cbfinc.methods import TABLE1_METHODS
from cbfinc.planning.problem import SET_NAMES
from cbfinc.planning.result import STOP_REASONS

VALIDATORS = ("discrete", "certified")
ROWS_FILE = "rows.jsonl"
ROW_FORMAT = "cbfinc.table1_row"
ROW_VERSION = 1
#: Row fields measured on the clock: they differ between two runs of the same trial, so they are
#: left out whenever rows of two runs are compared.
TIMING_FIELDS = ("planning_time", "online_time", "wall_time", "finished_utc")


class Trial(NamedTuple):
    """One planning query of the table; also the key of its row."""

    robot: str
    difficulty: str
    index: int  # type: ignore[assignment]  # shadows tuple.index: the rows' own name
    method: str
    seed: int


def trial_key(row: Mapping[str, Any]) -> Trial:
    """The :class:`Trial` a (validated) row belongs to."""
    return Trial(str(row["robot"]), str(row["difficulty"]), int(row["index"]),
                 str(row["method"]), int(row["seed"]))


def row_order(trial: Trial) -> tuple:
    """Sort key of a trial: problem index, seed, robot, difficulty, method (the order in which
    :func:`~cbfinc.experiments.table1_trials.order_trials` runs them)."""
    return (trial.index, trial.seed, trial.robot, trial.difficulty, trial.method)


# ------------------------------------------------------------------------------ validation
def _int(row: Mapping[str, Any], name: str, where: str, low: int) -> None:
    v = row.get(name)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise bad_field(where, name, f"an integer >= {low}", v)


def _time(row: Mapping[str, Any], name: str, where: str, *, optional: bool = False) -> None:
    v = row.get(name)
    if optional and v is None:
        return
    if not files.finite_number(v) or v < 0:
        raise bad_field(where, name, "a finite number >= 0" + (" or null" if optional else ""), v)


def _choice(row: Mapping[str, Any], name: str, where: str, choices: Iterable[str]) -> None:
    v = row.get(name)
    choices = tuple(choices)
    if v not in choices or not isinstance(v, str):
        raise bad_field(where, name, f"one of {', '.join(choices)}", v)


def _text(row: Mapping[str, Any], name: str, where: str, *, optional: bool) -> None:
    v = row.get(name)
    if not (isinstance(v, str) and v) and not (optional and v is None):
        raise bad_field(where, name, "a non-empty string" + (" or null" if optional else ""), v)


def check_row(row: Any, where: str) -> None:
    """Check one decoded row: every field a report or a resume reads.

    Raises:
        FileFormatError: ``<where>: <field>: must be …, got …`` for the first bad field.
    """
    from cbfinc.robots import ROBOT_NAMES

    check_row_header(row, where, ROW_FORMAT, ROW_VERSION)
    _choice(row, "robot", where, ROBOT_NAMES)
    _choice(row, "difficulty", where, SET_NAMES)
    _int(row, "index", where, 0)
    _choice(row, "method", where, TABLE1_METHODS)
    _int(row, "seed", where, 0)
    if not isinstance(row.get("success"), bool):
        raise bad_field(where, "success", "true or false", row.get("success"))
    _int(row, "explored_nodes", where, 0)
    for name in ("planning_time", "online_time", "wall_time"):
        _time(row, name, where)
    _time(row, "path_duration", where, optional=True)
    if "path_duration" not in row:
        raise bad_field(where, "path_duration", "present (a duration or null)", "nothing")
    if (row["path_duration"] is not None) != row["success"]:
        raise bad_field(where, "path_duration", "a duration exactly when success is true",
                   row["path_duration"])
    _int(row, "max_explored", where, 1)
    _choice(row, "validator", where, VALIDATORS)
    _text(row, "problem_id", where, optional=False)
    _text(row, "problem_hash", where, optional=False)
    _text(row, "model_hash", where, optional=True)
    _text(row, "git_rev", where, optional=True)
    # the rest of what a trial records: checked so that no damaged row passes unnoticed
    _choice(row, "stop_reason", where, STOP_REASONS)
    _int(row, "tree_size", where, 1)
    _int(row, "collision_checks", where, 0)
    _time(row, "goal_distance", where)  # [rad], not a time, but the same rule: finite, >= 0
    rng_seed = row.get("rng_seed")
    if (not isinstance(rng_seed, list) or not rng_seed
            or any(isinstance(x, bool) or not isinstance(x, int) or x < 0 for x in rng_seed)):
        raise bad_field(where, "rng_seed", "a non-empty list of integers >= 0", rng_seed)
    _text(row, "finished_utc", where, optional=False)
    _extensions(row, where)


def _extensions(row: Mapping[str, Any], where: str) -> None:
    """``extensions`` (absent or null in rows written before it existed): per-cause counts."""
    ext = row.get("extensions")
    if ext is None:
        return
    from cbfinc.planning.extensions import END_CAUSES

    def counts(v: Any) -> bool:
        return (isinstance(v, dict) and set(v) == set(END_CAUSES)
                and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0
                        for x in v.values()))

    fr = ext.get("from_root") if isinstance(ext, dict) else None
    if (not isinstance(ext, dict) or not counts(ext.get("counts")) or not counts(ext.get("steps"))
            or isinstance(fr, bool) or not isinstance(fr, int) or fr < 0):
        raise bad_field(where, "extensions", "null or {counts: {cause: n}, steps: {cause: n}, "
                        "from_root: n} over the causes " + ", ".join(END_CAUSES), ext)


def _raw_lines(p: Path, what: str) -> list[bytes]:
    """The complete lines of a rows file (``.gz``: decompressed), the piece after the last
    newline (a write cut short) left out. Both the file and its decompressed text are capped at
    :data:`cbfinc.files.MAX_JSONL_BYTES` (a small gzip bomb would otherwise fill the memory)."""
    data = files.read_bytes(p, what, max_bytes=files.MAX_JSONL_BYTES)
    if p.suffix == ".gz":
        try:
            with gzip.GzipFile(fileobj=io.BytesIO(data)) as gz:
                data = gz.read(files.MAX_JSONL_BYTES + 1)
        except (OSError, EOFError, zlib.error) as exc:
            raise FileFormatError(f"{what} {p}: not a readable gzip file ({exc})") from None
        if len(data) > files.MAX_JSONL_BYTES:
            raise FileFormatError(f"{what} {p}: decompresses to over "
                                  f"{files.MAX_JSONL_BYTES} bytes")
    return data.split(b"\n")[:-1]


def read_rows(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The validated rows of a ``rows.jsonl`` file (or ``.jsonl.gz``), sorted by trial.

    A missing file has no rows. A last line without its newline (a write cut short) is ignored;
    a duplicated trial keeps its first row.

    Raises:
        FileFormatError: a complete line is not valid JSON or not a valid row
            (``<path>: line N: <field>: must be …, got …``).
    """
    p = files.as_path(path, "rows file")
    what = "rows file"
    if p.suffix != ".gz" and not os.path.lexists(p):  # a run that has not written a row yet
        return []
    lines = [(n, files.loads_json(x, f"{what} {p}: line {n}"))
             for n, x in enumerate(_raw_lines(p, what), start=1) if x.strip()]
    return checked_rows(lines, f"{what} {p}", check_row, trial_key, row_order)


def read_row_at(path: str | os.PathLike, line: int) -> dict[str, Any]:
    """Line ``line`` (1-based) of a rows file, decoded and validated as :func:`read_rows`
    validates every line (``cbfinc view --row FILE:LINE`` reads a row through this).

    Raises:
        FileFormatError: the file is missing, not a regular file, too large, has fewer complete
            lines, or that line is not a valid row.
    """
    p = files.as_path(path, "rows file")
    what = "rows file"
    lines = _raw_lines(p, what)
    if not 1 <= line <= len(lines):
        raise FileFormatError(f"{what} {p}: has {len(lines)} complete lines, no line {line}")
    where = f"{what} {p}: line {line}"
    row = files.loads_json(lines[line - 1], where)
    check_row(row, where)
    return row
