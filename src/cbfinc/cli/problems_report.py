"""``cbfinc problems report``: the table of the structured families' sets in a folder
(counts, drops by reason, effort, times, sizes) and, for one robot, the figure of their scenes
(:func:`cbfinc.experiments.family_sets.family_report`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cbfinc.cli._args import _path_arg
from cbfinc.errors import InvalidInputError


def register(psub: argparse._SubParsersAction) -> None:
    """Register ``problems report`` on the problems subparsers ``psub``."""
    r = psub.add_parser("report", help="the Markdown table of the family sets in a "
                        "folder and, with --robot, the figure of that robot's family scenes")
    r.add_argument("--dir", default="src/cbfinc/data/problems", type=_path_arg,
                   help="folder of the family sets (default src/cbfinc/data/problems)")
    r.add_argument("--robot", default=None,
                   help="also draw problem 0 of each of this robot's families")
    r.add_argument("--figure", default=None, type=_path_arg,
                   help="with --robot: the figure (default "
                        "docs/figures/family_scenes_ROBOT.png)")
    r.set_defaults(func=_cmd_problems_report)


def _cmd_problems_report(args: argparse.Namespace) -> int:
    from cbfinc.experiments.family_sets import family_report, plot_family_scenes

    if args.figure is not None and args.robot is None:
        raise InvalidInputError("--figure: goes with --robot")
    if not Path(args.dir).is_dir():
        raise InvalidInputError(f"--dir: must be a folder, got {args.dir!r}")
    table = family_report(args.dir)
    if len(table.splitlines()) <= 2:  # the header and its rule: no family set in the folder
        raise InvalidInputError(f"--dir: holds no family set (ROBOT_FAMILY.npz), got {args.dir!r}")
    print(table, end="")
    if args.robot is not None:
        fig = args.figure or f"docs/figures/family_scenes_{args.robot}.png"
        print(f"figure: {plot_family_scenes(args.robot, fig, args.dir)}")
    return 0
