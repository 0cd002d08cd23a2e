"""Per-robot benchmark profiles: the numbers and shipped files every command uses for a robot.

A robot's profile is its robot folder's ``profile.json``
(:class:`cbfinc.robots.robot_profile.RobotProfile`): the shipped Panda and Magician
(``cbfinc/robots/folders/<name>/``), or a folder loaded with ``--robot FOLDER``. Their
benchmark numbers:

=========  ===========  ================  ==================
robot      max nodes    effort (E1, E2)   BIT* check budget
=========  ===========  ================  ==================
magician   200          (150, 3000)       3000
panda      500          (600, 6000)       6000
=========  ===========  ================  ==================

The node limits are the authors'. E1 is about the 55th percentile of the solved candidates'
BIT* effort in a pilot (the first 150 Panda / 1000 Magician candidates of seed 0) and E2 the
check budget; see docs/problems.md. Their models (``<robot>_scbf.pt``, ``_ocbf``, ``_sil``,
``_srl``, ``_oil``, ``_orl``) live in ``cbfinc/models``, their problem sets in
``cbfinc/data/problems``, both named by the profiles.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cache
from types import MappingProxyType
from typing import TYPE_CHECKING

from cbfinc.errors import InvalidInputError
from cbfinc.robots import robot_profile
from cbfinc.robots.robot_profile import SHIPPED_ROBOTS, profile_of, shipped_profile

if TYPE_CHECKING:
    from cbfinc.planning.problem import ProblemSet
    from cbfinc.robots.robot import Robot


@dataclass(frozen=True, eq=False)
class RobotProfile(robot_profile.RobotProfile):
    """A robot's profile (:class:`cbfinc.robots.robot_profile.RobotProfile`) that also loads
    its problem sets (through the planning layer, which the robots' layer sits below)."""

    def problem_set(self, difficulty: str) -> ProblemSet:
        """The ``"easy"`` or ``"hard"`` problem set (or a family's) of the robot: the shipped
        one, or the one in the problem folder of its robot folder.

        Raises:
            FileFormatError: no such set (with the command that makes it), or a malformed one.
        """
        from cbfinc.planning.problem import shipped_problem_set

        return shipped_problem_set(self.name, difficulty)


@cache
def _benchmark(profile: robot_profile.RobotProfile) -> RobotProfile:
    return RobotProfile(**{f.name: getattr(profile, f.name) for f in fields(profile)})


#: The shipped robots with a benchmark split (the Panda and the Magician), by name.
PROFILES: Mapping[str, RobotProfile] = MappingProxyType({
    name: _benchmark(shipped_profile(name)) for name in sorted(SHIPPED_ROBOTS)
    if shipped_profile(name).effort_thresholds is not None
})


def benchmark_profile(robot: str | Robot) -> RobotProfile | None:
    """The profile of ``robot`` (a name or a Robot) where it has a benchmark split (effort
    thresholds), else None."""
    profile = profile_of(robot)
    if profile is None or profile.effort_thresholds is None:
        return None
    return _benchmark(profile)


def get_profile(robot: str | Robot) -> RobotProfile:
    """The benchmark profile of ``robot`` (a name or a :class:`~cbfinc.robots.Robot`): a
    shipped robot's, or that of a robot folder loaded in this process.

    Raises:
        InvalidInputError: no profile for that robot (a bare URDF: set it up with ``cbfinc
            robot setup``).
    """
    name = robot if isinstance(robot, str) else robot.name
    profile = profile_of(name)
    if profile is None:
        raise InvalidInputError(f"robot: must be one of {', '.join(sorted(SHIPPED_ROBOTS))} or a "
                                f"robot folder (`cbfinc robot setup ARM.urdf` makes one), got "
                                f"{name!r}")
    return _benchmark(profile)
