"""Row regression: re-run a fixed sample of every shipped row file and compare its outcomes.

A refactor of the planners, the compiled fast path, the layers or the inputs must leave every
shipped row's outcome bit-identical (same seed -> same tree, same success). This module is the
check: for a shipped rows file it picks a **fixed** sample of rows (:func:`sample_rows`),
re-runs each one through the very function that wrote it, and compares the deterministic
outcome fields with the shipped ones.

Which code path re-runs a row (the row's ``format`` decides):

* ``cbfinc.table1_row`` (docs/table1_*rows.jsonl.gz, the structured families included):
  :func:`cbfinc.experiments.table1_trials.run_trial` on the shipped problem set, with the row's
  ``validator`` (what ``cbfinc bench table1`` and ``cbfinc view --row`` run);
* ``cbfinc.arena_row`` (docs/arena/*_rows.jsonl.gz): :func:`cbfinc.experiments.arena.run_trial`
  with the row's budgets, after one untimed warm-up plan per (robot, method) in each worker,
  as ``cbfinc bench arena`` does;
* ``cbfinc.controller_row`` (docs/controller_rows.jsonl.gz):
  :func:`cbfinc.experiments.controller_bench.run_trial` with the row's protocol.

Compared fields (:data:`KINDS`; never a clock reading):

* Table I: success, explored_nodes, tree_size, collision_checks, stop_reason, goal_distance,
  path_duration, problem_id, rng_seed, max_explored, extensions (the last only where the shipped
  row has it: rows written before the field existed hold none).
* Controller: every field of the episode (success, reached, collided, first_collision_step,
  steps, sim_steps, n_states, n_unsafe, safe_fraction, makespan_steps, makespan,
  min_clearance, final_goal_distance, start_offset, active_fraction) and method, rng_seed,
  problem_id, protocol.
* Arena: success, explored_nodes, collision_checks, stop_reason, dense_valid, path_length,
  path_duration, problem_id. An arena run ends at its first solution *or at its wall-clock
  limit*: a run the clock stopped has a tree whose size depends on the machine and its load,
  so only rows whose outcome the clock did not decide are eligible: ``stop_reason == "solved"``
  (the planner returned a first solution, dense-valid or not) with ``wall_time <=``
  :data:`ARENA_TIME_FRACTION` x ``time_limit``, a 10x margin against a slower or busier
  machine. Until that solution, nothing in a planner reads the clock but its stop test, so the
  tree, the checks and the path are the seed's. A re-run that nevertheless hits the limit is
  reported as a difference (with the cause), never dropped.

Every field is compared exactly (``==``, NaN equal to NaN): a behaviour-preserving change
keeps them bit-identical. One measured exception: rows written by a revision older than
:data:`FLOAT_BOUNDARY` (df528f1, 2026-12-24) carry floats of the geometry before our own GJK
took over the clearances and distances (809a1dc: the learned steers' observation; df528f1: the
world's distance queries), and of an earlier round-off change in the goal distance. On those
rows a float field of the kind's ``float_fields`` may differ from today's by at most
:data:`FLOAT_TOLERANCE` (1e-6, in the field's unit: rad, m or s; measured differences:
<= 1e-9 for goal distances, <= 4e-7 m for a penetrating controller clearance) and is then
counted as *close*, not equal; every other field, and every field of a newer row, must be
bit-identical. Whether a row is older is asked of git (is :data:`FLOAT_BOUNDARY` an ancestor of
the row's ``git_rev``?); without git, a row finished before the boundary commit's time is older.

The inputs of a row are checked before it is re-run: its ``problem_hash`` and ``problem_id``
against today's shipped problem set, its ``model_hash`` against today's shipped trained files
(the same hash functions the benchmark used). A row whose inputs changed is reported as an
*input mismatch* (and fails the check), not re-run and not skipped silently.

Sampling (:func:`sample_rows`): the file's eligible rows are grouped into strata (robot, set
or setting, method or variant, git_rev, so every revision that wrote rows of the file is
checked); the requested count (raised to the number of strata: the families' file has 132)
is shared out as evenly as the strata allow (a stratum with too
few rows gives its share to the others); within a stratum the rows are ordered by (seed,
index) and taken at evenly spaced positions. The sample depends only on the file's rows and
the count, never on a random stream or the clock.

Which shipped rows reproduce on today's code is measured, not assumed: see
:data:`SHIPPED_FILES`, which names each shipped file and what is known about it, and the
report of ``python -m cbfinc.experiments.row_regression``.

Usage::

    python -m cbfinc.experiments.row_regression [--files F ...] [--sample N] [--workers 2]

prints, per file, the rows re-run, equal, differing (the first few differences) and the
seconds it took; exit status 1 if any row differs or has changed inputs, 0 otherwise.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from cbfinc.errors import CbfincError, FileFormatError, InvalidInputError

#: The repository's root (the shipped row files are under ``docs/``).
REPO_ROOT = Path(__file__).resolve().parents[3]
#: Arena rows eligible for the check: solved within this fraction of the time limit.
ARENA_TIME_FRACTION = 0.1
#: Rows per file of the full check (the issue's target: >= 100 trials per shipped file).
DEFAULT_SAMPLE = 100
#: The last commit that moved a compared float (the world's distances by our GJK), its time.
FLOAT_BOUNDARY = "df528f1"
FLOAT_BOUNDARY_UTC = "2026-12-24T00:39:49+00:00"
#: How far a float of a row older than FLOAT_BOUNDARY may be from today's (rad, m or s).
FLOAT_TOLERANCE = 1e-6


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
            on a row older than :data:`FLOAT_BOUNDARY`).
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


@dataclass(frozen=True)
class ShippedFile:
    """A shipped rows file and what is known about how it reproduces.

    Attributes:
        path: relative to the repository root.
        kind: a key of :data:`KINDS`.
        note: what the file holds.
        superseded: why the file is left out of the default check (empty: it is checked): a
            newer shipped file holds the same trials, and this one's cannot be re-run as
            they were (e.g. planned with models retrained since).
    """

    path: str
    kind: str
    note: str = ""
    superseded: str = ""


#: Every shipped rows file. The notes say what was measured on the code of this commit.
SHIPPED_FILES: tuple[ShippedFile, ...] = (
    ShippedFile("docs/table1_retimed_rows.jsonl.gz", "table1",
                "rrt + scbf-rrt, the newest Table I rows (b1061dd)"),
    ShippedFile("docs/table1_rows.jsonl.gz", "table1", "rrt + scbf-rrt, the full Table I",
                superseded="its scbf-rrt rows were planned with the sCBF models before their "
                "retraining (model_hash c2e477cf0a338a81 / 22ef58db86f1bb00, today "
                "e1b30d3172dcc835 / 6f568e805c756cad): they cannot be re-run; the same rrt and "
                "scbf-rrt trials (first 400 + 400 x 3 seeds) are re-timed on today's models in "
                "docs/table1_retimed_rows.jsonl.gz"),
    ShippedFile("docs/table1_hcbf_rows.jsonl.gz", "table1", "hcbf-rrt (+ rrt, scbf-rrt)"),
    ShippedFile("docs/table1_lidar_rows.jsonl.gz", "table1", "oil-rrt-lidar, orl-rrt(-lidar)"),
    ShippedFile("docs/table1_ocbf_rows.jsonl.gz", "table1", "ocbf-rrt(-lidar) (+ rrt, scbf-rrt)"),
    ShippedFile("docs/table1_oil_rows.jsonl.gz", "table1", "oil-rrt"),
    ShippedFile("docs/table1_rl_rows.jsonl.gz", "table1", "srl-rrt, sopt-rrt"),
    ShippedFile("docs/table1_robust_rows.jsonl.gz", "table1", "scbf-rrt-robust"),
    ShippedFile("docs/table1_sil_rows.jsonl.gz", "table1", "sil-rrt"),
    ShippedFile("docs/table1_families_rows.jsonl.gz", "table1", "structured families"),
    ShippedFile("docs/table1_families_ocbf_rows.jsonl.gz", "table1",
                "structured families, ocbf-rrt"),
    ShippedFile("docs/arena/arena_100_rows.jsonl.gz", "arena", "arena, 100 hard x 10 planners"),
    ShippedFile("docs/arena/arena_small_rows.jsonl.gz", "arena", "arena, 20 hard x 10 planners"),
    ShippedFile("docs/controller_rows.jsonl.gz", "controller", "controller-only (Fig. 6)"),
)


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


def _checker(kind: str) -> tuple[Callable[[Any, str], None], Callable, Callable]:
    """(check_row, trial_key, row_order) of a kind: the benchmark's own row validator."""
    if kind == "table1":
        from cbfinc.experiments import table1_rows as m
    elif kind == "arena":
        from cbfinc.experiments import arena as m  # type: ignore[no-redef]
    else:
        from cbfinc.experiments import controller_bench as m  # type: ignore[no-redef]
    return m.check_row, m.trial_key, m.row_order


