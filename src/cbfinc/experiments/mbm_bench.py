"""The MotionBenchMaker benchmark (``cbfinc bench mbm``): planners on the MBM Panda problems.

A *trial* is one (problem, method, seed) of a scene problem set (by default the shipped 350 MBM
Panda development problems, :func:`cbfinc.experiments.mbm.read_mbm`; or a folder written by
``cbfinc problems import``), planned with the robot the set names (``mbm-panda``) to its first
goal under a wall-clock limit, stopping at the first solution. Only the problems the source marks
``valid`` are planned (VAMP's figures count those too).

Each row records the planner's wall time to its first solution (``time_to_solution``; the world
is built before the clock starts: the arena's convention), the raw path's joint-space length,
the exact dense re-check of the raw path (0.005 rad, every planner: a path that fails it counts
as unsolved), and, when post-processing is on, the length and duration of the path after
:func:`cbfinc.planning.postprocess.postprocess` (shortcuts with the planner's validator, then
time-optimal timing under the velocity and acceleration bounds) and its wall time, which is not
part of ``time_to_solution``.

Before its first timed trial of a method, a worker plans one problem untimed (numba compilation
and OMPL's import are not charged to a trial). Tree planners get the arena's exploration limit
(:data:`~cbfinc.experiments.arena.ARENA_MAX_EXPLORED`) so that only the time ends them, the
OMPL experts no validity-check budget.

Runs are resumable as the arena's (:mod:`cbfinc.infra.resumable`): rows are appended as fsynced
JSON lines of ``<out>/rows.jsonl`` (format ``cbfinc.mbm_row`` v1, docs/formats.md), the folder
is locked, and the file is rewritten sorted at the end.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cbfinc._checks import name_list, optional_count, positive, seed_list
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.arena import ARENA_MAX_EXPLORED, path_length
from cbfinc.experiments.scene_problems import SceneProblem, SceneProblemSet
from cbfinc.experiments.table1_rows import VALIDATORS
from cbfinc.infra.executor import ExecutorSettings, Job
from cbfinc.infra.provenance import git_revision
from cbfinc.infra.resumable import ResumableRun, RowsFile, WorkerCache, run_resumable, trial_errors
from cbfinc.infra.row_keys import row_key
from cbfinc.infra.row_schema import PROVENANCE_FIELDS, Field, RowSchema, Rule, exactly_when
from cbfinc.planning.result import STOP_REASONS
from cbfinc.robots import robot_names

ROWS_FILE = "rows.jsonl"
ROW_FORMAT = "cbfinc.mbm_row"
ROW_VERSION = 1
#: The methods ``cbfinc bench mbm`` runs by default: the two RRT-Connects, ours and OMPL's.
MBM_DEFAULT_METHODS = ("rrtc-line", "ompl-rrtc")
#: The methods that plan with a robot without a benchmark profile (no learned model): the
#: straight-line and LQR trees and the OMPL experts.
MBM_METHODS = ("rrtc-line", "rrtc", "rrt-line", "rrt", "ompl-rrtc", "bitstar", "rrtc-fast")


def problem_digest(p: SceneProblem) -> str:
    """A short fingerprint of a problem's start, first goal and scene (to catch a changed set)."""
    from cbfinc.scene import scene_to_dict

    h = hashlib.sha1()
    h.update(p.start.tobytes())
    h.update(p.goal.tobytes())
    h.update(repr(scene_to_dict(p.scene)).encode())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class MbmSettings:
    """What a ``bench mbm`` run covers.

    Attributes:
        methods: names of :data:`MBM_METHODS`.
        seeds: planner seeds (integers >= 0).
        time_limit: each run's wall-clock limit [s].
        per_family: only the first N problems of each family (None: all).
        families: only these families (None: all of the set).
        validator: the tree planners' edge validator (``"discrete"`` or ``"certified"``).
        postprocess: shortcut and time the solved paths (their length and duration after).
    """

    methods: tuple[str, ...] = MBM_DEFAULT_METHODS
    seeds: tuple[int, ...] = (0,)
    time_limit: float = 1.0
    per_family: int | None = None
    families: tuple[str, ...] | None = None
    validator: str = "discrete"
    postprocess: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", name_list(self.methods, "methods", MBM_METHODS))
        object.__setattr__(self, "seeds", seed_list(self.seeds))
        object.__setattr__(self, "time_limit", positive(self.time_limit, "time_limit"))
        object.__setattr__(self, "per_family", optional_count(self.per_family, "per_family"))
        if self.validator not in VALIDATORS:
            raise InvalidInputError(f"validator: unknown value {self.validator!r}; choose "
                                    f"from {', '.join(VALIDATORS)}")
        if not isinstance(self.postprocess, bool):
            raise InvalidInputError(f"postprocess: must be a bool, got {self.postprocess!r}")


