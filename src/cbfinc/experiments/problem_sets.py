"""Generate and grade the easy / hard planning problem sets (``cbfinc.problems`` v1 files).

The structured families' sets (:mod:`.family_sets`) reuse this machinery with another draw.

A *candidate* with index i is drawn entirely from ``numpy.random.default_rng(base_seed + i)``:
a :func:`cbfinc.scene.test_scene`, then a start and a goal uniform within the joint limits, each
safe (scene clearance >= ``clearance`` m, no self-collision), at least ``min_separation`` rad
apart (Euclidean). BIT* (:func:`cbfinc.planning.bitstar.solve_bitstar`, seeded with the same
seed) then grades it: ``effort`` = validity checks until its first solution. A candidate's record
depends only on its index, never on the process that graded it or on what ran before, so the
generation can run in parallel and resume after an interruption.

Classes (thresholds ``E1 = easy_below``, ``E2 = hard_max``, per robot, in
:attr:`~cbfinc.methods.RobotProfile.effort_thresholds`; :class:`Thresholds` lives in
:mod:`.problem_candidates` with the checkpoint format):

* ``easy``: solved, dense-valid path, effort < E1;
* ``hard``: solved, dense-valid path, E1 <= effort <= E2;
* dropped: effort > E2 (``too_hard``), unsolved within the budget, a BIT* path that the dense
  re-check rejects (``dense_invalid``), or no safe start / goal found in the scene.

Candidates are graded on the executor (:mod:`.executor`: a local spawn pool or Ray). Every
graded candidate is appended to a JSONL checkpoint as soon as it is done (the checkpoint is locked
while a run writes it: ``<checkpoint>.lock``); a rerun reads it and grades only the missing
indices. The generation stops once the lowest indices hold both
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
import os
import shlex
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import CbfincError, InvalidInputError
from cbfinc.experiments.executor import ExecutorSettings, Job, run_job
from cbfinc.experiments.output_lock import OutputLock
from cbfinc.experiments.problem_candidates import (
    WHAT,
    Thresholds,
    checkpoint_header,
    effort_summary,
    plot_effort,
    read_checkpoint,
)
from cbfinc.geometry.world import CollisionWorld
from cbfinc.methods.profiles import PROFILES
from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
from cbfinc.planning.problem import Problem, ProblemSet, save_problem_set
from cbfinc.scene import scene_from_dict, scene_to_dict, test_scene


@dataclass(frozen=True)
class GenerationSettings:
    """How candidates are drawn and graded (everything that determines a candidate's record).

    Attributes:
        robot: robot name for :func:`cbfinc.robots.load_robot`.
        clearance: minimum scene clearance of start and goal [m] (FACTS: r_thres = 0.05).
        min_separation: minimum Euclidean joint-space distance from start to goal [rad].
        max_sample_attempts: draws allowed for the start, then for the goal, before the
            candidate is dropped (``no_safe_start`` / ``no_safe_goal``).
        n_boxes: boxes per test scene (unused with ``family``: a family fixes its box count).
        bitstar: the grading planner's settings (its ``seed`` is replaced per candidate).
        family: None for the random test scenes, else a scene family of
            :mod:`cbfinc.scene.families` (the candidate is drawn by
            :func:`cbfinc.experiments.family_sets.draw_family_endpoints`).
        tool_draws: with ``family``: joint draws allowed per endpoint while looking for a tool
            point in its region (each costs one forward kinematics, not a collision check;
            ``max_sample_attempts`` still bounds the collision checks).
    """

    robot: str
    clearance: float = 0.05
    min_separation: float = 0.7
    max_sample_attempts: int = 200
    n_boxes: int = 8
    bitstar: BitStarSettings = field(default_factory=BitStarSettings)
    family: str | None = None
    tool_draws: int = 20000

    def __post_init__(self) -> None:
        if not isinstance(self.robot, str) or not self.robot:
            raise InvalidInputError(f"robot: must be a robot name, got {self.robot!r}")
        for name in ("clearance", "min_separation"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"{name}: must be a finite number >= 0, got {v!r}")
        if self.family is not None:
            from cbfinc.scene.families import check_family

            check_family(self.family)
        for name in ("max_sample_attempts", "n_boxes", "tool_draws"):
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
        if self.family is None:
            # the random sets' checkpoints were written before families existed: same header
            d.pop("family")
            d.pop("tool_draws")
        else:
            d.pop("n_boxes")
        return d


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

    The scene, start and goal come from the test-scene distribution, or with
    ``settings.family`` from :func:`cbfinc.experiments.family_sets.draw_family_endpoints`
    (which may also drop the candidate as ``line_free``); the BIT* grading is the same.

    Record keys: ``index``, ``seed``, ``status`` (one of
    :data:`.problem_candidates.STATUSES`), ``effort`` (BIT* checks to the first solution, None
    unless solved), ``checks`` (checks made), ``stopped_by``, ``path_length`` [rad],
    ``waypoints``, ``bitstar_time_s``, ``time_s`` (whole candidate [s]), ``start``, ``goal``
    ((n,) lists or None) and ``scene`` (``cbfinc.scene`` v1 dict).
    """
    t0 = time.perf_counter()
    seed = int(base_seed) + int(index)
    rng = np.random.default_rng(seed)
    if settings.family is None:
        scene = test_scene(rng, n_boxes=settings.n_boxes)
        world = CollisionWorld(robot, scene)
        start = _sample_safe(robot, world, rng, settings.clearance, settings.max_sample_attempts)
        goal = None if start is None else _sample_safe(
            robot, world, rng, settings.clearance, settings.max_sample_attempts, start,
            settings.min_separation)
        failure = "no_safe_start" if start is None else ("no_safe_goal" if goal is None
                                                          else None)
    else:
        from cbfinc.experiments.family_sets import draw_family_endpoints

        scene, world, start, goal, failure = draw_family_endpoints(robot, settings, rng)
    rec: dict[str, Any] = {
        "index": int(index), "seed": seed, "status": failure, "effort": None, "checks": 0,
        "stopped_by": None, "path_length": None, "waypoints": None, "bitstar_time_s": None,
        "start": None if start is None else start.tolist(),
        "goal": None if goal is None else goal.tolist(), "scene": scene_to_dict(scene),
    }
    if failure is None:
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


# Per-worker robot and settings (set by _init_worker, read by _grade_in_worker).
_WORKER: dict[str, Any] = {}


def _init_worker(settings: GenerationSettings, base_seed: int) -> None:
    _WORKER.update(robot=_load_robot(settings.robot), settings=settings, base_seed=base_seed)


def _grade_in_worker(index: int) -> dict[str, Any]:
    return grade_candidate(_WORKER["robot"], _WORKER["settings"], index, _WORKER["base_seed"])


# --------------------------------------------------------------------------------- selection
class _Prefix:
    """Classes of the contiguous prefix of graded indices, extended as records arrive.

    ``classify`` maps a record to its class; ``quotas`` gives how many of each class are
    wanted. ``cutoff`` is the smallest m such that indices [0, m) are all graded and hold every
    quota (None until reached); ``by_class`` lists the indices below it. Extending is
    incremental, so checking the quotas after every record costs O(1) on average.
    """

    def __init__(self, classify: Callable[[dict[str, Any]], str],
                 quotas: dict[str, int]) -> None:
        self.classify, self.quotas = classify, dict(quotas)
        self.next = 0
        self.cutoff: int | None = None
        self.by_class: dict[str, list[int]] = {}

    def extend(self, records: dict[int, dict[str, Any]]) -> bool:
        """Take in the newly contiguous records; return whether the quotas are reached."""
        while self.cutoff is None and self.next in records:
            c = self.classify(records[self.next])
            self.by_class.setdefault(c, []).append(self.next)
            self.next += 1
            if all(len(self.by_class.get(k, [])) >= n for k, n in self.quotas.items()):
                self.cutoff = self.next
        return self.cutoff is not None

    def counts(self) -> dict[str, int]:
        """Candidates of each wanted class found so far (for the progress bar)."""
        return {k: len(self.by_class.get(k, [])) for k in self.quotas}


def _to_problem(rec: dict[str, Any], robot: str, difficulty: str) -> Problem:
    return Problem(
        robot=robot, scene=scene_from_dict(rec["scene"]), start=np.array(rec["start"]),
        goal=np.array(rec["goal"]), problem_id=f"{robot}-{difficulty}-{rec['index']:06d}",
        effort=int(rec["effort"]), difficulty=difficulty, seed=int(rec["seed"]),
    )


# ------------------------------------------------------------------------------- generation
def _default_checkpoint(robot: str) -> Path:
    return Path("runs") / "problems" / f"{robot}_candidates.jsonl"


def _checkpoint_lock(checkpoint: Path) -> OutputLock:
    return OutputLock(checkpoint.with_name(checkpoint.name + ".lock"))


def grade_range(settings: GenerationSettings, indices: Iterable[int], base_seed: int,
                checkpoint: Path, executor: ExecutorSettings | None = None,
                progress: bool = True, desc: str = "candidates") -> dict[int, dict[str, Any]]:
    """Grade ``indices`` (skipping those already in ``checkpoint``), appending each record.

    The checkpoint is locked (``<checkpoint>.lock``) meanwhile. Returns all checkpoint
    records (old and new) by index.
    """
    with _checkpoint_lock(checkpoint):
        return _grade(settings, list(indices), base_seed, checkpoint, executor, progress, desc)


def _grade(settings: GenerationSettings, indices: Iterable[int], base_seed: int,
           checkpoint: Path, executor: ExecutorSettings | None, progress: bool, desc: str,
           prefix: _Prefix | None = None) -> dict[int, dict[str, Any]]:
    """:func:`grade_range` without the lock; with ``prefix``, grading stops at its cutoff
    (``indices`` may then be endless and the bar shows no total)."""
    settings_dict = settings.to_dict()
    records = read_checkpoint(checkpoint, settings_dict, base_seed)
    if prefix is None:
        todo: Iterable[int] = [i for i in indices if i not in records]
        total: int | None = len(todo)  # type: ignore[arg-type]
    else:
        todo = (i for i in indices if i not in records)
        total = None
    job = Job(_grade_in_worker, _init_worker, (settings, base_seed), desc=desc)
    with files.JsonlAppender(checkpoint, name=WHAT) as log:
        if log.empty:
            log.append(checkpoint_header(settings_dict, base_seed))

        def sink(index: int, rec: dict[str, Any]) -> None:
            log.append(rec)
            records[index] = rec

        n_new = run_job(job, todo, sink, executor, progress=progress, total=total,
                        stop=None if prefix is None else lambda: prefix.extend(records),
                        postfix=None if prefix is None else prefix.counts)
    if n_new:
        # stored by index, not in completion order (atomic: a kill here keeps the old log)
        lines = [checkpoint_header(settings_dict, base_seed)] + [records[i]
                                                                  for i in sorted(records)]
        files.write_text(checkpoint, "".join(json.dumps(x, allow_nan=False) + "\n"
                                             for x in lines), name=WHAT)
    return records


def _max_checks(robot: str) -> int:
    """BIT*'s check budget when grading ``robot``'s candidates (its profile's, else BIT*'s)."""
    profile = PROFILES.get(robot)
    return BitStarSettings().max_checks if profile is None else profile.bitstar_max_checks


def generate_problem_sets(
    robot: str,
    n_easy: int = 1000,
    n_hard: int = 1000,
    *,
    out_dir: str | os.PathLike[str] = "src/cbfinc/data/problems",
    seed: int = 0,
    executor: ExecutorSettings | None = None,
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
        out_dir: where ``{robot}_easy.npz`` and ``{robot}_hard.npz`` are written.
        seed: base seed; candidate i uses ``seed + i``.
        executor: backend and workers grading the candidates (default: a local pool of 2).
        thresholds: the split (default: the robot profile's ``effort_thresholds``).
        settings: candidate settings (default: ``GenerationSettings(robot)`` with the robot's
            :data:`DEFAULT_MAX_CHECKS`).
        checkpoint: the JSONL checkpoint (default ``runs/problems/{robot}_candidates.jsonl``;
            locked while the run lasts: ``<checkpoint>.lock``).
        max_candidates: give up (InvalidInputError) if the quotas are not met by then.
        figure: effort histogram path (default ``docs/figures/problem_effort_{robot}.png``;
            pass ``""`` for none).
        progress: show a tqdm bar.
        command: the command line recorded in the metadata.

    Returns:
        ``{"easy": ProblemSet, "hard": ProblemSet}``.
    """
    executor = executor or ExecutorSettings()
    for name, v in (("n_easy", n_easy), ("n_hard", n_hard), ("seed", seed),
                    ("max_candidates", max_candidates)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise InvalidInputError(f"{name}: must be a non-negative integer, got {v!r}")
    if thresholds is None:
        if robot not in PROFILES:
            raise InvalidInputError(
                f"thresholds: no default for robot {robot!r}; pass Thresholds(E1, E2) "
                f"(defaults exist for {', '.join(sorted(PROFILES))})"
            )
        thresholds = Thresholds(*PROFILES[robot].effort_thresholds)
    if settings is None:
        settings = GenerationSettings(robot,
                                      bitstar=BitStarSettings(max_checks=_max_checks(robot)))
    if settings.robot != robot:
        raise InvalidInputError(f"settings.robot: {settings.robot!r} differs from {robot!r}")
    if settings.bitstar.max_checks < thresholds.hard_max:
        raise InvalidInputError(
            f"settings.bitstar.max_checks: {settings.bitstar.max_checks} is below hard_max "
            f"({thresholds.hard_max}); hard problems could never be found"
        )
    ckpt = Path(checkpoint) if checkpoint is not None else _default_checkpoint(robot)
    with _checkpoint_lock(ckpt):
        return _generate(robot, n_easy, n_hard, out_dir, seed, executor, thresholds, settings,
                         ckpt, max_candidates, figure, progress, command)


def _generate(robot: str, n_easy: int, n_hard: int, out_dir: str | os.PathLike[str],
              seed: int, executor: ExecutorSettings, thresholds: Thresholds,
              settings: GenerationSettings, ckpt: Path, max_candidates: int,
              figure: str | os.PathLike[str] | None, progress: bool, command: str | None
              ) -> dict[str, ProblemSet]:
    """:func:`generate_problem_sets` once its arguments are checked and the checkpoint locked."""
    t0 = time.perf_counter()
    prefix = _Prefix(thresholds.classify, {"easy": n_easy, "hard": n_hard})
    records = read_checkpoint(ckpt, settings.to_dict(), seed)
    if not prefix.extend(records):
        records = _grade(settings, range(max_candidates), seed, ckpt, executor, progress,
                         f"{robot} candidates", prefix)
        prefix.extend(records)
    cutoff, by_class = prefix.cutoff, prefix.by_class
    if cutoff is None:
        raise InvalidInputError(
            f"max_candidates: {max_candidates} candidates did not give {n_easy} easy and "
            f"{n_hard} hard problems; widen the thresholds or raise max_candidates"
        )
    wall = time.perf_counter() - t0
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
        "workers": executor.workers,
        "executor": executor.backend,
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
        plot_effort(graded, thresholds.easy_below, thresholds.hard_max, robot, figure, counts)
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
    p.add_argument("--workers", type=int, default=2,
                   help="grading processes or Ray actors (default 2)")
    p.add_argument("--executor", default="local", choices=("local", "ray"),
                   help="local process pool (default) or Ray (pip install 'cbfinc[ray]')")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join (with --executor ray; default: a local one)")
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
        e1d, e2d = PROFILES[robot].effort_thresholds if robot in PROFILES else (None, None)
        e1 = args.easy_below if args.easy_below is not None else e1d
        e2 = args.hard_max if args.hard_max is not None else e2d
        if e1 is None or e2 is None:
            raise InvalidInputError(f"--easy-below/--hard-max: no defaults for robot {robot!r}")
        thresholds = Thresholds(e1, e2)
        mc = args.max_checks or _max_checks(robot)
        settings = GenerationSettings(
            robot, bitstar=BitStarSettings(max_checks=mc, time_limit=args.time_limit))
        ckpt = Path(args.checkpoint) if args.checkpoint else _default_checkpoint(robot)
        executor = ExecutorSettings(backend=args.executor, workers=args.workers,
                                    address=args.address)
        if args.pilot:
            t0 = time.perf_counter()
            records = grade_range(settings, range(args.pilot), args.seed, ckpt, executor,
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
                plot_effort(recs, thresholds.easy_below, thresholds.hard_max, robot, fig)
            return 0
        command = "python -m cbfinc.experiments.problem_sets " + shlex.join(
            sys.argv[1:] if argv is None else list(argv))
        sets = generate_problem_sets(
            robot, args.n_easy, args.n_hard, out_dir=args.out, seed=args.seed,
            executor=executor, thresholds=thresholds, settings=settings, checkpoint=ckpt,
            figure=args.figure, progress=not args.no_progress, command=command,
        )
        meta = sets["easy"].meta
        print(json.dumps({"robot": robot, "easy": len(sets["easy"]), "hard": len(sets["hard"]),
                          "candidates": meta["candidates"], "wall_time_s": meta["wall_time_s"]}))
        return 0
    except CbfincError as exc:
        print(f"cbfinc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # skip interpreter teardown: nanobind (OMPL's bindings) would print a harmless
    # "leaked instances" report at exit
    os._exit(code)
