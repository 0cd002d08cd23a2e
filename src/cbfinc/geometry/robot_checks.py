"""Checks of a user's robot before any work is done with it: one clear line, not a useless run.

:func:`check_default_configuration` refuses a robot whose default configuration collides with
itself. Such a robot almost always lacks the SRDF that disables its adjacent-link pairs (links
whose convex hulls overlap at the joint in every configuration): every configuration would then
be labelled unsafe, and every start refused.
"""

from __future__ import annotations

import numpy as np

from cbfinc.errors import RobotModelError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene


def default_configuration(robot: Robot) -> tuple[np.ndarray, str]:
    """(q (n,), its name): the zero configuration where it lies within the joint limits, else
    the middle of the joint-limit box [rad or m]."""
    zero = np.zeros(robot.n_dof)
    if robot.within_limits(zero):
        return zero, "the zero configuration"
    return 0.5 * (robot.lower + robot.upper), "the middle of the joint limits"


def check_default_configuration(robot: Robot) -> None:
    """Raise RobotModelError, naming the link pair and suggesting ``--srdf``, where ``robot``
    collides with itself at its :func:`default_configuration`."""
    q, which = default_configuration(robot)
    world = CollisionWorld(robot, Scene((), floor=False))
    if not world.in_self_collision(q):
        return
    s = world.self_clearance(q, gradient=False)
    assert s is not None  # a self-collision implies self pairs
    other = robot.bodies[s.obstacle].link
    raise RobotModelError(
        f"robot '{robot.name}' collides with itself at {which}: links {s.link} and {other}, "
        f"distance {s.distance:.3f} m; give the SRDF that disables such pairs (--srdf FILE, "
        "or one named like the URDF beside it or in ../srdf/)"
    )