class MbmTrial(NamedTuple):
    """One run of the benchmark; also the key of its row."""

    problem_id: str
    method: str
    seed: int


#: The :class:`MbmTrial` a (validated) row belongs to.
trial_key = row_key(MbmTrial)


def _natural(problem_id: str) -> tuple[str, int]:
    """``cage-12`` -> ``("cage", 12)``: ids sort by family, then index as a number."""
    stem, _, tail = problem_id.rpartition("-")
    return (stem, int(tail)) if tail.isdigit() else (problem_id, -1)


def row_order(trial: MbmTrial) -> tuple:
    """Sort key: family and index, seed, method."""
    return (_natural(trial.problem_id), trial.seed, trial.method)


def _null_with_post_length(name: str) -> Callable[[Mapping[str, Any]], bool]:
    """A rule's ``holds``: the row's ``name`` is empty exactly when ``post_length`` is (a
    function binds the name, which a typed lambda in the loop could not)."""
    return lambda r: (r[name] is None) == (r["post_length"] is None)


#: The ``cbfinc.mbm_row`` v1 schema (docs/formats.md, "MBM benchmark rows").
ROW_SCHEMA: RowSchema[MbmTrial] = RowSchema(
    ROW_FORMAT, ROW_VERSION, (
        Field("robot", "choice", "the robot the problems are posed for (`mbm-panda`)",
              choices=robot_names),
        Field("problem_id", "str", "the problem's id (`<family>-<index>`)"),
        Field("family", "str", "the problem's family"),
        Field("index", "int", "the problem's index in its family (MBM: from 1)", low=0),
        Field("method", "choice", "the method", choices=MBM_METHODS),
        Field("seed", "int", "trial seed", low=0),
        Field("success", "bool", "a path was found and it passed the dense re-check"),
        Field("time_limit", "float", "the run's wall-clock limit [s]", low=0, above=True),
        Field("time_to_solution", "float", "the planner's wall time to its first solution "
              "[s]", low=0, nullable=True),
        Field("wall_time", "float", "the planner's own wall time (its search) [s]", low=0),
        Field("cpu_time", "float", "`time.process_time` over the `cbfinc.plan` call [s]",
              low=0),
        Field("path_length", "float", "joint-space length of the raw path [rad]", low=0,
              nullable=True),
        Field("dense_valid", "bool", "the raw path passed the exact 0.005 rad dense re-check "
              "(null: no path)", nullable=True),
        Field("postprocess", "bool", "whether solved paths were post-processed (`--no-post`: "
              "false)"),
        Field("post_length", "float", "joint-space length after post-processing [rad] (null: "
              "unsolved or post-processing off or skipped)", low=0, nullable=True),
        Field("post_duration", "float", "duration after post-processing [s]", low=0,
              nullable=True),
        Field("post_time", "float", "post-processing wall time [s]", low=0, nullable=True),
        Field("explored_nodes", "int", "extension attempts (null: an expert)", low=0,
              nullable=True),
        Field("collision_checks", "int", "state checks made by the planner", low=0),
        Field("stop_reason", "choice", "why the planner stopped", choices=STOP_REASONS),
        Field("validator", "choice", "the tree planners' edge validator (the OMPL experts check "
              "edges with OMPL's discrete validator at 0.03 rad)", choices=VALIDATORS),
        Field("load_avg_1m", "float", "the 1-minute load average at the run's start", low=0),
        *PROVENANCE_FIELDS,
    ), trial_key, row_order, rules=(
        Rule("success", "false when dense_valid is false",
             lambda r: not (r["success"] and r["dense_valid"] is False)),
        Rule("post_length", "null unless success",
             lambda r: r["success"] or r["post_length"] is None),
        *(exactly_when(name) for name in ("time_to_solution", "path_length")),
        *(Rule(name, "a value exactly when post_length has one", _null_with_post_length(name))
          for name in ("post_duration", "post_time")),
    ))

#: The validated rows of a ``bench mbm`` ``rows.jsonl`` (or ``.jsonl.gz``), sorted by trial.
read_rows = ROW_SCHEMA.read

#: The benchmark's rows file: ``<out>/rows.jsonl``, one row per trial.
MBM_ROWS = RowsFile(ROWS_FILE, read_rows, trial_key, row_order)