def read_shipped(path: str | Path) -> tuple[str, list[ShippedRow]]:
    """The kind and the validated rows of a rows file (``.jsonl`` or ``.jsonl.gz``), in the
    file's line order.

    Every row is checked by its benchmark's own validator; the kind is that of the first row's
    ``format``, and every row must share it.

    Raises:
        FileFormatError: unreadable file, invalid JSON, a bad row, mixed formats, or a
            repeated trial.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
        raw = gzip.decompress(data) if p.suffix == ".gz" else data
    except (OSError, EOFError, zlib.error) as exc:
        raise FileFormatError(f"rows file {p}: cannot read it ({exc})") from None
    decoded = []
    for n, text in enumerate(raw.split(b"\n"), start=1):
        if text.strip():
            try:
                decoded.append((n, json.loads(text)))
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise FileFormatError(f"rows file {p}: line {n}: not JSON ({exc})") from None
    if not decoded:
        raise FileFormatError(f"rows file {p}: holds no rows")
    first = decoded[0][1]
    fmt = first.get("format") if isinstance(first, dict) else None
    if fmt not in _KIND_OF_FORMAT:
        raise FileFormatError(f"rows file {p}: line {decoded[0][0]}: format: must be one of "
                              f"{', '.join(_KIND_OF_FORMAT)}, got {fmt!r}")
    kind = _KIND_OF_FORMAT[fmt]
    check_row, trial_key, _ = _checker(kind)
    seen: dict[Any, int] = {}
    out = []
    for n, row in decoded:
        check_row(row, f"rows file {p}: line {n}")
        key = trial_key(row)
        if key in seen:
            raise FileFormatError(f"rows file {p}: line {n}: repeats the trial of line "
                                  f"{seen[key]}")
        seen[key] = n
        out.append(ShippedRow(str(path), n, row))
    return kind, out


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


# ---------------------------------------------------------------------------------- re-running
# Per-process caches (one worker re-runs many rows of the same robots, sets and models).
@cache
def _robot(name: str):
    from cbfinc.robots import load_robot

    return load_robot(name)


@cache
def _table1_set(robot: str, difficulty: str):
    from cbfinc.experiments.table1_trials import load_table1_problem_set

    return load_table1_problem_set(robot, difficulty)


@cache
def _controller_set(robot: str):
    from cbfinc.experiments.controller_problems import load_shipped_controller_problems

    return load_shipped_controller_problems(robot)


@cache
def _artefacts(method: str, robot: str) -> dict[str, Any] | None:
    from cbfinc.methods import get_method, load_artefacts

    m = get_method(method)
    return load_artefacts(m, _robot(robot)) if m.artefacts else None


@cache
def _planner_model_hash(method: str, robot: str) -> str | None:
    """Today's model hash of a Table I / arena method (the benchmarks' own function)."""
    from types import SimpleNamespace

    from cbfinc.experiments.table1_trials import check_models

    return check_models(SimpleNamespace(methods=(method,), robots=(robot,))).get((robot, method))


@cache
def _controller_model_hash(variant: str, robot: str) -> str | None:
    from cbfinc.experiments.controller_bench import ControllerBenchSettings, model_hashes

    settings = ControllerBenchSettings(robots=(robot,), variants=(variant,), seeds=(0,))
    return model_hashes(settings).get((robot, variant))


@cache
def _arena_warm(robot: str, method: str, difficulty: str, validator: str) -> bool:
    """One untimed plan per (robot, method) before the first timed one (as the arena's
    workers do): compilation and model loading are not charged to a re-run's clock."""
    from cbfinc.experiments.arena import ArenaTrial, run_trial

    run_trial(ArenaTrial(robot, 0, method, 0), _table1_set(robot, difficulty)[0], _robot(robot),
              difficulty=difficulty, budgets=(0.2,), validator=validator,
              artefacts=_artefacts(method, robot))
    return True


