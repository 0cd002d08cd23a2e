"""RRT-Connect with a pluggable steer (bidirectional; beyond the paper, which shows only RRT).

Two trees grow toward each other: tree A from the start, tree B from the goal. One iteration:

1. *extend*: sample a configuration uniformly in the joint limits and ask the steer for an
   edge from the nearest node of the active tree toward it (one exploration);
2. *connect*: from the other tree's node nearest to the active tree's newest node ``q_new``,
   ask the steer again and again for an edge toward ``q_new`` (a goal-like roll-out:
   ``is_goal=True``, so a controller steer gets its longer horizon), each one exploration,
   until an edge ends within ``goal_tolerance`` rad of ``q_new``, or the steer is trapped (no
   motion, a collision, or stuck), or ``connect_steps`` edges were tried. An end within the
   tolerance is followed by a straight joint-space join to ``q_new`` validated by the same
   motion validator as every edge: the trees are connected when it is free;
3. swap the roles of the trees.

Why a join: an LQR (or CBF-QP) roll-out converges to its target only asymptotically and never
lands on it; the same straight, validated finish as :func:`~cbfinc.planning.rrt.plan_rrt`'s
goal join closes the gap. Because the goal is tree B's root, a solution always ends exactly at
the goal (``goal_criterion="exact"``).

Solution: the chain of tree A from the start to its connecting node, the join, then tree B's
chain from its connecting node back to the goal, *reversed*. A reversed roll-out is still a
valid motion of q̇ = u (the same states in reverse order, velocity −u, inside the same bounds),
and the static scene makes every validity check independent of time, so the re-timed path is
as valid as the edges that were checked.

Static scenes only: a backward tree has no known times (a node of tree B is reached at an
unknown time after the start), so a moving scene is refused with InvalidInputError.

The limits are those of :func:`plan_rrt`: ``max_explored`` steer calls (extend and connect
calls together: every call is one "explored node") and an optional wall-clock ``time_limit``.
The search is deterministic per ``rng`` without a time limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc._checks import count as _count
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionValidator
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.result import PlanResult, SearchTree
from cbfinc.planning.steer import Steer
from cbfinc.planning.trajectory import Trajectory, segment_duration
from cbfinc.planning.tree import Query, Tree, TreePlannerSpec, TreeSettings, start_query
from cbfinc.robots.robot import Robot


@dataclass(frozen=True, kw_only=True)
class ConnectSettings(TreeSettings):
    """Settings of :func:`plan_rrt_connect`.

    Besides those of :class:`~cbfinc.planning.tree.TreeSettings` (``max_explored``: steer
    calls allowed, extend and connect calls together; ``goal_tolerance``: an edge of the
    connect step that ends within this distance of the other tree's node is followed by a join
    attempt [rad], the paper's r_goal as for :class:`~cbfinc.planning.rrt.RrtSettings`;
    ``time_limit``; ``segment_nodes``):

    Attributes:
        connect_steps: most steer calls of one connect step.
        goal_criterion: ``"exact"`` only: the goal is tree B's root, so a solution always
            ends exactly at it.
    """

    connect_steps: int = 8
    goal_criterion: str = "exact"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "connect_steps", _count(self.connect_steps, "connect_steps"))
        if self.goal_criterion != "exact":
            raise InvalidInputError("goal_criterion: must be 'exact' (RRT-Connect always ends "
                                    f"at the goal), got {self.goal_criterion!r}")


def check_static_scene(world: CollisionWorld) -> None:
    """Refuse a moving scene (InvalidInputError): RRT-Connect's goal tree has no known times."""
    if not world.scene.is_static:
        raise InvalidInputError(
            "scene: RRT-Connect plans in static scenes only (its goal tree has no known "
            "times); use an RRT method (rrt, scbf-rrt, ...) for a moving scene")