# ---------------------------------------------------------------------------------- one trial
def _seed(problem: SceneProblem, family_rank: int, seed: int) -> list[int]:
    """The trial's seed stream: the seed, then a number fixed per problem (family rank in
    the set times 1000 plus the index), so that problems draw different samples."""
    return [int(seed), int(family_rank) * 1000 + int(problem.index)]


def _plan(method: str, robot: Any, world: Any, problem: SceneProblem, seed: Sequence[int],
          time_limit: float, validator: str) -> Any:
    from cbfinc.methods import ExpertSettings, get_method, get_planner
    from cbfinc.methods.planner import plan
    from cbfinc.methods.planners import OMPL_RRTC_MAX_CHECKS

    if get_planner(get_method(method).planner).steered:  # a tree planner: a seed stream
        options: dict[str, Any] = dict(seed=list(seed), max_explored=ARENA_MAX_EXPLORED,
                                       validator=validator, goal_criterion="exact")
    else:  # an expert: one integer seed, and no validity-check budget
        options = dict(seed=int(seed[0]) * 100_003 + int(seed[1]),
                       settings=ExpertSettings(max_checks=OMPL_RRTC_MAX_CHECKS))
    return plan(robot, world, problem.start, problem.goal, method=method,
                time_limit=time_limit, **options)


def run_trial(trial: MbmTrial, problem: SceneProblem, robot: Any, *, family_rank: int,
              time_limit: float, validator: str = "discrete", postprocess: bool = True,
              git_rev: str | None = None, digest: str | None = None) -> dict[str, Any]:
    """Plan ``problem`` once with ``trial.method`` and return its row (see the module
    docstring)."""
    from cbfinc.geometry import CollisionWorld
    from cbfinc.geometry.motion import dense_recheck

    world = CollisionWorld(robot, problem.scene)
    seed = _seed(problem, family_rank, trial.seed)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    c0 = time.process_time()
    res = _plan(trial.method, robot, world, problem, seed, time_limit, validator)
    cpu = time.process_time() - c0
    path = res.path
    # every path gets the dense re-check: an OMPL expert's has had it (res.dense_valid; a
    # failed one is res.success false), a tree planner's gets it here
    dense = None if path is None else (bool(res.dense_valid) if res.dense_valid is not None
                                       else bool(dense_recheck(world, path.states)))
    ok = bool(res.success) and path is not None and bool(dense)
    post = _postprocess(robot, world, path, validator, seed) if ok and postprocess else None
    return {
        "format": ROW_FORMAT, "version": ROW_VERSION, "robot": robot.name,
        "problem_id": problem.problem_id, "family": problem.family, "index": int(problem.index),
        "method": trial.method, "seed": int(trial.seed), "success": ok,
        "time_limit": float(time_limit),
        "time_to_solution": float(res.wall_time) if ok else None,
        "wall_time": float(res.wall_time), "cpu_time": float(cpu),
        "path_length": path_length(path.states) if ok else None, "dense_valid": dense,
        "postprocess": bool(postprocess),
        "post_length": None if post is None else post[0],
        "post_duration": None if post is None else post[1],
        "post_time": None if post is None else post[2],
        "explored_nodes": None if res.explored_nodes is None else int(res.explored_nodes),
        "collision_checks": int(res.collision_checks), "stop_reason": res.stop_reason,
        "validator": validator, "load_avg_1m": float(load),
        "problem_hash": digest or problem_digest(problem), "model_hash": None,
        "git_rev": git_rev, "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _postprocess(robot: Any, world: Any, path: Any, validator: str, seed: Sequence[int]
                 ) -> tuple[float, float, float] | None:
    """(length [rad], duration [s], wall time [s]) of ``path`` after post-processing with the
    run's validator; None where post-processing refuses it (kept as unsolved-after: the row
    still counts the planner's solution)."""
    from cbfinc.errors import PlanningError
    from cbfinc.methods.planner import make_validator
    from cbfinc.planning.postprocess import postprocess

    t0 = time.perf_counter()
    try:
        post = postprocess(robot, make_validator(world, validator), path,
                           rng=np.random.default_rng(list(seed)))
    except PlanningError:  # an expert's resolution-checked edge the validator refuses
        return None
    return float(post.length), float(post.duration), time.perf_counter() - t0


_CACHE = WorkerCache()


def _load_set(source: str | None) -> SceneProblemSet:
    """The problems of a folder written by ``problems import`` (``source``) or, for None, the
    shipped MBM development set."""
    from cbfinc.experiments.mbm import read_mbm
    from cbfinc.experiments.scene_problems import load_scene_problems

    return read_mbm() if source is None else load_scene_problems(source)


