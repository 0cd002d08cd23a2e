"""Table I of the paper (state-based setting): RRT vs sCBF-INC-RRT on the easy / hard sets.

A *trial* is one (robot, difficulty, problem index, method, seed). :func:`run_table1` runs every
trial of a :class:`Table1Settings` over a spawn pool and appends each finished trial as one JSON
line to ``<out>/rows.jsonl`` (flushed and fsynced). A rerun skips the trials already in the file
and repairs a torn last line, so an interrupted run resumes without losing or duplicating a row.
Trials are ordered problem index first (then seed, robot, difficulty, method), so a run stopped
early holds the same first problems for every method.

Every trial draws from ``numpy.random.default_rng([seed, index])``: both methods face the same
random stream on a problem. The exploration limit is the authors' (Magician 200, Panda 500,
:meth:`cbfinc.planning.RrtSettings.for_robot`), and every edge is validated by the same
validator (``discrete`` by default: every simulation step is checked, as in the paper).

:func:`summarise` averages over seeds, then over problems, as the paper does, over the problems
for which every method x seed finished (a paired comparison); :func:`write_report` writes
``table1.md`` (beside the paper's numbers), ``table1.csv`` and ``table1.png``.

Metrics (paper Sec. V-A): SR = share of trials that found a collision-free path within the
limit [%]; explored nodes = extension attempts, successful or not, averaged over all trials
(a failure counts its whole budget); planning / online time "summed over 100 testing cases"
= the mean per-trial time x 100 [s].
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import multiprocessing as mp
import os
import subprocess
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cbfinc._atomic import atomic_output
from cbfinc.errors import CbfincError, FileFormatError, InvalidInputError
from cbfinc.planning.problem import DIFFICULTIES, Problem, ProblemSet

#: Methods a Table I run accepts (``bitstar`` has no exploration count and is left out).
TABLE1_METHODS = ("rrt", "rrt-line", "scbf-rrt")
VALIDATORS = ("discrete", "certified")
ROWS_FILE = "rows.jsonl"
ROW_FORMAT = "cbfinc.table1_row"

#: The paper's Table I, state-based: (robot, difficulty, method) -> (SR %, explored nodes,
#: planning time summed over 100 cases [s]).
PAPER_TABLE1: dict[tuple[str, str, str], tuple[float, float, float]] = {
    ("magician", "easy", "rrt"): (91.2, 37.4, 42.3),
    ("magician", "easy", "scbf-rrt"): (97.7, 24.1, 45.8),
    ("magician", "hard", "rrt"): (68.1, 81.2, 43.3),
    ("magician", "hard", "scbf-rrt"): (84.6, 54.6, 45.3),
    ("panda", "easy", "rrt"): (85.7, 112.3, 166.0),
    ("panda", "easy", "scbf-rrt"): (92.0, 67.5, 160.5),
    ("panda", "hard", "rrt"): (62.8, 252.5, 278.6),
    ("panda", "hard", "scbf-rrt"): (76.1, 162.5, 345.8),
}

_ROBOT_ORDER = ("magician", "panda")
_METHOD_LABEL = {"rrt": "RRT", "rrt-line": "RRT (line)", "scbf-rrt": "sCBF-INC-RRT"}


# ---------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class Table1Settings:
    """What a Table I run covers.

    Attributes:
        robots: robot names (``"magician"``, ``"panda"``).
        difficulties: ``"easy"`` and/or ``"hard"``.
        methods: names from :data:`TABLE1_METHODS`.
        seeds: planner seeds (integers >= 0); the paper averages over 3.
        limit: only the first ``limit`` problems of each set (None: all).
        validator: edge validator, ``"discrete"`` (every simulation step, the paper's) or
            ``"certified"``.
        workers: processes (1: in this process; more: a spawn pool).
        problem_dir: folder holding ``{robot}_{difficulty}.npz`` problem sets to use instead
            of the shipped ones (None: the shipped sets).
    """

    robots: tuple[str, ...] = ("magician", "panda")
    difficulties: tuple[str, ...] = ("easy", "hard")
    methods: tuple[str, ...] = ("rrt", "scbf-rrt")
    seeds: tuple[int, ...] = (0, 1, 2)
    limit: int | None = None
    validator: str = "discrete"
    workers: int = 2
    problem_dir: str | None = None

    def __post_init__(self) -> None:
        from cbfinc.robots import ROBOT_NAMES

        def names(field_name: str, choices: Sequence[str]) -> tuple[str, ...]:
            value = getattr(self, field_name)
            items = (value,) if isinstance(value, str) else tuple(value)
            if not items:
                raise InvalidInputError(f"{field_name}: give at least one")
            for item in items:
                if item not in choices:
                    raise InvalidInputError(
                        f"{field_name}: unknown value {item!r}; choose from {', '.join(choices)}"
                    )
            if len(set(items)) != len(items):
                raise InvalidInputError(f"{field_name}: values must be unique, got {list(items)}")
            return items

        object.__setattr__(self, "robots", names("robots", ROBOT_NAMES))
        object.__setattr__(self, "difficulties", names("difficulties", DIFFICULTIES))
        object.__setattr__(self, "methods", names("methods", TABLE1_METHODS))
        seeds = (self.seeds,) if isinstance(self.seeds, int) else tuple(self.seeds)
        if not seeds:
            raise InvalidInputError("seeds: give at least one")
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
                raise InvalidInputError(f"seeds: each must be an integer >= 0, got {s!r}")
        if len(set(seeds)) != len(seeds):
            raise InvalidInputError(f"seeds: values must be unique, got {list(seeds)}")
        object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
        lim = self.limit
        if lim is not None and (isinstance(lim, bool) or not isinstance(lim, int | np.integer)
                                or lim < 1):
            raise InvalidInputError(f"limit: must be None or an integer >= 1, got {lim!r}")
        if self.validator not in VALIDATORS:
            raise InvalidInputError(
                f"validator: unknown value {self.validator!r}; choose from {', '.join(VALIDATORS)}"
            )
        w = self.workers
        if isinstance(w, bool) or not isinstance(w, int | np.integer) or w < 1:
            raise InvalidInputError(f"workers: must be an integer >= 1, got {w!r}")
        if self.problem_dir is not None and not Path(self.problem_dir).is_dir():
            raise InvalidInputError(f"problem_dir: no such folder: {self.problem_dir}")


class Trial(NamedTuple):
    """One planning query of the table; also the key of its row."""

    robot: str
    difficulty: str
    index: int
    method: str
    seed: int


def trial_key(row: Mapping[str, Any]) -> Trial:
    """The :class:`Trial` a row belongs to."""
    return Trial(str(row["robot"]), str(row["difficulty"]), int(row["index"]),
                 str(row["method"]), int(row["seed"]))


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
    from cbfinc.planning.problem import load_problem_set, shipped_problem_set

    if problem_dir is None:
        ps = shipped_problem_set(robot, difficulty)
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


def file_hash(path: str | os.PathLike) -> str:
    """First 16 hex digits of a file's SHA-256."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def git_revision() -> str | None:
    """The source tree's commit (12 digits, ``+dirty`` if tracked files differ), or None."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=here,
                             capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "") if rev else None


def check_models(settings: Table1Settings) -> dict[str, str]:
    """Hashes of the sCBF models the run needs, by robot ({} without ``scbf-rrt``).

    Raises:
        InvalidInputError: a robot's shipped model file is missing.
    """
    from cbfinc.experiments.methods import default_model_path

    if "scbf-rrt" not in settings.methods:
        return {}
    hashes = {}
    for robot in settings.robots:
        path = default_model_path(robot)
        if not path.is_file():
            raise InvalidInputError(
                f"method scbf-rrt needs the sCBF model of robot '{robot}', but {path} does "
                f"not exist (train it with `cbfinc train --robot {robot} ...`)"
            )
        hashes[robot] = file_hash(path)
    return hashes


# ---------------------------------------------------------------------------------- one trial
def run_trial(trial: Trial, problem: Problem, robot, *, validator: str = "discrete",
              cbf_model=None, model_hash: str | None = None, git_rev: str | None = None,
              problem_digest: str | None = None) -> dict[str, Any]:
    """Plan ``problem`` with ``trial.method`` and return the trial's JSON-compatible row.

    Args:
        trial: the trial (its ``index`` and ``seed`` make the random stream:
            ``numpy.random.default_rng([seed, index])``, the same for every method).
        problem: problem ``trial.index`` of the ``trial.robot`` / ``trial.difficulty`` set.
        robot: the loaded :class:`cbfinc.robots.Robot`.
        validator: ``"discrete"`` or ``"certified"``.
        cbf_model: the loaded sCBF model for ``scbf-rrt`` (None: load the shipped one).
        model_hash, git_rev, problem_digest: recorded in the row as they are.
    Returns:
        robot, difficulty, problem_id, index, method, seed, rng_seed, success, explored_nodes,
        tree_size, planning_time, online_time, wall_time [s], collision_checks, stop_reason,
        goal_distance [rad], path_duration [s] (None on failure), max_explored, validator,
        problem_hash, model_hash, git_rev, finished_utc.
    """
    from cbfinc.experiments.methods import make_steer, make_validator
    from cbfinc.geometry import CollisionWorld
    from cbfinc.planning import RrtSettings, plan_rrt

    world = CollisionWorld(robot, problem.scene)
    steer = make_steer(trial.method, robot, world, cbf_model=cbf_model)
    # the paper's success test (a node in the goal region), for comparability with its Table I
    settings = RrtSettings.for_robot(robot, goal_criterion="region")
    rng_seed = [int(trial.seed), int(trial.index)]
    res = plan_rrt(robot, make_validator(world, validator), problem.start, problem.goal, steer,
                   settings, np.random.default_rng(rng_seed))
    return {
        "format": ROW_FORMAT, "version": 1,
        "robot": trial.robot, "difficulty": trial.difficulty, "problem_id": problem.problem_id,
        "index": int(trial.index), "method": trial.method, "seed": int(trial.seed),
        "rng_seed": rng_seed,
        "success": bool(res.success), "explored_nodes": int(res.explored_nodes),
        "tree_size": int(res.tree_size), "planning_time": float(res.planning_time),
        "online_time": float(res.online_time), "wall_time": float(res.wall_time),
        "collision_checks": int(res.collision_checks), "stop_reason": res.stop_reason,
        "goal_distance": float(res.goal_distance),
        "path_duration": float(res.path.duration) if res.path is not None else None,
        "max_explored": int(settings.max_explored), "validator": validator,
        "problem_hash": problem_digest or problem_hash(problem),
        "model_hash": model_hash if trial.method == "scbf-rrt" else None,
        "git_rev": git_rev,
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


# Per-process cache of robots, problem sets and models (filled lazily by _run_cached).
_CACHE: dict[str, Any] = {}


def _init_worker(problem_dir: str | None, validator: str, git_rev: str | None,
                 model_hashes: dict[str, str]) -> None:
    _CACHE.clear()
    _CACHE.update(problem_dir=problem_dir, validator=validator, git_rev=git_rev,
                  model_hashes=model_hashes, robots={}, sets={}, models={}, digests={})


def _run_cached(trial: Trial) -> dict[str, Any]:
    from cbfinc.robots import load_robot

    c = _CACHE
    try:
        if trial.robot not in c["robots"]:
            c["robots"][trial.robot] = load_robot(trial.robot)
        set_key = (trial.robot, trial.difficulty)
        if set_key not in c["sets"]:
            c["sets"][set_key] = load_table1_problem_set(trial.robot, trial.difficulty,
                                                         c["problem_dir"])
        model = None
        if trial.method == "scbf-rrt":
            if trial.robot not in c["models"]:
                from cbfinc.experiments.methods import load_cbf_model

                c["models"][trial.robot] = load_cbf_model(trial.robot)
            model = c["models"][trial.robot]
        problem = c["sets"][set_key][trial.index]
        digest_key = (*set_key, trial.index)
        if digest_key not in c["digests"]:
            c["digests"][digest_key] = problem_hash(problem)
        return run_trial(trial, problem, c["robots"][trial.robot], validator=c["validator"],
                         cbf_model=model, model_hash=c["model_hashes"].get(trial.robot),
                         git_rev=c["git_rev"], problem_digest=c["digests"][digest_key])
    except CbfincError as exc:
        raise type(exc)(f"trial {trial.robot}/{trial.difficulty}#{trial.index} "
                        f"{trial.method} seed {trial.seed}: {exc}") from None


# ---------------------------------------------------------------------------------- rows file
def read_rows(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The rows of a ``rows.jsonl`` file, in file order ([] if it does not exist).

    A last line without its newline (a write cut short) is ignored; a duplicated trial keeps
    its first row.

    Raises:
        FileFormatError: a complete line is not a Table I row.
    """
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    lines = data.split(b"\n")
    lines = lines[:-1]  # the piece after the last newline is empty or torn
    rows, seen = [], set()
    for lineno, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            row = json.loads(raw)
        except ValueError:
            raise FileFormatError(f"{path}: line {lineno}: not valid JSON") from None
        if not isinstance(row, dict) or row.get("format") != ROW_FORMAT:
            raise FileFormatError(f"{path}: line {lineno}: not a {ROW_FORMAT} row")
        try:
            key = trial_key(row)
        except (KeyError, TypeError, ValueError):
            raise FileFormatError(f"{path}: line {lineno}: row lacks a trial field") from None
        if key not in seen:
            seen.add(key)
            rows.append(row)
    return rows


def _open_rows(path: Path):
    """Open ``path`` for appending, first cutting a torn last line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        with open(path, "rb+") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):
                fh.truncate(data.rfind(b"\n") + 1)
                fh.flush()
                os.fsync(fh.fileno())
    return open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed by the caller


def _check_resume(path: Path, rows: Sequence[Mapping[str, Any]], settings: Table1Settings,
                  sets: Mapping[tuple[str, str], ProblemSet],
                  model_hashes: Mapping[str, str]) -> None:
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
        if row["method"] == "scbf-rrt" and row["robot"] in model_hashes \
                and row.get("model_hash") != model_hashes[row["robot"]]:
            raise FileFormatError(f"{what} used another sCBF model (hash "
                                  f"{row.get('model_hash')}, now {model_hashes[row['robot']]})"
                                  f"{hint}")


@dataclass(frozen=True)
class Table1Run:
    """What :func:`run_table1` did.

    Attributes:
        rows: every row of ``rows.jsonl`` after the run (old and new, file order).
        n_trials: trials of the settings; n_skipped: of those, already in the file;
        n_new: rows added now; wall_time: [s]; path: the rows file.
    """

    rows: list[dict[str, Any]]
    n_trials: int
    n_skipped: int
    n_new: int
    wall_time: float
    path: Path
    set_sizes: dict[str, int] = field(default_factory=dict)


def run_table1(settings: Table1Settings, out_dir: str | os.PathLike, progress: bool = True
               ) -> Table1Run:
    """Run every trial of ``settings`` not yet in ``out_dir/rows.jsonl``, appending its row.

    Raises:
        InvalidInputError: a needed sCBF model is missing.
        FileFormatError: a problem set is missing or malformed, or the rows file holds rows
            of another validator, problem or model.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    out = Path(out_dir)
    path = out / ROWS_FILE
    model_hashes = check_models(settings)
    sets = {(r, d): load_table1_problem_set(r, d, settings.problem_dir)
            for r in settings.robots for d in settings.difficulties}
    sizes = {k: len(ps) if settings.limit is None else min(len(ps), int(settings.limit))
             for k, ps in sets.items()}
    trials = order_trials(settings, sizes)
    rows = read_rows(path)
    _check_resume(path, rows, settings, sets, model_hashes)
    done = {trial_key(r) for r in rows}
    todo = [t for t in trials if t not in done]
    git_rev = git_revision()
    init_args = (settings.problem_dir, settings.validator, git_rev, dict(model_hashes))
    workers = min(int(settings.workers), max(1, len(todo)))
    fh = _open_rows(path)
    bar = tqdm(total=len(trials), initial=len(trials) - len(todo), desc="table1 trials",
               disable=not progress, dynamic_ncols=True, smoothing=0.05)
    pool = None
    n_new = 0
    try:
        if workers > 1 and todo:
            pool = _spawn_pool(workers, init_args)
            results: Iterable[dict[str, Any]] = pool.imap_unordered(_run_cached, todo,
                                                                    chunksize=1)
        else:
            _init_worker(*init_args)
            results = (_run_cached(t) for t in todo)
        for row in results:
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
            rows.append(row)
            n_new += 1
            bar.update(1)
    finally:
        bar.close()
        fh.close()
        if pool is not None:
            pool.terminate()
            pool.join()
    return Table1Run(rows=rows, n_trials=len(trials), n_skipped=len(trials) - len(todo),
                     n_new=n_new, wall_time=time.perf_counter() - t0, path=path,
                     set_sizes={f"{r}_{d}": n for (r, d), n in sizes.items()})


def _spawn_pool(workers: int, init_args: tuple):
    """A spawn pool whose workers use one BLAS/OpenMP thread each (no oversubscription)."""
    keys = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {k: os.environ.get(k) for k in keys}
    try:
        for k in keys:
            os.environ.setdefault(k, "1")
        return mp.get_context("spawn").Pool(workers, initializer=_init_worker,
                                            initargs=init_args)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# ---------------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class Table1Cell:
    """One robot x difficulty x method entry (seed means, then problem means).

    Attributes:
        sr: success rate [%]; explored_nodes: mean explored nodes (failures included);
        planning_time_100 / online_time_100: mean per-trial time x 100 [s] (the paper's
        "summed over 100 testing cases"); wall_time_100: the same for the wall time;
        path_duration: mean duration of the solved paths [s] (None: none solved);
        n_problems, n_seeds: what the means cover; paper_*: Table I (None if not in it).
    """

    robot: str
    difficulty: str
    method: str
    n_problems: int
    n_seeds: int
    sr: float
    explored_nodes: float
    planning_time_100: float
    online_time_100: float
    wall_time_100: float
    path_duration: float | None
    paper_sr: float | None
    paper_explored_nodes: float | None
    paper_planning_time_100: float | None


@dataclass(frozen=True)
class Table1Comparison:
    """Candidate vs baseline on one robot x difficulty (the same paired problems).

    Attributes:
        sr_diff: SR(candidate) - SR(baseline) [points]; sr_diff_ci95: normal 95 % interval
            of that difference over the paired per-problem differences;
        nodes_change_pct: 100 (nodes_c / nodes_b - 1) [%];
        planning_time_ratio: planning time candidate / baseline; paper_*: the same from
        Table I (None when the paper has no such pair).
    """

    robot: str
    difficulty: str
    baseline: str
    candidate: str
    n_problems: int
    sr_diff: float
    sr_diff_ci95: tuple[float, float]
    nodes_change_pct: float | None
    planning_time_ratio: float | None
    paper_sr_diff: float | None
    paper_nodes_change_pct: float | None
    paper_planning_time_ratio: float | None


@dataclass(frozen=True)
class Table1Summary:
    """The summarised table: cells, and candidate-vs-baseline comparisons."""

    cells: tuple[Table1Cell, ...]
    comparisons: tuple[Table1Comparison, ...]

    def cell(self, robot: str, difficulty: str, method: str) -> Table1Cell | None:
        """The cell of (robot, difficulty, method), or None."""
        for c in self.cells:
            if (c.robot, c.difficulty, c.method) == (robot, difficulty, method):
                return c
        return None


def _ordered(values: Iterable[str], order: Sequence[str]) -> list[str]:
    vals = set(values)
    return [v for v in order if v in vals] + sorted(vals - set(order))


def summarise(rows: Iterable[Mapping[str, Any]], *, baseline: str = "rrt",
              candidate: str = "scbf-rrt") -> Table1Summary:
    """Per robot x difficulty x method means, as the paper averages (seeds, then problems).

    Within a robot x difficulty, the methods and seeds are those its rows hold, and only the
    problems for which every method x seed has a row are included, so every method is
    compared on the same problems. Comparisons ``candidate`` vs ``baseline`` are made where
    both methods are present.
    """
    groups: dict[tuple[str, str], dict[Trial, Mapping[str, Any]]] = {}
    for row in rows:
        key = trial_key(row)
        groups.setdefault((key.robot, key.difficulty), {}).setdefault(key, row)
    cells, comps = [], []
    robots = _ordered({r for r, _ in groups}, _ROBOT_ORDER)
    for robot in robots:
        for difficulty in _ordered({d for r, d in groups if r == robot}, DIFFICULTIES):
            g = groups[(robot, difficulty)]
            methods = _ordered({k.method for k in g}, TABLE1_METHODS)
            seeds = sorted({k.seed for k in g})
            indices = sorted({k.index for k in g})
            complete = [i for i in indices
                        if all(Trial(robot, difficulty, i, m, s) in g
                               for m in methods for s in seeds)]
            if not complete:
                continue
            by_method: dict[str, dict[str, np.ndarray]] = {}
            for m in methods:
                pp = {k: np.array([np.mean([float(g[Trial(robot, difficulty, i, m, s)][k])
                                            for s in seeds]) for i in complete])
                      for k in ("success", "explored_nodes", "planning_time", "online_time",
                                "wall_time")}
                by_method[m] = pp
                durations = [g[Trial(robot, difficulty, i, m, s)]["path_duration"]
                             for i in complete for s in seeds]
                durations = [d for d in durations if d is not None]
                paper = PAPER_TABLE1.get((robot, difficulty, m))
                cells.append(Table1Cell(
                    robot=robot, difficulty=difficulty, method=m, n_problems=len(complete),
                    n_seeds=len(seeds), sr=100.0 * float(pp["success"].mean()),
                    explored_nodes=float(pp["explored_nodes"].mean()),
                    planning_time_100=100.0 * float(pp["planning_time"].mean()),
                    online_time_100=100.0 * float(pp["online_time"].mean()),
                    wall_time_100=100.0 * float(pp["wall_time"].mean()),
                    path_duration=float(np.mean(durations)) if durations else None,
                    paper_sr=paper[0] if paper else None,
                    paper_explored_nodes=paper[1] if paper else None,
                    paper_planning_time_100=paper[2] if paper else None,
                ))
            if baseline in by_method and candidate in by_method and baseline != candidate:
                b, c = by_method[baseline], by_method[candidate]
                d = 100.0 * (c["success"] - b["success"])
                half = 1.96 * float(d.std(ddof=1)) / math.sqrt(len(d)) if len(d) > 1 \
                    else math.inf
                pb = PAPER_TABLE1.get((robot, difficulty, baseline))
                pc = PAPER_TABLE1.get((robot, difficulty, candidate))
                comps.append(Table1Comparison(
                    robot=robot, difficulty=difficulty, baseline=baseline, candidate=candidate,
                    n_problems=len(complete), sr_diff=float(d.mean()),
                    sr_diff_ci95=(float(d.mean()) - half, float(d.mean()) + half),
                    nodes_change_pct=_change_pct(c["explored_nodes"].mean(),
                                                 b["explored_nodes"].mean()),
                    planning_time_ratio=_ratio(c["planning_time"].mean(),
                                               b["planning_time"].mean()),
                    paper_sr_diff=round(pc[0] - pb[0], 6) if pb and pc else None,
                    paper_nodes_change_pct=_change_pct(pc[1], pb[1]) if pb and pc else None,
                    paper_planning_time_ratio=_ratio(pc[2], pb[2]) if pb and pc else None,
                ))
    return Table1Summary(tuple(cells), tuple(comps))


def _ratio(a: float, b: float) -> float | None:
    return float(a) / float(b) if b > 0 else None


def _change_pct(a: float, b: float) -> float | None:
    r = _ratio(a, b)
    return None if r is None else 100.0 * (r - 1.0)


# ---------------------------------------------------------------------------------- report
def _fmt(v: float | None, digits: int = 1, signed: bool = False) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


def format_markdown(summary: Table1Summary, rows: Sequence[Mapping[str, Any]] = ()) -> str:
    """The Markdown report: our numbers beside the paper's Table I, then the comparisons."""
    lines = ["# Table I (state-based): our run vs the paper", ""]
    if rows:
        revs = sorted({str(r.get("git_rev")) for r in rows})
        validators = sorted({str(r.get("validator")) for r in rows})
        limits = sorted({f"{r['robot']} {r.get('max_explored')}" for r in rows})
        lines += [f"{len(rows)} trial rows; validator {', '.join(validators)}; exploration "
                  f"limit {', '.join(limits)}; git {', '.join(revs)}.", ""]
    lines += [
        "Means over seeds, then over problems; only problems where every method x seed "
        "finished are counted (paired). Explored nodes: extension attempts, failures count "
        "their whole budget. Times: mean per-trial time x 100 (the paper's \"summed over 100 "
        "testing cases\"), machine-dependent. Paper values in parentheses. Success is the "
        "paper's test: a node within 0.2 rad of the goal and safe at 2 cm (`cbfinc plan` "
        "finishes at the exact goal instead).",
        "",
        "| robot | difficulty | method | problems x seeds | SR % (paper) | explored nodes "
        "(paper) | planning s / 100 (paper) | online s / 100 | mean path duration s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary.cells:
        lines.append(
            f"| {c.robot} | {c.difficulty} | {_METHOD_LABEL.get(c.method, c.method)} | "
            f"{c.n_problems} x {c.n_seeds} | {_fmt(c.sr)} ({_fmt(c.paper_sr)}) | "
            f"{_fmt(c.explored_nodes)} ({_fmt(c.paper_explored_nodes)}) | "
            f"{_fmt(c.planning_time_100)} ({_fmt(c.paper_planning_time_100)}) | "
            f"{_fmt(c.online_time_100)} | {_fmt(c.path_duration, 2)} |"
        )
    if summary.comparisons:
        lines += [
            "",
            "## Candidate vs baseline (same problems)",
            "",
            "| robot | difficulty | candidate vs baseline | problems | SR diff points "
            "(paper) | 95 % CI | explored-nodes change % (paper) | planning-time ratio "
            "(paper) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for k in summary.comparisons:
            lo, hi = k.sr_diff_ci95
            lines.append(
                f"| {k.robot} | {k.difficulty} | {k.candidate} vs {k.baseline} | "
                f"{k.n_problems} | {_fmt(k.sr_diff, signed=True)} "
                f"({_fmt(k.paper_sr_diff, signed=True)}) | "
                f"[{_fmt(lo, signed=True)}, {_fmt(hi, signed=True)}] | "
                f"{_fmt(k.nodes_change_pct, signed=True)} "
                f"({_fmt(k.paper_nodes_change_pct, signed=True)}) | "
                f"{_fmt(k.planning_time_ratio, 2)} ({_fmt(k.paper_planning_time_ratio, 2)}) |"
            )
    return "\n".join(lines) + "\n"


def format_csv(summary: Table1Summary) -> str:
    """One CSV line per cell (the :class:`Table1Cell` fields)."""
    buf = io.StringIO()
    names = list(Table1Cell.__dataclass_fields__)
    w = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    w.writeheader()
    for c in summary.cells:
        w.writerow({k: ("" if v is None else v) for k, v in asdict(c).items()})
    return buf.getvalue()


def plot_table1(summary: Table1Summary):
    """Grouped bars of SR and explored nodes per robot/difficulty and method (paper: marks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys((c.robot, c.difficulty) for c in summary.cells))
    methods = _ordered({c.method for c in summary.cells}, TABLE1_METHODS)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(groups))
    for ax, attr, paper_attr, label in (
        (axes[0], "sr", "paper_sr", "success rate (%)"),
        (axes[1], "explored_nodes", "paper_explored_nodes", "mean explored nodes"),
    ):
        for j, m in enumerate(methods):
            vals, paper = [], []
            for r, d in groups:
                c = summary.cell(r, d, m)
                vals.append(getattr(c, attr) if c else np.nan)
                paper.append(getattr(c, paper_attr) if c and getattr(c, paper_attr) is not None
                             else np.nan)
            xs = x - 0.4 + width * (j + 0.5)
            ax.bar(xs, vals, width * 0.9, label=f"{_METHOD_LABEL.get(m, m)} (ours)",
                   color=f"C{j}")
            if not np.all(np.isnan(paper)):
                ax.plot(xs, paper, "k_", markersize=18, markeredgewidth=2.5,
                        label="paper" if j == 0 else None)
        ax.set_xticks(x, [f"{r}\n{d}" for r, d in groups])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylim(0, 105)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9)
    ns = sorted({(c.n_problems, c.n_seeds) for c in summary.cells})
    fig.suptitle("Table I: ours (bars) vs paper (black marks); problems x seeds: "
                 + ", ".join(f"{a}x{b}" for a, b in ns))
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def _atomic_write_text(path: Path, text: str) -> None:
    with atomic_output(path, text=True) as fh:
        fh.write(text)


def write_report(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike
                 ) -> dict[str, Path]:
    """Write ``table1.md``, ``table1.csv`` and ``table1.png`` (atomically) into ``out_dir``.

    Returns the paths by kind (``md``, ``csv``, ``png``).

    Raises:
        InvalidInputError: no problem has every method x seed finished yet.
    """
    from cbfinc.experiments.viz import save_figure

    summary = summarise(rows)
    if not summary.cells:
        raise InvalidInputError(
            "no problem has a row for every method x seed yet: nothing to report"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / "table1.md", "csv": out / "table1.csv", "png": out / "table1.png"}
    _atomic_write_text(paths["md"], format_markdown(summary, list(rows)))
    _atomic_write_text(paths["csv"], format_csv(summary))
    save_figure(plot_table1(summary), paths["png"])
    return paths
