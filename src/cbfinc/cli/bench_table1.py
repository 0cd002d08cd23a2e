"""``cbfinc bench table1``: Table I, RRT against sCBF-INC-RRT (and the other Table I methods) on
the easy/hard sets or the structured families (parallel, resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cbfinc.cli import runs
from cbfinc.cli._args import _int_arg, _path_arg
from cbfinc.cli.runs import _bench, _executor_settings, _ints, _names
from cbfinc.methods import TABLE1_METHODS


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench table1`` on the bench subparsers ``bsub``."""
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    t1 = bsub.add_parser("table1", help="Table I: RRT vs sCBF-INC-RRT on the easy/hard sets "
                         "(parallel, resumable; rows.jsonl + table1.md/.csv/.png)")
    t1.add_argument("--robots", default="magician,panda", help="comma-separated robot names")
    t1.add_argument("--difficulties", default="easy,hard",
                    help="comma-separated problem sets: easy, hard, structured families "
                         "(shelf, cage, table, wall, pile) or FAMILY-tune (default easy,hard)")
    t1.add_argument("--methods", default="rrt,scbf-rrt",
                    help=f"comma-separated: {', '.join(TABLE1_METHODS)}")
    t1.add_argument("--seeds", default="0,1,2", help="comma-separated planner seeds")
    t1.add_argument("--limit", type=integer, default=None,
                    help="only the first N problems of each set (default: all)")
    t1.add_argument("--validator", default="discrete", help="discrete (default) or certified")
    runs._add_executor_args(t1)
    t1.add_argument("--problem-dir", default=None, type=_path_arg,
                    help="folder of {robot}_{set}.npz sets (default: the shipped ones)")
    t1.add_argument("--out", default="runs/table1", type=_path_arg,
                    help="folder of rows.jsonl and the report")
    t1.add_argument("--report-only", action="store_true",
                    help="only rebuild the report from OUT/rows.jsonl")
    t1.add_argument("--quiet", action="store_true", help="no progress bar")
    t1.set_defaults(func=_cmd_bench_table1)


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
