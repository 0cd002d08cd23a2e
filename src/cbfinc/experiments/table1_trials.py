"""Table I trials: settings, the trial list, one trial, and the resumable run (rows.jsonl).

A *trial* is one (robot, difficulty, problem index, method, seed). :func:`run_table1` runs every
trial of a :class:`Table1Settings` on the executor (:mod:`cbfinc.infra.executor`: a local
spawn pool or Ray) and appends each finished trial as one fsynced JSON line to
``<out>/rows.jsonl``. A rerun skips the trials already in the file and cuts a torn last line, so
an interrupted run resumes without losing or duplicating a row; at the end the file is rewritten
sorted by trial, so it does not depend on the backend, the workers or the completion order. The
folder is locked (``<out>/cbfinc.lock``) while a run writes there. Trials run problem index
first (then seed, robot, difficulty, method), so a run stopped early holds the same first
problems for every method.

Every trial draws from ``numpy.random.default_rng([seed, index])``: both methods face the same
random stream on a problem. The exploration limit is the robot profile's (the authors':
Magician 200, Panda 500, :mod:`cbfinc.methods.profiles`), and every edge is validated by the same
validator (``discrete`` by default: every simulation step is checked, as in the paper).
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cbfinc import files
from cbfinc._checks import name_list, optional_count, seed_list
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.table1_rows import (
    ROW_FORMAT,
    ROW_VERSION,
    ROWS_FILE,
    VALIDATORS,
    Trial,
    read_rows,
    row_order,
    trial_key,
)
from cbfinc.infra.executor import ExecutorSettings, Job
from cbfinc.infra.provenance import git_revision
from cbfinc.infra.resumable import (
    ResumableRun,
    RowsFile,
    WorkerCache,
    absolute_folder,
    check_model_hash,
    limited_sizes,
    run_resumable,
    trial_errors,
)
from cbfinc.methods import (
    TABLE1_METHODS,
    get_method,
    get_profile,
    load_artefacts,
    shipped_model_hash,
)
from cbfinc.methods.planner import plan
from cbfinc.planning.problem import SET_NAMES, Problem, ProblemSet


# ---------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class Table1Settings:
    """What a Table I run covers.

    Attributes:
        robots: robot names (``"magician"``, ``"panda"``).
        difficulties: problem sets: ``"easy"``, ``"hard"``, structured families (``"shelf"``,
            ``"wall"``...) or their tuning sets (``"shelf-tune"``); any of
            :data:`cbfinc.planning.problem.SET_NAMES`.
        methods: names from :data:`TABLE1_METHODS`.
        seeds: planner seeds (integers >= 0); the paper averages over 3.
        limit: only the first ``limit`` problems of each set (None: all).
        validator: edge validator, ``"discrete"`` (every simulation step, the paper's) or
            ``"certified"``.
        problem_dir: folder holding ``{robot}_{difficulty}.npz`` problem sets to use instead
            of the shipped ones (None: the shipped sets).
    """

    robots: tuple[str, ...] = ("magician", "panda")
    difficulties: tuple[str, ...] = ("easy", "hard")
    methods: tuple[str, ...] = ("rrt", "scbf-rrt")
    seeds: tuple[int, ...] = (0, 1, 2)
    limit: int | None = None
    validator: str = "discrete"
    problem_dir: str | None = None

    def __post_init__(self) -> None:
        from cbfinc.robots import robot_names

        def names(field_name: str, choices: Sequence[str]) -> tuple[str, ...]:
            return name_list(getattr(self, field_name), field_name, choices)

        object.__setattr__(self, "robots", names("robots", robot_names()))
        object.__setattr__(self, "difficulties", names("difficulties", SET_NAMES))
        object.__setattr__(self, "methods", names("methods", TABLE1_METHODS))
        for m in self.methods:
            for r in self.robots:
                get_method(m).check_robot(r)  # e.g. hcbf-rrt: the Panda only
        object.__setattr__(self, "seeds", seed_list(self.seeds))
        object.__setattr__(self, "limit", optional_count(self.limit, "limit"))
        if self.validator not in VALIDATORS:
            raise InvalidInputError(
                f"validator: unknown value {self.validator!r}; choose from {', '.join(VALIDATORS)}"
            )
        if self.problem_dir is not None and not Path(self.problem_dir).is_dir():
            raise InvalidInputError(f"problem_dir: no such folder: {self.problem_dir}")



def order_trials(settings: Table1Settings, set_sizes: Mapping[tuple[str, str], int]
                 ) -> list[Trial]:
    """All trials, interleaved so that any prefix is balanced.

    Problem index is the outer loop, then seed, robot, difficulty and method: a run stopped
    early has finished (nearly) the same first problems of every set, for every method and
    seed. ``set_sizes`` gives the problems used per (robot, difficulty) (already limited).
    """
    n_max = max(set_sizes.values(), default=0)
    trials = []
    for index in range(n_max):
        for seed in settings.seeds:
            for robot in settings.robots:
                for difficulty in settings.difficulties:
                    if index >= set_sizes.get((robot, difficulty), 0):
                        continue
                    for method in settings.methods:
                        trials.append(Trial(robot, difficulty, index, method, seed))
    return trials


# ---------------------------------------------------------------------------------- inputs
def load_table1_problem_set(robot: str, difficulty: str, problem_dir: str | None = None
                            ) -> ProblemSet:
    """The problem set of ``robot`` and ``difficulty``: shipped, or ``problem_dir``'s
    ``{robot}_{difficulty}.npz``.

    Raises:
        FileFormatError: the set is missing or malformed, or holds another robot/difficulty.
    """
    from cbfinc.planning.problem import load_problem_set

    if problem_dir is None:
        ps = get_profile(robot).problem_set(difficulty)
        where = f"the shipped {robot} {difficulty} set"
    else:
        path = Path(problem_dir) / f"{robot}_{difficulty}.npz"
        ps = load_problem_set(path)
        where = str(path)
    if ps.robot != robot or ps.difficulty != difficulty:
        raise FileFormatError(
            f"{where}: holds {ps.robot} {ps.difficulty} problems, expected {robot} {difficulty}"
        )
    return ps


def problem_hash(problem: Problem) -> str:
    """A short fingerprint of a problem's start, goal and scene (to catch a changed set)."""
    h = hashlib.sha1()
    h.update(problem.start.tobytes())
    h.update(problem.goal.tobytes())
    for b in problem.scene.boxes:
        h.update(np.asarray(b.center, dtype=float).tobytes())
        h.update(np.asarray(b.half_extents, dtype=float).tobytes())
        h.update(np.asarray(b.quat_wxyz, dtype=float).tobytes())
    h.update(b"floor" if problem.scene.floor else b"nofloor")
    return h.hexdigest()[:16]


class MethodsAndRobots(Protocol):
    """What :func:`check_models` reads of a run's settings (a :class:`Table1Settings`, or the
    arena's and the row re-run's pairs)."""

    @property
    def methods(self) -> Sequence[str]: ...

    @property
    def robots(self) -> Sequence[str]: ...


def check_models(settings: MethodsAndRobots) -> dict[tuple[str, str], str]:
    """The model hashes of the run by (robot, method), for the methods that need trained
    artefacts (:func:`~cbfinc.infra.provenance.files_hash` of its shipped artefacts: each file's
    hash, joined by ``+`` when a method needs several).

    Raises:
        InvalidInputError: a robot's shipped artefact file is missing.
    """
    hashes = {}
    for name in settings.methods:
        method = get_method(name)
        for robot in settings.robots if method.artefacts else ():
            hashes[(robot, name)] = shipped_model_hash(method, robot)
    return hashes


# ---------------------------------------------------------------------------------- one trial
def run_trial(trial: Trial, problem: Problem, robot, *, validator: str = "discrete",
              artefacts: Mapping[str, Any] | None = None, model_hash: str | None = None,
              git_rev: str | None = None, problem_digest: str | None = None) -> dict[str, Any]:
    """Plan ``problem`` with ``trial.method`` and return the trial's JSON-compatible row.

    Args:
        trial: the trial (its ``index`` and ``seed`` make the random stream:
            ``numpy.random.default_rng([seed, index])``, the same for every method).
        problem: problem ``trial.index`` of the ``trial.robot`` / ``trial.difficulty`` set.
        robot: the loaded :class:`cbfinc.robots.Robot`.
        validator: ``"discrete"`` or ``"certified"``.
        artefacts: the method's loaded artefacts by name (None: load the shipped ones).
        model_hash, git_rev, problem_digest: recorded in the row as they are (model_hash only
            for a method that uses artefacts).
    Returns:
        robot, difficulty, problem_id, index, method, seed, rng_seed, success, explored_nodes,
        tree_size, planning_time, online_time, wall_time [s], collision_checks, stop_reason,
        goal_distance [rad], path_duration [s] (None on failure), max_explored, validator,
        problem_hash, model_hash, git_rev, finished_utc, extensions (how the extension
        attempts ended: :meth:`cbfinc.planning.extensions.ExtensionStats.to_dict`).
    """
    rng_seed = [int(trial.seed), int(trial.index)]
    # the paper's success test (a node in the goal region), for comparability with its Table I
    res = plan(robot, problem.scene, problem.start, problem.goal, method=trial.method,
               seed=rng_seed, validator=validator, goal_criterion="region", artefacts=artefacts)
    assert res.explored_nodes is not None  # a Table I method is steered (Method.in_table1)
    return {
        "format": ROW_FORMAT, "version": ROW_VERSION,
        "robot": trial.robot, "difficulty": trial.difficulty, "problem_id": problem.problem_id,
        "index": int(trial.index), "method": trial.method, "seed": int(trial.seed),
        "rng_seed": rng_seed,
        "success": bool(res.success), "explored_nodes": int(res.explored_nodes),
        "tree_size": int(res.tree_size), "planning_time": float(res.planning_time),
        "online_time": float(res.online_time), "wall_time": float(res.wall_time),
        "collision_checks": int(res.collision_checks), "stop_reason": res.stop_reason,
        "goal_distance": float(res.goal_distance),
        "path_duration": float(res.path.duration) if res.path is not None else None,
        "max_explored": get_profile(robot).max_explored, "validator": validator,
        "problem_hash": problem_digest or problem_hash(problem),
        "model_hash": model_hash if get_method(trial.method).artefacts else None,
        "git_rev": git_rev,
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "extensions": None if res.extensions is None else res.extensions.to_dict(),
    }


# Per-process cache of robots, problem sets and artefacts (filled lazily by _run_cached).
_CACHE = WorkerCache()


def _init_worker(problem_dir: str | None, validator: str, git_rev: str | None,
                 model_hashes: dict[tuple[str, str], str]) -> None:
    _CACHE.reset(problem_dir=problem_dir, validator=validator, git_rev=git_rev,
                 model_hashes=model_hashes)


def _run_cached(trial: Trial) -> dict[str, Any]:
    from cbfinc.robots import load_robot
    from cbfinc.warmup import warm_up

    c, v = _CACHE, _CACHE.values
    with trial_errors(f"{trial.robot}/{trial.difficulty}#{trial.index} {trial.method} "
                      f"seed {trial.seed}"):
        robot = c.get("robots", trial.robot, lambda: load_robot(trial.robot))
        set_key = (trial.robot, trial.difficulty)
        problems = c.get("sets", set_key, lambda: load_table1_problem_set(
            trial.robot, trial.difficulty, v["problem_dir"]))
        art_key = (trial.robot, trial.method)
        artefacts = c.get("artefacts", art_key,
                          lambda: load_artefacts(get_method(trial.method), robot))
        problem = problems[trial.index]
        # numba's kernels compiled (or loaded) before a worker's first timed trial per method
        c.get("warm", art_key, lambda: warm_up(robot, problem.scene, problem.start, problem.goal,
                                               [trial.method], stream=None,
                                               validator=v["validator"], artefacts=artefacts))
        digest = c.get("digests", (*set_key, trial.index), lambda: problem_hash(problem))
        return run_trial(trial, problem, robot, validator=v["validator"], artefacts=artefacts,
                         model_hash=v["model_hashes"].get(art_key), git_rev=v["git_rev"],
                         problem_digest=digest)


def _check_resume(path: Path, rows: Sequence[Mapping[str, Any]], settings: Table1Settings,
                  sets: Mapping[tuple[str, str], ProblemSet],
                  model_hashes: Mapping[tuple[str, str], str]) -> None:
    """Refuse to mix rows of another validator, problem set or model into one file."""
    digests: dict[tuple[str, str, int], str] = {}
    for row in rows:
        what = (f"{path}: the row of {row['robot']}/{row['difficulty']}#{row['index']} "
                f"{row['method']} seed {row['seed']}")
        hint = "; use another --out folder"
        if row.get("validator") != settings.validator:
            raise FileFormatError(f"{what} used validator {row.get('validator')!r}, this run "
                                  f"uses {settings.validator!r}{hint}")
        ps = sets.get((row["robot"], row["difficulty"]))
        if ps is not None and row["index"] < len(ps):
            p = ps[row["index"]]
            dkey = (row["robot"], row["difficulty"], int(row["index"]))
            if dkey not in digests:
                digests[dkey] = problem_hash(p)
            if row.get("problem_id") != p.problem_id or row.get("problem_hash") != digests[dkey]:
                raise FileFormatError(f"{what} is of another problem ({row.get('problem_id')}) "
                                      f"than this run's {p.problem_id}{hint}")
        check_model_hash(row, model_hashes.get((row["robot"], row["method"])), what, hint)


@dataclass(frozen=True)
class Table1Run(ResumableRun):
    """What :func:`run_table1` did (:class:`~.resumable.ResumableRun`): ``rows`` are those of
    ``rows.jsonl``, ``set_sizes`` the problems used per ``{robot}_{difficulty}`` set."""


#: The Table I rows file: ``<out>/rows.jsonl``, one row per trial.
TABLE1_ROWS = RowsFile(ROWS_FILE, read_rows, trial_key, row_order)


def run_table1(settings: Table1Settings, out_dir: str | os.PathLike, progress: bool = True,
               executor: ExecutorSettings | None = None) -> Table1Run:
    """Run every trial of ``settings`` not yet in ``out_dir/rows.jsonl``, appending its row.

    Args:
        settings: what the table covers.
        out_dir: the output folder (``rows.jsonl``; locked while the run writes there).
        progress: show a progress bar.
        executor: backend and workers (default: a local pool of 2).

    Raises:
        OutputLockedError: another live run is writing into ``out_dir``.
        InvalidInputError: a needed model (a method's artefact) is missing.
        FileFormatError: a problem set is missing or malformed, or the rows file holds a bad
            row or rows of another validator, problem or model.
    """
    t0 = time.perf_counter()
    out = files.as_path(out_dir, "out")
    model_hashes = check_models(settings)
    sets = {(r, d): load_table1_problem_set(r, d, settings.problem_dir)
            for r in settings.robots for d in settings.difficulties}
    sizes = limited_sizes(sets, settings.limit)
    trials = order_trials(settings, sizes)
    job = Job(_run_cached, _init_worker,
              (absolute_folder(settings.problem_dir), settings.validator, git_revision(),
               dict(model_hashes)),
              desc="table1 trials")
    return run_resumable(
        job, trials, out, TABLE1_ROWS,
        check_resume=lambda path, rows: _check_resume(path, rows, settings, sets, model_hashes),
        executor=executor, progress=progress, started=t0, run_type=Table1Run,
        set_sizes={f"{r}_{d}": n for (r, d), n in sizes.items()})
