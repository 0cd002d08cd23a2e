"""The planner arena: every planner under the same wall-clock budgets (``cbfinc bench arena``).

A *trial* is one (robot, problem index, method, seed) of a shipped problem set (``hard`` by
default). Each trial is **one** run with the time limit of the largest budget that stops at the
first solution and records its time: the trial is solved within budget ``b`` exactly when it
succeeded with ``time_to_solution <= b``, so every budget of the curve comes from the same run.
RRT methods get a very large exploration limit (:data:`ARENA_MAX_EXPLORED`) so that only the
time ends them, and the ``"exact"`` goal criterion (a plan ends at the goal, as the experts'
and RRT-Connect's do). The OMPL experts (``bitstar``, ``ompl-rrtc``) use our validity checker
through OMPL's discrete motion validator (0.03 rad) and, here, no validity-check budget (BIT*'s
grading budget of 20 000 checks is lifted): the time limit alone ends them too.

A path of an OMPL expert that fails the dense re-check (its edges are checked at a resolution
only; ``dense_valid``) counts as unsolved.

Before its first timed trial of a (robot, method), a worker plans one problem untimed (numba
compilation, model loading and OMPL's import are not charged to the first trial).

Wall-clock budgets depend on the machine and on its load: every row records the 1-minute load
average at its start (``load_avg_1m``) and the report prints its range.

Runs are resumable and parallel exactly as ``bench table1`` (:mod:`.resumable`): rows are
appended as fsynced JSON lines of ``<out>/rows.jsonl`` (format ``cbfinc.arena_row`` v1,
docs/formats.md), the folder is locked, and the file is rewritten sorted at the end.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cbfinc import files
from cbfinc._checks import name_list, optional_count, seed_list
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.table1_rows import VALIDATORS
from cbfinc.experiments.table1_trials import check_models, load_table1_problem_set, problem_hash
from cbfinc.infra.executor import ExecutorSettings, Job
from cbfinc.infra.provenance import git_revision
from cbfinc.infra.resumable import (
    ResumableRun,
    RowsFile,
    WorkerCache,
    check_model_hash,
    limited_sizes,
    run_resumable,
    trial_errors,
)
from cbfinc.infra.row_keys import row_key
from cbfinc.infra.row_schema import PROVENANCE_FIELDS, Field, RowSchema, Rule, exactly_when
from cbfinc.methods.registry import ARENA_METHODS
from cbfinc.planning.problem import SET_NAMES, Problem
from cbfinc.planning.result import STOP_REASONS
from cbfinc.robots import robot_names

ROWS_FILE = "rows.jsonl"
ROW_FORMAT = "cbfinc.arena_row"
ROW_VERSION = 1
#: RRT's exploration limit in the arena: large enough that the time budget ends a run.
ARENA_MAX_EXPLORED = 100_000
#: The methods of ``cbfinc bench arena`` by default: the registry's ``in_arena`` methods.
ARENA_DEFAULT_METHODS = ARENA_METHODS


def arena_methods() -> tuple[str, ...]:
    """The methods the arena may run: every method of the registry that plans static scenes
    (RRT and RRT-Connect steers, the OMPL experts)."""
    from cbfinc.methods import METHODS

    return tuple(METHODS)


def parse_budgets(text: str) -> tuple[float, ...]:
    """``"LOW:HIGH:N"``: N log-spaced budgets [s] from LOW to HIGH (both included; N >= 2),
    or a comma list of increasing budgets (``"0.1,1,10"``).

    Raises:
        InvalidInputError: ``--budgets: must be …, got …``.
    """
    must = "LOW:HIGH:N (0 < LOW < HIGH, N >= 2) or increasing numbers separated by commas"
    try:
        if ":" in text:
            low_s, high_s, n_s = text.split(":")
            low, high, n = float(low_s), float(high_s), int(n_s)
            if not (0 < low < high and math.isfinite(high) and 2 <= n <= 200):
                raise ValueError
            values = tuple(float(x) for x in np.geomspace(low, high, n))
        else:
            values = tuple(float(x) for x in text.split(","))
        return check_budgets(values)
    except (ValueError, InvalidInputError):
        raise InvalidInputError(f"--budgets: must be {must}, got {text!r}") from None


def check_budgets(values: Sequence[float]) -> tuple[float, ...]:
    """``values`` as a tuple of finite, positive, strictly increasing budgets [s]."""
    out = tuple(float(v) for v in values)
    if (not out or any(not math.isfinite(v) or v <= 0 for v in out)
            or any(b <= a for a, b in zip(out, out[1:], strict=False))):
        raise InvalidInputError(f"budgets: must be positive and increasing, got {list(values)}")
    return out


@dataclass(frozen=True)
class ArenaSettings:
    """What an arena run covers.

    Attributes:
        robots: robot names.
        methods: names of :func:`arena_methods`.
        seeds: planner seeds (integers >= 0).
        budgets: wall-clock budgets [s], increasing; each run's time limit is the last.
        limit: only the first ``limit`` problems of the set (None: all).
        difficulty: the problem set (default ``"hard"``).
        validator: the RRT methods' edge validator (``"discrete"`` or ``"certified"``).
    """

    robots: tuple[str, ...] = ("panda", "magician")
    methods: tuple[str, ...] = ARENA_DEFAULT_METHODS
    seeds: tuple[int, ...] = (0, 1, 2)
    budgets: tuple[float, ...] = tuple(float(x) for x in np.geomspace(0.05, 20.0, 12))
    limit: int | None = None
    difficulty: str = "hard"
    validator: str = "discrete"

    def __post_init__(self) -> None:
        from cbfinc.methods import get_method
        from cbfinc.robots import robot_names

        def names(field_name: str, choices: Sequence[str]) -> tuple[str, ...]:
            return name_list(getattr(self, field_name), field_name, choices)

        object.__setattr__(self, "robots", names("robots", robot_names()))
        object.__setattr__(self, "methods", names("methods", arena_methods()))
        for m in self.methods:
            for r in self.robots:
                get_method(m).check_robot(r)
        object.__setattr__(self, "seeds", seed_list(self.seeds))
        object.__setattr__(self, "budgets", check_budgets(self.budgets))
        object.__setattr__(self, "limit", optional_count(self.limit, "limit"))
        if self.difficulty not in SET_NAMES:
            raise InvalidInputError(f"difficulty: unknown value {self.difficulty!r}; choose "
                                    f"from {', '.join(SET_NAMES)}")
        if self.validator not in VALIDATORS:
            raise InvalidInputError(f"validator: unknown value {self.validator!r}; choose "
                                    f"from {', '.join(VALIDATORS)}")

    @property
    def time_limit(self) -> float:
        """Each run's time limit [s]: the largest budget."""
        return self.budgets[-1]


