"""Generate the problem sets of the structured scene families (:mod:`cbfinc.scene.families`).

A family set reuses the grading of the easy / hard sets (:mod:`.grading`: the per-index seeds,
the JSONL checkpoint, the executor, the BIT* grading and dense re-check, the first-by-index
selection); only the candidate draw differs (:mod:`.family_draw`). Candidate i of a set is drawn
from ``numpy.random.default_rng(base_seed + i)``:

1. the family's scene (:func:`cbfinc.scene.families.family_scene`);
2. a start whose tool point lies in the family's start region, then a goal whose tool point
   lies in its goal region (:func:`sample_in_region`), each safe (scene clearance >= 0.05 m,
   no self-collision), at least 0.7 rad apart (Euclidean);
3. the straight joint-space segment start -> goal must be *blocked*: a state on it, checked
   every ``dense_step`` = 0.005 rad (the BIT* dense re-check's step), is in collision; else the
   candidate is dropped as ``line_free``;
4. BIT* grades it (effort = validity checks to its first solution, within the family budget
   :func:`family_budget`: 4 x the random sets' E2) and its path must pass the dense re-check.

A set keeps the first ``n`` solved candidates by index with effort <= the family budget (the
easy / hard split is not applied: a family set holds both). Seeds: the test set of the family with
index k (:class:`cbfinc.scene.families.Family`) uses base seed ``20_000_000 + 1_000_000 k``, its
tuning set ``<family>-tune`` ``30_000_000 + 1_000_000 k``: disjoint from each other, from the
other families' and from the random sets (0 and 10_000_000) for up to 10^6 candidates.

Command line (see docs/problems.md)::

    cbfinc problems generate --robot panda --family shelf --workers 1 \\
        --out src/cbfinc/data/problems
    cbfinc problems report --robot panda     # the table of the sets, the figure
"""

from __future__ import annotations

import os
import shlex
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc.errors import InvalidInputError
from cbfinc.experiments.grading import (
    GenerationSettings,
    QuotaPrefix,
    checkpoint_lock,
    grade_candidates,
    to_problem,
)
from cbfinc.experiments.problem_candidates import effort_summary, plot_effort, read_checkpoint
from cbfinc.infra.executor import ExecutorSettings
from cbfinc.methods.profiles import PROFILES, benchmark_profile
from cbfinc.planning.bitstar import BitStarSettings
from cbfinc.planning.problem import ProblemSet, save_problem_set
from cbfinc.scene.families import FAMILIES, check_family

#: Base seeds of the test and tuning sets of the family with index k: TEST + STRIDE * k.
TEST_SEED_BASE = 20_000_000
TUNE_SEED_BASE = 30_000_000
SEED_STRIDE = 1_000_000
TUNE_SUFFIX = "-tune"
#: Default set sizes.
N_TEST = 200
N_TUNE = 100


def family_seed(family: str, tune: bool = False) -> int:
    """The base seed of a family's test (or tuning) set."""
    fam = check_family(family)
    return (TUNE_SEED_BASE if tune else TEST_SEED_BASE) + SEED_STRIDE * fam.index


def set_name(family: str, tune: bool = False) -> str:
    """The set (file) name of a family's test or tuning set: ``shelf`` / ``shelf-tune``."""
    return check_family(family).name + (TUNE_SUFFIX if tune else "")


# -------------------------------------------------------------------------------- generation
#: A family set's BIT* check budget, and its effort cut, is this many times the random sets'
#: E2 of the robot (Panda 24000, Magician 12000): at the random sets' budget a pilot of 10 Panda
#: wall candidates solved none; a structured scene needs a detour that random piles rarely do.
FAMILY_BUDGET_FACTOR = 4


def family_budget(robot: str) -> int:
    """The BIT* check budget (and effort cut) of ``robot``'s family sets [validity checks]."""
    return FAMILY_BUDGET_FACTOR * _thresholds(robot)[1]


def _thresholds(robot: str) -> tuple[int, int]:
    """(E1, E2) of ``robot``'s profile [validity checks].

    Raises:
        InvalidInputError: its profile has none.
    """
    profile = benchmark_profile(robot)
    if profile is None or profile.effort_thresholds is None:
        raise InvalidInputError(f"robot: no effort thresholds for {robot!r}; choose from "
                                f"{', '.join(sorted(PROFILES))} or a robot folder with "
                                "problem_sets.effort_thresholds")
    return profile.effort_thresholds


