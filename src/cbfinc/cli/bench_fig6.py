"""``cbfinc bench fig6``: redraw the Fig. 6 figure from a controller summary CSV
(``controller.csv``, which may summarise several runs whose rows are not at hand)."""

from __future__ import annotations

import argparse

from cbfinc.cli._args import _path_arg


def register(bsub: argparse._SubParsersAction) -> None:
    """Register ``bench fig6`` on the bench subparsers ``bsub``."""
    c = bsub.add_parser("fig6", help="redraw the Fig. 6 figure of a controller "
                        "summary CSV (controller.csv of `bench controller`)")
    c.add_argument("--csv", required=True, type=_path_arg, help="a controller.csv summary")
    c.add_argument("--png", required=True, type=_path_arg, help="the figure to write")
    c.set_defaults(func=_cmd_bench_fig6)


def _cmd_bench_fig6(args: argparse.Namespace) -> int:
    from cbfinc.experiments.controller_report import redraw_figure

    summary = redraw_figure(args.csv, args.png)
    print(f"{len(summary.cells)} cells; figure: {args.png}")
    return 0
