"""``cbfinc bench table1``: Table I, RRT against sCBF-INC-RRT (and the other Table I methods) on
the easy/hard sets or the structured families (parallel, resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cbfinc.cli import runs
from cbfinc.cli._robot_arg import robot_list
from cbfinc.cli.runs import _bench, _executor_settings, _ints, _names
from cbfinc.methods import TABLE1_METHODS


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench table1`` on the bench subparsers ``bsub``."""
    t1 = runs._bench_parser(bsub, "table1", "Table I: RRT vs sCBF-INC-RRT on the easy/hard sets "
                            "(parallel, resumable; rows.jsonl + table1.md/.csv/.png)",
                            robots="magician,panda", func=_cmd_bench_table1)
    t1.add_argument("--difficulties", default="easy,hard",
                    help="comma-separated problem sets: easy, hard, structured families "
                         "(shelf, cage, table, wall, pile) or FAMILY-tune (default easy,hard)")
    t1.add_argument("--methods", default="rrt,scbf-rrt",
                    help=f"comma-separated: {', '.join(TABLE1_METHODS)}")
    runs._add_seeds_arg(t1)
    runs._add_limit_arg(t1, "each set")
    t1.add_argument("--validator", default="discrete", help="discrete (default) or certified")
    runs._add_bench_run_args(t1, out="runs/table1", problem_sets="{robot}_{set}.npz sets")


def _cmd_bench_table1(args: argparse.Namespace) -> int:
    from cbfinc.experiments import table1
    from cbfinc.experiments.table1_trials import TABLE1_ROWS

    def run_bench(out: Path) -> list[dict[str, Any]]:
        settings = table1.Table1Settings(
            robots=robot_list(args.robots), difficulties=_names(args.difficulties),
            methods=_names(args.methods), seeds=_ints(args.seeds, "--seeds"), limit=args.limit,
            validator=args.validator, problem_dir=args.problem_dir,
        )
        executor = _executor_settings(args)
        run = table1.run_table1(settings, out, progress=not args.quiet, executor=executor)
        print(f"{runs._trials_done(run)}(problems per set: {run.set_sizes}); rows in {run.path}")
        return run.rows

    return _bench(args, run_bench, TABLE1_ROWS, "--report-only: no rows in {}", table1)
