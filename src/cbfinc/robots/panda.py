"""The Franka Emika Panda, from the ``example-robot-data`` package (real STL collision meshes)."""

from __future__ import annotations

import os

from cbfinc.errors import RobotModelError
from cbfinc.robots.robot import Robot, _package_share_dirs

#: Finger opening held fixed during planning [m per finger] (fully open).
PANDA_FINGER_OPENING = 0.04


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
    """The 7-DoF Panda with its fingers locked open, URDF limits and datasheet velocity bounds.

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
        u_max=(2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    )
