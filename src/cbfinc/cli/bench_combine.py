"""``cbfinc bench combine``: one Table I report from the rows files of several runs
(:mod:`cbfinc.experiments.table1_combine`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cbfinc.cli._args import _int_arg, _path_arg
from cbfinc.cli.runs import _ints, _names


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench combine`` on the bench subparsers ``bsub``."""
    c = bsub.add_parser("combine", help="one Table I report from the rows files of "
                        "several runs: the first row of each trial kept (table1.md/.csv/.png)")
    c.add_argument("--rows", required=True, help="comma-separated rows files (.jsonl[.gz])")
    c.add_argument("--limit", type=_int_arg(), default=None,  # range checked by combine_report
                   help="first N problems of each set")
    c.add_argument("--seeds", default=None, help="comma-separated seeds (default: all)")
    c.add_argument("--methods", default=None, help="comma-separated methods (default: all)")
    c.add_argument("--baseline", default="rrt", help="the method the others are compared with "
                   "(default rrt)")
    c.add_argument("--out", required=True, type=_path_arg,
                   help="folder of table1.md/.csv/.png")
    c.set_defaults(func=_cmd_bench_combine)


def _cmd_bench_combine(args: argparse.Namespace) -> int:
    from cbfinc.experiments.table1_combine import combine_report

    rows, written = combine_report(
        [Path(x) for x in _names(args.rows)], args.out, limit=args.limit,
        seeds=None if args.seeds is None else _ints(args.seeds, "--seeds"),
        methods=None if args.methods is None else _names(args.methods),
        baseline=args.baseline)
    print(f"{len(rows)} rows; report: {', '.join(str(v) for v in written.values())}")
    return 0
