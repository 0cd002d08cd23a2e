"""``cbfinc robot``: set up a robot folder from a URDF (``robot setup``)."""

from __future__ import annotations

import argparse

from cbfinc.cli import robot_train
from cbfinc.cli._args import _int_arg, _path_arg


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``robot`` (with its ``setup`` subcommand) on the command subparsers ``sub``."""
    r = sub.add_parser("robot", help="set up a robot folder from a URDF (robot setup) and "
                                     "train its learned steer (robot train)")
    rsub = r.add_subparsers(dest="robot_command", metavar="SUBCOMMAND")
    rsub.required = True
    s = rsub.add_parser(
        "setup", help="write a robot folder: URDF, SRDF with the self-collision matrix, profile",
        description="Write a robot folder for ARM.urdf: the URDF and its meshes, an SRDF with "
                    "the self-collision matrix computed as MoveIt's setup assistant does "
                    "(Adjacent, Always, Never), and profile.json (limits, tool frame, floor "
                    "exemptions, LiDAR mounts, planner defaults to tune).")
    s.add_argument("urdf", type=_path_arg, metavar="ARM.urdf", help="the robot's URDF")
    s.add_argument("--srdf", type=_path_arg, default=None,
                   help="an SRDF whose disabled pairs are kept (default: <stem>.srdf beside the "
                        "URDF or in ../srdf/, if there is one)")
    s.add_argument("--no-srdf", action="store_true",
                   help="read no SRDF even if one lies beside the URDF")
    s.add_argument("--out", type=_path_arg, default=None,
                   help="the folder to write (default: ./<robot name>)")
    s.add_argument("--force", action="store_true", help="replace an existing folder")
    s.add_argument("--tool", default=None, help="the tool frame's link (default: the last link)")
    s.add_argument("--mounts", default=None, metavar="LINK,LINK",
                   help="the LiDARs' links (default: nearest to 50 %% and 85 %% of the chain)")
    s.add_argument("--samples", type=_int_arg(0, 10_000_000), default=10_000,
                   help="uniform configurations of the self-collision sampling (default 10000)")
    s.add_argument("--seed", type=_int_arg(0, 2**32 - 1), default=0)
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_setup)
    robot_train.register(rsub)


def _cmd_setup(args: argparse.Namespace) -> int:
    from cbfinc.errors import InvalidInputError
    from cbfinc.robots.setup import report, setup_robot

    if args.no_srdf and args.srdf is not None:
        raise InvalidInputError("--srdf and --no-srdf: give one of them")
    mounts = None
    if args.mounts is not None:
        mounts = [m.strip() for m in args.mounts.split(",") if m.strip()]
    result = setup_robot(args.urdf, False if args.no_srdf else args.srdf, out=args.out,
                         tool=args.tool, mounts=mounts, samples=args.samples, seed=args.seed,
                         force=args.force, progress=not args.quiet)
    print(report(result))
    return 0
