"""``cbfinc problems controller``: generate the controller-only (Fig. 6) problem set of a robot
(:mod:`cbfinc.experiments.controller_problems`)."""

from __future__ import annotations

import argparse

from cbfinc.cli._args import _int_arg, _path_arg


def register(psub: argparse._SubParsersAction) -> None:
    """Register ``problems controller`` on the problems subparsers ``psub``."""
    integer = _int_arg()  # ranges are checked by the settings each value goes to
    c = psub.add_parser("controller", help="generate the controller-only (Fig. 6) problem set "
                        "of a robot (no grading: the controllers alone are evaluated)")
    c.add_argument("--robot", required=True, help="panda or magician")
    c.add_argument("--n", type=integer, default=1000, help="problems (default 1000)")
    c.add_argument("--seed", type=integer, default=0,
                   help="base seed: problem i uses [seed, i]")
    c.add_argument("--out", default="runs/controller_problems", type=_path_arg,
                   help="output folder of {robot}.npz (the shipped sets are replaced only "
                        "when it is named: src/cbfinc/data/controller_problems)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=_cmd_problems_controller)


def _cmd_problems_controller(args: argparse.Namespace) -> int:
    import json
    import shlex
    import sys
    from pathlib import Path

    from cbfinc.experiments.controller_problems import (
        ControllerProblemSettings,
        controller_set_summary,
        generate_controller_problems,
        save_controller_problems,
    )

    settings = ControllerProblemSettings(args.robot, base_seed=args.seed)
    command = shlex.join(["cbfinc", *sys.argv[1:]])  # recorded in the set's metadata
    ps = generate_controller_problems(settings, args.n, progress=not args.quiet,
                                      command=command)
    path = save_controller_problems(ps, Path(args.out) / f"{args.robot}.npz")
    print(json.dumps(controller_set_summary(ps, path)))
    return 0
