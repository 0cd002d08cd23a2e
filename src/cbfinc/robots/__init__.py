"""Robot arms: the generic URDF loader, the two benchmark robots and the MBM Panda.

:func:`load_robot` picks a robot by name (``"panda"``, ``"magician"`` or ``"mbm-panda"``, the
MotionBenchMaker model of :mod:`.mbm_panda`), loads a robot folder (``cbfinc robot setup``;
:mod:`.robot_profile`) or a user's ``.urdf`` file (with an optional SRDF of pairs never checked
for self-collision).
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path

from cbfinc.errors import InvalidInputError
from cbfinc.robots.magician import magician
from cbfinc.robots.mbm_panda import MBM_PANDA_NAME, mbm_panda
from cbfinc.robots.panda import panda
from cbfinc.robots.robot import CollisionBody, Robot
from cbfinc.robots.robot_profile import (
    is_robot_folder,
    load_profile,
    profile_of,
    register_profile,
    registered_names,
    robot_from_profile,
)
from cbfinc.robots.srdf_lookup import find_srdf

__all__ = ["ROBOT_NAMES", "CollisionBody", "Robot", "is_robot_folder", "is_urdf_path",
           "load_folder_robot", "load_robot", "magician", "mbm_panda", "panda", "robot_names"]

_FACTORIES: dict[str, Callable[..., Robot]] = {"magician": magician, "panda": panda,
                                               MBM_PANDA_NAME: mbm_panda}

ROBOT_NAMES: tuple[str, ...] = tuple(sorted(_FACTORIES))
"""The built-in robots' names, accepted by :func:`load_robot`, sorted."""


def robot_names() -> tuple[str, ...]:
    """The names :func:`load_robot` accepts now: :data:`ROBOT_NAMES`, then those of the robot
    folders loaded in this process (or its parent), sorted."""
    return ROBOT_NAMES + tuple(n for n in registered_names() if n not in ROBOT_NAMES)


def is_urdf_path(name: object) -> bool:
    """Whether :func:`load_robot` reads ``name`` as a URDF file (a path object, or a string
    ending in ``.urdf``, that is not a folder) rather than as a built-in robot's name."""
    if is_robot_folder(name):
        return False
    return isinstance(name, os.PathLike) or (isinstance(name, str)
                                              and name.lower().endswith(".urdf"))


def load_folder_robot(folder: str | os.PathLike, **kwargs) -> Robot:
    """The robot of the robot folder ``folder``, its profile registered
    (:func:`~cbfinc.robots.robot_profile.register_profile`); a shipped robot's folder loads
    that robot as :func:`load_robot` does by name.

    Raises:
        FileFormatError: no or a bad ``profile.json``, or joints that are not the URDF's.
        InvalidInputError: its name clashes with another robot's.
        RobotModelError: the URDF or SRDF cannot be loaded.
    """
    profile = register_profile(load_profile(folder))
    if profile.name in _FACTORIES:
        return load_robot(profile.name, **kwargs)
    return robot_from_profile(profile, **kwargs)


def load_robot(name: str | os.PathLike, /, **kwargs) -> Robot:
    """A robot by name, from a robot folder, or from a user's URDF file.

    Args:
        name: one of :data:`ROBOT_NAMES` (case-insensitive), the path of a robot folder (its
            profile is registered: :func:`load_folder_robot`)
            or the name of one registered in this process or its parent,
            or the path of a ``.urdf`` file (positional only, so that ``name=`` can name a
            robot loaded from a URDF).
        **kwargs: passed to the factory (e.g. ``scale=`` for the Magician), or for a URDF path
            to :meth:`Robot.from_urdf` (``srdf=``, ``name=``, ``locked_joints=``,
            ``floor_exempt_links=``, ``u_max=``, ``package_dirs=``). Without ``srdf=`` a
            URDF's SRDF is the one :func:`~cbfinc.robots.srdf_lookup.find_srdf` finds beside
            it (``srdf=None``: none).

    Raises:
        InvalidInputError: ``name`` is neither a known robot nor a ``.urdf`` path, or the
            factory rejects ``kwargs``.
        RobotModelError: the URDF (or SRDF) file is missing or cannot be loaded.
        FileFormatError: a folder without a valid ``profile.json``.
    """
    if is_robot_folder(name):
        return load_folder_robot(name, **kwargs)
    if is_urdf_path(name):
        kwargs = dict(kwargs)
        # no srdf= given: the one beside the URDF (cbfinc.robots.srdf_lookup), if any;
        # srdf=None: none
        srdf = kwargs.pop("srdf") if "srdf" in kwargs else find_srdf(name)
        return Robot.from_urdf(Path(name), srdf, **kwargs)
    key = name.lower() if isinstance(name, str) else None
    profile = None if key in _FACTORIES else profile_of(name)
    if profile is not None:  # a robot folder loaded earlier (or by the parent process)
        return robot_from_profile(profile, **kwargs)
    if key not in _FACTORIES:
        raise InvalidInputError(
            f"robot: must be one of {', '.join(ROBOT_NAMES)} or the path of a .urdf file, "
            f"got unknown robot {name!r}"
        )
    factory = _FACTORIES[key]
    params = inspect.signature(factory).parameters
    unknown = sorted(set(kwargs) - set(params))
    if unknown:
        raise InvalidInputError(
            f"options: robot '{key}' takes only {sorted(params) or 'none'}, got {unknown}"
        )
    return factory(**kwargs)
