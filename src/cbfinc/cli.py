"""The ``cbfinc`` command line: parse, call the library, print.

Exit status (docs/formats.md, "Exit codes"): 0 success, 1 a plan or grading that found no path,
2 bad input (one line ``cbfinc: error: ...`` on stderr, usage errors included), 3 an internal
error (one line; the traceback only with ``--debug``), 130 interrupted. Heavy imports (torch,
OMPL, matplotlib) happen inside the subcommands that need them, so ``cbfinc --help`` is instant.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from cbfinc.errors import CbfincError, InvalidInputError
from cbfinc.files import as_path, check_writable_target, ensure_folder

EXIT_OK = 0
EXIT_NOT_SOLVED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

#: Longest message printed [characters]: a hostile value echoed back stays one readable line.
_MAX_MESSAGE = 1000
#: Most digits of an integer option: every accepted value fits in an int64 and far below
#: Python's 4300-digit conversion limit.
_MAX_INT_DIGITS = 18
#: Most processes or threads one option may ask for: such options act before any settings
#: class sees them, and a huge count would exhaust the machine.
_MAX_WORKERS = 256
#: Seeds of the planners (BIT* through OMPL takes seeds below 2^31 - 1).
_MAX_SEED = 2**31 - 2

_INT_RE = re.compile(rf"[+-]?[0-9]{{1,{_MAX_INT_DIGITS}}}")
# ASCII only: float() also takes "nan", "1_0" and Unicode digits such as "٣"
_FLOAT_RE = re.compile(
    r"[+-]?(?:[0-9]{1,40}(?:\.[0-9]{0,40})?|\.[0-9]{1,40})(?:[eE][+-]?[0-9]{1,4})?"
)
_PROBLEM_RE = re.compile(r"(easy|hard):([0-9]{1,9})")


def _shown(text: str, limit: int = 40) -> str:
    """``repr(text)``, cut to ``limit`` characters: a 5000-digit value is not echoed whole."""
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}... ({len(text)} characters)"


def _int_arg(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=``: a plain ASCII integer (optionally in [lo, hi]), else one line."""

    def parse(text: str) -> int:
        if not _INT_RE.fullmatch(text):
            raise argparse.ArgumentTypeError(
                f"must be an integer of at most {_MAX_INT_DIGITS} ASCII digits, got {_shown(text)}"
            )
        value = int(text)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            span = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {value}")
        return value

    return parse


def _float_arg(text: str) -> float:
    """An argparse ``type=``: a finite decimal number; ``nan``, ``inf`` and ``1e999`` refused."""
    value = float(text) if _FLOAT_RE.fullmatch(text) else math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite decimal number, got {_shown(text)}")
    return value


def _path_arg(text: str) -> str:
    """An argparse ``type=`` for a file or folder: never empty (``--out ''`` once meant "the
    default" and overwrote a shipped model)."""
    try:
        as_path(text, "path")
    except InvalidInputError as exc:
        raise argparse.ArgumentTypeError(str(exc).partition(": ")[2]) from None
    return text