def family_settings(robot: str, family: str, time_limit: float = 30.0) -> GenerationSettings:
    """The :class:`~cbfinc.experiments.grading.GenerationSettings` of a family set: the family's
    BIT* check budget (:func:`family_budget`) and the shared endpoint rules."""
    check_family(family)
    return GenerationSettings(robot, family=family, bitstar=BitStarSettings(
        max_checks=family_budget(robot), time_limit=time_limit))


def _grade_until(settings: GenerationSettings, seed: int, hard_max: int, n: int, ckpt: Path,
                 executor: ExecutorSettings, max_candidates: int, progress: bool, robot: str,
                 name: str) -> tuple[dict[int, dict[str, Any]], QuotaPrefix]:
    """Grade candidates (resuming the checkpoint ``ckpt``) until ``n`` are accepted, an
    accepted one being solved by BIT* with effort <= ``hard_max`` checks.

    Returns:
        The graded records by candidate index and the prefix that holds ``n`` accepted ones
        (its ``cutoff`` set).
    Raises:
        InvalidInputError: ``max_candidates`` candidates did not give ``n`` accepted ones.
    """

    def classify(rec: dict[str, Any]) -> str:
        if rec["status"] != "solved":
            return rec["status"]
        return "accepted" if rec["effort"] <= hard_max else "too_hard"

    with checkpoint_lock(ckpt):
        prefix = QuotaPrefix(classify, {"accepted": n})
        records = read_checkpoint(ckpt, settings.to_dict(), seed)
        if not prefix.extend(records):
            records = grade_candidates(settings, range(max_candidates), seed, ckpt, executor,
                                       progress, f"{robot} {name}", prefix)
            prefix.extend(records)
    if prefix.cutoff is None:
        raise InvalidInputError(f"max_candidates: {max_candidates} candidates did not give "
                                f"{n} {name} problems")
    return records, prefix


def generate_family_set(robot: str, family: str, n: int | None = None, *, tune: bool = False,
                        out_dir: str | os.PathLike[str] = "src/cbfinc/data/problems",
                        executor: ExecutorSettings | None = None,
                        checkpoint: str | os.PathLike[str] | None = None,
                        max_candidates: int = 100_000, time_limit: float = 30.0,
                        figure: str | os.PathLike[str] | None = None, progress: bool = True,
                        command: str | None = None) -> ProblemSet:
    """Generate, grade and save one family set (``{robot}_{family}[-tune].npz``).

    Args:
        robot: ``"panda"`` or ``"magician"``.
        family: a name of :data:`cbfinc.scene.families.FAMILIES`.
        n: problems wanted (the first ``n`` accepted candidates by index; None: :data:`N_TEST`,
            with ``tune`` :data:`N_TUNE`).
        tune: the tuning set (other seeds) instead of the test set.
        out_dir: output folder.
        executor: grading backend and workers (default: a local pool of 2).
        checkpoint: JSONL checkpoint (default ``runs/problems/{robot}_{set}_candidates.jsonl``).
        max_candidates: give up (InvalidInputError) beyond this many candidates.
        time_limit: BIT*'s wall-clock safety limit [s] (the check budget decides normally).
        figure: effort histogram (default ``docs/figures/problem_effort_{robot}_{set}.png``;
            ``""``: none).
        progress: show a progress bar.
        command: the command line recorded in the metadata.
    """
    name = set_name(family, tune)
    seed = family_seed(family, tune)
    settings = family_settings(robot, family, time_limit)
    hard_max = family_budget(robot)
    if n is None:
        n = N_TUNE if tune else N_TEST
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InvalidInputError(f"n: must be an integer >= 1, got {n!r}")
    executor = executor or ExecutorSettings()
    ckpt = Path(checkpoint) if checkpoint else (Path("runs") / "problems"
                                                / f"{robot}_{name}_candidates.jsonl")

    t0 = time.perf_counter()
    records, prefix = _grade_until(settings, seed, hard_max, n, ckpt, executor,
                                   max_candidates, progress, robot, name)
    assert prefix.cutoff is not None  # _grade_until refused a prefix without one
    graded = [records[i] for i in range(prefix.cutoff)]
    counts = {k: len(v) for k, v in sorted(prefix.by_class.items())}
    summary = effort_summary(graded)
    problems = tuple(to_problem(records[i], robot, name) for i in prefix.by_class["accepted"])
    meta = {
        "effort": "BIT* validity-checker calls until its first solution (machine-independent)",
        "effort_thresholds": {"hard_max": hard_max},
        "family": family, "tuning": bool(tune),
        "generator": {"scene": f"cbfinc.scene.families.{family}", **settings.to_dict(),
                      "straight_line": "blocked (a colliding state every dense_step rad)"},
        "base_seed": seed,
        "candidates": {"graded": prefix.cutoff, **counts},
        "effort_quantiles": summary.get("effort_quantiles"),
        "wall_time_s": round(time.perf_counter() - t0, 3),
        "candidate_time_s": round(float(sum(r["time_s"] for r in graded)), 3),
        "workers": executor.workers, "executor": executor.backend,
        "command": command or "cbfinc problems generate " + shlex.join(
            ["--robot", robot, "--family", family, "--n", str(n)]
            + (["--tune"] if tune else [])),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "robot": robot, "difficulty": name,
    }
    ps = ProblemSet(problems, meta)
    save_problem_set(ps, Path(out_dir) / f"{robot}_{name}.npz")
    if figure is None:
        figure = Path("docs") / "figures" / f"problem_effort_{robot}_{name}.png"
    if figure:
        e1 = _thresholds(robot)[0]
        plot_effort(graded, e1, hard_max, f"{robot} {name}", figure)
    return ps


