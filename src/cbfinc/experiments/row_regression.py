"""Row regression: re-run a fixed sample of every shipped row file and compare its outcomes.

A refactor of the planners, the compiled fast path, the layers or the inputs must leave every
shipped row's outcome bit-identical (same seed -> same tree, same success). This module is the
check: for a shipped rows file it picks a **fixed** sample of rows (:func:`sample_rows`),
re-runs each one through the very function that wrote it, and compares the deterministic
outcome fields with the shipped ones.

Which code path re-runs a row (the row's ``format`` decides):

* ``cbfinc.table1_row`` (data/table1_*rows.jsonl.gz, the structured families included):
  :func:`cbfinc.experiments.table1_trials.run_trial` on the shipped problem set, with the row's
  ``validator`` (what ``cbfinc bench table1`` and ``cbfinc view --row`` run);
* ``cbfinc.arena_row`` (data/arena/*_rows.jsonl.gz): :func:`cbfinc.experiments.arena.run_trial`
  with the row's budgets, after one untimed warm-up plan per (robot, method) in each worker,
  as ``cbfinc bench arena`` does;
* ``cbfinc.controller_row`` (data/controller_rows.jsonl.gz):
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
  :data:`~.row_sample.ARENA_TIME_FRACTION` x ``time_limit``, a 10x margin against a slower or busier
  machine. Until that solution, nothing in a planner reads the clock but its stop test, so the
  tree, the checks and the path are the seed's. A re-run that nevertheless hits the limit is
  reported as a difference (with the cause), never dropped.

Every field is compared exactly (``==``, NaN equal to NaN): a behaviour-preserving change
keeps them bit-identical. One measured exception: rows written by a revision older than
:data:`FLOAT_BOUNDARY` (df528f1, 2026-12-24) carry floats of the geometry before our own GJK
took over the clearances and distances (62d2268: the learned steers' observation; df528f1:
the world's distance queries), of the compiled motion checks of 2026-12-22, and of an earlier
round-off change in the goal distance. On those
rows a float field of the kind's ``float_fields`` may differ from today's by at most
:data:`FLOAT_TOLERANCE` (1e-6, in the field's unit: rad, m or s; the largest such difference
measured over the full sample is 8.2e-7, round-off 1e-15 for the LQR steer's goal distances)
and is then counted as *close*, not equal; every other field, and every field of a newer row,
must be bit-identical. A behaviour-preserving change keeps today's values, so a close row
stays close; the rows of the newest files (Table I re-timed, the 100-problem arena) get no
tolerance at all. Whether a row is older is asked of git (is :data:`FLOAT_BOUNDARY` an ancestor of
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

Which shipped rows reproduce on today's code is measured, not assumed: :data:`SHIPPED_FILES`
names each shipped file, and for a file written before a documented change, the *ledger* of
its sampled rows that differ on today's code (``known``, measured by ``--strict``, with the
change that explains them in ``known_why``). A listed row is reported as *known to differ*
and does not fail the check; any other differing row does, and so does any row whose inputs
changed. The ledger is small (31 of the 1 332 sampled rows of the shipped files) and each
entry is a row of the fixed sample (a test checks it), so a refactor that changes any other
sampled row is caught.

Usage::

    python -m cbfinc.experiments.row_regression [--files F ...] [--sample N] [--workers 2]

prints, per file, the rows re-run, equal, differing (the first few differences) and the
seconds it took; exit status 1 if any row differs or has changed inputs, 0 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from cbfinc.errors import CbfincError, InvalidInputError
from cbfinc.experiments.row_rerun import rerun
from cbfinc.experiments.row_sample import (
    KINDS,
    ShippedRow,
    read_shipped,
    sample_rows,
)

#: The repository's root (the shipped row files are under ``docs/``).
REPO_ROOT = Path(__file__).resolve().parents[3]
#: Rows per file of the full check (the issue's target: >= 100 trials per shipped file).
DEFAULT_SAMPLE = 100
#: The last commit that moved a compared float (the world's distances by our GJK), its time.
FLOAT_BOUNDARY = "df528f1"
FLOAT_BOUNDARY_UTC = "2026-12-24T00:39:49+00:00"
#: How far a float of a row older than FLOAT_BOUNDARY may be from today's (rad, m or s).
FLOAT_TOLERANCE = 1e-6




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
        known: lines of sampled rows measured to differ on today's code for a documented
            earlier change (``known_why``): reported as *known*, not failing the check
            (``--strict`` fails them too). Every other sampled row must be equal.
        known_why: the documented change behind ``known``.
    """

    path: str
    kind: str
    note: str = ""
    superseded: str = ""
    known: tuple[int, ...] = ()
    known_why: str = ""