class ArenaTrial(NamedTuple):
    """One run of the arena; also the key of its row."""

    robot: str
    index: int  # type: ignore[assignment]  # shadows tuple.index: the rows' own name
    method: str
    seed: int


#: The :class:`ArenaTrial` a (validated) row belongs to.
trial_key = row_key(ArenaTrial)


def row_order(trial: ArenaTrial) -> tuple:
    """Sort key: problem index, seed, robot, method (the order the trials run in)."""
    return (trial.index, trial.seed, trial.robot, trial.method)


def order_trials(settings: ArenaSettings, set_sizes: Mapping[str, int]) -> list[ArenaTrial]:
    """Every trial, problem index first (a run stopped early is balanced over methods)."""
    return [ArenaTrial(robot, index, method, seed)
            for index in range(max(set_sizes.values(), default=0))
            for seed in settings.seeds for robot in settings.robots
            if index < set_sizes.get(robot, 0) for method in settings.methods]


# ---------------------------------------------------------------------------------- rows
def _budget_list(b: Any) -> bool:
    """``budgets``: a list of finite, positive, increasing numbers [s]."""
    try:
        return isinstance(b, list) and all(files.finite_number(x) for x in b) \
            and bool(check_budgets(b))
    except InvalidInputError:
        return False


#: The ``cbfinc.arena_row`` v1 schema (docs/formats.md, "Planner arena rows").
ROW_SCHEMA: RowSchema[ArenaTrial] = RowSchema(
    ROW_FORMAT, ROW_VERSION, (
        Field("robot", "choice", "the robot", choices=robot_names),
        Field("difficulty", "choice", "the problem set (`--set`)", choices=SET_NAMES),
        Field("problem_id", "str", "the problem's id"),
        Field("index", "int", "problem index in the set", low=0),
        Field("method", "choice", "a method of the registry (`cbfinc methods`)",
              choices=arena_methods),
        Field("seed", "int", "trial seed", low=0),
        Field("success", "bool", "a valid path was found (an expert's passed its dense "
              "re-check)"),
        Field("time_limit", "float", "the run's time limit: the largest budget [s]", low=0,
              above=True),
        Field("budgets", "custom", "the budgets of the run [s]", test=_budget_list,
              must="a list of increasing finite numbers > 0"),
        Field("time_to_solution", "float", "the planner's wall time when solved [s]", low=0,
              nullable=True),
        Field("wall_time", "float", "the planner's own wall time (its search) [s]", low=0),
        Field("cpu_time", "float", "`time.process_time` over the whole `cbfinc.plan` call "
              "(set-up included) [s]", low=0),
        Field("path_length", "float", "joint-space length of the path [rad]", low=0,
              nullable=True),
        Field("path_duration", "float", "duration of the path [s]", low=0, nullable=True),
        Field("explored_nodes", "int", "extension attempts (null: an expert)", low=0,
              nullable=True),
        Field("collision_checks", "int", "state checks made", low=0),
        Field("stop_reason", "choice", "why the planner stopped", choices=STOP_REASONS),
        Field("dense_valid", "bool", "the dense re-check verdict of an OMPL path (null: RRT "
              "methods)", nullable=True, absent_ok=True),
        Field("validator", "choice", "the RRT methods' edge validator (the OMPL experts "
              "check edges with OMPL's discrete validator at 0.03 rad)", choices=VALIDATORS),
        Field("load_avg_1m", "float", "the 1-minute load average at the run's start", low=0),
        *PROVENANCE_FIELDS,
    ), trial_key, row_order, rules=(
        Rule("success", "false when dense_valid is false",
             lambda r: not (r["success"] and r.get("dense_valid") is False)),
        Rule("budgets", "a list ending at time_limit",
             lambda r: r["budgets"][-1] == r["time_limit"]),
        *(exactly_when(name) for name in ("time_to_solution", "path_length", "path_duration")),
    ))