def _inputs_table1(row: Mapping[str, Any], problem) -> list[str]:
    from cbfinc.experiments.table1_trials import problem_hash

    out = []
    if problem.problem_id != row["problem_id"] or problem_hash(problem) != row["problem_hash"]:
        out.append(f"problem: the row's {row['problem_id']} ({row['problem_hash']}) is not "
                   f"today's {problem.problem_id} ({problem_hash(problem)})")
    now = _planner_model_hash(row["method"], row["robot"])
    if now != row.get("model_hash"):
        out.append(f"model_hash: the row's {row.get('model_hash')} is not today's {now}")
    return out


def _rerun_table1(row: Mapping[str, Any]) -> tuple[list[str], dict[str, Any] | None]:
    from cbfinc.experiments.table1_rows import Trial
    from cbfinc.experiments.table1_trials import run_trial

    ps = _table1_set(row["robot"], row["difficulty"])
    if row["index"] >= len(ps):
        return [f"problem: index {row['index']} beyond today's set of {len(ps)}"], None
    problem = ps[row["index"]]
    bad = _inputs_table1(row, problem)
    if bad:
        return bad, None
    trial = Trial(row["robot"], row["difficulty"], row["index"], row["method"], row["seed"])
    return [], run_trial(trial, problem, _robot(row["robot"]), validator=row["validator"],
                         artefacts=_artefacts(row["method"], row["robot"]),
                         model_hash=row.get("model_hash"))