# ------------------------------------------------------------------------------------ report
_DROPS = ("line_free", "no_safe_start", "no_safe_goal", "unsolved", "dense_invalid", "too_hard")


def family_report(folder: str | os.PathLike[str] = "src/cbfinc/data/problems") -> str:
    """Markdown table of the family sets in ``folder``: counts, drops by reason, effort of the
    kept problems (and the share at or above the random sets' easy / hard cut E1: Panda 600,
    Magician 150), times and file sizes (read from each file's metadata)."""
    from cbfinc.planning.problem import load_problem_set

    head = ("| robot | set | problems | candidates | " + " | ".join(_DROPS)
            + " | effort min / p10 / median / p90 / max | % >= E1 | generation wall s | file kB |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for robot in ("panda", "magician"):
        for fam in FAMILIES:
            for tune in (False, True):
                path = Path(folder) / f"{robot}_{set_name(fam, tune)}.npz"
                if not path.is_file():
                    continue
                ps = load_problem_set(path)
                c = ps.meta["candidates"]
                eff = np.array([p.effort for p in ps])
                e1 = _thresholds(robot)[0]
                q10, q50, q90 = np.quantile(eff, (0.1, 0.5, 0.9))
                lines.append(
                    f"| {robot} | {ps.difficulty} | {len(ps)} | {c['graded']} | "
                    + " | ".join(str(c.get(k, 0)) for k in _DROPS)
                    + f" | {eff.min()} / {q10:.0f} / {q50:.0f} / {q90:.0f} / {eff.max()} | "
                    f"{100 * np.mean(eff >= e1):.0f} | {ps.meta['wall_time_s']:.0f} | "
                    f"{path.stat().st_size / 1000:.0f} |")
    return "\n".join(lines) + "\n"


def plot_family_scenes(robot_name: str, path: str | os.PathLike[str],
                       folder: str | os.PathLike[str] = "src/cbfinc/data/problems") -> Path:
    """One 3-D panel per shipped family of ``robot_name``: problem 0's scene, start (green)
    and goal (red), written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cbfinc import files
    from cbfinc.planning.problem import load_problem_set
    from cbfinc.robots import load_robot
    from cbfinc.view.figures import plot_path

    robot = load_robot(robot_name)
    shown = [f for f in FAMILIES if (Path(folder) / f"{robot_name}_{f}.npz").is_file()]
    fig = plt.figure(figsize=(4.2 * max(1, len(shown)), 4.4))
    for k, fam in enumerate(shown):
        p = load_problem_set(Path(folder) / f"{robot_name}_{fam}.npz")[0]
        ax = fig.add_subplot(1, len(shown), k + 1, projection="3d")
        plot_path(robot, p.scene, np.array([p.start, p.goal]), n_ghosts=2, ax=ax,
                  title=f"{fam}:0 (effort {p.effort})")
    fig.tight_layout()
    return files.save_figure(fig, path, dpi=90)


def set_summary(ps: ProblemSet) -> dict[str, Any]:
    """What the command lines print of a generated family set (one JSON line): its robot, name
    and size, the candidates graded by class and the wall time [s]."""
    return {"robot": ps.meta["robot"], "set": ps.meta["difficulty"], "problems": len(ps),
            "candidates": ps.meta["candidates"], "wall_time_s": ps.meta["wall_time_s"]}