#: The validated rows of an arena ``rows.jsonl`` (or ``.jsonl.gz``), sorted by trial.
read_rows = ROW_SCHEMA.read


#: The arena's rows file: ``<out>/rows.jsonl``, one row per trial.
ARENA_ROWS = RowsFile(ROWS_FILE, read_rows, trial_key, row_order)


# ---------------------------------------------------------------------------------- one trial
def path_length(states: np.ndarray) -> float:
    """The joint-space length of a path [rad]: the sum of its steps' Euclidean norms."""
    s = np.asarray(states, dtype=float)
    return float(np.linalg.norm(np.diff(s, axis=0), axis=1).sum()) if len(s) > 1 else 0.0


def _plan(method: str, robot, problem: Problem, seed: Sequence[int], time_limit: float,
          validator: str, artefacts: Mapping[str, Any] | None):
    from cbfinc.methods import ExpertSettings, get_method, get_planner
    from cbfinc.methods.planner import plan
    from cbfinc.methods.planners import OMPL_RRTC_MAX_CHECKS

    if get_planner(get_method(method).planner).steered:  # a tree planner: a seed stream
        options: dict[str, Any] = dict(
            seed=seed, max_explored=ARENA_MAX_EXPLORED, validator=validator,
            goal_criterion="exact", artefacts=artefacts)
    else:  # an expert: one integer seed, and no validity-check budget
        options = dict(seed=int(seed[0]) * 100_003 + int(seed[1]),
                       settings=ExpertSettings(max_checks=OMPL_RRTC_MAX_CHECKS))
    return plan(robot, problem.scene, problem.start, problem.goal, method=method,
                time_limit=time_limit, **options)


