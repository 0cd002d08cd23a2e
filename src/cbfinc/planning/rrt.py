"""RRT with a pluggable steer function (the paper's planner; vanilla RRT with a straight line).

One *exploration* (the paper's "explored node") is one extension attempt, successful or not:
sample a target (the goal with probability ``goal_bias``, else uniform in the joint limits),
find the nearest tree node (Euclidean in joint space), and ask the steer for an edge toward the
target. Whatever motion the edge kept becomes new tree nodes: one at every segment end of a
roll-out (``segment_nodes=True``, so later extensions can branch from the middle of a long
edge), or only at its last state.

Reaching and finishing. A new node *reaches the goal region* when it is within
``goal_tolerance`` rad of the goal and safe at ``goal_margin`` m (scene clearance >= margin and
no self-collision): the paper's success test. Under ``goal_criterion="region"`` (Table I) the
search stops there. Under ``"exact"`` (the default) the planner then tries to *finish*: a
straight joint-space join from that node to the exact goal, timed at the velocity bounds
(:func:`~cbfinc.planning.trajectory.segment_duration`) and checked by the same validator as
every edge. A straight join rather than the steer's own motion, because the LQR roll-out only
converges to its target asymptotically and never ends on it. If the join is blocked the node
stays in the tree as an ordinary node and the search goes on; every later goal-region node gets
its own join attempt (``PlanResult.join_attempts`` counts them). The search also stops after
``max_explored`` attempts or ``time_limit`` seconds.

The tree, its edge insertion and the argument checks are the shared core of
:mod:`cbfinc.planning.tree`; the solution is the concatenation of the tree's edge pieces (a
time-stamped trajectory at the roll-out's simulation rate), then the join.

Times: a node's time is the scene time at which the roll-out reached it (the root is at
``t_start``). Straight-line edges and the join advance time by their shortest duration under the
velocity bounds. In a moving scene every check is made at that time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc._checks import choice as _choice
from cbfinc._checks import count as _count
from cbfinc._checks import real as _real
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionValidator
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.extensions import FAILED_CAUSES, ExtensionStats
from cbfinc.planning.result import GOAL_CRITERIA, PlanResult
from cbfinc.planning.steer import Steer
from cbfinc.planning.trajectory import segment_duration
from cbfinc.planning.tree import Query, Tree, TreePlannerSpec, TreeSettings, start_query
from cbfinc.robots.robot import Robot


@dataclass(frozen=True, kw_only=True)
class RrtSettings(TreeSettings):
    """Settings of :func:`plan_rrt` (defaults: the authors' setup, finishing at the exact goal).

    Besides those of :class:`~cbfinc.planning.tree.TreeSettings` (``max_explored``,
    ``goal_tolerance``: r_goal, the goal region radius [rad], ``time_limit``,
    ``segment_nodes``; :meth:`~cbfinc.planning.tree.TreeSettings.for_robot`):

    Attributes:
        goal_bias: probability of sampling the goal instead of a uniform configuration.
        goal_margin: scene clearance a node needs to count as reaching the goal [m].
        goal_criterion: ``"exact"`` (finish with a validated join to the goal) or ``"region"``
            (the paper's benchmark test: stop at the first goal-region node); see
            :mod:`cbfinc.planning.result`.
        goal_retire_after: failed goal extensions from one node after which goal samples no
            longer extend from it (they use the nearest node not yet retired; the node stays in
            the tree and random samples still extend from it); None: never (the authors'
            RRT). A failed goal extension is one that ended stalled, stuck, cut by a collision
            or blocked (:data:`cbfinc.planning.extensions.FAILED_CAUSES`). Why: a roll-out cut
            by a collision keeps its motion up to the last safe state, so the tree's node
            closest to the goal is often one pressed against the obstacle in the way; every
            goal sample then extends from it and fails the same way, and the goal bias is spent
            on one node (see docs/architecture.md, "Robustness of the learned steer").
    """

    goal_bias: float = 0.2
    goal_margin: float = 0.02
    goal_criterion: str = "exact"
    goal_retire_after: int | None = None

    def __post_init__(self) -> None:
        gb = _real(self.goal_bias, "goal_bias")
        if not 0.0 <= gb <= 1.0:
            raise InvalidInputError(f"goal_bias: must be in [0, 1], got {gb!r}")
        super().__post_init__()
        if _real(self.goal_margin, "goal_margin", " [m]") < 0:
            raise InvalidInputError(f"goal_margin: must be >= 0 m, got {self.goal_margin!r}")
        _choice(self.goal_criterion, "goal_criterion", GOAL_CRITERIA)
        if self.goal_retire_after is not None:
            object.__setattr__(self, "goal_retire_after",
                               _count(self.goal_retire_after, "goal_retire_after"))


class _RrtSearch:
    """One RRT search: its tree, the goal tests and joins, and the retired goal nodes."""

    def __init__(self, robot: Robot, query: Query, steer: Steer, settings: RrtSettings,
                 rng: np.random.Generator) -> None:
        self.robot, self.query, self.steer, self.settings, self.rng = (
            robot, query, steer, settings, rng)
        self.tree = Tree(query.q_start, query.t0)
        self.stats = ExtensionStats()
        self.goal_tests = 0  # goal-region safety tests: collision checks outside the validator
        self.region_reached = False
        self.join_attempts = 0
        self.goal_failures: dict[int, int] = {}  # node -> failed goal extensions from it
        self.retired: set[int] = set()

    def finish(self, node: int) -> int:
        """The goal node reached from new tree node ``node``, or -1 (keep searching)."""
        tree, q_goal, s = self.tree, self.query.q_goal, self.settings
        q, t = tree.states[node], float(tree.time[node])
        if float(np.linalg.norm(q - q_goal)) > s.goal_tolerance:
            return -1
        self.goal_tests += 1
        if self.query.world.in_collision(q, t, margin=s.goal_margin):
            return -1
        self.region_reached = True
        if s.goal_criterion != "exact" or np.array_equal(q, q_goal):
            return node
        # the join: the straight segment to the exact goal at the velocity bounds, checked by
        # the validator like every edge (the segment stays in the joint box, which is convex)
        self.join_attempts += 1
        t_goal = t + segment_duration(q, q_goal, self.robot.u_max)
        if not self.query.validator.segment_valid(q, q_goal, t, t_goal):
            return -1  # reached but blocked: an ordinary node from here on
        return tree.add(q_goal, t_goal, node, q_goal[None, :].copy(), np.array([t_goal]))

    def explore(self) -> int:
        """One exploration (sample, nearest node, steer, new nodes); the goal node, or -1."""
        s, rng, tree = self.settings, self.rng, self.tree
        retire_after = s.goal_retire_after
        is_goal = bool(rng.random() < s.goal_bias)
        target = self.query.q_goal if is_goal else rng.uniform(self.robot.lower, self.robot.upper)
        near = (tree.nearest_active(target, self.retired) if is_goal and retire_after is not None
                else tree.nearest(target))
        edge = self.query.extend(self.steer, tree, near, target, rng, is_goal)
        cause = self.stats.record(edge, near == 0)
        if is_goal and retire_after is not None and cause in FAILED_CAUSES:
            self.goal_failures[near] = self.goal_failures.get(near, 0) + 1
            if self.goal_failures[near] >= retire_after:
                self.retired.add(near)
        if not edge.moved:
            return -1
        for node in tree.edge_nodes(near, edge, s.segment_nodes):
            goal_node = self.finish(node)
            if goal_node >= 0:
                return goal_node
        return -1

    def run(self) -> tuple[int, str]:
        """Search until solved or a limit; (goal node or -1, stop reason)."""
        if (goal_node := self.finish(0)) >= 0:
            return goal_node, "solved"
        while self.query.explored < self.settings.max_explored:
            if self.query.out_of_time():
                return -1, "time_limit"
            if (goal_node := self.explore()) >= 0:
                return goal_node, "solved"
        return -1, "max_explored"

    def result(self, goal_node: int, reason: str) -> PlanResult:
        """The query's :class:`PlanResult` (``goal_node`` −1: unsolved)."""
        tree, q_goal, solved = self.tree, self.query.q_goal, goal_node >= 0
        goal_distance = (float(np.linalg.norm(tree.states[goal_node] - q_goal)) if solved
                         else float(np.min(tree.distances(q_goal))))
        return self.query.result(
            success=solved, path=tree.path_to(goal_node) if solved else None,
            readout=tree.readout_to(goal_node) if solved else None, tree_size=tree.size,
            stop_reason=reason, goal_distance=goal_distance,
            goal_criterion=self.settings.goal_criterion, region_reached=self.region_reached,
            join_attempts=self.join_attempts, tree=tree.search_tree(),
            extra_checks=self.goal_tests, extensions=self.stats)


def plan_rrt(
    robot: Robot,
    world_or_validator: CollisionWorld | MotionValidator,
    start: np.ndarray,
    goal: np.ndarray,
    steer: Steer,
    settings: RrtSettings | None,
    rng: np.random.Generator,
    *,
    t_start: float = 0.0,
) -> PlanResult:
    """Plan from ``start`` to ``goal`` with RRT and ``steer``.

    Under ``settings.goal_criterion == "exact"`` a solved plan's trajectory ends exactly at
    ``goal``; under ``"region"`` it ends at the first node of the goal region (see the module
    docstring).

    Args:
        robot: the robot (limits, joint count); must be the validator's robot.
        world_or_validator: a :class:`MotionValidator` (its settings choose certified or
            discrete checks and a motion margin), or a :class:`CollisionWorld`, which gets a
            default (certified) validator.
        start: (n,) start joint angles [rad].
        goal: (n,) goal joint angles [rad].
        steer: the steer function (:class:`StraightLineSteer`, :class:`ControllerSteer`...).
        settings: planner settings; None for the defaults.
        rng: the only source of randomness (same seed, same result, without a time limit).
        t_start: scene time at the start [s].

    Returns:
        The :class:`PlanResult`; failing to find a path is a result (``success=False``,
        ``stop_reason`` saying which limit ended the search, ``region_reached`` whether a goal
        join was blocked rather than the region never reached).

    Raises:
        InvalidInputError: start or goal of the wrong shape or not finite; bad arguments.
        PlanningError: start or goal outside the joint limits or in collision (the goal is
            checked for collision only in a static scene, since in a moving one it may be
            free later).
    """
    query, settings = start_query(robot, world_or_validator, start, goal, steer, settings,
                                  RrtSettings, rng, t_start)
    search = _RrtSearch(robot, query, steer, settings, rng)
    return search.result(*search.run())


#: RRT for the planner registry (:mod:`cbfinc.methods.planners`).
PLANNER = TreePlannerSpec(plan_rrt, RrtSettings)
