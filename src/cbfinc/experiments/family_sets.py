"""Generate the problem sets of the structured scene families (:mod:`cbfinc.scene.families`).

A family set reuses the easy / hard machinery of :mod:`.problem_sets` (the per-index seeds, the
JSONL checkpoint, the executor, the BIT* grading and dense re-check, the first-by-index
selection); only the candidate draw differs. Candidate i of a set is drawn from
``numpy.random.default_rng(base_seed + i)``:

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

    python -m cbfinc.experiments.family_sets --robot panda --family shelf --workers 1 \\
        --out src/cbfinc/data/problems
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc.errors import CbfincError, InvalidInputError
from cbfinc.experiments.executor import ExecutorSettings
from cbfinc.experiments.problem_candidates import effort_summary, plot_effort, read_checkpoint
from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator
from cbfinc.geometry.world import CollisionWorld
from cbfinc.methods.profiles import PROFILES
from cbfinc.planning.bitstar import BitStarSettings
from cbfinc.planning.problem import ProblemSet, save_problem_set
from cbfinc.scene.families import FAMILIES, TOOL_FRAMES, Region, check_family, family_scene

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


# ---------------------------------------------------------------------------------- sampling
class ToolPoint:
    """Forward kinematics of a robot's tool point (:data:`TOOL_FRAMES`)."""

    def __init__(self, robot) -> None:
        import pinocchio as pin

        tool = TOOL_FRAMES.get(robot.name)
        if tool is None:
            raise InvalidInputError(f"robot: families know the tool point of "
                                    f"{', '.join(TOOL_FRAMES)}, not {robot.name!r}")
        self._pin, self._robot = pin, robot
        self._data = robot.model.createData()
        self._fid = robot.model.getFrameId(tool[0])
        self._offset = np.array(tool[1], dtype=float)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """(3,) world position [m] of the tool point at (n,) q."""
        self._pin.framesForwardKinematics(self._robot.model, self._data, q)
        M = self._data.oMf[self._fid]
        return M.translation + M.rotation @ self._offset


def sample_in_region(robot, world: CollisionWorld, tool: ToolPoint, region: Region | None,
                     rng: np.random.Generator, clearance: float, draws: int, checks: int,
                     away_from: np.ndarray | None = None, min_separation: float = 0.0
                     ) -> np.ndarray | None:
    """A safe configuration whose tool point lies in ``region``, or None.

    Each draw takes q uniform in the joint limits and a target point uniform in the region,
    then turns the base joint (joint 1, a yaw about the world z axis through the base, for
    both robots) so that the tool point's azimuth is the target's; a draw whose base angle
    leaves the limits, or whose tool point still misses the region (radius or height), is
    redrawn. This is rejection sampling on the tool point with a proposal that aims the
    azimuth: tens of times fewer draws than plain rejection for a small region. Up to
    ``draws`` draws [forward kinematics] and ``checks`` collision checks (with ``clearance`` [m]
    and no self-collision) are made; a configuration closer than ``min_separation`` [rad] to
    ``away_from`` is refused. ``region`` None: plain uniform sampling.
    """
    lo0, hi0 = float(robot.lower[0]), float(robot.upper[0])
    n_checks = 0
    for _ in range(draws):
        q = robot.sample_uniform(rng)
        if region is not None:
            target = region.sample(rng)
            p = tool(q)
            turn = math.atan2(target[1], target[0]) - math.atan2(p[1], p[0])
            a = (q[0] + turn + math.pi) % (2 * math.pi) - math.pi
            if not lo0 <= a <= hi0:
                continue
            c, s = math.cos(a - q[0]), math.sin(a - q[0])
            q[0] = a
            if not region.contains(np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]])):
                continue
        if away_from is not None and float(np.linalg.norm(q - away_from)) < min_separation:
            continue
        n_checks += 1
        if not world.in_collision(q, margin=clearance):
            return q
        if n_checks >= checks:
            return None
    return None


def line_blocked(world: CollisionWorld, start: np.ndarray, goal: np.ndarray,
                 step: float) -> bool:
    """Whether a state of the straight joint-space segment start -> goal, checked every
    ``step`` [rad], is in collision (scene contact or self-collision)."""
    mv = MotionValidator(world, MotionCheckSettings(method="discrete", resolution=step))
    return not mv.segment_valid(start, goal)


