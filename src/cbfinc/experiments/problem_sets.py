"""Generate and grade the easy / hard planning problem sets (``cbfinc.problems`` v1 files).

The candidates, their grading by BIT* and the JSONL checkpoint are :mod:`.grading`'s (shared
with the structured families' sets, :mod:`.family_sets`): candidate i is a random test scene and
a safe start and goal drawn from ``numpy.random.default_rng(base_seed + i)``, graded by its
``effort`` = BIT*'s validity checks until its first solution.

Classes (thresholds ``E1 = easy_below``, ``E2 = hard_max``, per robot, in
:attr:`~cbfinc.methods.RobotProfile.effort_thresholds`; :class:`Thresholds` lives in
:mod:`.problem_candidates` with the checkpoint format):

* ``easy``: solved, dense-valid path, effort < E1;
* ``hard``: solved, dense-valid path, E1 <= effort <= E2;
* dropped: effort > E2 (``too_hard``), unsolved within the budget, a BIT* path that the dense
  re-check rejects (``dense_invalid``), or no safe start / goal found in the scene.

Candidates are graded on the executor (:mod:`cbfinc.infra.executor`: a local spawn pool or
Ray). Every graded candidate is appended to a JSONL checkpoint as soon as it is done (the
checkpoint is locked while a run writes it: ``<checkpoint>.lock``); a rerun reads it and grades
only the missing indices. The generation stops once the lowest indices hold both
quotas: the sets are the first ``n_easy`` easy and first ``n_hard`` hard candidates by index, so
the result does not depend on timing or on the number of workers.

Command line (see docs/problems.md)::

    cbfinc problems generate --robot panda --workers 1 --out src/cbfinc/data/problems
"""

from __future__ import annotations

import os
import shlex
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from cbfinc.errors import InvalidInputError
from cbfinc.experiments.grading import (
    GenerationSettings,
    QuotaPrefix,
    checkpoint_lock,
    grade_candidates,
    to_problem,
)
from cbfinc.experiments.problem_candidates import (
    Thresholds,
    plot_effort,
    read_checkpoint,
)
from cbfinc.infra.executor import ExecutorSettings
from cbfinc.methods.profiles import PROFILES, benchmark_profile
from cbfinc.planning.bitstar import BitStarSettings
from cbfinc.planning.problem import ProblemSet, save_problem_set


def _default_checkpoint(robot: str) -> Path:
    return Path("runs") / "problems" / f"{robot}_candidates.jsonl"


def _max_checks(robot: str) -> int:
    """BIT*'s check budget when grading ``robot``'s candidates (its profile's, else BIT*'s)."""
    profile = benchmark_profile(robot)
    if profile is None or profile.bitstar_max_checks is None:
        return BitStarSettings().max_checks
    return profile.bitstar_max_checks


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
        profile = benchmark_profile(robot)
        if profile is None or profile.effort_thresholds is None:
            raise InvalidInputError(
                f"thresholds: no default for robot {robot!r}; pass Thresholds(E1, E2) "
                f"(defaults exist for {', '.join(sorted(PROFILES))} and robot folders whose "
                "profile has problem_sets.effort_thresholds)"
            )
        thresholds = Thresholds(*profile.effort_thresholds)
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
    with checkpoint_lock(ckpt):
        return _generate(robot, n_easy, n_hard, out_dir, seed, executor, thresholds, settings,
                         ckpt, max_candidates, figure, progress, command)


def _generate(robot: str, n_easy: int, n_hard: int, out_dir: str | os.PathLike[str],
              seed: int, executor: ExecutorSettings, thresholds: Thresholds,
              settings: GenerationSettings, ckpt: Path, max_candidates: int,
              figure: str | os.PathLike[str] | None, progress: bool, command: str | None
              ) -> dict[str, ProblemSet]:
    """:func:`generate_problem_sets` once its arguments are checked and the checkpoint locked."""
    t0 = time.perf_counter()
    prefix = QuotaPrefix(thresholds.classify, {"easy": n_easy, "hard": n_hard})
    records = read_checkpoint(ckpt, settings.to_dict(), seed)
    if not prefix.extend(records):
        records = grade_candidates(settings, range(max_candidates), seed, ckpt, executor, progress,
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
        "command": command or "cbfinc problems generate " + shlex.join(
            ["--robot", robot, "--seed", str(seed), "--n-easy", str(n_easy),
             "--n-hard", str(n_hard)]),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    out = {}
    quotas = {"easy": n_easy, "hard": n_hard}
    for difficulty in ("easy", "hard"):
        idx = by_class.get(difficulty, [])[: quotas[difficulty]]
        problems = tuple(to_problem(records[i], robot, difficulty) for i in idx)
        ps = ProblemSet(problems, {**meta_common, "robot": robot, "difficulty": difficulty})
        if problems:
            save_problem_set(ps, Path(out_dir) / f"{robot}_{difficulty}.npz")
        out[difficulty] = ps
    if figure is None:
        figure = Path("docs") / "figures" / f"problem_effort_{robot}.png"
    if figure:
        plot_effort(graded, thresholds.easy_below, thresholds.hard_max, robot, figure, counts)
    return out


def sets_summary(robot: str, sets: dict[str, ProblemSet]) -> dict[str, Any]:
    """What the command lines print of a generation (one JSON line): the set sizes, the
    candidates graded by class and the wall time [s]."""
    meta = sets["easy"].meta
    return {"robot": robot, "easy": len(sets["easy"]), "hard": len(sets["hard"]),
            "candidates": meta["candidates"], "wall_time_s": meta["wall_time_s"]}
