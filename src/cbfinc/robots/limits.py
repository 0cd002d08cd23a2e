"""Per-robot planner numbers that the planners themselves need (data, below the planners).

:data:`MAX_EXPLORED` holds the authors' exploration limits (the paper's node limits). The
benchmark profiles (:mod:`cbfinc.methods.profiles`) read them from here, so that the tree
planners (:meth:`cbfinc.planning.tree.TreeSettings.for_robot`) do not import the methods layer.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cbfinc.robots.robot import Robot

#: RRT's exploration limit per robot name (the paper's node limit).
MAX_EXPLORED: Mapping[str, int] = MappingProxyType({"magician": 200, "panda": 500})


def max_explored_for(robot: Robot | str, default: int) -> int:
    """The exploration limit of ``robot`` (a name or a Robot), or ``default`` for a robot
    without one (a URDF robot)."""
    return MAX_EXPLORED.get(robot if isinstance(robot, str) else robot.name, default)