#: Why the ledgers' rows differ (measured: see the entries).
LEARNED_DRIFT = (
    "learned-steer trials of a revision before 2026-12-23 whose tree later changes of the "
    "roll-out and the geometry moved (a few collision checks or tree nodes, a goal distance or "
    "path duration beyond 1e-6; no success flips). Measured: re-run on the tree of eacda96 "
    "(2026-12-23 22:05) every listed row of rl, robust, ocbf and families tried already gives "
    "today's values (none is due to today's refactors); on 38ec885 (2026-12-22 16:43, before "
    "the GJK observation 62d2268) ocbf:112 and families:4783 give today's values, rl:117, "
    "rl:118 and robust:108 a third one: the 2026-12-22 compiled motion checks and the "
    "2026-12-23 GJK observation both moved them (not bisected further)")
#: Every shipped rows file, with the ledger measured on the code of this commit by
#: ``python -m cbfinc.experiments.row_regression --strict --show 1000``.
SHIPPED_FILES: tuple[ShippedFile, ...] = (
    ShippedFile("data/table1_retimed_rows.jsonl.gz", "table1",
                "rrt + scbf-rrt, the newest Table I rows (b1061dd)"),
    ShippedFile("data/table1_rows.jsonl.gz", "table1", "rrt + scbf-rrt, the full Table I",
                superseded="its scbf-rrt rows were planned with the sCBF models before their "
                "retraining (model_hash c2e477cf0a338a81 / 22ef58db86f1bb00, today "
                "e1b30d3172dcc835 / 6f568e805c756cad): they cannot be re-run; the same rrt and "
                "scbf-rrt trials (first 400 + 400 x 3 seeds) are re-timed on today's models in "
                "data/table1_retimed_rows.jsonl.gz"),
    ShippedFile("data/table1_hcbf_rows.jsonl.gz", "table1", "hcbf-rrt (+ rrt, scbf-rrt)"),
    ShippedFile("data/table1_lidar_rows.jsonl.gz", "table1", "oil-rrt-lidar, orl-rrt(-lidar)"),
    ShippedFile("data/table1_ocbf_rows.jsonl.gz", "table1", "ocbf-rrt(-lidar) (+ rrt, scbf-rrt)",
                known=(112, 805, 1795, 1806, 2428, 2888, 3718, 4038, 4112),
                known_why=LEARNED_DRIFT),
    ShippedFile("data/table1_oil_rows.jsonl.gz", "table1", "oil-rrt"),
    ShippedFile("data/table1_rl_rows.jsonl.gz", "table1", "srl-rrt, sopt-rrt",
                known=(117, 118, 787, 788, 3081, 3082, 4231, 6198, 7520),
                known_why=LEARNED_DRIFT),
    ShippedFile("data/table1_robust_rows.jsonl.gz", "table1", "scbf-rrt-robust",
                known=(108, 152, 180, 186, 200), known_why=LEARNED_DRIFT),
    ShippedFile("data/table1_sil_rows.jsonl.gz", "table1", "sil-rrt"),
    ShippedFile("data/table1_families_rows.jsonl.gz", "table1", "structured families",
                known=(4783, 6435), known_why=LEARNED_DRIFT),
    ShippedFile("data/table1_families_ocbf_rows.jsonl.gz", "table1",
                "structured families, ocbf-rrt"),
    ShippedFile("data/arena/arena_100_rows.jsonl.gz", "arena", "arena, 100 hard x 10 planners"),
    ShippedFile("data/arena/arena_small_rows.jsonl.gz", "arena", "arena, 20 hard x 10 planners",
                known=(141, 199), known_why=LEARNED_DRIFT.split(". Measured")[0]
                + "; today's values are those of data/arena/arena_100_rows.jsonl.gz (2026-12-24)"),
    ShippedFile("data/controller_rows.jsonl.gz", "controller", "controller-only (Fig. 6)",
                known=(599, 3023, 4202, 4207),
                known_why="sOpt / sRL roll-outs of 2026-12-20 (626878f) that the later "
                "geometry changes moved (final goal distance, active fraction; no success or "
                "collision flips); the LQR and oRL / oIL roll-outs of the sample reproduce"),
)