def _nonempty_arg(text: str) -> str:
    """An argparse ``type=`` for a name or address: not empty or blank."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must not be empty, got {text!r}")
    return text


def _parse_q(text: str, what: str) -> list[float]:
    """Joint values separated by commas and/or spaces; each a finite ASCII decimal number."""
    tokens = re.split(r"\s*,\s*|\s+", text.strip())
    if len(tokens) > 64:  # no robot has that many joints; refuse before converting them all
        raise InvalidInputError(f"{what}: expected joint values, got {len(tokens)} of them")
    for tok in tokens:
        if not _FLOAT_RE.fullmatch(tok) or not math.isfinite(float(tok)):
            raise InvalidInputError(
                f"{what}: expected finite joint values separated by commas, got {_shown(text)}"
            )
    return [float(tok) for tok in tokens]


# ---------------------------------------------------------------------------- plan / demo
def _resolve_problem(args: argparse.Namespace):
    """(robot, scene, start, goal, label) from --problem or --scene/--start/--goal."""
    from cbfinc.planning.problem import DIFFICULTIES, shipped_problem_set
    from cbfinc.robots import load_robot
    from cbfinc.scene import load_scene

    robot = load_robot(args.robot)
    given = [x is not None for x in (args.scene, args.start, args.goal)]
    if args.problem is not None:  # '' is a bad id, not "no problem given"
        if any(given):
            raise InvalidInputError("give either --problem or --scene/--start/--goal, not both")
        # ASCII digits only: str.isdigit() accepts '²', which int() refuses
        m = _PROBLEM_RE.fullmatch(args.problem)
        if m is None or m.group(1) not in DIFFICULTIES:
            raise InvalidInputError(
                "--problem: expected easy:N or hard:N (N a problem index of at most 9 digits), "
                f"got {_shown(args.problem)}"
            )
        diff, i = m.group(1), int(m.group(2))
        ps = shipped_problem_set(robot.name, diff)
        if i >= len(ps):
            raise InvalidInputError(
                f"--problem: index {i} out of range: the {robot.name} {diff} set has "
                f"{len(ps)} problems (0..{len(ps) - 1})"
            )
        pr = ps[i]
        return robot, pr.scene, pr.start, pr.goal, pr.problem_id
    if not all(given):
        raise InvalidInputError("give --problem easy:N|hard:N, or all of --scene, --start, --goal")
    scene = load_scene(args.scene)
    start = robot.check_configuration(_parse_q(args.start, "--start"), "--start")
    goal = robot.check_configuration(_parse_q(args.goal, "--goal"), "--goal")
    return robot, scene, start, goal, Path(args.scene).stem


#: Upper bound of --max-nodes. A roll-out exploration keeps up to 180 simulated states in the
#: tree (about 10 kB for the Panda), so 10^5 explorations stay near 1 GB; the Python API
#: (``RrtSettings.max_explored``) has no such bound.
MAX_NODES = 100_000


def run_planner(method: str, robot, scene, start, goal, *, seed: int = 0,
                max_nodes: int | None = None, time_limit: float | None = None,
                validator: str = "certified", model_path: str | None = None):
    """Plan with one method, finishing at the exact goal.

    Returns (summary dict, Trajectory | None, world); the summary is
    :meth:`PlanResult.summary` with ``success`` false for a BIT* path that fails its dense
    re-check (such a path is not a solution, and no trajectory is returned for it).
    """
    from cbfinc.experiments.methods import METHODS, plan_method
    from cbfinc.geometry import CollisionWorld

    if method not in METHODS:
        raise InvalidInputError(f"--planner: must be one of {', '.join(METHODS)}, got {method!r}")
    world = CollisionWorld(robot, scene)
    res = plan_method(method, robot, world, start, goal, seed=seed, max_explored=max_nodes,
                      time_limit=time_limit, validator=validator, model_path=model_path)
    summary = res.summary()
    ok = res.success and res.dense_valid is not False
    summary["success"] = ok
    return summary, res.path if ok else None, world


def _check_seed(seed: int) -> None:
    """A planner seed: every planner (BIT* included, through OMPL) takes the same range."""
    if not 0 <= seed <= _MAX_SEED:
        raise InvalidInputError(f"--seed: must be an integer in [0, {_MAX_SEED}], got {seed}")


def _check_limits(args: argparse.Namespace) -> None:
    import math

    n = args.max_nodes
    if n is not None and not 1 <= n <= MAX_NODES:
        raise InvalidInputError(f"--max-nodes: must be an integer in 1..{MAX_NODES}, got {n}")
    tl = args.time_limit
    if tl is not None and not (math.isfinite(tl) and tl > 0):
        raise InvalidInputError(f"--time-limit: must be a number of seconds > 0, got {tl}")


def _cmd_plan(args: argparse.Namespace) -> int:
    from cbfinc.experiments.plan_report import prepare_out_dir, summary_line, write_plan_outputs
    from cbfinc.files import replaced_folder

    _check_seed(args.seed)
    _check_limits(args)
    ignored = []
    if args.planner == "bitstar":
        ignored = [f for f, v in (("--max-nodes", args.max_nodes), ("--model", args.model))
                   if v is not None]
        if args.validator != "certified":
            ignored.append("--validator")
    elif args.planner != "scbf-rrt" and args.model is not None:
        ignored = ["--model"]
    if ignored:
        raise InvalidInputError(
            f"{', '.join(ignored)} has no effect with --planner {args.planner}; leave it out"
        )
    out = Path(args.out_dir)
    prepare_out_dir(out)
    robot, scene, start, goal, label = _resolve_problem(args)
    summary, traj, world = run_planner(args.planner, robot, scene, start, goal, seed=args.seed,
                                       max_nodes=args.max_nodes, time_limit=args.time_limit,
                                       validator=args.validator, model_path=args.model)
    with replaced_folder(out) as tmp:
        summary = write_plan_outputs(tmp, robot, scene, world, traj, summary,
                                     f"{robot.name} {label}: {args.planner}")
    print(summary_line(args.planner, summary))
    print(f"outputs in {out}/" + (" (no path: nothing but summary.json)" if traj is None else ""))
    return 0 if summary["success"] else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    import matplotlib.pyplot as plt
    import numpy as np

    from cbfinc.experiments.plan_report import prepare_out_dir, summary_line, write_plan_outputs
    from cbfinc.experiments.viz import plot_clearance, plot_path, save_figure
    from cbfinc.files import replaced_folder

    _check_seed(args.seed)
    args.scene = args.start = args.goal = None
    out = Path(args.out_dir)
    prepare_out_dir(out)
    robot, scene, start, goal, label = _resolve_problem(args)
    methods = ["rrt", "scbf-rrt"]
    trajs, clear = {}, {}
    fig = plt.figure(figsize=(12, 5.5))
    with replaced_folder(out) as tmp:
        for k, method in enumerate(methods):
            summary, traj, world = run_planner(method, robot, scene, start, goal, seed=args.seed)
            summary = write_plan_outputs(tmp / method, robot, scene, world, traj, summary,
                                         f"{robot.name} {label}: {method}")
            print(summary_line(method, summary))
            ax = fig.add_subplot(1, 2, k + 1, projection="3d")
            if traj is not None:
                t30 = traj.resample(1 / 30, keep_corners=True)
                trajs[method] = t30
                clear[method] = [world.distance(q, t) for q, t in zip(t30.states, t30.times,
                                                                      strict=True)]
                plot_path(robot, scene, t30.states, ax=ax,
                          title=f"{method}: solved, {summary['explored_nodes']} explored")
            else:
                plot_path(robot, scene, np.array([start, goal]), ax=ax, n_ghosts=2,
                          title=f"{method}: not solved in {summary['explored_nodes']} "
                                "explorations (start green, goal red)")
        save_figure(fig, tmp / "comparison.png")
        if clear:
            save_figure(plot_clearance({m: t.times for m, t in trajs.items()},
                                       {m: np.array(c) for m, c in clear.items()},
                                       title=f"{robot.name} {label}"),
                        tmp / "clearance.png")
    print(f"outputs in {out}/ (comparison.png, clearance.png, one folder per method)")
    return 0


# ---------------------------------------------------------------------------- problems
def _cmd_problems_generate(args: argparse.Namespace) -> int:
    from cbfinc.experiments import problem_sets

    argv = ["--robot", args.robot, "--n-easy", str(args.n_easy), "--n-hard", str(args.n_hard),
            "--workers", str(args.workers), "--executor", args.executor, "--out", args.out,
            "--seed", str(args.seed)]
    if args.address is not None:
        argv += ["--address", args.address]
    return int(problem_sets.main(argv) or 0)


def _cmd_problems_show(args: argparse.Namespace) -> int:
    import numpy as np

    from cbfinc.planning.problem import load_problem_set, shipped_problem_set

    ps = load_problem_set(args.file) if args.file else shipped_problem_set(args.robot,
                                                                           args.difficulty)
    if args.index is None:
        eff = np.array([p.effort for p in ps])
        meta = ps.meta
        print(f"{len(ps)} {ps.robot} {ps.difficulty} problems; BIT* effort (validity checks to "
              f"first solution): median {np.median(eff):.0f}, range {eff.min()}..{eff.max()}; "
              f"thresholds {meta.get('effort_thresholds')}; made by: {meta.get('command')}")
        return 0
    if not 0 <= args.index < len(ps):
        raise InvalidInputError(f"--index: must be in 0..{len(ps) - 1}, got {args.index}")
    p = ps[args.index]
    print(f"{p.problem_id}: effort {p.effort} ({p.difficulty}), seed {p.seed}, "
          f"{len(p.scene.boxes)} boxes")
    print("start " + ",".join(repr(float(x)) for x in p.start))
    print("goal  " + ",".join(repr(float(x)) for x in p.goal))
    if args.scene_out:
        from cbfinc.scene import save_scene

        save_scene(p.scene, args.scene_out)
        print(f"scene written to {args.scene_out}")
    return 0


def _cmd_problems_grade(args: argparse.Namespace) -> int:
    import numpy as np

    from cbfinc.experiments.problem_sets import DEFAULT_MAX_CHECKS, DEFAULT_THRESHOLDS
    from cbfinc.geometry import CollisionWorld
    from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
    from cbfinc.robots import load_robot
    from cbfinc.scene import load_scene

    _check_seed(args.seed)
    robot = load_robot(args.robot)
    scene = load_scene(args.scene)
    start = robot.check_configuration(_parse_q(args.start, "--start"), "--start")
    goal = robot.check_configuration(_parse_q(args.goal, "--goal"), "--goal")
    world = CollisionWorld(robot, scene)
    res = solve_bitstar(robot, world, np.asarray(start), np.asarray(goal),
                        BitStarSettings(seed=args.seed,
                                        max_checks=DEFAULT_MAX_CHECKS.get(robot.name, 20000)))
    e1, e2 = DEFAULT_THRESHOLDS.get(robot.name, (None, None))
    if not res.success:
        print(f"BIT* found no solution within {res.collision_checks} checks: not a valid problem")
        return 1
    if not res.dense_valid:
        print("BIT*'s path fails the 0.005 rad dense re-check: not a valid problem "
              "(the shipped sets drop such candidates)")
        return 1
    kind = "easy" if e1 is not None and res.collision_checks < e1 else (
        "hard" if e2 is not None and res.collision_checks <= e2 else "beyond the hard band")
    print(f"effort {res.collision_checks} BIT* checks -> {kind} (easy < {e1} <= hard <= {e2})")
    return 0


# ---------------------------------------------------------------------------- long runs
def _add_executor_args(sp: argparse.ArgumentParser) -> None:
    """--executor, --address and --workers of the commands that run on the executor."""
    sp.add_argument("--executor", default="local", choices=("local", "ray"),
                    help="local: a process pool on this machine (default); ray: Ray actors "
                         "(needs pip install 'cbfinc[ray]')")
    sp.add_argument("--address", default=None, type=_nonempty_arg,
                    help="Ray cluster to join (with --executor ray; default: start a local one)")
    sp.add_argument("--workers", type=_int_arg(1, _MAX_WORKERS), default=2,
                    help="worker processes or Ray actors (default 2; local 1: in this process)")


def _executor_settings(args: argparse.Namespace):
    from cbfinc.experiments.executor import ExecutorSettings

    return ExecutorSettings(backend=args.executor, workers=args.workers, address=args.address)


# ---------------------------------------------------------------------------- collect / train
def _cmd_collect(args: argparse.Namespace) -> int:
    from cbfinc.cbf.collect import CollectSettings, collect_dataset

    settings = CollectSettings(
        n_scenes=args.scenes,
        samples_per_scene=args.samples_per_scene,
        rollouts_per_scene=args.rollouts_per_scene,
        rollout_steps=args.rollout_steps,
        action_noise=args.action_noise,
        fd_step=args.fd_step,
        seed=args.seed,
    )
    ds = collect_dataset(args.robot, settings, args.out, executor=_executor_settings(args),
                         progress=not args.quiet)
    counts = ds.class_counts()
    total = sum(counts.values())
    share = ", ".join(f"{k} {v} ({100 * v / total:.1f} %)" for k, v in counts.items())
    print(f"wrote {args.out}: {total} samples from {args.scenes} scenes: {share}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from cbfinc.cbf.checkpoint import save_checkpoint
    from cbfinc.cbf.dataset import CbfDataset
    from cbfinc.cbf.train import TrainSettings, train_state_cbf
    from cbfinc.robots import load_robot

    robot = load_robot(args.robot)
    settings = TrainSettings(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                             seed=args.seed, num_threads=args.threads)
    # Defaults stay under runs/: the shipped model is replaced only by naming it in --out.
    default_dir = Path("runs") / "train" / robot.name
    out = Path(args.out) if args.out is not None else default_dir / f"{robot.name}_scbf.pt"
    log_dir = Path(args.log_dir) if args.log_dir is not None else default_dir
    check_writable_target(out, "--out")  # refused before the training, not after it
    ds = CbfDataset.load(args.data)
    if ds.meta.get("robot") != robot.name:
        raise InvalidInputError(
            f"dataset {args.data} was collected for robot '{ds.meta.get('robot')}', "
            f"not '{robot.name}'"
        )
    ensure_folder(log_dir, "--log-dir")  # created only once the input is known to be good
    result = train_state_cbf(ds, robot.name, robot.lower, robot.upper, robot.u_max, settings,
                             log_dir=log_dir, progress=not args.quiet)
    save_checkpoint(out, result.model, robot_name=robot.name, n_dof=robot.n_dof,
                    settings_dict=settings.to_dict(), train_info=result.summary())
    best = result.history[result.best_epoch - 1] if result.history else {}
    rates = ", ".join(f"{k} {100 * v:.2f} %" for k, v in best.items() if k.startswith("val_sat_")
                      and not k.endswith("_margin"))
    print(f"wrote {out} (best epoch {result.best_epoch}, {result.wall_time:.0f} s); "
          f"validation satisfaction: {rates}; logs in {log_dir}")
    return 0


def _cmd_bench_table1(args: argparse.Namespace) -> int:
    import time

    from cbfinc.experiments.table1 import (
        Table1Settings,
        format_markdown,
        read_rows,
        run_table1,
        summarise,
        write_report,
    )

    def names(text: str) -> tuple[str, ...]:
        return tuple(x.strip() for x in text.split(",") if x.strip())

    def ints(text: str, what: str) -> tuple[int, ...]:
        try:
            return tuple(int(x) for x in names(text))
        except ValueError:
            raise InvalidInputError(
                f"{what}: expected integers separated by commas, got {text!r}"
            ) from None

    out = Path(args.out)
    t0 = time.perf_counter()
    if args.report_only:
        rows = read_rows(out / "rows.jsonl")
        if not rows:
            raise InvalidInputError(f"--report-only: no rows in {out / 'rows.jsonl'}")
    else:
        settings = Table1Settings(
            robots=names(args.robots), difficulties=names(args.difficulties),
            methods=names(args.methods), seeds=ints(args.seeds, "--seeds"), limit=args.limit,
            validator=args.validator, problem_dir=args.problem_dir,
        )
        executor = _executor_settings(args)
        run = run_table1(settings, out, progress=not args.quiet, executor=executor)
        rows = run.rows
        print(f"{run.n_new} trials run, {run.n_skipped} already done, of {run.n_trials} "
              f"(problems per set: {run.set_sizes}); rows in {run.path}")
    paths = write_report(rows, out)
    print(format_markdown(summarise(rows), rows), end="")
    print(f"report: {paths['md']}, {paths['csv']}, {paths['png']} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


# ---------------------------------------------------------------------------- parser
class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line like every other bad input (exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        text = _one_line(f"{message} (see '{self.prog} --help')")
        self.exit(EXIT_BAD_INPUT, f"cbfinc: error: {text}\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (its subparsers are :class:`_Parser` too)."""
    p = _Parser(
        prog="cbfinc",
        description="CBF-INC-RRT: motion planning for robot arms with a learned CBF steer.",
        epilog="Exit status: 0 success, 1 no path found, 2 bad input, 3 internal error, "
               "130 interrupted.",
    )
    p.add_argument("--debug", action="store_true",
                   help="on an internal error, print its traceback")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    n_workers = _int_arg(1, _MAX_WORKERS)  # used before any settings class sees it

    c = sub.add_parser("collect", help="collect sCBF-INF training data (uniform + LQR roll-outs)")
    c.add_argument("--robot", required=True, help="panda or magician")
    c.add_argument("--out", required=True, type=_path_arg,
                   help="output dataset (.npz, cbfinc.cbfdata v1)")
    c.add_argument("--scenes", type=integer, default=100)
    c.add_argument("--samples-per-scene", type=integer, default=750)
    c.add_argument("--rollouts-per-scene", type=integer, default=8)
    c.add_argument("--rollout-steps", type=integer, default=60)
    c.add_argument("--action-noise", type=_float_arg, default=0.3, help="fraction of u_max")
    c.add_argument("--fd-step", type=_float_arg, default=None,
                   help="also store d(q + δe_i) for the numeric Lie derivative [rad]")
    c.add_argument("--seed", type=integer, default=0)
    _add_executor_args(c)
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=_cmd_collect)

    t = sub.add_parser("train", help="train sCBF-INF on a collected dataset")
    t.add_argument("--robot", required=True)
    t.add_argument("--data", required=True, type=_path_arg,
                   help="dataset .npz from `cbfinc collect`")
    t.add_argument("--out", default=None, type=_path_arg,
                   help="checkpoint path (default: runs/train/ROBOT/ROBOT_scbf.pt; the "
                        "shipped model is replaced only when named here)")
    t.add_argument("--log-dir", default=None, type=_path_arg,
                   help="where history.csv + learning_curves.png go (default runs/train/ROBOT)")
    t.add_argument("--epochs", type=integer, default=100)
    t.add_argument("--batch-size", type=integer, default=256)
    t.add_argument("--lr", type=_float_arg, default=5e-4)
    t.add_argument("--seed", type=integer, default=0)
    t.add_argument("--threads", type=n_workers, default=2)
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=_cmd_train)

    def add_problem_args(sp):
        sp.add_argument("--robot", default="panda", help="panda (default) or magician")
        sp.add_argument("--problem", default=None,
                        help="a shipped problem: easy:N or hard:N")
        sp.add_argument("--seed", type=integer, default=0)
        sp.add_argument("--out-dir", default="out/plan", type=_path_arg)

    pl = sub.add_parser("plan", help="plan one problem to its exact goal; write trajectory, "
                        "picture, clearance")
    add_problem_args(pl)
    pl.add_argument("--scene", default=None, type=_path_arg,
                    help="scene JSON file (cbfinc.scene v1)")
    pl.add_argument("--start", default=None, help="start joint values, comma-separated [rad]")
    pl.add_argument("--goal", default=None, help="goal joint values, comma-separated [rad]")
    pl.add_argument("--planner", default="rrt",
                    help="rrt (LQR steer), rrt-line (straight line), scbf-rrt, bitstar")
    pl.add_argument("--max-nodes", type=integer, default=None,
                    help=f"exploration limit, at most {MAX_NODES} (default: 500 Panda, "
                         "200 Magician)")
    pl.add_argument("--time-limit", type=_float_arg, default=None, metavar="SECONDS",
                    help="wall-clock limit of the search (default: none; BIT* 10 s); a limit "
                         "makes the result depend on the machine")
    pl.add_argument("--validator", default="certified", help="certified (default) or discrete")
    pl.add_argument("--model", default=None, type=_path_arg,
                    help="sCBF checkpoint (default: the shipped one)")
    pl.set_defaults(func=_cmd_plan)

    de = sub.add_parser("demo", help="plan a shipped problem with RRT and sCBF-INC-RRT")
    add_problem_args(de)
    de.set_defaults(func=_cmd_demo, problem="hard:0", out_dir="out/demo")

    pr = sub.add_parser("problems", help="generate, grade or show problem sets")
    psub = pr.add_subparsers(dest="problems_command", metavar="ACTION")
    psub.required = True
    g = psub.add_parser("generate", help="generate and grade the easy/hard sets of a robot")
    g.add_argument("--robot", required=True)
    g.add_argument("--n-easy", type=integer, default=1000)
    g.add_argument("--n-hard", type=integer, default=1000)
    _add_executor_args(g)
    g.add_argument("--out", default="runs/problems", type=_path_arg,
                   help="output folder (default runs/problems; the shipped sets are "
                        "replaced only when named here: src/cbfinc/data/problems)")
    g.add_argument("--seed", type=integer, default=0)
    g.set_defaults(func=_cmd_problems_generate)
    sh = psub.add_parser("show", help="summarise a problem set, or print one problem")
    sh.add_argument("--robot", default="panda")
    sh.add_argument("--difficulty", default="hard", choices=("easy", "hard"))
    sh.add_argument("--file", default=None, type=_path_arg,
                    help="a problem-set .npz instead of a shipped one")
    sh.add_argument("--index", type=integer, default=None)
    sh.add_argument("--scene-out", default=None, type=_path_arg,
                    help="write the problem's scene JSON here")
    sh.set_defaults(func=_cmd_problems_show)
    gr = psub.add_parser("grade", help="grade a problem by BIT* effort")
    gr.add_argument("--robot", required=True)
    gr.add_argument("--scene", required=True, type=_path_arg)
    gr.add_argument("--start", required=True)
    gr.add_argument("--goal", required=True)
    gr.add_argument("--seed", type=integer, default=0,
                    help="BIT*'s seed; a shipped problem's effort is reproduced with the seed "
                         "`problems show --index N` prints")
    gr.set_defaults(func=_cmd_problems_grade)

    be = sub.add_parser("bench", help="benchmarks of the paper (Table I)")
    bsub = be.add_subparsers(dest="bench_command", metavar="BENCH")
    bsub.required = True
    t1 = bsub.add_parser("table1", help="Table I: RRT vs sCBF-INC-RRT on the easy/hard sets "
                         "(parallel, resumable; rows.jsonl + table1.md/.csv/.png)")
    t1.add_argument("--robots", default="magician,panda", help="comma-separated robot names")
    t1.add_argument("--difficulties", default="easy,hard", help="comma-separated: easy,hard")
    t1.add_argument("--methods", default="rrt,scbf-rrt",
                    help="comma-separated: rrt, rrt-line, scbf-rrt")
    t1.add_argument("--seeds", default="0,1,2", help="comma-separated planner seeds")
    t1.add_argument("--limit", type=integer, default=None,
                    help="only the first N problems of each set (default: all)")
    t1.add_argument("--validator", default="discrete", help="discrete (default) or certified")
    _add_executor_args(t1)
    t1.add_argument("--problem-dir", default=None, type=_path_arg,
                    help="folder of {robot}_{difficulty}.npz sets (default: the shipped ones)")
    t1.add_argument("--out", default="runs/table1", type=_path_arg,
                    help="folder of rows.jsonl and the report")
    t1.add_argument("--report-only", action="store_true",
                    help="only rebuild the report from OUT/rows.jsonl")
    t1.add_argument("--quiet", action="store_true", help="no progress bar")
    t1.set_defaults(func=_cmd_bench_table1)
    return p


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--start -0.1,0.2`` → ``--start=-0.1,0.2``: argparse would take ``-0.1,...`` for an
    option, and joint values often start with a minus sign."""
    out, it = [], iter(argv)
    for tok in it:
        if tok in ("--start", "--goal"):
            nxt = next(it, None)
            out.append(tok if nxt is None else f"{tok}={nxt}")
        else:
            out.append(tok)
    return out


def _one_line(text: str) -> str:
    """``text`` on one line of at most :data:`_MAX_MESSAGE` characters."""
    text = " ".join(text.split("\n")).strip()
    return text if len(text) <= _MAX_MESSAGE else text[:_MAX_MESSAGE] + "..."


def _error(text: str) -> int:
    print(f"cbfinc: error: {_one_line(text)}", file=sys.stderr)
    return EXIT_BAD_INPUT


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; return its exit status (never raises, but for SystemExit's code).

    0 success, 1 not solved, 2 bad input (one line on stderr), 3 internal error (one line; the
    traceback with ``--debug``), 130 interrupted.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:  # --help (0) or a usage error, already printed as one line
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    try:
        return int(args.func(args) or EXIT_OK)
    except CbfincError as exc:
        return _error(str(exc) or type(exc).__name__)
    except OSError as exc:  # a file or folder the user named could not be read or written
        where = f" ({exc.filename})" if exc.filename else ""
        return _error(f"{exc.strerror or exc}{where}")
    except KeyboardInterrupt:
        print("cbfinc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemExit as exc:  # a wrapped module's own argument parser gave up
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    except Exception as exc:  # a bug, not the user's input: say so, keep the trace for --debug
        if args.debug:
            traceback.print_exc()
        message = str(exc).strip().split("\n")[0] if str(exc).strip() else "(no message)"
        print(_one_line(f"cbfinc: internal error: {type(exc).__name__}: {message}")
              + " (run with --debug for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


def console_main() -> None:
    """Entry point of the ``cbfinc`` script.

    OMPL's nanobind bindings print a long "leaked instances" report at interpreter exit (harmless);
    when OMPL was used, exit right after flushing so users see only cbfinc's own output.
    """
    code = main()
    if "ompl" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console_main()
