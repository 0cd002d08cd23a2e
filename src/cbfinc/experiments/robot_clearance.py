"""The clearance a robot must be able to have before ``cbfinc robot train`` makes anything:
problems need starts and goals 5 cm clear of the scene and the labels need SAFE samples, so
an arm of which almost no configuration is that clear of the floor and of itself is refused in
seconds (with what to check) rather than after minutes of candidates without a safe start."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cbfinc.errors import InvalidInputError

if TYPE_CHECKING:
    from cbfinc.robots.robot import Robot

#: Configurations drawn by :func:`check_clearance_reachable`, and the share of them that must
#: be clear (the problem sets need safe starts and goals among ~200 draws per candidate).
CLEARANCE_DRAWS = 500
MIN_CLEAR_SHARE = 0.01


def check_clearance_reachable(robot: Robot, clearance: float, seed: int = 0) -> float:
    """The share of uniform configurations of ``robot`` at least ``clearance`` [m] from the
    floor and from itself (an empty scene). Problems need starts and goals that clear and the
    labels need SAFE samples, so a robot with almost none is refused before any work.

    Raises:
        InvalidInputError: under :data:`MIN_CLEAR_SHARE` of :data:`CLEARANCE_DRAWS` draws are
            clear; the message says whether the floor or the robot itself is in the way.
    """
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.scene import Scene

    world = CollisionWorld(robot, Scene(boxes=(), floor=True))
    qs = robot.sample_uniform(np.random.default_rng(seed), CLEARANCE_DRAWS)
    self_d = np.array([world.self_distance(q) for q in qs])
    floor_d = np.array([world.distance(q) for q in qs])  # the scene is the floor alone
    share = float(np.mean(np.minimum(self_d, floor_d) >= clearance))
    if share >= MIN_CLEAR_SHARE:
        return share
    why = []
    if self_d.max() < clearance:
        why.append(f"the robot comes within {100 * self_d.max():.1f} cm of itself in every one "
                   "(check the SRDF: a pair of links whose hulls stay this close at a joint "
                   "must be disabled, as a robot's shipped SRDF does; `cbfinc robot setup "
                   "--srdf FILE`)")
    if floor_d.max() < clearance:
        why.append(f"the floor is within {100 * floor_d.max():.1f} cm in every one (a link next "
                   "to the floor whatever the motion: mount the arm higher, the URDF's world "
                   "joint, or list the link in profile.json's floor_exempt_links)")
    raise InvalidInputError(
        f"robot train: {100 * share:.1f} % of {CLEARANCE_DRAWS} uniform configurations of "
        f"{robot.name} are {100 * clearance:.0f} cm clear of the floor and of the robot itself, "
        f"the clearance the problems' starts and goals and the safe labels need; "
        + ("; ".join(why) or "check the floor exemptions and the SRDF"))
