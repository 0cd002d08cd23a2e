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

The tree lives in preallocated NumPy arrays (states, parent, time) that double when full, so
the nearest-neighbour query is one vectorised argmin. Each node also keeps the states of the
edge piece that leads to it, so the solution is the concatenation of those pieces: a
time-stamped trajectory at the roll-out's simulation rate, then the join.

Times: a node's time is the scene time at which the roll-out reached it (the root is at
``t_start``). Straight-line edges and the join advance time by their shortest duration under the
velocity bounds. In a moving scene every check is made at that time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cbfinc._checks import choice as _choice
from cbfinc._checks import count as _count
from cbfinc._checks import positive as _positive
from cbfinc._checks import real as _real
from cbfinc._checks import rng as check_rng
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionValidator, validator_for
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.endpoints import check_endpoint
from cbfinc.planning.extensions import FAILED_CAUSES, ExtensionStats
from cbfinc.planning.result import GOAL_CRITERIA, PlanResult, SearchTree
from cbfinc.planning.steer import Edge, Steer
from cbfinc.planning.trajectory import Trajectory, segment_duration
from cbfinc.robots.robot import Robot


@dataclass(frozen=True)
class RrtSettings:
    """Settings of :func:`plan_rrt` (defaults: the authors' setup, finishing at the exact goal).

    Attributes:
        goal_bias: probability of sampling the goal instead of a uniform configuration.
        max_explored: extension attempts allowed (the paper's node limit: 500 for the Panda,
            200 for the Magician; see :meth:`for_robot`).
        goal_tolerance: r_goal, the goal region radius (Euclidean in joint space) [rad].
        goal_margin: scene clearance a node needs to count as reaching the goal [m].
        time_limit: wall-clock limit [s], or None. A limit makes the result depend on the
            machine; the exploration count is the reproducible limit.
        segment_nodes: add a tree node at every segment end of an edge (True) or only at its
            last state (False).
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
            on one node (see docs/design.md, "Robustness of the learned steer").
    """

    goal_bias: float = 0.2
    max_explored: int = 500
    goal_tolerance: float = 0.2
    goal_margin: float = 0.02
    time_limit: float | None = None
    segment_nodes: bool = True
    goal_criterion: str = "exact"
    goal_retire_after: int | None = None

    def __post_init__(self) -> None:
        gb = _real(self.goal_bias, "goal_bias")
        if not 0.0 <= gb <= 1.0:
            raise InvalidInputError(f"goal_bias: must be in [0, 1], got {gb!r}")
        object.__setattr__(self, "max_explored", _count(self.max_explored, "max_explored"))
        _positive(self.goal_tolerance, "goal_tolerance")
        if _real(self.goal_margin, "goal_margin", " [m]") < 0:
            raise InvalidInputError(f"goal_margin: must be >= 0 m, got {self.goal_margin!r}")
        if self.time_limit is not None:
            _positive(self.time_limit, "time_limit")
        if not isinstance(self.segment_nodes, bool):
            raise InvalidInputError(f"segment_nodes: must be a bool, got {self.segment_nodes!r}")
        _choice(self.goal_criterion, "goal_criterion", GOAL_CRITERIA)
        if self.goal_retire_after is not None:
            object.__setattr__(self, "goal_retire_after",
                               _count(self.goal_retire_after, "goal_retire_after"))

    @classmethod
    def for_robot(cls, robot: Robot | str, **overrides) -> RrtSettings:
        """Defaults with the exploration limit of ``robot``'s profile (name or Robot; the
        authors' limits, :mod:`cbfinc.methods.profiles`).

        Robots without a profile keep the default of 500; ``overrides`` are passed to the
        constructor.
        """
        from cbfinc.methods.profiles import PROFILES

        profile = PROFILES.get(robot if isinstance(robot, str) else robot.name)
        overrides.setdefault("max_explored",
                             cls.max_explored if profile is None else profile.max_explored)
        return cls(**overrides)


