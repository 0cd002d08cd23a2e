"""The start/goal check every planner and the command line share: one place, one message."""

from __future__ import annotations

import numpy as np

from cbfinc.errors import PlanningError
from cbfinc.geometry.collision_report import describe_collision
from cbfinc.geometry.world import CollisionWorld
from cbfinc.robots.robot import Robot


def check_endpoint(robot: Robot, world: CollisionWorld, q, what: str, *, t: float = 0.0,
                   margin: float = 0.0, check_collision: bool = True) -> np.ndarray:
    """Return ``q`` as a checked (n,) array if it can start or end a plan.

    Args:
        robot: the robot (joint count and limits).
        world: the robot in its scene.
        q: (n,) joint angles [rad].
        what: the field name in messages (``"start"``, ``"goal"``).
        t: scene time of the check [s].
        margin: scene clearance required [m] (a planner's motion margin; 0: contact only).
        check_collision: False skips the collision test (a goal in a moving scene may be free
            later).

    Raises:
        InvalidInputError: ``q`` of the wrong length or not finite.
        PlanningError: ``q`` outside the joint limits, or in collision (the message names the
            link and the obstacle, or the two links).
    """
    q = robot.check_configuration(q, what)
    if not robot.within_limits(q):
        bad = np.flatnonzero((q < robot.lower - 1e-9) | (q > robot.upper + 1e-9))
        parts = [
            f"q[{i}] ({robot.joint_names[i]}) = {q[i]:.4f} outside "
            f"[{robot.lower[i]:.4f}, {robot.upper[i]:.4f}]"
            for i in bad
        ]
        raise PlanningError(f"{what}: must be within the joint limits, got " + "; ".join(parts))
    if check_collision and world.in_collision(q, t, margin=margin):
        why = describe_collision(world, q, t, margin) or "closer than the motion margin"
        raise PlanningError(f"{what}: must not be in collision, got {why}")
    return q
