"""The long runs: ``cbfinc collect``, ``cbfinc train``, ``cbfinc bench table1`` and
``cbfinc bench controller``."""

from __future__ import annotations

import argparse
from pathlib import Path

from cbfinc.cli._args import _MAX_WORKERS, _int_arg, _nonempty_arg
from cbfinc.errors import InvalidInputError
from cbfinc.files import check_writable_target, ensure_folder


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
    from cbfinc.cbf.inputs import CloudInputs, StateInputs
    from cbfinc.cbf.train import TrainSettings, train_cbf
    from cbfinc.robots import load_robot

    robot = load_robot(args.robot)
    settings = TrainSettings(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                             seed=args.seed, num_threads=args.threads,
                             lr_schedule=args.lr_schedule)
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
                f"{what}: must be integers separated by commas, got {text!r}"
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


def _cmd_bench_controller(args: argparse.Namespace) -> int:
    import time

    from cbfinc.experiments.controller_bench import (
        ROWS_FILE,
        ControllerBenchSettings,
        EpisodeProtocol,
        read_rows,
        run_controller_bench,
    )
    from cbfinc.experiments.controller_report import format_markdown, summarise, write_report

    def names(text: str) -> tuple[str, ...]:
        return tuple(x.strip() for x in text.split(",") if x.strip())

    out = Path(args.out)
    t0 = time.perf_counter()
    if args.report_only:
        rows = read_rows(out / ROWS_FILE)
        if not rows:
            raise InvalidInputError(f"--report-only: must find rows in {out / ROWS_FILE}, "
                                    "got none")
    else:
        try:
            seeds = tuple(int(x) for x in names(args.seeds))
        except ValueError:
            raise InvalidInputError(
                f"--seeds: must be integers separated by commas, got {args.seeds!r}") from None
        protocol = EpisodeProtocol(horizon=args.horizon, goal_tolerance=args.goal_tolerance,
                                   collision_margin=args.margin, start_noise=args.start_noise,
                                   action_noise=args.action_noise,
                                   stop_at_collision=args.stop_at_collision)
        settings = ControllerBenchSettings(
            robots=names(args.robots), scenes=names(args.settings),
            variants=None if args.methods is None else names(args.methods), seeds=seeds,
            limit=args.limit, protocol=protocol, problem_dir=args.problem_dir,
        )
        run = run_controller_bench(settings, out, progress=not args.quiet,
                                   executor=_executor_settings(args))
        rows = run.rows
        print(f"{run.n_new} trials run, {run.n_skipped} already done, of {run.n_trials} "
              f"(variants {', '.join(settings.variants)}; problems per robot: "
              f"{run.set_sizes}; {run.wall_time:.1f} s); rows in {run.path}")
    paths = write_report(rows, out)
    print(format_markdown(summarise(rows), rows), end="")
    print(f"report: {paths['md']}, {paths['csv']}, {paths['png']} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0
