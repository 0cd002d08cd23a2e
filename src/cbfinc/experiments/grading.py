"""Candidates drawn, graded into a checkpoint and selected by index: what the random easy / hard
sets (:mod:`.problem_sets`) and the structured families' sets (:mod:`.family_sets`) share.

A *candidate* with index i is drawn entirely from ``numpy.random.default_rng(base_seed + i)``:
a :func:`cbfinc.scene.test_scene`, then a start and a goal uniform within the joint limits, each
safe (scene clearance >= ``clearance`` m, no self-collision), at least ``min_separation`` rad
apart (Euclidean); a family candidate is drawn by
:func:`~cbfinc.experiments.family_draw.draw_family_endpoints` instead. BIT*
(:func:`cbfinc.planning.bitstar.solve_bitstar`, seeded with the same seed) then grades it:
``effort`` = validity checks until its first solution. A candidate's record depends only on its
index, never on the process that graded it or on what ran before, so the grading can run in
parallel and resume after an interruption.

Candidates are graded on the executor (:mod:`cbfinc.infra.executor`: a local spawn pool or Ray).
Every graded candidate is appended to a JSONL checkpoint (:mod:`.problem_candidates`) as soon as
it is done (the checkpoint is locked while a run writes it: ``<checkpoint>.lock``,
:func:`checkpoint_lock`); a rerun reads it and grades only the missing indices
(:func:`grade_range`, :func:`grade_candidates`). A set is the first candidates of each wanted
class by index (:class:`QuotaPrefix`, :func:`to_problem`), so it does not depend on timing or on
the number of workers.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import InvalidInputError
from cbfinc.experiments.family_draw import draw_family_endpoints
from cbfinc.experiments.problem_candidates import WHAT, checkpoint_header, read_checkpoint
from cbfinc.geometry.world import CollisionWorld
from cbfinc.infra.executor import ExecutorSettings, Job, run_job
from cbfinc.infra.output_lock import OutputLock
from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
from cbfinc.planning.problem import Problem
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
            :func:`cbfinc.experiments.family_draw.draw_family_endpoints`).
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


def sample_safe(robot, world: CollisionWorld, rng: np.random.Generator, clearance: float,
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
    ``settings.family`` from :func:`cbfinc.experiments.family_draw.draw_family_endpoints`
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
        start = sample_safe(robot, world, rng, settings.clearance, settings.max_sample_attempts)
        goal = None if start is None else sample_safe(
            robot, world, rng, settings.clearance, settings.max_sample_attempts, start,
            settings.min_separation)
        failure = "no_safe_start" if start is None else ("no_safe_goal" if goal is None
                                                          else None)
    else:
        scene, world, start, goal, failure = draw_family_endpoints(robot, settings, rng)
    rec: dict[str, Any] = {
        "index": int(index), "seed": seed, "status": failure, "effort": None, "checks": 0,
        "stopped_by": None, "path_length": None, "waypoints": None, "bitstar_time_s": None,
        "start": None if start is None else start.tolist(),
        "goal": None if goal is None else goal.tolist(), "scene": scene_to_dict(scene),
    }
    if failure is None:
        assert start is not None and goal is not None  # no failure: both were drawn
        bs = dataclasses.replace(settings.bitstar, seed=seed % (2**31 - 2))
        res = solve_bitstar(robot, world, start, goal, bs)
        rec.update(checks=res.collision_checks, stopped_by=res.stop_reason,
                   bitstar_time_s=round(res.wall_time, 6))
        if res.path is None:  # a path that fails the dense re-check is graded below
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
class QuotaPrefix:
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


def to_problem(rec: dict[str, Any], robot: str, difficulty: str) -> Problem:
    return Problem(
        robot=robot, scene=scene_from_dict(rec["scene"]), start=np.array(rec["start"]),
        goal=np.array(rec["goal"]), problem_id=f"{robot}-{difficulty}-{rec['index']:06d}",
        effort=int(rec["effort"]), difficulty=difficulty, seed=int(rec["seed"]),
    )



# --------------------------------------------------------------------------------- grading runs
def checkpoint_lock(checkpoint: Path) -> OutputLock:
    return OutputLock(checkpoint.with_name(checkpoint.name + ".lock"))


def grade_range(settings: GenerationSettings, indices: Iterable[int], base_seed: int,
                checkpoint: Path, executor: ExecutorSettings | None = None,
                progress: bool = True, desc: str = "candidates") -> dict[int, dict[str, Any]]:
    """Grade ``indices`` (skipping those already in ``checkpoint``), appending each record.

    The checkpoint is locked (``<checkpoint>.lock``) meanwhile. Returns all checkpoint
    records (old and new) by index.
    """
    with checkpoint_lock(checkpoint):
        return grade_candidates(settings, list(indices), base_seed, checkpoint, executor,
                                progress, desc)


def grade_candidates(settings: GenerationSettings, indices: Iterable[int], base_seed: int,
                     checkpoint: Path, executor: ExecutorSettings | None, progress: bool,
                     desc: str, prefix: QuotaPrefix | None = None
                     ) -> dict[int, dict[str, Any]]:
    """:func:`grade_range` without the lock; with ``prefix``, grading stops at its cutoff
    (``indices`` may then be endless and the bar shows no total)."""
    settings_dict = settings.to_dict()
    records = read_checkpoint(checkpoint, settings_dict, base_seed)
    if prefix is None:
        pending = [i for i in indices if i not in records]
        todo: Iterable[int] = pending
        total: int | None = len(pending)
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