class _ConnectSearch:
    """One RRT-Connect search: the two trees, the joins tried, the connection found."""

    def __init__(self, robot: Robot, query: Query, steer: Steer, settings: ConnectSettings,
                 rng: np.random.Generator) -> None:
        self.robot, self.query, self.steer, self.settings, self.rng = (
            robot, query, steer, settings, rng)
        # times in a static scene only order the states; tree B's are "time since the goal"
        self.trees = (Tree(query.q_start, query.t0), Tree(query.q_goal, 0.0))
        self.join_attempts = 0
        self.connection: tuple[int, int] | None = None  # (node of tree A, node of tree B)

    def grow(self, tree: Tree, near: int, target: np.ndarray, is_goal: bool
             ) -> tuple[int, bool]:
        """One steer call from ``near`` toward ``target``: (the new last node or -1, whether
        the edge was cut by a collision or got stuck)."""
        edge = self.query.extend(self.steer, tree, near, target, self.rng, is_goal)
        if not edge.moved:
            return -1, edge.collided or edge.stuck
        return tree.add_edge(near, edge, self.settings.segment_nodes), edge.collided or edge.stuck

    def join(self, a: Tree, i: int, b: Tree, j: int) -> bool:
        """Whether the straight segment between node i of a and node j of b is free."""
        self.join_attempts += 1
        qa, qb = a.states[i], b.states[j]
        if np.array_equal(qa, qb):
            return True
        return self.query.validator.segment_valid(qa, qb, 0.0, 0.0)

    def connect(self, ta: Tree, new: int, tb: Tree) -> int:
        """The connect step from ``tb`` toward node ``new`` of ``ta``: the node of ``tb``
        joined to it, or -1 (a blocked join, trapped, or out of steps or limits)."""
        q_new = ta.states[new].copy()
        node, steps, s, tol = tb.nearest(q_new), 0, self.settings, self.settings.goal_tolerance
        while True:
            if float(np.linalg.norm(tb.states[node] - q_new)) <= tol:
                # a blocked join: the trees try again from other nodes later
                return node if self.join(ta, new, tb, node) else -1
            if (steps >= s.connect_steps or self.query.explored >= s.max_explored
                    or self.query.out_of_time()):
                return -1
            last, trapped = self.grow(tb, node, q_new, True)
            steps += 1
            if last < 0:
                return -1  # trapped: no motion kept
            node = last
            if trapped and float(np.linalg.norm(tb.states[node] - q_new)) > tol:
                return -1  # trapped: the next call would start from the same blocked spot

    def run(self) -> str:
        """Search until connected or a limit; the stop reason."""
        q, trees, lower, upper = self.query, self.trees, self.robot.lower, self.robot.upper
        # the straight start-goal segment first: free, it is the shortest solution
        if (float(np.linalg.norm(q.q_goal - q.q_start)) <= self.settings.goal_tolerance
                and self.join(trees[0], 0, trees[1], 0)):
            self.connection = (0, 0)
            return "solved"
        active = 0
        while True:
            if q.explored >= self.settings.max_explored:
                return "max_explored"
            if q.out_of_time():
                return "time_limit"
            ta, tb = trees[active], trees[1 - active]
            target = self.rng.uniform(lower, upper)
            new, _ = self.grow(ta, ta.nearest(target), target, False)
            if new >= 0 and (node := self.connect(ta, new, tb)) >= 0:
                self.connection = (new, node) if active == 0 else (node, new)
                return "solved"
            active = 1 - active

    def result(self, reason: str) -> PlanResult:
        """The query's :class:`PlanResult`."""
        path = readout = None
        if self.connection is not None:
            path, readout = _solution(self.trees, self.connection, self.robot.u_max)
            goal_distance = 0.0
        else:
            goal_distance = float(np.min(self.trees[0].distances(self.query.q_goal)))
        return self.query.result(
            success=self.connection is not None, path=path, readout=readout,
            tree_size=self.trees[0].size + self.trees[1].size, stop_reason=reason,
            goal_distance=goal_distance, goal_criterion=self.settings.goal_criterion,
            region_reached=self.join_attempts > 0, join_attempts=self.join_attempts,
            tree=_both_trees(self.trees))


