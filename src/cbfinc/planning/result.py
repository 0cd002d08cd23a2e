"""The one result type of every planner (RRT with any steer, BIT*), and its stop reasons.

Goal criteria (:data:`GOAL_CRITERIA`), chosen per RRT query with ``RrtSettings.goal_criterion``:

* ``"exact"`` (the default, what ``cbfinc plan`` and ``cbfinc demo`` use): a plan is finished
  only when its trajectory ends exactly at the requested goal. Reaching the paper's goal region
  is the trigger to try a validated straight join to the goal; a blocked join does not end the
  search.
* ``"region"`` (the paper's benchmark criterion, what Table I uses for comparability): a node
  within r_goal = 0.2 rad of the goal and safe at 2 cm counts as success; the trajectory ends at
  that node, up to 0.2 rad from the goal.

BIT* always ends exactly at the goal (its goal is a single state).

``success`` means a valid path, for every planner: a tree planner's path is made of edges the
motion validator accepted; an OMPL expert's path (edges checked at a resolution only) must also
pass the dense re-check, and one that fails it is *not repaired but reported as no success*
(``success=False``, ``dense_valid=False``, ``stop_reason="solved"``: the expert stopped at what
it took for a solution; the path is kept for inspection). :class:`PlanResult` refuses
``success=True`` with ``dense_valid=False``, so no caller needs its own test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from cbfinc._checks import choice as _choice
from cbfinc.errors import InvalidInputError
from cbfinc.planning.trajectory import Trajectory

if TYPE_CHECKING:
    from cbfinc.planning.extensions import ExtensionStats

#: Values of :attr:`PlanResult.stop_reason`:
#:
#: * ``"solved"`` - the planner found a solution under the query's goal criterion (an expert's
#:   may still fail the dense re-check: then ``success`` is False);
#: * ``"max_explored"`` - RRT's exploration limit was used up;
#: * ``"time_limit"`` - the wall-clock limit passed (the result then depends on the machine);
#: * ``"check_budget"`` - BIT*'s validity-check budget was used up;
#: * ``"exhausted"`` - the planner ended on its own without a solution (BIT*).
STOP_REASONS = ("solved", "max_explored", "time_limit", "check_budget", "exhausted")

#: Values of :attr:`PlanResult.goal_criterion` (see the module docstring).
GOAL_CRITERIA = ("exact", "region")


@dataclass(frozen=True)
class SearchTree:
    """The nodes of an RRT search, for drawing (node 0 the root).

    Attributes:
        states: (N, n) node configurations [rad].
        parent: (N,) index of each node's parent (−1 for the root).
        times: (N,) scene time of each node [s].
    """

    states: np.ndarray
    parent: np.ndarray
    times: np.ndarray


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one planning query, for every planner.

    Attributes:
        success: a valid solution under ``goal_criterion`` was found: a path every check
            accepted (an expert's must pass the dense re-check too: ``dense_valid`` is never
            False on success; see the module docstring).
        path: the time-stamped trajectory from the start (RRT: the concatenation of the tree
            edges, then the goal join; BIT*: its waypoints timed at the velocity bounds), or
            None without a solution; an expert's path that failed the dense re-check is kept
            (with ``success=False``) for inspection: test ``success``, not ``path``.
        explored_nodes: RRT's extension attempts, successful or not; None for BIT*.
        tree_size: nodes in the tree at the end, root (and goal node) included; BIT*: the
            vertices of its planner data.
        planning_time: wall_time − online_time [s].
        online_time: time in observation and controller calls, summed over edges [s].
        wall_time: total wall-clock time of the query [s].
        collision_checks: state checks made (RRT: the validator's ``checks`` counter over the
            query, plus one per goal-region safety test; BIT*: its validity-checker calls, the
            problem sets' effort measure).
        stop_reason: one of :data:`STOP_REASONS`.
        goal_distance: the final goal error [rad]: the distance from the path's end to the goal
            on success (0.0 for a plan finished at the exact goal), else the distance of the
            tree's closest node (nan for BIT*, which does not report its tree).
        goal_criterion: one of :data:`GOAL_CRITERIA`: what ``success`` required.
        region_reached: a node met the paper's benchmark test (within the goal tolerance and
            safe at the goal margin), whether or not the plan was finished.
        join_attempts: goal-region nodes from which a join to the exact goal was tried (0 under
            ``"region"``); more than 1 on success means the first joins were blocked and the
            search went on.
        dense_valid: the dense re-check verdict of the path (BIT*, whose edges are checked at a
            resolution only; False makes ``success`` False); None where none was run (RRT
            paths pass the same validator as every edge).
        tree: the RRT's nodes and parents (None for BIT*).
        path_h: (T,) along ``path.states``: the barrier value h of the control step that led
            to each state (nan where no controller chose it: the start, straight segments,
            the goal join), or None when the steer records none (straight lines, BIT*).
        path_correction: (T,) |u − u_nom| [rad/s] of that control step, or None likewise.
        extensions: how the extension attempts ended (RRT; None for BIT*), see
            :mod:`cbfinc.planning.extensions`.
    """

    success: bool
    path: Trajectory | None
    explored_nodes: int | None
    tree_size: int
    planning_time: float
    online_time: float
    wall_time: float
    collision_checks: int
    stop_reason: str
    goal_distance: float
    goal_criterion: str
    region_reached: bool
    join_attempts: int
    dense_valid: bool | None = None
    tree: SearchTree | None = field(default=None, repr=False, compare=False)
    path_h: np.ndarray | None = field(default=None, repr=False, compare=False)
    path_correction: np.ndarray | None = field(default=None, repr=False, compare=False)
    extensions: ExtensionStats | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        _choice(self.stop_reason, "stop_reason", STOP_REASONS)
        _choice(self.goal_criterion, "goal_criterion", GOAL_CRITERIA)
        if self.success and self.dense_valid is False:
            raise InvalidInputError("success: must be False when dense_valid is False (a path "
                                    "that fails the dense re-check is no solution), got True")

    @property
    def exact_goal_reached(self) -> bool:
        """Whether a solved plan ends exactly at the requested goal (always so for a finished
        ``"exact"`` plan; under ``"region"`` only when the reaching node is the goal itself)."""
        return self.success and self.path is not None and self.goal_distance == 0.0

    def summary(self) -> dict[str, object]:
        """The JSON-compatible numbers of the result (no path; nan written as None)."""

        def num(x: float) -> float | None:
            return None if math.isnan(x) else float(x)

        return {
            "success": bool(self.success), "stop_reason": self.stop_reason,
            "goal_criterion": self.goal_criterion,
            "region_reached": bool(self.region_reached),
            "exact_goal_reached": self.exact_goal_reached,
            "goal_distance_rad": num(self.goal_distance),
            "join_attempts": int(self.join_attempts),
            "explored_nodes": self.explored_nodes, "tree_size": int(self.tree_size),
            "collision_checks": int(self.collision_checks),
            "planning_time": float(self.planning_time), "online_time": float(self.online_time),
            "wall_time": float(self.wall_time), "dense_valid": self.dense_valid,
            "extensions": None if self.extensions is None else self.extensions.to_dict(),
        }
