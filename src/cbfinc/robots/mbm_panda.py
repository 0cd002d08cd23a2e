"""The MotionBenchMaker Panda: the model the MBM Panda problems were generated for.

Its files (``data/mbm_panda/``: URDF, SRDF, OBJ collision meshes) come from KavrakiLab/vamp's
``resources/panda/`` (Apache-2.0), which took them from robowflex_resources; see
``data/mbm_panda/PROVENANCE.md``; its profile is ``folders/mbm-panda/profile.json``. It differs
from the built-in :func:`~cbfinc.robots.panda` (``example-robot-data``): the fingers are fixed
joints of the URDF (no locked joints), the joint limits are slightly wider than the Franka
datasheet's (e.g. joint 4 up to +0.0873 rad, joint 6 from -0.0873 to 3.8223 rad) and the
collision meshes are MBM's. The learned steers, trained on the built-in Panda's limits, do not
apply to it (its profile lists no models); the straight-line planners and the OMPL experts do.
"""

from __future__ import annotations

from pathlib import Path

from cbfinc.robots.robot import Robot

#: The name :func:`cbfinc.robots.load_robot` knows it by.
MBM_PANDA_NAME = "mbm-panda"

#: The folder of the shipped URDF, SRDF and meshes.
MBM_PANDA_DIR = Path(__file__).resolve().parent / "data" / "mbm_panda"


def mbm_panda() -> Robot:
    """The 7-DoF MBM Panda: the URDF's joint and velocity limits (2.3925 rad/s for joints 1-4,
    2.871 rad/s for 5-7), the Franka datasheet's acceleration bounds (those of the built-in
    Panda, the same arm; used only to time a path), the SRDF's disabled self-collision pairs.

    MBM scenes have no floor (the robot's base and the tables are boxes); in a scene with a
    floor, the base (``panda_link0``) and the first moving link (``panda_link1``) are not checked
    against it, as for the built-in Panda.

    Raises:
        RobotModelError: the shipped files are missing (a broken install).
    """
    from cbfinc.robots.robot_profile import robot_from_profile, shipped_profile

    return robot_from_profile(shipped_profile(MBM_PANDA_NAME), package_dirs=(MBM_PANDA_DIR,))
