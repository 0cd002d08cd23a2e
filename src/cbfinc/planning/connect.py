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

import time
from dataclasses import dataclass

import numpy as np

from cbfinc._checks import count as _count
from cbfinc._checks import positive as _positive
from cbfinc._checks import real as _real
from cbfinc._checks import rng as check_rng
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionValidator, validator_for
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.endpoints import check_endpoint
from cbfinc.planning.result import PlanResult, SearchTree
from cbfinc.planning.rrt import _Tree
from cbfinc.planning.steer import Edge, Steer
from cbfinc.planning.trajectory import Trajectory, segment_duration
from cbfinc.robots.robot import Robot


@dataclass(frozen=True)
class ConnectSettings:
    """Settings of :func:`plan_rrt_connect`.

    Attributes:
        max_explored: steer calls allowed (extend and connect calls together).
        goal_tolerance: an edge of the connect step that ends within this distance of the
            other tree's node (Euclidean in joint space) is followed by a join attempt [rad]
            (the paper's r_goal, as for :class:`~cbfinc.planning.rrt.RrtSettings`).
        connect_steps: most steer calls of one connect step.
        time_limit: wall-clock limit [s], or None (the result then depends on the machine).
        segment_nodes: add a tree node at every segment end of an edge (True) or only at its
            last state.
    """

    max_explored: int = 500
    goal_tolerance: float = 0.2
    connect_steps: int = 8
    time_limit: float | None = None
    segment_nodes: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_explored", _count(self.max_explored, "max_explored"))
        _positive(self.goal_tolerance, "goal_tolerance")
        object.__setattr__(self, "connect_steps", _count(self.connect_steps, "connect_steps"))
        if self.time_limit is not None:
            _positive(self.time_limit, "time_limit")
        if not isinstance(self.segment_nodes, bool):
            raise InvalidInputError(f"segment_nodes: must be a bool, got {self.segment_nodes!r}")

    @classmethod
    def for_robot(cls, robot: Robot | str, **overrides) -> ConnectSettings:
        """Defaults with the exploration limit of ``robot``'s profile (as
        :meth:`RrtSettings.for_robot`); ``overrides`` are passed to the constructor."""
        from cbfinc.methods.profiles import PROFILES

        profile = PROFILES.get(robot if isinstance(robot, str) else robot.name)
        overrides.setdefault("max_explored",
                             cls.max_explored if profile is None else profile.max_explored)
        return cls(**overrides)