def _rerun_arena(row: Mapping[str, Any]) -> tuple[list[str], dict[str, Any] | None]:
    from cbfinc.experiments.arena import ArenaTrial, run_trial

    ps = _table1_set(row["robot"], row["difficulty"])
    if row["index"] >= len(ps):
        return [f"problem: index {row['index']} beyond today's set of {len(ps)}"], None
    problem = ps[row["index"]]
    bad = _inputs_table1(row, problem)
    if bad:
        return bad, None
    _arena_warm(row["robot"], row["method"], row["difficulty"], row["validator"])
    trial = ArenaTrial(row["robot"], row["index"], row["method"], row["seed"])
    return [], run_trial(trial, problem, _robot(row["robot"]), difficulty=row["difficulty"],
                         budgets=row["budgets"], validator=row["validator"],
                         artefacts=_artefacts(row["method"], row["robot"]))


def _rerun_controller(row: Mapping[str, Any]) -> tuple[list[str], dict[str, Any] | None]:
    from cbfinc.experiments.controller_bench import (
        ControllerTrial,
        EpisodeProtocol,
        problem_hash,
        run_trial,
    )

    ps = _controller_set(row["robot"])
    if row["index"] >= len(ps):
        return [f"problem: index {row['index']} beyond today's set of {len(ps)}"], None
    problem = ps[row["index"]]
    bad = []
    if problem.problem_id != row["problem_id"] or problem_hash(problem) != row["problem_hash"]:
        bad.append(f"problem: the row's {row['problem_id']} ({row['problem_hash']}) is not "
                   f"today's {problem.problem_id} ({problem_hash(problem)})")
    now = _controller_model_hash(row["variant"], row["robot"])
    if now != row.get("model_hash"):
        bad.append(f"model_hash: the row's {row.get('model_hash')} is not today's {now}")
    if bad:
        return bad, None
    trial = ControllerTrial(row["robot"], row["setting"], row["index"], row["variant"],
                            row["seed"])
    return [], run_trial(trial, problem, _robot(row["robot"]), EpisodeProtocol(**row["protocol"]),
                         artefacts=_artefacts(row["method"], row["robot"]))


_RERUN = {"table1": _rerun_table1, "arena": _rerun_arena, "controller": _rerun_controller}