def run_trial(trial: ArenaTrial, problem: Problem, robot, *, difficulty: str,
              budgets: Sequence[float],
              validator: str = "discrete", artefacts: Mapping[str, Any] | None = None,
              model_hash: str | None = None, git_rev: str | None = None,
              problem_digest: str | None = None) -> dict[str, Any]:
    """Plan ``problem`` once with ``trial.method`` under the largest of ``budgets`` [s] (the
    row records them all, for the report) and return its row.

    The time to the first solution is the planner's wall time (every arena planner stops at its
    first solution); ``cpu_time`` is :func:`time.process_time` over the same call.
    """
    seed = [int(trial.seed), int(trial.index)]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    c0 = time.process_time()
    res = _plan(trial.method, robot, problem, seed, float(budgets[-1]), validator, artefacts)
    cpu = time.process_time() - c0
    ok = bool(res.success)  # a valid path (an expert's passed its dense re-check)
    return {
        "format": ROW_FORMAT, "version": ROW_VERSION,
        "robot": trial.robot, "difficulty": difficulty, "problem_id": problem.problem_id,
        "index": int(trial.index), "method": trial.method, "seed": int(trial.seed),
        "success": ok, "time_limit": float(budgets[-1]), "budgets": [float(x) for x in budgets],
        "time_to_solution": float(res.wall_time) if ok else None,
        "wall_time": float(res.wall_time), "cpu_time": float(cpu),
        "path_length": path_length(res.path.states) if ok and res.path is not None else None,
        "path_duration": float(res.path.duration) if ok and res.path is not None else None,
        "explored_nodes": None if res.explored_nodes is None else int(res.explored_nodes),
        "collision_checks": int(res.collision_checks), "stop_reason": res.stop_reason,
        "dense_valid": res.dense_valid, "validator": validator,
        "problem_hash": problem_digest or problem_hash(problem),
        "model_hash": model_hash, "git_rev": git_rev, "load_avg_1m": float(load),
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


_CACHE = WorkerCache()


def _init_worker(difficulty: str, budgets: tuple[float, ...], validator: str,
                 git_rev: str | None, model_hashes: dict[tuple[str, str], str]) -> None:
    _CACHE.reset(difficulty=difficulty, budgets=budgets, validator=validator,
                 git_rev=git_rev, model_hashes=model_hashes)


def _run_cached(trial: ArenaTrial) -> dict[str, Any]:
    from cbfinc.methods import get_method, load_artefacts
    from cbfinc.robots import load_robot

    c, v = _CACHE, _CACHE.values
    with trial_errors(f"{trial.robot}#{trial.index} {trial.method} seed {trial.seed}"):
        robot = c.get("robots", trial.robot, lambda: load_robot(trial.robot))
        problems = c.get("sets", trial.robot,
                         lambda: load_table1_problem_set(trial.robot, v["difficulty"]))
        key = (trial.robot, trial.method)
        m = get_method(trial.method)
        artefacts = c.get("artefacts", key, lambda: load_artefacts(m, robot))
        problem = problems[trial.index]

        def warm_up() -> bool:  # compile and load before the first timed run
            _plan(trial.method, robot, problems[0], [0, 0], 0.2, v["validator"], artefacts)
            return True

        c.get("warm", key, warm_up)
        digest = c.get("digests", (trial.robot, trial.index), lambda: problem_hash(problem))
        return run_trial(trial, problem, robot, difficulty=v["difficulty"],
                         budgets=v["budgets"], validator=v["validator"],
                         artefacts=artefacts, model_hash=v["model_hashes"].get(key),
                         git_rev=v["git_rev"], problem_digest=digest)


def _check_resume(path: Path, rows: Sequence[Mapping[str, Any]], settings: ArenaSettings,
                  sets: Mapping[str, Any], model_hashes: Mapping[tuple[str, str], str]) -> None:
    """Refuse to mix rows of another time limit, validator, problem set or model."""
    hint = "; use another --out folder"
    for row in rows:
        what = f"{path}: the row of {row['robot']}#{row['index']} {row['method']} seed " \
               f"{row['seed']}"
        same = (len(row["budgets"]) == len(settings.budgets)
                and np.allclose(row["budgets"], settings.budgets, rtol=1e-9, atol=0))
        if not same:
            raise FileFormatError(f"{what} ran with budgets {row['budgets']} s, this run "
                                  f"uses {list(settings.budgets)} s{hint}")
        if row["validator"] != settings.validator or row["difficulty"] != settings.difficulty:
            raise FileFormatError(f"{what} used validator {row['validator']!r} on the "
                                  f"{row['difficulty']!r} set, this run {settings.validator!r} "
                                  f"on {settings.difficulty!r}{hint}")
        ps = sets.get(row["robot"])
        if ps is not None and row["index"] < len(ps):
            p = ps[row["index"]]
            if row["problem_id"] != p.problem_id or row["problem_hash"] != problem_hash(p):
                raise FileFormatError(f"{what} is of another problem ({row['problem_id']}) "
                                      f"than this run's {p.problem_id}{hint}")
        check_model_hash(row, model_hashes.get((row["robot"], row["method"])), what, hint)


def run_arena(settings: ArenaSettings, out_dir: str | os.PathLike, progress: bool = True,
              executor: ExecutorSettings | None = None) -> ResumableRun:
    """Run every arena trial of ``settings`` not yet in ``out_dir/rows.jsonl``.

    Raises:
        OutputLockedError: another live run is writing into ``out_dir``.
        InvalidInputError: a needed model is missing.
        FileFormatError: a bad row, or rows of another time limit, validator, problem or model.
    """
    from types import SimpleNamespace

    t0 = time.perf_counter()
    out = files.as_path(out_dir, "out")
    model_hashes = check_models(SimpleNamespace(methods=settings.methods,
                                                robots=settings.robots))
    sets = {r: load_table1_problem_set(r, settings.difficulty) for r in settings.robots}
    sizes = limited_sizes(sets, settings.limit)
    job = Job(_run_cached, _init_worker,
              (settings.difficulty, settings.budgets, settings.validator, git_revision(),
               dict(model_hashes)), desc="arena trials")
    return run_resumable(
        job, order_trials(settings, sizes), out, ARENA_ROWS,
        check_resume=lambda path, rows: _check_resume(path, rows, settings, sets, model_hashes),
        executor=executor, progress=progress, started=t0,
        set_sizes={f"{r}_{settings.difficulty}": n for r, n in sizes.items()})
