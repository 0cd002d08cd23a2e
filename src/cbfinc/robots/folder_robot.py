"""A robot loaded from its robot folder (``cbfinc robot setup``'s output), and the registry of
the folders loaded in this process.

``load_robot("robots/ur5")`` (the folder, holding ``profile.json``) loads the folder's URDF
and SRDF with the profile's name and floor exemptions, and remembers the folder under the
robot's name, so that the name-keyed lookups above the robots layer (the benchmark profile of
:func:`cbfinc.methods.profiles.get_profile`: node limit, trained models, problem sets) find
the folder's files; :func:`cbfinc.planning.problem.shipped_problem_set` finds its problem
sets. A worker process that loads the same folder registers it too.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from cbfinc.errors import InvalidInputError
from cbfinc.robots.profile import read_profile
from cbfinc.robots.robot import Robot
from cbfinc.robots.robot_folder import PROFILE_NAME

#: The problem-set grading of a folder whose profile names none (``"problem_sets"``): the
#: Panda's effort thresholds (E1, E2) and BIT* budget [validity checks], an arm of similar
#: reach and joint count (docs/problems.md); ``cbfinc robot train`` writes them into the
#: profile, where they can be tuned for the arm.
DEFAULT_EFFORT_THRESHOLDS = (600, 6000)
DEFAULT_BITSTAR_MAX_CHECKS = 6000

# robot name -> (folder, its profile), for the folders loaded in this process
_LOADED: dict[str, tuple[Path, dict[str, Any]]] = {}


def is_robot_folder(name: object) -> bool:
    """Whether ``name`` (a string or path) is a folder holding a ``profile.json``."""
    if not isinstance(name, str | os.PathLike):
        return False
    p = Path(name)
    return p.is_dir() and (p / PROFILE_NAME).is_file()


def load_robot_folder(folder: str | os.PathLike, **kwargs: Any) -> Robot:
    """The robot of robot folder ``folder``, registered under its name.

    Args:
        folder: a folder written by ``cbfinc robot setup``.
        **kwargs: more keyword arguments of :meth:`Robot.from_urdf` (``u_max=``, ...); the
            URDF, SRDF, name and floor exemptions are the folder's.

    Raises:
        InvalidInputError: ``kwargs`` names what the folder fixes.
        FileFormatError: the profile is malformed.
        RobotModelError: the URDF or SRDF does not load.
    """
    fixed = sorted(set(kwargs) & {"srdf", "name", "floor_exempt_links"})
    if fixed:
        raise InvalidInputError(f"options: a robot folder fixes {fixed}; edit its profile.json "
                                "or run `cbfinc robot setup` again")
    root = Path(folder).absolute()
    profile = read_profile(root / PROFILE_NAME)
    robot = Robot.from_urdf(root / profile["urdf"], root / profile["srdf"],
                            name=profile["name"],
                            floor_exempt_links=profile["floor_exempt_links"], **kwargs)
    _LOADED[robot.name] = (root, profile)
    return robot


def loaded_folder(name: str) -> tuple[Path, dict[str, Any]] | None:
    """(folder, profile as read) of the robot folder loaded in this process under ``name``,
    or None. The profile is read again from disk, so that a model registered after the
    robot was loaded (``cbfinc robot train``) is seen."""
    found = _LOADED.get(name)
    if found is None:
        return None
    root = found[0]
    return root, read_profile(root / PROFILE_NAME)


def folder_problem_set_path(name: str, difficulty: str) -> Path | None:
    """The ``difficulty`` problem set that the profile of the robot folder loaded under
    ``name`` registers (``"problem_sets"``, written by ``cbfinc robot train``), or None (no
    such folder loaded, or no such set registered)."""
    found = loaded_folder(name)
    if found is None:
        return None
    root, profile = found
    files = (profile.get("problem_sets") or {}).get("files") or {}
    return root / files[difficulty] if difficulty in files else None