def draw_family_endpoints(robot, settings, rng: np.random.Generator):
    """Scene, world, start, goal and failure status (None, ``no_safe_start``,
    ``no_safe_goal``, ``line_free``) of one family candidate; see the module docstring.

    ``settings`` is a :class:`.problem_sets.GenerationSettings` with ``family`` set. Draw
    order: scene, start draws, goal draws.
    """
    fs = family_scene(settings.family, robot.name, rng)
    world = CollisionWorld(robot, fs.scene)
    tool = ToolPoint(robot)
    start = sample_in_region(robot, world, tool, fs.start_region, rng, settings.clearance,
                             settings.tool_draws, settings.max_sample_attempts)
    if start is None:
        return fs.scene, world, None, None, "no_safe_start"
    goal = sample_in_region(robot, world, tool, fs.goal_region, rng, settings.clearance,
                            settings.tool_draws, settings.max_sample_attempts, start,
                            settings.min_separation)
    if goal is None:
        return fs.scene, world, start, None, "no_safe_goal"
    if not line_blocked(world, start, goal, settings.bitstar.dense_step):
        return fs.scene, world, start, goal, "line_free"
    return fs.scene, world, start, goal, None


# -------------------------------------------------------------------------------- generation
#: A family set's BIT* check budget, and its effort cut, is this many times the random sets'
#: E2 of the robot (Panda 24000, Magician 12000): at the random sets' budget a pilot of 10 Panda
#: wall candidates solved none; a structured scene needs a detour that random piles rarely do.
FAMILY_BUDGET_FACTOR = 4


def family_budget(robot: str) -> int:
    """The BIT* check budget (and effort cut) of ``robot``'s family sets [validity checks]."""
    if robot not in PROFILES:
        raise InvalidInputError(f"robot: no effort thresholds for {robot!r}; choose from "
                                f"{', '.join(sorted(PROFILES))}")
    return FAMILY_BUDGET_FACTOR * PROFILES[robot].effort_thresholds[1]


def family_settings(robot: str, family: str, time_limit: float = 30.0):
    """The :class:`.problem_sets.GenerationSettings` of a family set: the family's BIT* check
    budget (:func:`family_budget`) and the shared endpoint rules."""
    from cbfinc.experiments.problem_sets import GenerationSettings

    check_family(family)
    return GenerationSettings(robot, family=family, bitstar=BitStarSettings(
        max_checks=family_budget(robot), time_limit=time_limit))


