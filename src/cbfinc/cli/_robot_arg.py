"""``--robot NAME|FOLDER|ARM.urdf`` with ``--srdf FILE``: the robot of a command, loaded and
checked.

A robot folder (``cbfinc robot setup``, or a shipped one under ``cbfinc/robots/folders``) holds
its URDF, SRDF and ``profile.json``; its profile is registered for the process
(:func:`cbfinc.robots.load_folder_robot`), so the planner defaults, models and
problem sets it names are the ones every part uses. A folder without a valid profile is one
line, exit 2.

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
    built-in robot or a robot folder. ``announce``: print a discovered SRDF on stderr (one line)."""
    from cbfinc.robots import is_robot_folder, is_urdf_path
    from cbfinc.robots.srdf_lookup import find_srdf

    srdf = getattr(args, "srdf", None)
    if is_robot_folder(args.robot):
        if srdf is not None:
            raise InvalidInputError(f"--srdf: a robot folder has its own SRDF (see its "
                                    f"profile.json), got --robot {args.robot}")
        return {}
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
    """The robot of ``args.robot`` (and ``args.srdf``); a URDF or folder robot checked for
    self-collision at its default configuration (RobotModelError: one line, exit 2)."""
    from cbfinc.geometry.robot_checks import check_default_configuration
    from cbfinc.robots import ROBOT_NAMES, load_robot

    robot = load_robot(args.robot, **robot_options(args))
    if not (isinstance(args.robot, str) and args.robot.lower() in ROBOT_NAMES):
        check_default_configuration(robot)
    return robot


def robot_list(text: str) -> tuple[str, ...]:
    """A comma list of robots (``--robots magician,panda,./ur5``): names as given, robot
    folders loaded and their profiles registered (their names returned), for the benchmarks'
    settings, which look robots up by name (the workers they start find the folders too).

    Raises:
        InvalidInputError: a URDF (set it up first).
        FileFormatError: a folder without a valid ``profile.json``.
    """
    from cbfinc.robots import is_robot_folder, is_urdf_path
    from cbfinc.robots.robot_profile import load_profile, register_profile

    out = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        if is_urdf_path(item):
            raise InvalidInputError(f"--robots: takes robot names or robot folders, not a "
                                    f"URDF; make a folder with: cbfinc robot setup {item}")
        out.append(register_profile(load_profile(item)).name if is_robot_folder(item) else item)
    return tuple(out)


def robot_name(args: argparse.Namespace) -> str:
    """The robot name of ``args.robot`` for commands that look robots up by name (benchmarks,
    viewers): a built-in name as given, a robot folder loaded and its profile registered (its
    name returned), a URDF refused with what to do.

    Raises:
        InvalidInputError: a bare URDF (set it up first), or an unknown name.
        FileFormatError: a folder without a valid ``profile.json``.
    """
    from cbfinc.robots import is_robot_folder, is_urdf_path, robot_names
    from cbfinc.robots.robot_profile import load_profile, register_profile

    value = args.robot
    if is_robot_folder(value):
        return register_profile(load_profile(value)).name
    if is_urdf_path(value):
        raise InvalidInputError(f"--robot: this command takes a robot name or a robot folder, "
                                f"not a URDF; make a folder with: cbfinc robot setup {value}")
    names = robot_names()
    if isinstance(value, str) and value in names:
        return value
    if isinstance(value, str) and value.lower() in names:  # built-in names: any case
        return value.lower()
    raise InvalidInputError(f"--robot: must be one of {', '.join(names)} or a robot "
                            f"folder, got {value!r}")
