"""The long runs: ``cbfinc collect``, ``cbfinc train``, ``cbfinc bench table1`` and
``cbfinc bench controller``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from cbfinc.cli._args import _MAX_WORKERS, _int_arg, _int_list, _nonempty_arg
from cbfinc.errors import InvalidInputError
from cbfinc.files import check_writable_target, ensure_folder

if TYPE_CHECKING:
    from cbfinc.experiments.resumable import RowsFile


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
        scene_family=args.scene_family,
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
    from cbfinc.cbf.inputs import CloudInputs, StateInputs
    from cbfinc.cbf.train import TrainSettings, train_cbf
    from cbfinc.robots import load_robot

    robot = load_robot(args.robot)
    settings = TrainSettings(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                             seed=args.seed, num_threads=args.threads,
                             lr_schedule=args.lr_schedule,
                             unsafe_clearance=args.unsafe_clearance)
    cloud = args.observation == "pointcloud"
    if not cloud and (args.points_per_link is not None or args.selection is not None):
        raise InvalidInputError("--points-per-link/--selection: must be used with "
                                "--observation pointcloud, got --observation state")
    chosen = {k: v for k, v in (("points_per_link", args.points_per_link),
                                 ("selection", args.selection)) if v is not None}
    inputs = CloudInputs(**chosen) if cloud else StateInputs(settings.hidden)
    # Defaults stay under runs/: the shipped model is replaced only by naming it in --out.
    default_dir = Path("runs") / "train" / robot.name
    name = f"{robot.name}_{'ocbf' if cloud else 'scbf'}.pt"
    out = Path(args.out) if args.out is not None else default_dir / name
    log_dir = Path(args.log_dir) if args.log_dir is not None else default_dir
    check_writable_target(out, "--out")  # refused before the training, not after it
    ds = CbfDataset.load(args.data)
    if ds.meta.get("robot") != robot.name:
        raise InvalidInputError(
            f"dataset {args.data} was collected for robot '{ds.meta.get('robot')}', "
            f"not '{robot.name}'"
        )
    ensure_folder(log_dir, "--log-dir")  # created only once the input is known to be good
    result = train_cbf(ds, robot, inputs, settings, log_dir=log_dir, progress=not args.quiet)
    save_checkpoint(out, result.model, robot_name=robot.name, n_dof=robot.n_dof,
                    settings_dict=settings.to_dict(), train_info=result.summary(),
                    inputs=result.inputs)
    best = result.history[result.best_epoch - 1] if result.history else {}
    rates = ", ".join(f"{k} {100 * v:.2f} %" for k, v in best.items() if k.startswith("val_sat_")
                      and not k.endswith("_margin"))
    print(f"wrote {out} (best epoch {result.best_epoch}, {result.wall_time:.0f} s); "
          f"validation satisfaction: {rates}; logs in {log_dir}")
    return 0


# ---------------------------------------------------------------------------- bench
def _names(text: str) -> tuple[str, ...]:
    """A comma list (``"rrt, scbf-rrt"``) as its non-blank items, stripped."""
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _ints(text: str, what: str) -> tuple[int, ...]:
    """A comma list of seeds (``"0,1,2"``); ``what`` names the option in the error."""
    return _int_list(text, what)


def _bench(args: argparse.Namespace, run: Callable[[Path], list[dict[str, Any]]],
           rows_file: RowsFile, no_rows: str, report: ModuleType) -> int:
    """What ``bench table1`` and ``bench controller`` share: the rows (with ``--report-only``
    read from the output folder, else ``run(out)``, which runs the missing trials, prints what
    it did and returns every row), then the report, printed and written to the folder.

    Args:
        args: the parsed command line (``out``, ``report_only``).
        run: runs the benchmark into the output folder and returns its rows.
        rows_file: the benchmark's rows file (its name and reader).
        no_rows: the ``--report-only`` error when the file holds no rows; ``{}`` is its path.
        report: the benchmark's report module (``summarise``, ``format_markdown``,
            ``write_report``).
    Returns:
        The exit status, 0.
    """
    import time

    out = Path(args.out)
    t0 = time.perf_counter()
    if args.report_only:
        path = out / rows_file.name
        rows = rows_file.read(path)
        if not rows:
            raise InvalidInputError(no_rows.format(path))
    else:
        rows = run(out)
    paths = report.write_report(rows, out)
    print(report.format_markdown(report.summarise(rows), rows), end="")
    print(f"report: {paths['md']}, {paths['csv']}, {paths['png']} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0


def _cmd_bench_table1(args: argparse.Namespace) -> int:
    from cbfinc.experiments import table1
    from cbfinc.experiments.table1_trials import TABLE1_ROWS

    def run_bench(out: Path) -> list[dict[str, Any]]:
        settings = table1.Table1Settings(
            robots=_names(args.robots), difficulties=_names(args.difficulties),
            methods=_names(args.methods), seeds=_ints(args.seeds, "--seeds"), limit=args.limit,
            validator=args.validator, problem_dir=args.problem_dir,
        )
        executor = _executor_settings(args)
        run = table1.run_table1(settings, out, progress=not args.quiet, executor=executor)
        print(f"{run.n_new} trials run, {run.n_skipped} already done, of {run.n_trials} "
              f"(problems per set: {run.set_sizes}); rows in {run.path}")
        return run.rows

    return _bench(args, run_bench, TABLE1_ROWS, "--report-only: no rows in {}", table1)


def _cmd_bench_arena(args: argparse.Namespace) -> int:
    from cbfinc.experiments import arena_report
    from cbfinc.experiments.arena import ARENA_ROWS, ArenaSettings, parse_budgets, run_arena

    def run_bench(out: Path) -> list[dict[str, Any]]:
        settings = ArenaSettings(
            robots=_names(args.robots), methods=_names(args.methods),
            seeds=_ints(args.seeds, "--seeds"), budgets=parse_budgets(args.budgets),
            limit=args.limit, difficulty=args.difficulty, validator=args.validator)
        run = run_arena(settings, out, progress=not args.quiet,
                        executor=_executor_settings(args))
        print(f"{run.n_new} trials run, {run.n_skipped} already done, of {run.n_trials} "
              f"(problems per set: {run.set_sizes}; {run.wall_time:.1f} s); rows in {run.path}")
        return run.rows

    return _bench(args, run_bench, ARENA_ROWS, "--report-only: no rows in {}", arena_report)


def _cmd_bench_controller(args: argparse.Namespace) -> int:
    from cbfinc.experiments import controller_report
    from cbfinc.experiments.controller_bench import (
        CONTROLLER_ROWS,
        ControllerBenchSettings,
        EpisodeProtocol,
        run_controller_bench,
    )

    def run_bench(out: Path) -> list[dict[str, Any]]:
        seeds = _ints(args.seeds, "--seeds")
        protocol = EpisodeProtocol(horizon=args.horizon, goal_tolerance=args.goal_tolerance,
                                   collision_margin=args.margin, start_noise=args.start_noise,
                                   action_noise=args.action_noise,
                                   stop_at_collision=args.stop_at_collision)
        settings = ControllerBenchSettings(
            robots=_names(args.robots), scenes=_names(args.settings),
            variants=None if args.methods is None else _names(args.methods), seeds=seeds,
            limit=args.limit, protocol=protocol, problem_dir=args.problem_dir,
        )
        run = run_controller_bench(settings, out, progress=not args.quiet,
                                   executor=_executor_settings(args))
        print(f"{run.n_new} trials run, {run.n_skipped} already done, of {run.n_trials} "
              f"(variants {', '.join(settings.variants)}; problems per robot: "
              f"{run.set_sizes}; {run.wall_time:.1f} s); rows in {run.path}")
        return run.rows

    return _bench(args, run_bench, CONTROLLER_ROWS,
                  "--report-only: must find rows in {}, got none", controller_report)
