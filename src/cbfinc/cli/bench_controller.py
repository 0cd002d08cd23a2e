"""``cbfinc bench controller``: Fig. 6, the controllers alone (no planner) in static and moving
scenes (parallel, resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cbfinc.cli import runs
from cbfinc.cli._args import _float_arg, _int_arg
from cbfinc.cli._robot_arg import robot_list
from cbfinc.cli.runs import _bench, _executor_settings, _ints, _names
from cbfinc.experiments.controller_variants import VARIANT_NAMES

#: The episode protocol's real-valued options (flag, default, help), in the order --help lists
#: them (the handler passes them on to EpisodeProtocol).
_PROTOCOL_FLOATS: tuple[tuple[str, float, str], ...] = (
    ("--goal-tolerance", 0.2, "goal reached at ||q - goal||_2 <= this [rad] (default 0.2)"),
    ("--margin", 0.0, "a state is unsafe below this scene distance [m] (default 0: contact)"),
    ("--start-noise", 0.02, "per-joint uniform start perturbation drawn from the seed [rad] "
                            "(default 0.02)"),
    ("--action-noise", 0.0, "per-joint uniform action noise, fraction of u_max (default 0)"),
)


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench controller`` on the bench subparsers ``bsub``."""
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    bc = runs._bench_parser(bsub, "controller", "Fig. 6: controllers alone, no planner, static and "
                            "moving scenes (parallel, resumable; rows.jsonl + controller.md/.csv/"
                            ".png)", robots="magician,panda", func=_cmd_bench_controller)
    bc.add_argument("--settings", default="static,moving",
                    help="comma-separated: static (full observation), moving (boxes at "
                         "0.03 m/s; oCBF with LiDAR)")
    bc.add_argument("--methods", default=None,
                    help="comma-separated controller variants: "
                         f"{', '.join(VARIANT_NAMES)} (default: all this build can run, per "
                         "robot)")
    runs._add_seeds_arg(bc, "comma-separated seeds (each perturbs the start; default 0,1,2)")
    runs._add_limit_arg(bc, "each robot's set", "all 1000")
    bc.add_argument("--horizon", type=integer, default=600, help="control steps (default 600)")
    for flag, default, text in _PROTOCOL_FLOATS:
        bc.add_argument(flag, type=_float_arg, default=default, help=text)
    bc.add_argument("--stop-at-collision", action="store_true",
                    help="end an episode at its first unsafe state (default: go on, for the "
                         "per-state safety rate)")
    runs._add_bench_run_args(bc, out="runs/bench_controller",
                             out_help="folder of rows.jsonl and the report "
                                      "(default runs/bench_controller)",
                             problem_sets="{robot}.npz controller sets")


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
            robots=robot_list(args.robots), scenes=_names(args.settings),
            variants=None if args.methods is None else _names(args.methods), seeds=seeds,
            limit=args.limit, protocol=protocol, problem_dir=args.problem_dir,
        )
        run = run_controller_bench(settings, out, progress=not args.quiet,
                                   executor=_executor_settings(args))
        print(f"{runs._trials_done(run)}(variants {', '.join(settings.variants or ())}; "
              f"problems per robot: {run.set_sizes}; {run.wall_time:.1f} s); rows in {run.path}")
        return run.rows

    return _bench(args, run_bench, CONTROLLER_ROWS,
                  "--report-only: must find rows in {}, got none", controller_report)
