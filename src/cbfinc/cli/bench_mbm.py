"""``cbfinc bench mbm``: planners on the MotionBenchMaker Panda problems (resumable; rows.jsonl
+ mbm.md/.csv, VAMP's figures beside)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cbfinc.cli import runs
from cbfinc.cli._args import _float_arg, _int_arg, _path_arg
from cbfinc.cli.runs import _bench, _executor_settings, _ints, _names


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench mbm`` on the bench subparsers ``bsub``."""
    from cbfinc.experiments.mbm_bench import MBM_DEFAULT_METHODS, MBM_METHODS

    mb = bsub.add_parser("mbm", help="MotionBenchMaker: planners on the MBM Panda problems, per "
                         "family solved, median/p95 time to first solution, VAMP's figures "
                         "beside (resumable; rows.jsonl + mbm.md/.csv)")
    mb.set_defaults(func=_cmd_bench_mbm)
    mb.add_argument("--problems", default=None, type=_path_arg,
                    help="a folder written by `cbfinc problems import` (default: the shipped "
                         "350 MBM Panda development problems)")
    mb.add_argument("--methods", default=",".join(MBM_DEFAULT_METHODS),
                    help=f"comma-separated: {', '.join(MBM_METHODS)} "
                         f"(default {','.join(MBM_DEFAULT_METHODS)})")
    mb.add_argument("--families", default=None,
                    help="comma-separated families (default: all of the set)")
    mb.add_argument("--per-family", type=_int_arg(), default=None,
                    help="only the first N problems of each family (default: all)")
    mb.add_argument("--seeds", default="0", help="comma-separated planner seeds (default 0)")
    mb.add_argument("--time-limit", type=_float_arg, default=1.0,
                    help="each run's wall-clock limit [s] (default 1)")
    mb.add_argument("--validator", default="discrete",
                    help="tree planners' edge validator: discrete (default) or certified")
    mb.add_argument("--no-post", action="store_true",
                    help="do not post-process the solved paths (no length/duration after)")
    runs._add_executor_args(mb)
    # timings: one process by default, so that two trials do not share the 2 cores
    mb.set_defaults(workers=1)
    mb.add_argument("--out", default="runs/mbm", type=_path_arg,
                    help="folder of rows.jsonl and the report (default runs/mbm)")
    mb.add_argument("--report-only", action="store_true",
                    help="only rebuild the report from OUT/rows.jsonl")
    mb.add_argument("--quiet", action="store_true", help="no progress bar")


def _cmd_bench_mbm(args: argparse.Namespace) -> int:
    from cbfinc.experiments import mbm_report
    from cbfinc.experiments.mbm_bench import MBM_ROWS, MbmSettings, run_mbm

    def run_bench(out: Path) -> list[dict[str, Any]]:
        settings = MbmSettings(
            methods=_names(args.methods), seeds=_ints(args.seeds, "--seeds"),
            time_limit=args.time_limit, per_family=args.per_family,
            families=None if args.families is None else _names(args.families),
            validator=args.validator, postprocess=not args.no_post)
        run = run_mbm(settings, out, source=args.problems, progress=not args.quiet,
                      executor=_executor_settings(args))
        print(f"{runs._trials_done(run)}(valid problems per family: {run.set_sizes}; "
              f"{run.wall_time:.1f} s); rows in {run.path}")
        return run.rows

    return _bench(args, run_bench, MBM_ROWS, "--report-only: no rows in {}", mbm_report)