# ---------------------------------------------------------------------------------- comparing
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
        where: ``FILE:LINE`` of the row; line: its line (from 1).
        label: the trial, in words.
        inputs: why it was not re-run: its inputs no longer match, or the re-run failed
            (empty: it was re-run).
        diffs: ``(field, shipped, new)`` of the outcome fields that differ.
        close: ``(field, shipped, new)`` of float fields only *close* (see :func:`compare`).
        note: a hint on a difference (e.g. an arena re-run the clock stopped).
        seconds: wall time of the re-run [s].
    """

    where: str
    line: int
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
    try:
        inputs, new = rerun(kind, item.row)
    except CbfincError as exc:  # e.g. a shipped model missing: reported, the check goes on
        inputs, new = [f"the re-run failed: {exc}"], None
    diffs, close = compare(kind, item.row, new) if new is not None else ([], [])
    note = ""
    if diffs and kind == "arena" and new is not None and new["stop_reason"] == "time_limit":
        note = (f"the re-run hit the {new['time_limit']} s limit (a slow or busy machine?); "
                f"the shipped row solved in {item.row['wall_time']:.3f} s")
    return RowResult(item.where, item.line, _label(item.row), tuple(inputs), tuple(diffs),
                     tuple(close), note=note, seconds=time.perf_counter() - t0)


def _task(key: tuple[str, ShippedRow]) -> RowResult:
    """The executor's task: one row (the key carries the row itself)."""
    kind, item = key
    return rerun_row(kind, item)


