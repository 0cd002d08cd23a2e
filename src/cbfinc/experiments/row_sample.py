"""The row kinds of the row regression check and its fixed sample (for
:mod:`cbfinc.experiments.row_regression`, which documents both).

A :class:`RowKind` says which outcome fields of a row format are compared and which rows are
deterministic; :func:`read_shipped` reads a rows file through its format's schema;
:func:`sample_rows` picks the fixed, stratified sample.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cbfinc import files
from cbfinc.errors import FileFormatError
from cbfinc.experiments.row_formats import row_schemas
from cbfinc.infra.row_files import decoded_lines
from cbfinc.infra.row_schema import schema_of

#: Arena rows eligible for the check: solved within this fraction of the time limit.
ARENA_TIME_FRACTION = 0.1


# ---------------------------------------------------------------------------------- kinds
@dataclass(frozen=True)
class RowKind:
    """How rows of one format are read, sampled, re-run and compared.

    Attributes:
        format: the rows' ``format`` field.
        fields: the outcome fields compared (exactly).
        optional_fields: compared only where the shipped row holds a non-null value (fields
            added to the format after some rows were written).
        float_fields: the fields computed in floating point from the geometry (may be *close*
            on a row older than
            :data:`~cbfinc.experiments.row_regression.FLOAT_BOUNDARY`).
        stratum: the sampling stratum of a row (without git_rev, which is always added).
        eligible: whether a row's outcome is deterministic (its seed alone decides it).
    """

    format: str
    fields: tuple[str, ...]
    optional_fields: tuple[str, ...]
    float_fields: tuple[str, ...]
    stratum: Callable[[Mapping[str, Any]], tuple]
    eligible: Callable[[Mapping[str, Any]], bool] = lambda row: True


def _arena_eligible(row: Mapping[str, Any]) -> bool:
    """The clock did not decide the row: a first solution well inside the time limit."""
    return (row["stop_reason"] == "solved"
            and row["wall_time"] <= ARENA_TIME_FRACTION * row["time_limit"])


KINDS: dict[str, RowKind] = {
    "table1": RowKind(
        "cbfinc.table1_row",
        ("problem_id", "rng_seed", "success", "explored_nodes", "tree_size",
         "collision_checks", "stop_reason", "goal_distance", "path_duration", "max_explored"),
        ("extensions",),
        ("goal_distance", "path_duration"),
        lambda r: (r["robot"], r["difficulty"], r["method"])),
    "arena": RowKind(
        "cbfinc.arena_row",
        ("problem_id", "success", "explored_nodes", "collision_checks", "stop_reason",
         "path_length", "path_duration"),
        ("dense_valid",),
        ("path_length", "path_duration"),
        lambda r: (r["robot"], r["method"]), _arena_eligible),
    "controller": RowKind(
        "cbfinc.controller_row",
        ("problem_id", "method", "rng_seed", "protocol", "success", "reached", "collided",
         "first_collision_step", "steps", "sim_steps", "n_states", "n_unsafe",
         "safe_fraction", "makespan_steps", "makespan", "min_clearance",
         "final_goal_distance", "start_offset", "active_fraction"),
        (),
        ("safe_fraction", "makespan", "min_clearance", "final_goal_distance", "start_offset",
         "active_fraction"),
        lambda r: (r["robot"], r["setting"], r["variant"])),
}
_KIND_OF_FORMAT = {k.format: name for name, k in KINDS.items()}


# ---------------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class ShippedRow:
    """One row of a rows file and where it is (``line``: 1-based, as ``cbfinc view --row``)."""

    path: str
    line: int
    row: dict[str, Any]

    @property
    def where(self) -> str:
        return f"{self.path}:{self.line}"


def read_shipped(path: str | Path) -> tuple[str, list[ShippedRow]]:
    """The kind and the validated rows of a rows file (``.jsonl`` or ``.jsonl.gz``), in the
    file's line order.

    Every row is checked against its format's schema (:mod:`.row_formats`); the kind is that of
    the first row's ``format``, and every row must share it.

    Raises:
        FileFormatError: unreadable file, invalid JSON, a bad row, mixed formats, or a
            repeated trial.
    """
    p = files.as_path(path, "rows file")
    lines = decoded_lines(p)
    if not lines:
        raise FileFormatError(f"rows file {p}: holds no rows")
    schemas = row_schemas()
    schema = schema_of(lines[0][1], f"rows file {p}: line {lines[0][0]}",
                       tuple(schemas.values()))
    seen: dict[Any, int] = {}
    out = []
    for n, row in schema.checked_lines(lines, f"rows file {p}"):
        key = schema.key(row)
        if key in seen:
            raise FileFormatError(f"rows file {p}: line {n}: repeats the trial of line "
                                  f"{seen[key]}")
        seen[key] = n
        out.append(ShippedRow(str(path), n, row))
    if schema.format not in _KIND_OF_FORMAT:  # a timing benchmark's rows (cbfinc.mbm_row)
        raise FileFormatError(f"rows file {p}: {schema.format} rows are not re-run (formats: "
                              f"{', '.join(_KIND_OF_FORMAT)})")
    return _KIND_OF_FORMAT[schema.format], out


# ---------------------------------------------------------------------------------- sampling
def _shares(sizes: Sequence[int], n: int) -> list[int]:
    """``n`` shared out over strata of ``sizes`` (>= 1) rows as evenly as they allow (a full
    stratum's leftover share goes to the others, in stratum order); fewer than one per
    stratum: one each to evenly spaced strata."""
    take = [0] * len(sizes)
    left = min(n, sum(sizes))
    if left < len(sizes):
        for j in range(left):
            take[int((j + 0.5) * len(sizes) / left)] = 1
        return take
    while left > 0:
        open_ = [i for i, s in enumerate(sizes) if take[i] < s]
        each, extra = divmod(left, len(open_))
        for j, i in enumerate(open_):
            add = min(each + (1 if j < extra else 0), sizes[i] - take[i])
            take[i] += add
            left -= add
    return take


def sample_rows(kind: str, rows: Sequence[ShippedRow], n: int, *, cover: bool = True
                ) -> list[ShippedRow]:
    """The fixed sample of ``n`` rows (all eligible rows if fewer), in file order.

    Strata: the kind's stratum plus ``git_rev``; within one, rows ordered by (seed, index)
    and taken at evenly spaced positions (the middle of ``m`` equal slices). ``cover``: at
    least one row of every stratum (the sample grows to the number of strata if needed).
    """
    k = KINDS[kind]
    strata: dict[tuple, list[ShippedRow]] = {}
    for r in rows:
        if k.eligible(r.row):
            key = (*k.stratum(r.row), str(r.row.get("git_rev")))
            strata.setdefault(key, []).append(r)
    keys = sorted(strata)
    groups = [sorted(strata[s], key=lambda r: (r.row["seed"], r.row["index"])) for s in keys]
    n = max(n, len(groups)) if cover else n
    picked = []
    for group, m in zip(groups, _shares([len(g) for g in groups], n), strict=True):
        picked += [group[int((j + 0.5) * len(group) / m)] for j in range(m)]
    return sorted(picked, key=lambda r: r.line)
