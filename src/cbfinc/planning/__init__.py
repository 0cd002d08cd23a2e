"""Planning: RRT with a pluggable steer function, BIT*, one result type, trajectories.

* :class:`Steer` (protocol), :class:`Edge`, :class:`StraightLineSteer` (OMPL-style vanilla RRT
  step), :class:`ControllerSteer` (the paper's controller roll-out, LQR by default).
* :func:`plan_rrt`, :class:`RrtSettings`; :func:`plan_rrt_connect`, :class:`ConnectSettings`
  (bidirectional, static scenes); both on the shared tree core of :mod:`cbfinc.planning.tree`
  (:class:`Tree`, :class:`TreeSettings`); BIT* in :mod:`cbfinc.planning.bitstar` (imports
  OMPL).
* :class:`PlanResult` (every planner's result), :data:`STOP_REASONS`, :data:`GOAL_CRITERIA`.
* :func:`check_endpoint` - the start/goal check every planner and the CLI use.
* :mod:`cbfinc.planning.postprocess` - shortcutting (:mod:`~cbfinc.planning.shortcuts`) and
  time-optimal parameterisation (:mod:`~cbfinc.planning.timing`, which alone imports toppra)
  of any planner's path.
* :class:`Trajectory` - times (T,) and states (T, n), resampling, CSV / JSON files;
  :func:`segment_duration`, :func:`timed_polyline` - straight motions at the velocity bounds.
"""

from cbfinc.planning.connect import ConnectSettings, plan_rrt_connect
from cbfinc.planning.edge import Edge
from cbfinc.planning.endpoints import check_endpoint
from cbfinc.planning.result import GOAL_CRITERIA, STOP_REASONS, PlanResult
from cbfinc.planning.rrt import RrtSettings, plan_rrt
from cbfinc.planning.steer import (
    ControllerSteer,
    Steer,
    StraightLineSteer,
    default_range,
)
from cbfinc.planning.trajectory import Trajectory, segment_duration, timed_polyline
from cbfinc.planning.tree import Tree, TreeSettings

__all__ = [
    "GOAL_CRITERIA",
    "STOP_REASONS",
    "ConnectSettings",
    "ControllerSteer",
    "Edge",
    "PlanResult",
    "RrtSettings",
    "Steer",
    "StraightLineSteer",
    "Trajectory",
    "Tree",
    "TreeSettings",
    "check_endpoint",
    "default_range",
    "plan_rrt",
    "plan_rrt_connect",
    "segment_duration",
    "timed_polyline",
]
