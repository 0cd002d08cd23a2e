"""The Franka Emika Panda, from the ``example-robot-data`` package (real STL collision meshes).

Everything but the model files is in its robot folder, ``cbfinc/robots/folders/panda/``
(:func:`~cbfinc.robots.robot_profile.shipped_profile`): the fingers locked fully open (0.04 m
per finger), the Franka Emika datasheet's velocity bounds (q̇_max 2.175 rad/s for joints 1-4,
2.61 rad/s for 5-7) and acceleration bounds (q̈_max 15, 7.5, 10, 12.5, 15, 20, 20 rad/s²; used
by the time-optimal parameterisation of :mod:`cbfinc.planning.postprocess`, planning itself,
q̇ = u, has no acceleration bound), the floor exemptions.
"""

from __future__ import annotations

import os

from cbfinc.errors import RobotModelError
from cbfinc.robots.robot import Robot, _package_share_dirs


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
    and acceleration bounds (its profile's).

    The floor is not checked against the base (``panda_link0``) and the first moving link
    (``panda_link1``), which sit on it.
    """
    from cbfinc.robots.robot_profile import robot_from_profile, shipped_profile

    panda_description_dir()  # the one clear error where example-robot-data is missing
    return robot_from_profile(shipped_profile("panda"))