def plan_rrt_connect(
    robot: Robot,
    world_or_validator: CollisionWorld | MotionValidator,
    start: np.ndarray,
    goal: np.ndarray,
    steer: Steer,
    settings: ConnectSettings | None,
    rng: np.random.Generator,
    *,
    t_start: float = 0.0,
) -> PlanResult:
    """Plan from ``start`` to exactly ``goal`` with RRT-Connect and ``steer``.

    Args:
        robot: the robot; must be the validator's robot.
        world_or_validator: a :class:`MotionValidator` or a :class:`CollisionWorld` (then a
            default, certified validator); its scene must be static.
        start: (n,) start joint angles [rad].
        goal: (n,) goal joint angles [rad].
        steer: any steer (:class:`StraightLineSteer`, :class:`ControllerSteer`...).
        settings: planner settings; None for the defaults.
        rng: the only source of randomness.
        t_start: scene time of the start [s] (the path's first time stamp).

    Returns:
        The :class:`PlanResult` (``goal_criterion="exact"``); ``tree`` holds both trees (tree
        B's root, the goal, is the second node with parent −1); ``region_reached`` says
        whether the trees came within the tolerance at least once (a join was tried).

    Raises:
        InvalidInputError: bad arguments, or a moving scene.
        PlanningError: start or goal outside the joint limits or in collision.
    """
    query, settings = start_query(robot, world_or_validator, start, goal, steer, settings,
                                  ConnectSettings, rng, t_start, check_world=check_static_scene)
    search = _ConnectSearch(robot, query, steer, settings, rng)
    return search.result(search.run())


def _solution(trees: tuple[Tree, Tree], connection: tuple[int, int], u_max: np.ndarray
              ) -> tuple[Trajectory, tuple[np.ndarray, np.ndarray] | None]:
    """The start → goal trajectory through ``connection`` and its (h, correction) read-out."""
    a, b = trees
    i, j = connection
    head = a.path_to(i)
    tail = b.path_to(j)  # goal → connecting node of tree B; reversed below
    q_i, q_j = head.states[-1], tail.states[-1]
    t_join = float(head.times[-1]) + segment_duration(q_i, q_j, u_max)
    # reversed: the state order flips, and so do the time steps between the states
    rev_states = tail.states[::-1]
    rev_times = t_join + (tail.times[-1] - tail.times[::-1])
    states = np.concatenate([head.states, rev_states])
    times = np.concatenate([head.times, rev_times])
    if np.array_equal(q_i, q_j):  # no join segment: drop the repeated state
        states = np.delete(states, len(head), axis=0)
        times = np.delete(times, len(head))
    path = Trajectory(times, states)
    ra, rb = a.readout_to(i), b.readout_to(j)
    if ra is None and rb is None:
        return path, None
    ha, ca = ra if ra is not None else (np.full(len(head), np.nan),) * 2
    hb, cb = rb if rb is not None else (np.full(len(tail), np.nan),) * 2
    # a reversed state keeps the read-out of the control step that produced it in tree B
    h = np.concatenate([ha, hb[::-1]])
    c = np.concatenate([ca, cb[::-1]])
    if len(h) != len(path):
        h, c = np.delete(h, len(head)), np.delete(c, len(head))
    return path, (h, c)


def _both_trees(trees: tuple[Tree, Tree]) -> SearchTree:
    """Both trees as one :class:`SearchTree` (tree B's indices shifted; its root's parent −1)."""
    a, b = trees[0].search_tree(), trees[1].search_tree()
    parent_b = np.where(b.parent >= 0, b.parent + len(a.states), -1)
    return SearchTree(np.concatenate([a.states, b.states]),
                      np.concatenate([a.parent, parent_b]),
                      np.concatenate([a.times, b.times]))


#: RRT-Connect for the planner registry (:mod:`cbfinc.methods.planners`).
PLANNER = TreePlannerSpec(plan_rrt_connect, ConnectSettings, check_world=check_static_scene)