# ---------------------------------------------------------------------------------- a file
@dataclass
class FileReport:
    """The outcome of checking one file's sample (``known``: the lines of
    :attr:`ShippedFile.known`, ``known_why`` their reason)."""

    path: str
    kind: str
    rows: int
    eligible: int
    results: list[RowResult] = field(default_factory=list)
    seconds: float = 0.0
    known: frozenset[int] = frozenset()
    known_why: str = ""

    @property
    def differing(self) -> list[RowResult]:
        """Rows with a differing outcome field that the file's ledger does not list."""
        return [r for r in self.results if r.diffs and r.line not in self.known]

    @property
    def known_differing(self) -> list[RowResult]:
        """Rows with a differing outcome field that the ledger lists (a documented change)."""
        return [r for r in self.results if r.diffs and r.line in self.known]

    @property
    def input_mismatch(self) -> list[RowResult]:
        return [r for r in self.results if r.inputs]

    @property
    def equal(self) -> int:
        return sum(r.equal for r in self.results)

    @property
    def ok(self) -> bool:
        """Rows were re-run, and none differs (but as listed) or has changed inputs."""
        return bool(self.results) and not self.differing and not self.input_mismatch

    def text(self, show: int = 5) -> str:
        """The report's lines for this file (the first ``show`` bad rows in detail)."""
        exact = sum(r.exact for r in self.results)
        lines = [f"{self.path} ({self.kind}): {self.rows} rows, {self.eligible} eligible, "
                 f"{len(self.results)} sampled: {self.equal} equal ({exact} bit-identical, "
                 f"{self.equal - exact} close), {len(self.differing)} differing, "
                 f"{len(self.known_differing)} known to differ, "
                 f"{len(self.input_mismatch)} not re-run (changed inputs or an error); "
                 f"{self.seconds:.1f} s"]
        if self.known_differing:
            lines.append(f"  known to differ ({self.known_why}): lines "
                         + ", ".join(str(r.line) for r in self.known_differing))
        gone = sorted((self.known & {r.line for r in self.results})
                      - {r.line for r in self.known_differing})
        if gone:  # the ledger is stale: those rows reproduce now
            lines.append("  listed as known to differ but equal now: lines "
                         + ", ".join(map(str, gone)))
        if self.equal > exact:
            worst = max(abs(a - b) for r in self.results for _, a, b in r.close)
            lines.append(f"  close: float fields of rows older than {FLOAT_BOUNDARY}, largest "
                         f"difference {worst:.1e} (<= {FLOAT_TOLERANCE:g})")
        bad = [r for r in self.results if r.inputs or r in self.differing]
        for r in bad[:show]:
            what = "; ".join(r.inputs) if r.inputs else ", ".join(
                f"{f}: {a!r} -> {b!r}" for f, a, b in r.diffs)
            lines.append(f"  {r.where} {r.label}: {what}" + (f" ({r.note})" if r.note else ""))
        if len(bad) > show:
            lines.append(f"  ... and {len(bad) - show} more")
        if self.differing:  # what a ledger entry (ShippedFile.known) would list
            lines.append("  differing lines: " + ", ".join(str(r.line) for r in self.differing))
        return "\n".join(lines)


def shipped_entry(path: str | Path) -> ShippedFile | None:
    """The :data:`SHIPPED_FILES` entry of ``path`` (None: not a shipped file)."""
    p = Path(path).resolve()
    return next((f for f in SHIPPED_FILES if (REPO_ROOT / f.path).resolve() == p), None)


def check_file(path: str | Path, n: int = DEFAULT_SAMPLE, *, workers: int = 1,
               progress: bool = False, cover: bool = True, strict: bool = False
               ) -> FileReport:
    """Re-run the fixed sample of ``n`` rows of a rows file and compare them.

    Args:
        path: a rows file (``.jsonl`` or ``.jsonl.gz``) of any kind in :data:`KINDS`.
        n: rows to sample (all eligible ones if fewer).
        workers: processes (1: in this process).
        progress: show a progress bar.
        cover: at least one row of every stratum (see :func:`sample_rows`).
        strict: ignore the file's ledger of known differences (:attr:`ShippedFile.known`).
    """
    from cbfinc.infra.executor import ExecutorSettings, Job, run_job

    t0 = time.perf_counter()
    kind, rows = read_shipped(path)
    sample = sample_rows(kind, rows, n, cover=cover)
    entry = None if strict else shipped_entry(path)
    report = FileReport(str(path), kind, len(rows),
                        sum(KINDS[kind].eligible(r.row) for r in rows),
                        known=frozenset(entry.known if entry else ()),
                        known_why=entry.known_why if entry else "")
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
    p.add_argument("--strict", action="store_true",
                   help="a row of a file's ledger of known differences fails too")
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
                             progress=not args.no_progress, strict=args.strict)
            print(rep.text(args.show), flush=True)
            reports.append(rep)
    except (CbfincError, InvalidInputError) as exc:
        print(f"row_regression: error: {exc}", file=sys.stderr)
        return 2
    def total(what: str) -> int:
        return sum(len(getattr(r, what)) for r in reports)

    ok = all(r.ok for r in reports)
    print(f"total: {len(reports)} files, {total('results')} rows sampled, "
          f"{sum(r.equal for r in reports)} equal, {total('known_differing')} known to differ, "
          f"{total('differing')} differing, {total('input_mismatch')} not re-run; "
          f"{time.perf_counter() - t0:.1f} s: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