def check_static_scene(world: CollisionWorld) -> None:
    """Refuse a moving scene (InvalidInputError): RRT-Connect's goal tree has no known times."""
    if not world.scene.is_static:
        raise InvalidInputError(
            "scene: RRT-Connect plans in static scenes only (its goal tree has no known "
            "times); use an RRT method (rrt, scbf-rrt, ...) for a moving scene")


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
    wall0 = time.perf_counter()
    settings = ConnectSettings() if settings is None else settings
    if not isinstance(settings, ConnectSettings):
        raise InvalidInputError(
            f"settings: must be ConnectSettings, got {type(settings).__name__}")
    check_rng(rng)
    if not callable(getattr(steer, "extend", None)):
        raise InvalidInputError(f"steer: must have an extend() method, got {type(steer).__name__}")
    validator = validator_for(robot, world_or_validator)
    world = validator.world
    check_static_scene(world)
    t0 = _real(t_start, "t_start", " [s]")
    margin = validator.settings.margin
    q_start = check_endpoint(robot, world, start, "start", t=t0, margin=margin)
    q_goal = check_endpoint(robot, world, goal, "goal", t=t0, margin=margin)

    checks0 = validator.checks
    tol = settings.goal_tolerance
    lower, upper, u_max = robot.lower, robot.upper, robot.u_max
    # times in a static scene only order the states; tree B's are "time since the goal"
    trees = (_Tree(q_start, t0), _Tree(q_goal, 0.0))
    explored = 0
    join_attempts = 0
    online = 0.0
    reason = "max_explored"
    connection: tuple[int, int] | None = None  # (node of tree A, node of tree B)

    def out_of_time() -> bool:
        return (settings.time_limit is not None
                and time.perf_counter() - wall0 >= settings.time_limit)

    def grow(tree: _Tree, near: int, target: np.ndarray, is_goal: bool) -> tuple[int, Edge]:
        """One steer call from ``near`` toward ``target``; the new last node (or -1)."""
        nonlocal explored, online
        explored += 1
        edge = steer.extend(tree.states[near].copy(), float(tree.time[near]), target,
                            validator, rng, is_goal)
        online += edge.online_time
        if not edge.moved:
            return -1, edge
        cuts = edge.breaks if settings.segment_nodes else (edge.breaks[-1],)
        parent, prev = near, 0
        for b in cuts:
            readout = (None if edge.h is None or edge.correction is None
                       else (edge.h[prev:b], edge.correction[prev:b]))
            parent = tree.add(edge.states[b], float(edge.times[b]), parent,
                              edge.states[prev + 1 : b + 1], edge.times[prev + 1 : b + 1],
                              readout)
            prev = b
        return parent, edge

    def join(a: _Tree, i: int, b: _Tree, j: int) -> bool:
        """Whether the straight segment between node i of a and node j of b is free."""
        nonlocal join_attempts
        join_attempts += 1
        qa, qb = a.states[i], b.states[j]
        if np.array_equal(qa, qb):
            return True
        return validator.segment_valid(qa, qb, 0.0, 0.0)

    # the straight start-goal segment first: free, it is the shortest solution
    if float(np.linalg.norm(q_goal - q_start)) <= tol and join(trees[0], 0, trees[1], 0):
        connection = (0, 0)
    active = 0
    while connection is None:
        if explored >= settings.max_explored:
            reason = "max_explored"
            break
        if out_of_time():
            reason = "time_limit"
            break
        ta, tb = trees[active], trees[1 - active]
        target = rng.uniform(lower, upper)
        new, _ = grow(ta, ta.nearest(target), target, False)
        if new >= 0:
            q_new = ta.states[new].copy()
            node = tb.nearest(q_new)
            steps = 0
            while True:
                if float(np.linalg.norm(tb.states[node] - q_new)) <= tol:
                    if join(ta, new, tb, node):
                        connection = (new, node) if active == 0 else (node, new)
                    break  # a blocked join: the trees try again from other nodes later
                if (steps >= settings.connect_steps or explored >= settings.max_explored
                        or out_of_time()):
                    break
                last, edge = grow(tb, node, q_new, True)
                steps += 1
                if last < 0:
                    break  # trapped: no motion kept
                node = last
                if (edge.collided or edge.stuck) and float(
                        np.linalg.norm(tb.states[node] - q_new)) > tol:
                    break  # trapped: the next call would start from the same blocked spot
        active = 1 - active

    solved = connection is not None
    path = readout = None
    if solved:
        path, readout = _solution(trees, connection, u_max)
        reason = "solved"
        goal_distance = 0.0
    else:
        goal_distance = float(np.min(trees[0].distances(q_goal)))
    wall = time.perf_counter() - wall0
    return PlanResult(
        success=solved,
        path=path,
        explored_nodes=explored,
        tree_size=trees[0].size + trees[1].size,
        planning_time=wall - online,
        online_time=online,
        wall_time=wall,
        collision_checks=validator.checks - checks0,
        stop_reason=reason,
        goal_distance=goal_distance,
        goal_criterion="exact",
        region_reached=join_attempts > 0,
        join_attempts=join_attempts,
        tree=_both_trees(trees),
        path_h=None if readout is None else readout[0],
        path_correction=None if readout is None else readout[1],
    )


def _solution(trees: tuple[_Tree, _Tree], connection: tuple[int, int], u_max: np.ndarray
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


def _both_trees(trees: tuple[_Tree, _Tree]) -> SearchTree:
    """Both trees as one :class:`SearchTree` (tree B's indices shifted; its root's parent −1)."""
    a, b = trees[0].search_tree(), trees[1].search_tree()
    parent_b = np.where(b.parent >= 0, b.parent + len(a.states), -1)
    return SearchTree(np.concatenate([a.states, b.states]),
                      np.concatenate([a.parent, parent_b]),
                      np.concatenate([a.times, b.times]))