def _init_worker(source: str | None, time_limit: float, validator: str, postprocess: bool,
                 git_rev: str | None) -> None:
    _CACHE.reset(source=source, time_limit=time_limit, validator=validator,
                 postprocess=postprocess, git_rev=git_rev)


def _run_cached(trial: MbmTrial) -> dict[str, Any]:
    from cbfinc.robots import load_robot

    c, v = _CACHE, _CACHE.values
    with trial_errors(f"{trial.problem_id} {trial.method} seed {trial.seed}"):
        ps = c.get("sets", "set", lambda: _load_set(v["source"]))
        by_id = c.get("ids", "set", lambda: {p.problem_id: p for p in ps})
        ranks = c.get("ranks", "set", lambda: {f: i for i, f in enumerate(ps.families)})
        robot = c.get("robots", ps.robot, lambda: load_robot(ps.robot))
        problem = by_id[trial.problem_id]

        def warm_up() -> bool:  # compile and load before the first timed run
            from cbfinc.geometry import CollisionWorld

            first = ps[0]
            _plan(trial.method, robot, CollisionWorld(robot, first.scene), first, [0, 0], 0.3,
                  v["validator"])
            return True

        c.get("warm", trial.method, warm_up)
        return run_trial(trial, problem, robot, family_rank=ranks[problem.family],
                         time_limit=v["time_limit"], validator=v["validator"],
                         postprocess=v["postprocess"], git_rev=v["git_rev"],
                         digest=c.get("digests", trial.problem_id,
                                      lambda: problem_digest(problem)))


def _check_resume(path: Path, rows: Sequence[Mapping[str, Any]], settings: MbmSettings,
                  ps: SceneProblemSet) -> None:
    """Refuse to mix rows of another time limit, validator, post-processing or problem."""
    hint = "; use another --out folder"
    by_id = {p.problem_id: p for p in ps}
    for row in rows:
        what = f"{path}: the row of {row['problem_id']} {row['method']} seed {row['seed']}"
        if row["time_limit"] != settings.time_limit or row["validator"] != settings.validator:
            raise FileFormatError(f"{what} ran with time limit {row['time_limit']} s and "
                                  f"validator {row['validator']!r}, this run "
                                  f"{settings.time_limit} s and {settings.validator!r}{hint}")
        if row["postprocess"] != settings.postprocess:
            raise FileFormatError(f"{what} ran with postprocess {row['postprocess']}, this "
                                  f"run with {settings.postprocess}{hint}")
        p = by_id.get(row["problem_id"])
        if p is not None and row["problem_hash"] != problem_digest(p):
            raise FileFormatError(f"{what} is of another problem than this run's "
                                  f"{p.problem_id}{hint}")


def select_problems(ps: SceneProblemSet, settings: MbmSettings) -> SceneProblemSet:
    """The valid problems of ``settings.families`` (None: all), the first
    ``settings.per_family`` of each."""
    chosen = ps.select(settings.families, settings.per_family)
    return SceneProblemSet(chosen.robot, chosen.joints,
                           tuple(p for p in chosen if p.valid), chosen.source)


def run_mbm(settings: MbmSettings, out_dir: str | os.PathLike, *, source: str | None = None,
            progress: bool = True, executor: ExecutorSettings | None = None) -> ResumableRun:
    """Run every trial of ``settings`` on the problems of ``source`` (a folder written by
    ``problems import``; None: the shipped MBM development set) not yet in
    ``out_dir/rows.jsonl``.

    Raises:
        OutputLockedError: another live run is writing into ``out_dir``.
        InvalidInputError: a method that does not plan with the set's robot, an unknown family.
        FileFormatError: a bad row, or rows of another time limit, validator or problem.
    """
    from cbfinc import files
    from cbfinc.methods import get_method
    from cbfinc.robots import load_robot

    t0 = time.perf_counter()
    out = files.as_path(out_dir, "out")
    src = None if source is None else str(Path(source).resolve())
    ps = _load_set(src)
    robot = load_robot(ps.robot)
    for m in settings.methods:
        get_method(m).check_robot(robot.name)
    chosen = select_problems(ps, settings)
    trials = [MbmTrial(p.problem_id, m, s) for p in chosen for s in settings.seeds
              for m in settings.methods]
    job = Job(_run_cached, _init_worker,
              (src, settings.time_limit, settings.validator, settings.postprocess,
               git_revision()), desc="mbm trials")
    return run_resumable(
        job, trials, out, MBM_ROWS,
        check_resume=lambda path, rows: _check_resume(path, rows, settings, ps),
        executor=executor, progress=progress, started=t0,
        set_sizes={f: sum(p.family == f for p in chosen) for f in chosen.families})
