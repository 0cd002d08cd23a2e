"""Per-robot planner numbers that the planners themselves need (data, below the planners).

The exploration limit (the paper's node limit for the Panda, 500, and the Magician, 200) is a
field of the robot's profile (:class:`~cbfinc.robots.robot_profile.RobotProfile`), so that the
tree planners (:meth:`cbfinc.planning.tree.TreeSettings.for_robot`) do not import the methods
layer.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cbfinc.robots.robot_profile import profile_of

if TYPE_CHECKING:
    from cbfinc.robots.robot import Robot


def max_explored_for(robot: Robot | str, default: int) -> int:
    """The exploration limit of ``robot`` (a name or a Robot): its profile's, or ``default``
    for a robot without one (a bare URDF)."""
    profile = profile_of(robot)
    return default if profile is None else profile.max_explored
