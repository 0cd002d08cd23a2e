"""The Franka Emika Panda, from the ``example-robot-data`` package (real STL collision meshes)."""

from __future__ import annotations

import os

from cbfinc.errors import RobotModelError
from cbfinc.robots.robot import Robot, _package_share_dirs

#: Finger opening held fixed during planning [m per finger] (fully open).
PANDA_FINGER_OPENING = 0.04

#: Joint velocity bounds [rad/s] (Franka Emika datasheet, "Robot and interface
#: specifications": q̇_max 2.1750 rad/s for joints 1-4, 2.6100 rad/s for joints 5-7).
PANDA_VELOCITY_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)

#: Joint acceleration bounds [rad/s²] (the same Franka Emika datasheet, q̈_max: 15, 7.5, 10,
#: 12.5, 15, 20, 20). Used by the time-optimal parameterisation of
#: :mod:`cbfinc.planning.postprocess`; planning itself (q̇ = u) has no acceleration bound.
PANDA_ACCELERATION_LIMITS = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)


def panda_description_dir() -> str:
    """Folder ``.../example-robot-data/robots/panda_description`` inside the installed package.

    ``example-robot-data`` 6.x has no importable Python module, so the folder is found among the
    installed files under ``<site-packages>/cmeel.prefix/share``.
    """
    for share in _package_share_dirs():
        d = os.path.join(share, "example-robot-data", "robots", "panda_description")
        if os.path.isdir(d):
            return d
    raise RobotModelError(
        "the Panda model was not found: install the 'example-robot-data' package "
        "(pip install example-robot-data)"
    )


def panda() -> Robot:
    """The 7-DoF Panda with its fingers locked open, URDF limits, datasheet velocity
    and acceleration bounds.

    The floor is not checked against the base (``panda_link0``) and the first moving link
    (``panda_link1``), which sit on it.
    """
    d = panda_description_dir()
    return Robot.from_urdf(
        os.path.join(d, "urdf", "panda.urdf"),
        os.path.join(d, "srdf", "panda.srdf"),
        name="panda",
        locked_joints={
            "panda_finger_joint1": PANDA_FINGER_OPENING,
            "panda_finger_joint2": PANDA_FINGER_OPENING,
        },
        floor_exempt_links=("panda_link0", "panda_link1"),
        u_max=PANDA_VELOCITY_LIMITS,
        a_max=PANDA_ACCELERATION_LIMITS,
    )
