"""``cbfinc bench arena``: the planner arena, success rate against wall-clock budget for every
planner (parallel, resumable)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cbfinc.cli import runs
from cbfinc.cli._robot_arg import robot_list
from cbfinc.cli.runs import _bench, _executor_settings, _ints, _names
from cbfinc.methods import ARENA_METHODS, METHODS


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench arena`` on the bench subparsers ``bsub``."""
    ar = runs._bench_parser(bsub, "arena", "planner arena: success rate against wall-clock "
                            "budget for every planner (parallel, resumable; rows.jsonl + "
                            "arena.md/.csv/.png)", robots="panda,magician", func=_cmd_bench_arena)
    ar.add_argument("--methods", default=",".join(ARENA_METHODS),
                    help=f"comma-separated: {', '.join(METHODS)} "
                         f"(default {','.join(ARENA_METHODS)})")
    runs._add_seeds_arg(ar)
    ar.add_argument("--budgets", default="0.05:20:12",
                    help="wall-clock budgets [s]: LOW:HIGH:N log-spaced, or a comma list; "
                         "each run's time limit is the largest (default 0.05:20:12)")
    runs._add_limit_arg(ar, "each robot's set")
    ar.add_argument("--set", dest="difficulty", default="hard",
                    help="the shipped problem set (default hard)")
    ar.add_argument("--validator", default="discrete",
                    help="RRT methods' edge validator: discrete (default) or certified")
    runs._add_bench_run_args(ar, out="runs/arena")


def _cmd_bench_arena(args: argparse.Namespace) -> int:
    from cbfinc.experiments import arena_report
    from cbfinc.experiments.arena import ARENA_ROWS, ArenaSettings, parse_budgets, run_arena

    def run_bench(out: Path) -> list[dict[str, Any]]:
        settings = ArenaSettings(
            robots=robot_list(args.robots), methods=_names(args.methods),
            seeds=_ints(args.seeds, "--seeds"), budgets=parse_budgets(args.budgets),
            limit=args.limit, difficulty=args.difficulty, validator=args.validator)
        run = run_arena(settings, out, progress=not args.quiet,
                        executor=_executor_settings(args))
        print(f"{runs._trials_done(run)}(problems per set: {run.set_sizes}; "
              f"{run.wall_time:.1f} s); rows in {run.path}")
        return run.rows

    return _bench(args, run_bench, ARENA_ROWS, "--report-only: no rows in {}", arena_report)
