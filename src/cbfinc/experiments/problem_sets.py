"""Generate and grade the easy / hard planning problem sets (``cbfinc.problems`` v1 files).

A *candidate* with index i is drawn entirely from ``numpy.random.default_rng(base_seed + i)``:
a :func:`cbfinc.scene.test_scene`, then a start and a goal uniform within the joint limits, each
safe (scene clearance >= ``clearance`` m, no self-collision), at least ``min_separation`` rad
apart (Euclidean). BIT* (:func:`cbfinc.planning.bitstar.solve_bitstar`, seeded with the same
seed) then grades it: ``effort`` = validity checks until its first solution. A candidate's record
depends only on its index, never on the process that graded it or on what ran before, so the
generation can run in parallel and resume after an interruption.

Classes (thresholds ``E1 = easy_below``, ``E2 = hard_max``, per robot, in
:data:`DEFAULT_THRESHOLDS`):

* ``easy``: solved, dense-valid path, effort < E1;
* ``hard``: solved, dense-valid path, E1 <= effort <= E2;
* dropped: effort > E2 (``too_hard``), unsolved within the budget, a BIT* path that the dense
  re-check rejects (``dense_invalid``), or no safe start / goal found in the scene.

Every graded candidate is appended to a JSONL checkpoint as soon as it is done; a rerun reads it
and grades only the missing indices. The generation stops once the lowest indices hold both
quotas: the sets are the first ``n_easy`` easy and first ``n_hard`` hard candidates by index, so
the result does not depend on timing or on the number of workers.

Command line (see docs/problems.md)::

    python -m cbfinc.experiments.problem_sets --robot panda --workers 1 \\
        --out src/cbfinc/data/problems
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing as mp
import os
import shlex
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc.errors import CbfincError, FileFormatError, InvalidInputError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
from cbfinc.planning.problem import Problem, ProblemSet, save_problem_set
from cbfinc.scene import scene_from_dict, scene_to_dict, test_scene

CHECKPOINT_FORMAT = "cbfinc.problem_candidates"

#: Per-robot effort thresholds (E1, E2): easy = effort < E1, hard = E1 <= effort <= E2.
#: E1 is about the 55th percentile of the solved candidates' effort in a pilot (the first 150
#: Panda / 1000 Magician candidates of seed 0), E2 the check budget; see docs/problems.md.
DEFAULT_THRESHOLDS: dict[str, tuple[int, int]] = {
    "panda": (600, 6000),
    "magician": (150, 3000),
}

#: Per-robot BIT* check budget used for generation (must be >= E2).
DEFAULT_MAX_CHECKS: dict[str, int] = {"panda": 6000, "magician": 3000}

STATUSES = ("solved", "unsolved", "dense_invalid", "no_safe_start", "no_safe_goal")


@dataclass(frozen=True)
class GenerationSettings:
    """How candidates are drawn and graded (everything that determines a candidate's record).

    Attributes:
        robot: robot name for :func:`cbfinc.robots.load_robot`.
        clearance: minimum scene clearance of start and goal [m] (FACTS: r_thres = 0.05).
        min_separation: minimum Euclidean joint-space distance from start to goal [rad].
        max_sample_attempts: draws allowed for the start, then for the goal, before the
            candidate is dropped (``no_safe_start`` / ``no_safe_goal``).
        n_boxes: boxes per test scene.
        bitstar: the grading planner's settings (its ``seed`` is replaced per candidate).
    """

    robot: str
    clearance: float = 0.05
    min_separation: float = 0.7
    max_sample_attempts: int = 200
    n_boxes: int = 8
    bitstar: BitStarSettings = field(default_factory=BitStarSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.robot, str) or not self.robot:
            raise InvalidInputError(f"robot: must be a robot name, got {self.robot!r}")
        for name in ("clearance", "min_separation"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"{name}: must be a finite number >= 0, got {v!r}")
        for name in ("max_sample_attempts", "n_boxes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidInputError(f"{name}: must be an integer >= 1, got {v!r}")
        if not isinstance(self.bitstar, BitStarSettings):
            raise InvalidInputError(
                f"bitstar: must be a BitStarSettings, got {type(self.bitstar).__name__}"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible form (the BIT* seed is omitted: it is the candidate's seed)."""
        d = dataclasses.asdict(self)
        d["bitstar"].pop("seed")
        return d


@dataclass(frozen=True)
class Thresholds:
    """Effort thresholds of the easy / hard split.

    Attributes:
        easy_below: E1; easy = effort < E1.
        hard_max: E2; hard = E1 <= effort <= E2; above E2 the candidate is dropped.
    """

    easy_below: int
    hard_max: int

    def __post_init__(self) -> None:
        for name in ("easy_below", "hard_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise InvalidInputError(f"{name}: must be an integer >= 1, got {v!r}")
        if self.hard_max < self.easy_below:
            raise InvalidInputError(
                f"hard_max: must be >= easy_below ({self.easy_below}), got {self.hard_max}"
            )

    def classify(self, record: dict[str, Any]) -> str:
        """``easy``, ``hard``, ``too_hard`` or the record's failure status."""
        if record["status"] != "solved":
            return record["status"]
        e = record["effort"]
        if e < self.easy_below:
            return "easy"
        return "hard" if e <= self.hard_max else "too_hard"


# ------------------------------------------------------------------------------------ grading
def _load_robot(name: str):
    from cbfinc.robots import load_robot

    return load_robot(name)


def _sample_safe(robot, world: CollisionWorld, rng: np.random.Generator, clearance: float,
                 attempts: int, away_from: np.ndarray | None = None,
                 min_separation: float = 0.0) -> np.ndarray | None:
    """A uniform configuration with clearance >= ``clearance`` and no self-collision (and at
    least ``min_separation`` rad from ``away_from``), or None after ``attempts`` draws."""
    for _ in range(attempts):
        q = robot.sample_uniform(rng)
        if away_from is not None and float(np.linalg.norm(q - away_from)) < min_separation:
            continue
        if not world.in_collision(q, margin=clearance):
            return q
    return None


def grade_candidate(robot, settings: GenerationSettings, index: int, base_seed: int
                    ) -> dict[str, Any]:
    """Draw and grade candidate ``index``; return its JSON-compatible record.

    Record keys: ``index``, ``seed``, ``status`` (one of :data:`STATUSES`), ``effort`` (BIT*
    checks to the first solution, None unless solved), ``checks`` (checks made), ``stopped_by``,
    ``path_length`` [rad], ``waypoints``, ``bitstar_time_s``, ``time_s`` (whole candidate [s]),
    ``start``, ``goal`` ((n,) lists or None) and ``scene`` (``cbfinc.scene`` v1 dict).
    """
    t0 = time.perf_counter()
    seed = int(base_seed) + int(index)
    rng = np.random.default_rng(seed)
    scene = test_scene(rng, n_boxes=settings.n_boxes)
    world = CollisionWorld(robot, scene)
    rec: dict[str, Any] = {
        "index": int(index), "seed": seed, "status": None, "effort": None, "checks": 0,
        "stopped_by": None, "path_length": None, "waypoints": None, "bitstar_time_s": None,
        "start": None, "goal": None, "scene": scene_to_dict(scene),
    }
    start = _sample_safe(robot, world, rng, settings.clearance, settings.max_sample_attempts)
    if start is None:
        rec["status"] = "no_safe_start"
    else:
        rec["start"] = start.tolist()
        goal = _sample_safe(robot, world, rng, settings.clearance, settings.max_sample_attempts,
                            start, settings.min_separation)
        if goal is None:
            rec["status"] = "no_safe_goal"
        else:
            rec["goal"] = goal.tolist()
            bs = dataclasses.replace(settings.bitstar, seed=seed % (2**31 - 2))
            res = solve_bitstar(robot, world, start, goal, bs)
            rec.update(checks=res.collision_checks, stopped_by=res.stop_reason,
                       bitstar_time_s=round(res.wall_time, 6))
            if not res.success:
                rec["status"] = "unsolved"
            else:
                rec.update(path_length=res.path.length, waypoints=len(res.path))
                rec["status"] = "solved" if res.dense_valid else "dense_invalid"
                rec["effort"] = res.collision_checks
    rec["time_s"] = round(time.perf_counter() - t0, 6)
    return rec


_WORKER: dict[str, Any] = {}


def _init_worker(settings: GenerationSettings) -> None:
    _WORKER["robot"] = _load_robot(settings.robot)
    _WORKER["settings"] = settings


def _grade_in_worker(args: tuple[int, int]) -> dict[str, Any]:
    index, base_seed = args
    return grade_candidate(_WORKER["robot"], _WORKER["settings"], index, base_seed)


# --------------------------------------------------------------------------------- checkpoint
def _checkpoint_header(settings: GenerationSettings, base_seed: int) -> dict[str, Any]:
    return {"format": CHECKPOINT_FORMAT, "version": 1, "base_seed": int(base_seed),
            "settings": settings.to_dict()}


def read_checkpoint(path: Path, settings: GenerationSettings | None = None,
                    base_seed: int | None = None) -> dict[int, dict[str, Any]]:
    """Records of a JSONL checkpoint by index (a torn last line is ignored; duplicates keep the
    first). With ``settings`` and ``base_seed`` the header must match them.

    Raises:
        FileFormatError: not a checkpoint, or one made with other settings or another seed.
    """
    records: dict[int, dict[str, Any]] = {}
    if not path.exists():
        return records
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().split("\n")
    if not lines or not lines[0].strip():
        return records
    try:
        header = json.loads(lines[0])
    except ValueError:
        raise FileFormatError(f"{path}: line 1: not a JSON checkpoint header") from None
    if not isinstance(header, dict) or header.get("format") != CHECKPOINT_FORMAT:
        raise FileFormatError(f"{path}: line 1: format must be {CHECKPOINT_FORMAT!r}")
    if settings is not None and base_seed is not None:
        expected = json.loads(json.dumps(_checkpoint_header(settings, base_seed)))
        for key in ("base_seed", "settings"):
            if header.get(key) != expected[key]:
                raise FileFormatError(
                    f"{path}: header field '{key}' differs from this run's ({header.get(key)} "
                    f"vs {expected[key]}); use another --checkpoint or the same settings"
                )
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            if lineno == len(lines) or lineno == len(lines) - 1:
                continue  # torn last line of an interrupted run
            raise FileFormatError(f"{path}: line {lineno}: not valid JSON") from None
        idx = rec.get("index") if isinstance(rec, dict) else None
        if not isinstance(idx, int) or rec.get("status") not in STATUSES:
            raise FileFormatError(f"{path}: line {lineno}: not a candidate record")
        records.setdefault(idx, rec)
    return records


def _open_checkpoint(path: Path, settings: GenerationSettings, base_seed: int):
    path.parent.mkdir(parents=True, exist_ok=True)
    fresh = not path.exists() or path.stat().st_size == 0
    if not fresh:
        with open(path, "rb+") as fh:  # drop a torn last line before appending
            data = fh.read()
            if data and not data.endswith(b"\n"):
                cut = data.rfind(b"\n") + 1
                fh.truncate(cut)
    fh = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed by the caller
    if fresh:
        fh.write(json.dumps(_checkpoint_header(settings, base_seed)) + "\n")
        fh.flush()
    return fh


# --------------------------------------------------------------------------------- selection
def _select(records: dict[int, dict[str, Any]], thresholds: Thresholds, n_easy: int,
            n_hard: int) -> tuple[int | None, dict[str, list[int]]]:
    """(cutoff, indices by class) over the contiguous prefix of graded indices.

    cutoff is the smallest m such that indices [0, m) are all graded and hold n_easy easy and
    n_hard hard candidates (None when not reached yet); classes list indices below it.
    """
    by_class: dict[str, list[int]] = {}
    i = 0
    cutoff = None
    while i in records:
        c = thresholds.classify(records[i])
        by_class.setdefault(c, []).append(i)
        i += 1
        if len(by_class.get("easy", [])) >= n_easy and len(by_class.get("hard", [])) >= n_hard:
            cutoff = i
            break
    return cutoff, by_class


def _to_problem(rec: dict[str, Any], robot: str, difficulty: str) -> Problem:
    return Problem(
        robot=robot, scene=scene_from_dict(rec["scene"]), start=np.array(rec["start"]),
        goal=np.array(rec["goal"]), problem_id=f"{robot}-{difficulty}-{rec['index']:06d}",
        effort=int(rec["effort"]), difficulty=difficulty, seed=int(rec["seed"]),
    )


def effort_summary(records: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Counts by status and quantiles of the effort of solved candidates."""
    recs = list(records)
    counts: dict[str, int] = {}
    for r in recs:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    eff = np.array([r["effort"] for r in recs if r["status"] == "solved"], dtype=float)
    qs = (0.1, 0.25, 0.5, 0.75, 0.9, 0.95)
    out: dict[str, Any] = {"candidates": len(recs), "by_status": counts}
    if len(eff):
        out["effort_quantiles"] = {str(q): float(np.quantile(eff, q)) for q in qs}
        out["effort_min"] = int(eff.min())
        out["effort_max"] = int(eff.max())
    out["mean_time_s"] = float(np.mean([r["time_s"] for r in recs])) if recs else None
    return out


# ---------------------------------------------------------------------------------- the plot
def plot_effort(records: Iterable[dict[str, Any]], thresholds: Thresholds, robot: str,
                path: str | os.PathLike[str], counts: dict[str, int] | None = None) -> Path:
    """Histogram of log10(effort) of the solved candidates with the E1 / E2 cut lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eff = np.array([r["effort"] for r in records if r["status"] == "solved"], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(eff):
        lo, hi = np.log10(max(eff.min(), 1.0)), np.log10(eff.max())
        bins = np.linspace(lo, hi + 1e-9, 50)
        ax.hist(np.log10(eff), bins=bins, color="0.6", edgecolor="0.3")
    e1, e2 = np.log10(thresholds.easy_below), np.log10(thresholds.hard_max)
    ax.axvline(e1, color="tab:blue", ls="--", label=f"E1 = {thresholds.easy_below}")
    ax.axvline(e2, color="tab:red", ls="--", label=f"E2 = {thresholds.hard_max}")
    c = counts or {}
    n_easy = c.get("easy", int(np.sum(eff < thresholds.easy_below)))
    n_hard = c.get("hard", int(np.sum((eff >= thresholds.easy_below)
                                      & (eff <= thresholds.hard_max))))
    n_too = c.get("too_hard", int(np.sum(eff > thresholds.hard_max)))
    ax.set_title(f"{robot}: BIT* effort of {len(eff)} solved candidates "
                 f"(easy {n_easy}, hard {n_hard}, above E2 {n_too})", fontsize=10)
    ax.set_xlabel("log10(validity checks to first solution)")
    ax.set_ylabel("candidates")
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------- generation
def _default_checkpoint(robot: str) -> Path:
    return Path("runs") / "problems" / f"{robot}_candidates.jsonl"


def grade_range(settings: GenerationSettings, indices: Sequence[int], base_seed: int,
                checkpoint: Path, workers: int = 1, progress: bool = True,
                stop=None, desc: str = "candidates", known_total: bool = True
                ) -> dict[int, dict[str, Any]]:
    """Grade ``indices`` (skipping those already in ``checkpoint``), appending each record.

    ``stop(records, bar)`` is called after each block; when it returns True grading ends
    early (``known_total=False`` hides the bar's meaningless total and ETA in that case).
    Returns all checkpoint records (old and new) by index.
    """
    from tqdm import tqdm

    records = read_checkpoint(checkpoint, settings, base_seed)
    todo = [i for i in indices if i not in records]
    fh = _open_checkpoint(checkpoint, settings, base_seed)
    bar = tqdm(total=len(todo) if known_total else None, desc=desc, disable=not progress,
               dynamic_ncols=True)
    block = max(16, 8 * workers)
    pool = None
    try:
        if workers > 1:
            pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker,
                                                initargs=(settings,))
        else:
            _init_worker(settings)
        for b0 in range(0, len(todo), block):
            chunk = todo[b0:b0 + block]
            if pool is None:
                results: Iterable[dict[str, Any]] = (
                    _grade_in_worker((i, base_seed)) for i in chunk)
            else:
                results = pool.imap_unordered(_grade_in_worker, [(i, base_seed) for i in chunk])
            for rec in results:
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                records[rec["index"]] = rec
                bar.update(1)
            if stop is not None and stop(records, bar):
                break
    finally:
        bar.close()
        fh.close()
        if pool is not None:
            pool.terminate()
            pool.join()
    return records


def generate_problem_sets(
    robot: str,
    n_easy: int = 1000,
    n_hard: int = 1000,
    workers: int = 2,
    out_dir: str | os.PathLike[str] = "src/cbfinc/data/problems",
    seed: int = 0,
    *,
    thresholds: Thresholds | None = None,
    settings: GenerationSettings | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    max_candidates: int = 1_000_000,
    figure: str | os.PathLike[str] | None = None,
    progress: bool = True,
    command: str | None = None,
) -> dict[str, ProblemSet]:
    """Generate, grade and save the easy and hard sets of ``robot``.

    Args:
        robot: robot name.
        n_easy, n_hard: quotas (the first ones by candidate index are kept).
        workers: processes grading candidates (1: in this process; more: a spawn pool).
        out_dir: where ``{robot}_easy.npz`` and ``{robot}_hard.npz`` are written.
        seed: base seed; candidate i uses ``seed + i``.
        thresholds: the split (default :data:`DEFAULT_THRESHOLDS` of the robot).
        settings: candidate settings (default: ``GenerationSettings(robot)`` with the robot's
            :data:`DEFAULT_MAX_CHECKS`).
        checkpoint: the JSONL checkpoint (default ``runs/problems/{robot}_candidates.jsonl``).
        max_candidates: give up (InvalidInputError) if the quotas are not met by then.
        figure: effort histogram path (default ``docs/figures/problem_effort_{robot}.png``;
            pass ``""`` for none).
        progress: show a tqdm bar.
        command: the command line recorded in the metadata.

    Returns:
        ``{"easy": ProblemSet, "hard": ProblemSet}``.
    """
    for name, v in (("n_easy", n_easy), ("n_hard", n_hard), ("workers", workers),
                    ("seed", seed), ("max_candidates", max_candidates)):
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "workers" else 0):
            raise InvalidInputError(f"{name}: must be a non-negative integer, got {v!r}")
    if thresholds is None:
        if robot not in DEFAULT_THRESHOLDS:
            raise InvalidInputError(
                f"thresholds: no default for robot {robot!r}; pass Thresholds(E1, E2) "
                f"(defaults exist for {', '.join(sorted(DEFAULT_THRESHOLDS))})"
            )
        thresholds = Thresholds(*DEFAULT_THRESHOLDS[robot])
    if settings is None:
        mc = DEFAULT_MAX_CHECKS.get(robot, BitStarSettings().max_checks)
        settings = GenerationSettings(robot, bitstar=BitStarSettings(max_checks=mc))
    if settings.robot != robot:
        raise InvalidInputError(f"settings.robot: {settings.robot!r} differs from {robot!r}")
    if settings.bitstar.max_checks < thresholds.hard_max:
        raise InvalidInputError(
            f"settings.bitstar.max_checks: {settings.bitstar.max_checks} is below hard_max "
            f"({thresholds.hard_max}); hard problems could never be found"
        )
    ckpt = Path(checkpoint) if checkpoint is not None else _default_checkpoint(robot)
    t0 = time.perf_counter()

    def done(records, bar) -> bool:
        cutoff, by_class = _select(records, thresholds, n_easy, n_hard)
        bar.set_postfix(easy=len(by_class.get("easy", [])), hard=len(by_class.get("hard", [])))
        return cutoff is not None

    records = read_checkpoint(ckpt, settings, seed)
    cutoff, _ = _select(records, thresholds, n_easy, n_hard)
    if cutoff is None:
        records = grade_range(settings, range(max_candidates), seed, ckpt, workers, progress,
                              stop=done, desc=f"{robot} candidates", known_total=False)
        cutoff, _ = _select(records, thresholds, n_easy, n_hard)
    if cutoff is None:
        raise InvalidInputError(
            f"max_candidates: {max_candidates} candidates did not give {n_easy} easy and "
            f"{n_hard} hard problems; widen the thresholds or raise max_candidates"
        )
    wall = time.perf_counter() - t0
    cutoff, by_class = _select(records, thresholds, n_easy, n_hard)
    graded = [records[i] for i in range(cutoff)]
    counts = {k: len(v) for k, v in sorted(by_class.items())}
    meta_common = {
        "effort": "BIT* validity-checker calls until its first solution (machine-independent)",
        "effort_thresholds": {"easy_below": thresholds.easy_below,
                              "hard_min": thresholds.easy_below,
                              "hard_max": thresholds.hard_max},
        "generator": {"scene": "cbfinc.scene.test_scene", **settings.to_dict()},
        "base_seed": int(seed),
        "candidates": {"graded": cutoff, **counts},
        "wall_time_s": round(wall, 3),
        "candidate_time_s": round(float(sum(r["time_s"] for r in graded)), 3),
        "workers": workers,
        "command": command or "python -m cbfinc.experiments.problem_sets " + shlex.join(
            ["--robot", robot, "--seed", str(seed), "--n-easy", str(n_easy),
             "--n-hard", str(n_hard)]),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    out = {}
    quotas = {"easy": n_easy, "hard": n_hard}
    for difficulty in ("easy", "hard"):
        idx = by_class.get(difficulty, [])[: quotas[difficulty]]
        problems = tuple(_to_problem(records[i], robot, difficulty) for i in idx)
        ps = ProblemSet(problems, {**meta_common, "robot": robot, "difficulty": difficulty})
        if problems:
            save_problem_set(ps, Path(out_dir) / f"{robot}_{difficulty}.npz")
        out[difficulty] = ps
    if figure is None:
        figure = Path("docs") / "figures" / f"problem_effort_{robot}.png"
    if figure:
        plot_effort(graded, thresholds, robot, figure, counts)
    return out


# ---------------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m cbfinc.experiments.problem_sets",
        description="Generate and grade the easy/hard planning problem sets of a robot.",
    )
    p.add_argument("--robot", required=True, help="robot name (panda, magician)")
    p.add_argument("--n-easy", type=int, default=1000, help="easy problems (default 1000)")
    p.add_argument("--n-hard", type=int, default=1000, help="hard problems (default 1000)")
    p.add_argument("--workers", type=int, default=2, help="grading processes (default 2)")
    p.add_argument("--out", default="src/cbfinc/data/problems", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="base seed; candidate i uses seed + i")
    p.add_argument("--easy-below", type=int, default=None, help="E1 (default: per robot)")
    p.add_argument("--hard-max", type=int, default=None, help="E2 (default: per robot)")
    p.add_argument("--max-checks", type=int, default=None,
                   help="BIT* check budget (default: per robot)")
    p.add_argument("--time-limit", type=float, default=10.0, help="BIT* time limit [s]")
    p.add_argument("--checkpoint", default=None,
                   help="JSONL checkpoint (default runs/problems/{robot}_candidates.jsonl)")
    p.add_argument("--figure", default=None,
                   help="effort histogram (default docs/figures/problem_effort_{robot}.png)")
    p.add_argument("--pilot", type=int, default=0, metavar="N",
                   help="only grade the first N candidates and print the effort distribution")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        robot = args.robot
        e1d, e2d = DEFAULT_THRESHOLDS.get(robot, (None, None))
        e1 = args.easy_below if args.easy_below is not None else e1d
        e2 = args.hard_max if args.hard_max is not None else e2d
        if e1 is None or e2 is None:
            raise InvalidInputError(f"--easy-below/--hard-max: no defaults for robot {robot!r}")
        thresholds = Thresholds(e1, e2)
        mc = args.max_checks or DEFAULT_MAX_CHECKS.get(robot, BitStarSettings().max_checks)
        settings = GenerationSettings(
            robot, bitstar=BitStarSettings(max_checks=mc, time_limit=args.time_limit))
        ckpt = Path(args.checkpoint) if args.checkpoint else _default_checkpoint(robot)
        if args.pilot:
            t0 = time.perf_counter()
            records = grade_range(settings, range(args.pilot), args.seed, ckpt, args.workers,
                                  not args.no_progress, desc=f"{robot} pilot")
            recs = [records[i] for i in range(args.pilot)]
            summary = effort_summary(recs)
            summary["wall_time_s"] = round(time.perf_counter() - t0, 2)
            summary["classes"] = {}
            for r in recs:
                c = thresholds.classify(r)
                summary["classes"][c] = summary["classes"].get(c, 0) + 1
            print(json.dumps(summary, indent=2))
            if args.figure != "":
                fig = args.figure or f"docs/figures/problem_effort_{robot}_pilot.png"
                plot_effort(recs, thresholds, robot, fig)
            return 0
        command = "python -m cbfinc.experiments.problem_sets " + shlex.join(
            sys.argv[1:] if argv is None else list(argv))
        sets = generate_problem_sets(
            robot, args.n_easy, args.n_hard, args.workers, args.out, args.seed,
            thresholds=thresholds, settings=settings, checkpoint=ckpt,
            figure=args.figure, progress=not args.no_progress, command=command,
        )
        meta = sets["easy"].meta
        print(json.dumps({"robot": robot, "easy": len(sets["easy"]), "hard": len(sets["hard"]),
                          "candidates": meta["candidates"], "wall_time_s": meta["wall_time_s"]}))
        return 0
    except CbfincError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # skip interpreter teardown: nanobind (OMPL's bindings) would print a harmless
    # "leaked instances" report at exit
    os._exit(code)