def generate_family_set(robot: str, family: str, n: int, *, tune: bool = False,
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
        n: problems wanted (the first ``n`` accepted candidates by index).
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
    from cbfinc.experiments.problem_sets import _checkpoint_lock, _grade, _Prefix, _to_problem

    name = set_name(family, tune)
    seed = family_seed(family, tune)
    settings = family_settings(robot, family, time_limit)
    hard_max = family_budget(robot)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InvalidInputError(f"n: must be an integer >= 1, got {n!r}")
    executor = executor or ExecutorSettings()
    ckpt = Path(checkpoint) if checkpoint else (Path("runs") / "problems"
                                                / f"{robot}_{name}_candidates.jsonl")

    def classify(rec: dict[str, Any]) -> str:
        if rec["status"] != "solved":
            return rec["status"]
        return "accepted" if rec["effort"] <= hard_max else "too_hard"

    t0 = time.perf_counter()
    with _checkpoint_lock(ckpt):
        prefix = _Prefix(classify, {"accepted": n})
        records = read_checkpoint(ckpt, settings.to_dict(), seed)
        if not prefix.extend(records):
            records = _grade(settings, range(max_candidates), seed, ckpt, executor, progress,
                             f"{robot} {name}", prefix)
            prefix.extend(records)
    if prefix.cutoff is None:
        raise InvalidInputError(f"max_candidates: {max_candidates} candidates did not give "
                                f"{n} {name} problems")
    graded = [records[i] for i in range(prefix.cutoff)]
    counts = {k: len(v) for k, v in sorted(prefix.by_class.items())}
    summary = effort_summary(graded)
    problems = tuple(_to_problem(records[i], robot, name) for i in prefix.by_class["accepted"])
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
        "command": command or "python -m cbfinc.experiments.family_sets " + shlex.join(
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
        e1 = PROFILES[robot].effort_thresholds[0]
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
                e1 = PROFILES[robot].effort_thresholds[0]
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
    from cbfinc.experiments.viz import plot_path
    from cbfinc.planning.problem import load_problem_set
    from cbfinc.robots import load_robot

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


# ---------------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m cbfinc.experiments.family_sets",
        description="Generate and grade the problem sets of a structured scene family.")
    p.add_argument("--robot", default=None, help="robot name (panda, magician)")
    p.add_argument("--family", default=None, help=f"one of {', '.join(FAMILIES)}")
    p.add_argument("--report", action="store_true",
                   help="print the table of the sets in --out (and with --robot draw "
                        "docs/figures/family_scenes_{robot}.png) instead of generating")
    p.add_argument("--n", type=int, default=None,
                   help=f"problems in the set (default {N_TEST}, with --tune {N_TUNE})")
    p.add_argument("--tune", action="store_true", help="the tuning set (its own seeds)")
    p.add_argument("--workers", type=int, default=2, help="grading processes (default 2)")
    p.add_argument("--executor", default="local", choices=("local", "ray"))
    p.add_argument("--address", default=None, help="Ray cluster (with --executor ray)")
    p.add_argument("--out", default="src/cbfinc/data/problems", help="output folder")
    p.add_argument("--checkpoint", default=None, help="JSONL checkpoint (default "
                   "runs/problems/{robot}_{set}_candidates.jsonl)")
    p.add_argument("--max-candidates", type=int, default=100_000)
    p.add_argument("--figure", default=None, help="effort histogram ('' for none)")
    p.add_argument("--pilot", type=int, default=0, metavar="N",
                   help="only grade the first N candidates and print their statistics")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (2 on bad input)."""
    args = _parser().parse_args(argv)
    try:
        if args.report:
            print(family_report(args.out), end="")
            if args.robot:
                fig = args.figure or f"docs/figures/family_scenes_{args.robot}.png"
                print(f"figure: {plot_family_scenes(args.robot, fig, args.out)}")
            return 0
        if args.robot is None:
            raise InvalidInputError("--robot: required (unless --report)")
        check_family(args.family, "--family")
        executor = ExecutorSettings(backend=args.executor, workers=args.workers,
                                    address=args.address)
        name = set_name(args.family, args.tune)
        if args.pilot:
            from cbfinc.experiments.problem_sets import grade_range

            ckpt = Path(args.checkpoint or f"runs/problems/{args.robot}_{name}_candidates.jsonl")
            t0 = time.perf_counter()
            settings = family_settings(args.robot, args.family)
            records = grade_range(settings, range(args.pilot),
                                  family_seed(args.family, args.tune), ckpt, executor,
                                  not args.no_progress, desc=f"{args.robot} {name} pilot")
            summary = effort_summary([records[i] for i in range(args.pilot)])
            summary["wall_time_s"] = round(time.perf_counter() - t0, 2)
            print(json.dumps(summary, indent=2))
            return 0
        n = args.n if args.n is not None else (N_TUNE if args.tune else N_TEST)
        command = "python -m cbfinc.experiments.family_sets " + shlex.join(
            sys.argv[1:] if argv is None else list(argv))
        ps = generate_family_set(args.robot, args.family, n, tune=args.tune, out_dir=args.out,
                                 executor=executor, checkpoint=args.checkpoint,
                                 max_candidates=args.max_candidates, figure=args.figure,
                                 progress=not args.no_progress, command=command)
        print(json.dumps({"robot": args.robot, "set": name, "problems": len(ps),
                          "candidates": ps.meta["candidates"],
                          "wall_time_s": ps.meta["wall_time_s"]}))
        return 0
    except CbfincError as exc:
        print(f"cbfinc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # skip interpreter teardown (nanobind's "leaked instances" report)