def _same(a: Any, b: Any) -> bool:
    """Exact equality; NaN equals NaN; a bool equals only a bool (``True == 1`` in Python);
    ints and floats by value (JSON decodes 5.0 as a float, a fresh row may hold the int 5)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


@cache
def _git_is_ancestor(older: str, rev: str) -> bool | None:
    """Whether commit ``older`` is an ancestor of (or is) ``rev``; None if git cannot say."""
    import subprocess

    try:
        done = subprocess.run(["git", "merge-base", "--is-ancestor", older, rev], cwd=REPO_ROOT,
                              capture_output=True, timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return {0: True, 1: False}.get(done.returncode)


def older_than_boundary(row: Mapping[str, Any]) -> bool:
    """Whether a row was written by a revision without :data:`FLOAT_BOUNDARY` (git decides;
    without git or a known ``git_rev``: finished before the boundary commit's time)."""
    rev = str(row.get("git_rev") or "").removesuffix("+dirty")
    known = _git_is_ancestor(FLOAT_BOUNDARY, rev) if rev else None
    if known is not None:
        return not known
    return str(row["finished_utc"]) < FLOAT_BOUNDARY_UTC


def compare(kind: str, shipped: Mapping[str, Any], new: Mapping[str, Any]
            ) -> tuple[list[tuple[str, Any, Any]], list[tuple[str, Any, Any]]]:
    """``(differing, close)``: the compared fields whose values differ, as ``(field, shipped,
    new)``; *close* ones are float fields of a row older than :data:`FLOAT_BOUNDARY` within
    :data:`FLOAT_TOLERANCE` of today's (see the module docstring), all others differ."""
    k = KINDS[kind]
    names = list(k.fields) + [f for f in k.optional_fields if shipped.get(f) is not None]
    # a JSON round trip: the new row as it would be written (tuples become lists)
    new = json.loads(json.dumps(dict(new)))
    unequal = [(f, shipped.get(f), new.get(f)) for f in names
               if not _same(shipped.get(f), new.get(f))]
    tolerant = bool(unequal) and older_than_boundary(shipped)

    def close(f: str, a: Any, b: Any) -> bool:
        return (tolerant and f in k.float_fields and isinstance(a, float | int)
                and isinstance(b, float | int) and not isinstance(a, bool)
                and not isinstance(b, bool) and abs(a - b) <= FLOAT_TOLERANCE)

    return ([d for d in unequal if not close(*d)], [d for d in unequal if close(*d)])


@dataclass(frozen=True)
class RowResult:
    """What re-running one shipped row gave.

    Attributes:
        where: ``FILE:LINE`` of the row.
        label: the trial, in words.
        inputs: why its inputs no longer match (empty: they match and it was re-run).
        diffs: ``(field, shipped, new)`` of the outcome fields that differ.
        close: ``(field, shipped, new)`` of float fields only *close* (see :func:`compare`).
        note: a hint on a difference (e.g. an arena re-run the clock stopped).
        seconds: wall time of the re-run [s].
    """

    where: str
    label: str
    inputs: tuple[str, ...] = ()
    diffs: tuple[tuple[str, Any, Any], ...] = ()
    close: tuple[tuple[str, Any, Any], ...] = ()
    note: str = ""
    seconds: float = 0.0

    @property
    def equal(self) -> bool:
        """Every compared field equal (exactly, or close where allowed)."""
        return not self.inputs and not self.diffs

    @property
    def exact(self) -> bool:
        """Every compared field bit-identical."""
        return self.equal and not self.close


def _label(row: Mapping[str, Any]) -> str:
    where = row.get("difficulty") if "setting" not in row else row["setting"]
    who = row.get("variant", row["method"])
    return f"{row['robot']}/{where}#{row['index']} {who} seed {row['seed']}"


def rerun_row(kind: str, item: ShippedRow) -> RowResult:
    """Re-run one shipped row through the code path that wrote it and compare it."""
    t0 = time.perf_counter()
    inputs, new = _RERUN[kind](item.row)
    diffs, close = compare(kind, item.row, new) if new is not None else ([], [])
    note = ""
    if diffs and kind == "arena" and new is not None and new["stop_reason"] == "time_limit":
        note = (f"the re-run hit the {new['time_limit']} s limit (a slow or busy machine?); "
                f"the shipped row solved in {item.row['wall_time']:.3f} s")
    return RowResult(item.where, _label(item.row), tuple(inputs), tuple(diffs), tuple(close),
                     note, time.perf_counter() - t0)


def _task(key: tuple[str, ShippedRow]) -> RowResult:
    """The executor's task: one row (the key carries the row itself)."""
    kind, item = key
    return rerun_row(kind, item)


# ---------------------------------------------------------------------------------- a file
@dataclass
class FileReport:
    """The outcome of checking one file's sample."""

    path: str
    kind: str
    rows: int
    eligible: int
    results: list[RowResult] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def differing(self) -> list[RowResult]:
        return [r for r in self.results if r.diffs]

    @property
    def input_mismatch(self) -> list[RowResult]:
        return [r for r in self.results if r.inputs]

    @property
    def equal(self) -> int:
        return sum(r.equal for r in self.results)

    @property
    def ok(self) -> bool:
        return bool(self.results) and all(r.equal for r in self.results)

    def text(self, show: int = 5) -> str:
        """The report's lines for this file (the first ``show`` bad rows in detail)."""
        exact = sum(r.exact for r in self.results)
        lines = [f"{self.path} ({self.kind}): {self.rows} rows, {self.eligible} eligible, "
                 f"{len(self.results)} re-run: {self.equal} equal ({exact} bit-identical, "
                 f"{self.equal - exact} close), {len(self.differing)} differing, "
                 f"{len(self.input_mismatch)} with changed inputs; {self.seconds:.1f} s"]
        if self.equal > exact:
            worst = max(abs(a - b) for r in self.results for _, a, b in r.close)
            lines.append(f"  close: float fields of rows older than {FLOAT_BOUNDARY}, largest "
                         f"difference {worst:.1e} (<= {FLOAT_TOLERANCE:g})")
        bad = [r for r in self.results if not r.equal]
        for r in bad[:show]:
            what = "; ".join(r.inputs) if r.inputs else ", ".join(
                f"{f}: {a!r} -> {b!r}" for f, a, b in r.diffs)
            lines.append(f"  {r.where} {r.label}: {what}" + (f" ({r.note})" if r.note else ""))
        if len(bad) > show:
            lines.append(f"  ... and {len(bad) - show} more")
        return "\n".join(lines)


def check_file(path: str | Path, n: int = DEFAULT_SAMPLE, *, workers: int = 1,
               progress: bool = False, cover: bool = True) -> FileReport:
    """Re-run the fixed sample of ``n`` rows of a rows file and compare them.

    Args:
        path: a rows file (``.jsonl`` or ``.jsonl.gz``) of any kind in :data:`KINDS`.
        n: rows to sample (all eligible ones if fewer).
        workers: processes (1: in this process).
        progress: show a progress bar.
        cover: at least one row of every stratum (see :func:`sample_rows`).
    """
    from cbfinc.infra.executor import ExecutorSettings, Job, run_job

    t0 = time.perf_counter()
    kind, rows = read_shipped(path)
    sample = sample_rows(kind, rows, n, cover=cover)
    report = FileReport(str(path), kind, len(rows),
                        sum(KINDS[kind].eligible(r.row) for r in rows))
    got: dict[str, RowResult] = {}

    def sink(key: tuple[str, ShippedRow], result: RowResult) -> None:
        got[key[1].where] = result

    run_job(Job(_task, desc=Path(path).name), [(kind, r) for r in sample], sink,
            ExecutorSettings(workers=workers), progress=progress)
    report.results = [got[r.where] for r in sample]
    report.seconds = time.perf_counter() - t0
    return report


# ---------------------------------------------------------------------------------- CLI-free main
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m cbfinc.experiments.row_regression",
        description="Re-run a fixed sample of shipped rows files and compare their outcome "
                    "fields with the shipped ones (exit 1 on any difference).")
    p.add_argument("--files", nargs="+", metavar="FILE",
                   help="rows files (default: every shipped one of SHIPPED_FILES that is not "
                        "superseded)")
    p.add_argument("--all", action="store_true",
                   help="with no --files: the superseded shipped files too")
    p.add_argument("--sample", type=int, default=DEFAULT_SAMPLE, metavar="N",
                   help=f"rows per file, at least one per stratum (default {DEFAULT_SAMPLE})")
    p.add_argument("--workers", type=int, default=2, metavar="W",
                   help="processes (default 2; 1: in this process)")
    p.add_argument("--show", type=int, default=5, metavar="K",
                   help="differing rows shown per file (default 5)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Check the files; print one block per file and a total line. Returns the exit status:
    0 if every sampled row equals its shipped row, 1 if one differs, 2 on bad arguments."""
    args = _parser().parse_args(argv)
    if args.sample < 1 or args.workers < 1:
        print("row_regression: error: --sample and --workers must be >= 1", file=sys.stderr)
        return 2
    if args.files:
        paths = list(args.files)
    else:
        paths = [str(REPO_ROOT / f.path) for f in SHIPPED_FILES if args.all or not f.superseded]
        for f in SHIPPED_FILES:
            if f.superseded and not args.all:
                print(f"{f.path}: not checked (superseded: {f.superseded}; --all checks it)")
    reports = []
    t0 = time.perf_counter()
    try:
        for path in paths:
            rep = check_file(path, args.sample, workers=args.workers,
                             progress=not args.no_progress)
            print(rep.text(args.show), flush=True)
            reports.append(rep)
    except (CbfincError, InvalidInputError) as exc:
        print(f"row_regression: error: {exc}", file=sys.stderr)
        return 2
    n = sum(len(r.results) for r in reports)
    eq = sum(r.equal for r in reports)
    print(f"total: {len(reports)} files, {n} rows re-run, {eq} equal, {n - eq} not; "
          f"{time.perf_counter() - t0:.1f} s")
    return 0 if all(r.ok for r in reports) else 1


if __name__ == "__main__":
    raise SystemExit(main())
