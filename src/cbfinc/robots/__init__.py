"""Robot arms: the generic URDF loader, the two benchmark robots and the MBM Panda.

:func:`load_robot` picks a robot by name (``"panda"``, ``"magician"`` or ``"mbm-panda"``, the
MotionBenchMaker model of :mod:`.mbm_panda`) or loads a user's
``.urdf`` file (with an optional SRDF of pairs never checked for self-collision).
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path

from cbfinc.errors import InvalidInputError
from cbfinc.robots.folder_robot import is_robot_folder, load_robot_folder
from cbfinc.robots.magician import magician
from cbfinc.robots.mbm_panda import MBM_PANDA_NAME, mbm_panda
from cbfinc.robots.panda import panda
from cbfinc.robots.robot import CollisionBody, Robot
from cbfinc.robots.srdf_lookup import find_srdf

__all__ = ["ROBOT_NAMES", "CollisionBody", "Robot", "is_urdf_path", "load_robot", "magician",
           "mbm_panda",
           "panda"]

_FACTORIES: dict[str, Callable[..., Robot]] = {"magician": magician, "panda": panda,
                                               MBM_PANDA_NAME: mbm_panda}

ROBOT_NAMES: tuple[str, ...] = tuple(sorted(_FACTORIES))
"""Names accepted by :func:`load_robot`, sorted."""


def is_urdf_path(name: object) -> bool:
    """Whether :func:`load_robot` reads ``name`` as a URDF file (a path object, or a string
    ending in ``.urdf``) rather than as a built-in robot's name."""
    return isinstance(name, os.PathLike) or (isinstance(name, str)
                                              and name.lower().endswith(".urdf"))


def load_robot(name: str | os.PathLike, /, **kwargs) -> Robot:
    """A robot by name, or from a user's URDF file.

    Args:
        name: one of :data:`ROBOT_NAMES` (case-insensitive), the path of a ``.urdf`` file
            (positional only, so that ``name=`` can name a robot loaded from a URDF), or a
            robot folder (:mod:`cbfinc.robots.folder_robot`).
        **kwargs: passed to the factory (e.g. ``scale=`` for the Magician), or for a URDF path
            to :meth:`Robot.from_urdf` (``srdf=``, ``name=``, ``locked_joints=``,
            ``floor_exempt_links=``, ``u_max=``, ``package_dirs=``). Without ``srdf=`` a
            URDF's SRDF is the one :func:`~cbfinc.robots.srdf_lookup.find_srdf` finds beside
            it (``srdf=None``: none).

    Raises:
        InvalidInputError: ``name`` is neither a known robot nor a ``.urdf`` path, or the
            factory rejects ``kwargs``.
        RobotModelError: the URDF (or SRDF) file is missing or cannot be loaded.
    """
    if is_robot_folder(name) and not (isinstance(name, str) and name.lower() in _FACTORIES):
        return load_robot_folder(name, **kwargs)  # a `cbfinc robot setup` folder
    if is_urdf_path(name):
        kwargs = dict(kwargs)
        # no srdf= given: the one beside the URDF (cbfinc.robots.srdf_lookup), if any;
        # srdf=None: none
        srdf = kwargs.pop("srdf") if "srdf" in kwargs else find_srdf(name)
        return Robot.from_urdf(Path(name), srdf, **kwargs)
    key = name.lower() if isinstance(name, str) else None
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
