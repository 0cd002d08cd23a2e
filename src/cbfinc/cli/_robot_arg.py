"""``--robot NAME|ARM.urdf`` with ``--srdf FILE``: the robot of a command, loaded and checked.

A URDF robot's SRDF (the link pairs never checked for self-collision) is ``--srdf`` where given,
else the one found beside the URDF (:mod:`cbfinc.robots.srdf_lookup`: ``<stem>.srdf`` in the
URDF's folder, then ``../srdf/<stem>.srdf``), announced on stderr in one line. A URDF robot
that collides with itself at its default configuration is refused before any work
(:func:`cbfinc.geometry.robot_checks.check_default_configuration`).
"""

from __future__ import annotations

import argparse
import sys

from cbfinc.cli._args import _path_arg
from cbfinc.errors import InvalidInputError


def add_srdf_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--srdf FILE`` to a command that takes ``--robot``."""
    parser.add_argument("--srdf", default=None, type=_path_arg,
                        help="with --robot ARM.urdf: the SRDF whose <disable_collisions> pairs "
                             "are not checked (default: ARM.srdf beside the URDF, or "
                             "../srdf/ARM.srdf, if one exists)")


def robot_options(args: argparse.Namespace, *, announce: bool = True) -> dict:
    """The keyword arguments of :func:`cbfinc.robots.load_robot` for ``args.robot``:
    ``{"srdf": path}`` for a URDF (the given or the discovered SRDF, or None), ``{}`` for a
    built-in robot. ``announce``: print a discovered SRDF on stderr (one line)."""
    from cbfinc.robots import is_urdf_path
    from cbfinc.robots.srdf_lookup import find_srdf

    srdf = getattr(args, "srdf", None)
    if not is_urdf_path(args.robot):
        if srdf is not None:
            raise InvalidInputError(
                f"--srdf: only for a robot given as a .urdf file; the built-in robot "
                f"{args.robot!r} has its own SRDF")
        return {}
    if srdf is None:
        found = find_srdf(args.robot)
        if found is not None and announce:
            print(f"cbfinc: reading the SRDF found beside the URDF: {found} "
                  "(--srdf FILE to name another)", file=sys.stderr)
        return {"srdf": None if found is None else str(found)}
    return {"srdf": srdf}


def load_cli_robot(args: argparse.Namespace):
    """The robot of ``args.robot`` (and ``args.srdf``), a URDF robot checked for
    self-collision at its default configuration (RobotModelError: one line, exit 2)."""
    from cbfinc.geometry.robot_checks import check_default_configuration
    from cbfinc.robots import is_urdf_path, load_robot

    robot = load_robot(args.robot, **robot_options(args))
    if is_urdf_path(args.robot):
        check_default_configuration(robot)
    return robot
