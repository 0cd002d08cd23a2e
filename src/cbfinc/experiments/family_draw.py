"""How one candidate of a structured family's set is drawn (:mod:`.family_sets`): the family's
scene, a start and a goal whose tool points lie in the family's regions, and a straight line
between them that must be blocked.

Called by the shared grading (:func:`cbfinc.experiments.grading.grade_candidate`) for the
candidates of a :class:`~cbfinc.experiments.grading.GenerationSettings` with ``family`` set; it
imports neither the grading nor the family sets, so that both can import it.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator
from cbfinc.geometry.world import CollisionWorld
from cbfinc.robots.robot_profile import profile_of
from cbfinc.scene.families import Region, family_scene


class ToolPoint:
    """Forward kinematics of a robot's tool point (its profile's tool frame and offset)."""

    def __init__(self, robot) -> None:
        import pinocchio as pin

        profile = profile_of(robot)
        if profile is None:
            raise InvalidInputError(f"robot: {robot.name!r} has no profile, so no tool point "
                                    "(set it up with `cbfinc robot setup ARM.urdf`)")
        if not robot.model.existFrame(profile.tool_link):
            raise InvalidInputError(f"robot: the tool frame {profile.tool_link!r} of its "
                                    f"profile is not a frame of robot {robot.name!r}")
        self._pin, self._robot = pin, robot
        self._data = robot.model.createData()
        self._fid = robot.model.getFrameId(profile.tool_link)
        self._offset = np.array(profile.tool_offset, dtype=float)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """(3,) world position [m] of the tool point at (n,) q."""
        self._pin.framesForwardKinematics(self._robot.model, self._data, q)
        M = self._data.oMf[self._fid]
        return M.translation + M.rotation @ self._offset


def sample_in_region(robot, world: CollisionWorld, tool: ToolPoint, region: Region | None,
                     rng: np.random.Generator, clearance: float, draws: int, checks: int,
                     away_from: np.ndarray | None = None, min_separation: float = 0.0
                     ) -> np.ndarray | None:
    """A safe configuration whose tool point lies in ``region``, or None.

    Each draw takes q uniform in the joint limits and a target point uniform in the region,
    then turns the base joint (joint 1, a yaw about the world z axis through the base, for
    both robots) so that the tool point's azimuth is the target's; a draw whose base angle
    leaves the limits, or whose tool point still misses the region (radius or height), is
    redrawn. This is rejection sampling on the tool point with a proposal that aims the
    azimuth: tens of times fewer draws than plain rejection for a small region. Up to
    ``draws`` draws [forward kinematics] and ``checks`` collision checks (with ``clearance`` [m]
    and no self-collision) are made; a configuration closer than ``min_separation`` [rad] to
    ``away_from`` is refused. ``region`` None: plain uniform sampling.
    """
    lo0, hi0 = float(robot.lower[0]), float(robot.upper[0])
    n_checks = 0
    for _ in range(draws):
        q = robot.sample_uniform(rng)
        if region is not None:
            target = region.sample(rng)
            p = tool(q)
            turn = math.atan2(target[1], target[0]) - math.atan2(p[1], p[0])
            a = (q[0] + turn + math.pi) % (2 * math.pi) - math.pi
            if not lo0 <= a <= hi0:
                continue
            c, s = math.cos(a - q[0]), math.sin(a - q[0])
            q[0] = a
            if not region.contains(np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]])):
                continue
        if away_from is not None and float(np.linalg.norm(q - away_from)) < min_separation:
            continue
        n_checks += 1
        if not world.in_collision(q, margin=clearance):
            return q
        if n_checks >= checks:
            return None
    return None


def line_blocked(world: CollisionWorld, start: np.ndarray, goal: np.ndarray,
                 step: float) -> bool:
    """Whether a state of the straight joint-space segment start -> goal, checked every
    ``step`` [rad], is in collision (scene contact or self-collision)."""
    mv = MotionValidator(world, MotionCheckSettings(check="discrete", resolution=step))
    return not mv.segment_valid(start, goal)


def draw_family_endpoints(robot, settings, rng: np.random.Generator):
    """Scene, world, start, goal and failure status (None, ``no_safe_start``,
    ``no_safe_goal``, ``line_free``) of one family candidate; see the module docstring.

    ``settings`` is a :class:`~cbfinc.experiments.grading.GenerationSettings` with ``family``
    set. Draw order: scene, start draws, goal draws.
    """
    fs = family_scene(settings.family, robot.name, rng)
    world = CollisionWorld(robot, fs.scene)
    tool = ToolPoint(robot)
    start = sample_in_region(robot, world, tool, fs.start_region, rng, settings.clearance,
                             settings.tool_draws, settings.max_sample_attempts)
    if start is None:
        return fs.scene, world, None, None, "no_safe_start"
    goal = sample_in_region(robot, world, tool, fs.goal_region, rng, settings.clearance,
                            settings.tool_draws, settings.max_sample_attempts, start,
                            settings.min_separation)
    if goal is None:
        return fs.scene, world, start, None, "no_safe_goal"
    if not line_blocked(world, start, goal, settings.bitstar.dense_step):
        return fs.scene, world, start, goal, "line_free"
    return fs.scene, world, start, goal, None