class _Tree:
    """Tree nodes in growable arrays; node i's incoming edge piece excludes its parent state."""

    def __init__(self, root: np.ndarray, t: float, capacity: int = 256) -> None:
        n = len(root)
        self.states = np.empty((capacity, n))
        self.parent = np.empty(capacity, dtype=np.int64)
        self.time = np.empty(capacity)
        self.piece_states: list[np.ndarray] = []
        self.piece_times: list[np.ndarray] = []
        # per piece state: (h, |u - u_nom|) of the control step that led to it, or None
        self.piece_readout: list[tuple[np.ndarray, np.ndarray] | None] = []
        self.size = 0
        self.add(root, t, -1, np.empty((0, n)), np.empty(0))

    def add(self, q: np.ndarray, t: float, parent: int, piece_states: np.ndarray,
            piece_times: np.ndarray,
            readout: tuple[np.ndarray, np.ndarray] | None = None) -> int:
        if self.size == len(self.states):
            # double the capacity: amortised O(1) per node, and the arrays stay contiguous
            grow = len(self.states)
            self.states = np.concatenate([self.states, np.empty_like(self.states[:grow])])
            self.parent = np.concatenate([self.parent, np.empty_like(self.parent[:grow])])
            self.time = np.concatenate([self.time, np.empty_like(self.time[:grow])])
        i = self.size
        self.states[i] = q
        self.parent[i] = parent
        self.time[i] = t
        self.piece_states.append(piece_states)
        self.piece_times.append(piece_times)
        self.piece_readout.append(readout)
        self.size += 1
        return i

    def nearest(self, q: np.ndarray) -> int:
        d = self.states[: self.size] - q
        return int(np.argmin(np.einsum("ij,ij->i", d, d)))

    def nearest_active(self, q: np.ndarray, retired: set[int]) -> int:
        """The nearest node not in ``retired`` (the nearest of all when every node is)."""
        d = self.states[: self.size] - q
        d2 = np.einsum("ij,ij->i", d, d)
        if retired and len(retired) < self.size:
            d2[list(retired)] = np.inf
        return int(np.argmin(d2))

    def distances(self, q: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self.states[: self.size] - q, axis=1)

    def path_to(self, i: int) -> Trajectory:
        chain = []
        while i >= 0:
            chain.append(i)
            i = int(self.parent[i])
        chain.reverse()
        states = [self.states[chain[0]][None, :]]
        times = [self.time[chain[:1]]]
        for j in chain[1:]:
            states.append(self.piece_states[j])
            times.append(self.piece_times[j])
        return Trajectory(np.concatenate(times), np.concatenate(states))

    def readout_to(self, i: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(h, |u − u_nom|) along :meth:`path_to` ``i`` (nan where no controller chose the
        step: the root, straight segments, the goal join), or None if no piece has any."""
        chain = []
        while i >= 0:
            chain.append(i)
            i = int(self.parent[i])
        chain.reverse()
        if all(self.piece_readout[j] is None for j in chain):
            return None
        hs, cs = [np.full(1, np.nan)], [np.full(1, np.nan)]
        for j in chain[1:]:
            r = self.piece_readout[j]
            m = len(self.piece_times[j])
            hs.append(np.full(m, np.nan) if r is None else r[0])
            cs.append(np.full(m, np.nan) if r is None else r[1])
        return np.concatenate(hs), np.concatenate(cs)

    def search_tree(self) -> SearchTree:
        """The nodes and parents (copies) as a :class:`SearchTree`."""
        return SearchTree(self.states[: self.size].copy(), self.parent[: self.size].copy(),
                          self.time[: self.size].copy())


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
    wall0 = time.perf_counter()
    settings = RrtSettings() if settings is None else settings
    if not isinstance(settings, RrtSettings):
        raise InvalidInputError(f"settings: must be RrtSettings, got {type(settings).__name__}")
    check_rng(rng)
    if not callable(getattr(steer, "extend", None)):
        raise InvalidInputError(f"steer: must have an extend() method, got {type(steer).__name__}")
    validator = validator_for(robot, world_or_validator)
    world = validator.world
    t0 = _real(t_start, "t_start", " [s]")
    margin = validator.settings.margin
    q_start = check_endpoint(robot, world, start, "start", t=t0, margin=margin)
    q_goal = check_endpoint(robot, world, goal, "goal", t=t0, margin=margin,
                            check_collision=world.scene.is_static)

    checks0 = validator.checks
    goal_tests = 0
    tol, goal_margin = settings.goal_tolerance, settings.goal_margin
    exact = settings.goal_criterion == "exact"
    lower, upper, u_max = robot.lower, robot.upper, robot.u_max
    tree = _Tree(q_start, t0)
    region_reached = False
    join_attempts = 0

    def finish(node: int) -> int:
        """The goal node reached from new tree node ``node``, or -1 (keep searching)."""
        nonlocal goal_tests, region_reached, join_attempts
        q, t = tree.states[node], float(tree.time[node])
        if float(np.linalg.norm(q - q_goal)) > tol:
            return -1
        goal_tests += 1
        if world.in_collision(q, t, margin=goal_margin):
            return -1
        region_reached = True
        if not exact or np.array_equal(q, q_goal):
            return node
        # the join: the straight segment to the exact goal at the velocity bounds, checked by
        # the validator like every edge (the segment stays in the joint box, which is convex)
        join_attempts += 1
        t_goal = t + segment_duration(q, q_goal, u_max)
        if not validator.segment_valid(q, q_goal, t, t_goal):
            return -1  # reached but blocked: an ordinary node from here on
        return tree.add(q_goal, t_goal, node, q_goal[None, :].copy(), np.array([t_goal]))

    online = 0.0
    explored = 0
    stats = ExtensionStats()
    retire_after = settings.goal_retire_after
    goal_failures: dict[int, int] = {}  # node -> failed goal extensions from it
    retired: set[int] = set()
    goal_node = finish(0)
    reason = "solved" if goal_node >= 0 else "max_explored"
    while goal_node < 0 and explored < settings.max_explored:
        if settings.time_limit is not None and time.perf_counter() - wall0 >= settings.time_limit:
            reason = "time_limit"
            break
        explored += 1
        is_goal = bool(rng.random() < settings.goal_bias)
        target = q_goal if is_goal else rng.uniform(lower, upper)
        near = (tree.nearest_active(target, retired) if is_goal and retire_after is not None
                else tree.nearest(target))
        edge: Edge = steer.extend(tree.states[near].copy(), float(tree.time[near]), target,
                                  validator, rng, is_goal)
        online += edge.online_time
        cause = stats.record(edge, near == 0)
        if is_goal and retire_after is not None and cause in FAILED_CAUSES:
            goal_failures[near] = goal_failures.get(near, 0) + 1
            if goal_failures[near] >= retire_after:
                retired.add(near)
        if not edge.moved:
            continue
        cuts = edge.breaks if settings.segment_nodes else (edge.breaks[-1],)
        parent, prev = near, 0
        for b in cuts:
            q_b, t_b = edge.states[b], float(edge.times[b])
            readout = (None if edge.h is None or edge.correction is None
                       else (edge.h[prev:b], edge.correction[prev:b]))
            parent = tree.add(q_b, t_b, parent, edge.states[prev + 1 : b + 1],
                              edge.times[prev + 1 : b + 1], readout)
            prev = b
            goal_node = finish(parent)
            if goal_node >= 0:
                reason = "solved"
                break

    solved = goal_node >= 0
    path = tree.path_to(goal_node) if solved else None
    readout = tree.readout_to(goal_node) if solved else None
    if solved:
        goal_distance = float(np.linalg.norm(tree.states[goal_node] - q_goal))
    else:
        goal_distance = float(np.min(tree.distances(q_goal)))
    wall = time.perf_counter() - wall0
    return PlanResult(
        success=solved,
        path=path,
        explored_nodes=explored,
        tree_size=tree.size,
        planning_time=wall - online,
        online_time=online,
        wall_time=wall,
        collision_checks=validator.checks - checks0 + goal_tests,
        stop_reason=reason,
        goal_distance=goal_distance,
        goal_criterion=settings.goal_criterion,
        region_reached=region_reached,
        join_attempts=join_attempts,
        tree=tree.search_tree(),
        path_h=None if readout is None else readout[0],
        path_correction=None if readout is None else readout[1],
        extensions=stats,
    )
