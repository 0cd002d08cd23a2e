"""Planning: RRT with a pluggable steer function, and time-stamped trajectories.

* :class:`Steer` (protocol), :class:`Edge`, :class:`StraightLineSteer` (OMPL-style vanilla RRT
  step), :class:`ControllerSteer` (the paper's controller roll-out, LQR by default).
* :func:`plan_rrt`, :class:`RrtSettings`, :class:`PlanResult`.
* :class:`Trajectory` - times (T,) and states (T, n), resampling, CSV / JSON files.
"""

from cbfinc.planning.rrt import (
    MAX_EXPLORED,
    STOP_REASONS,
    PlanResult,
    RrtSettings,
    describe_collision,
    plan_rrt,
)
from cbfinc.planning.steer import (
    ControllerSteer,
    Edge,
    Steer,
    StraightLineSteer,
    default_range,
)
from cbfinc.planning.trajectory import Trajectory

__all__ = [
    "MAX_EXPLORED",
    "STOP_REASONS",
    "ControllerSteer",
    "Edge",
    "PlanResult",
    "RrtSettings",
    "Steer",
    "StraightLineSteer",
    "Trajectory",
    "default_range",
    "describe_collision",
    "plan_rrt",
]
