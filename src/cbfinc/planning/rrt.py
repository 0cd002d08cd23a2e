"""RRT with a pluggable steer function (the paper's planner; vanilla RRT with a straight line).

One *exploration* (the paper's "explored node") is one extension attempt, successful or not:
sample a target (the goal with probability ``goal_bias``, else uniform in the joint limits),
find the nearest tree node (Euclidean in joint space), and ask the steer for an edge toward the
target. Whatever motion the edge kept becomes new tree nodes: one at every segment end of a
roll-out (``segment_nodes=True``, so later extensions can branch from the middle of a long
edge), or only at its last state. The search stops as soon as a new node is within
``goal_tolerance`` rad of the goal and safe at ``goal_margin`` m (scene clearance >= margin and
no self-collision), after ``max_explored`` attempts, or after ``time_limit`` seconds.

The tree lives in preallocated NumPy arrays (states, parent, time) that double when full, so
the nearest-neighbour query is one vectorised argmin. Each node also keeps the states of the
edge piece that leads to it, so the solution is the concatenation of those pieces: a
time-stamped trajectory at the roll-out's simulation rate.

Times: a node's time is the scene time at which the roll-out reached it (the root is at
``t_start``). Straight-line edges advance time by their shortest duration under the velocity
bounds (see :mod:`cbfinc.planning.steer`). In a moving scene every check is made at that time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from cbfinc.errors import InvalidInputError, PlanningError
from cbfinc.geometry.motion import MotionValidator
from cbfinc.geometry.world import FLOOR, CollisionWorld
from cbfinc.planning.steer import Edge, Steer
from cbfinc.planning.trajectory import Trajectory
from cbfinc.robots.robot import Robot

#: The authors' exploration limits per robot (Magician 200, Panda 500).
MAX_EXPLORED = {"magician": 200, "panda": 500}

#: Values of :attr:`PlanResult.stop_reason`.
STOP_REASONS = ("solved", "max_explored", "time_limit")


@dataclass(frozen=True)
class RrtSettings:
    """Settings of :func:`plan_rrt` (defaults: the authors' setup).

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
    """

    goal_bias: float = 0.2
    max_explored: int = 500
    goal_tolerance: float = 0.2
    goal_margin: float = 0.02
    time_limit: float | None = None
    segment_nodes: bool = True

    def __post_init__(self) -> None:
        gb = self.goal_bias
        if isinstance(gb, bool) or not isinstance(gb, int | float) or not 0.0 <= gb <= 1.0:
            raise InvalidInputError(f"goal_bias: must be a number in [0, 1], got {gb!r}")
        me = self.max_explored
        if isinstance(me, bool) or not isinstance(me, int | np.integer) or me < 1:
            raise InvalidInputError(f"max_explored: must be an integer >= 1, got {me!r}")
        for name, low_ok in (("goal_tolerance", False), ("goal_margin", True)):
            v = getattr(self, name)
            if (isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
                    or v < 0 or (v == 0 and not low_ok)):
                bound = ">= 0" if low_ok else "> 0"
                raise InvalidInputError(f"{name}: must be a finite number {bound}, got {v!r}")
        tl = self.time_limit
        if tl is not None and (isinstance(tl, bool) or not isinstance(tl, int | float)
                               or not math.isfinite(tl) or tl <= 0):
            raise InvalidInputError(f"time_limit: must be None or a number > 0 s, got {tl!r}")
        if not isinstance(self.segment_nodes, bool):
            raise InvalidInputError(f"segment_nodes: must be a bool, got {self.segment_nodes!r}")
        object.__setattr__(self, "max_explored", int(me))

    @classmethod
    def for_robot(cls, robot: Robot | str, **overrides) -> RrtSettings:
        """Defaults with the authors' exploration limit for ``robot`` (name or Robot).

        Unknown robots keep the default of 500; ``overrides`` are passed to the constructor.
        """
        name = robot if isinstance(robot, str) else robot.name
        overrides.setdefault("max_explored", MAX_EXPLORED.get(name, cls.max_explored))
        return cls(**overrides)


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one planning query.

    Attributes:
        success: a node reached the goal region safely.
        path: the time-stamped trajectory from the start to that node (the concatenation of
            the tree edges), or None.
        explored_nodes: extension attempts made, successful or not.
        tree_size: nodes in the tree at the end, the root included.
        planning_time: wall_time − online_time [s].
        online_time: time in observation and controller calls, summed over edges [s].
        wall_time: total wall-clock time of the query [s].
        collision_checks: state checks made: the validator's ``checks`` counter over the
            query, plus one per goal-region safety test.
        stop_reason: one of :data:`STOP_REASONS`.
        goal_distance: distance to the goal of the path's end (success) or of the tree's
            closest node (failure) [rad].
    """

    success: bool
    path: Trajectory | None
    explored_nodes: int
    tree_size: int
    planning_time: float
    online_time: float
    wall_time: float
    collision_checks: int
    stop_reason: str
    goal_distance: float


class _Tree:
    """Tree nodes in growable arrays; node i's incoming edge piece excludes its parent state."""

    def __init__(self, root: np.ndarray, t: float, capacity: int = 256) -> None:
        n = len(root)
        self.states = np.empty((capacity, n))
        self.parent = np.empty(capacity, dtype=np.int64)
        self.time = np.empty(capacity)
        self.piece_states: list[np.ndarray] = []
        self.piece_times: list[np.ndarray] = []
        self.size = 0
        self.add(root, t, -1, np.empty((0, n)), np.empty(0))

    def add(self, q: np.ndarray, t: float, parent: int, piece_states: np.ndarray,
            piece_times: np.ndarray) -> int:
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
        self.size += 1
        return i

    def nearest(self, q: np.ndarray) -> int:
        d = self.states[: self.size] - q
        return int(np.argmin(np.einsum("ij,ij->i", d, d)))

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


def describe_collision(world: CollisionWorld, q: np.ndarray, t: float = 0.0,
                       margin: float = 0.0) -> str | None:
    """Why (n,) ``q`` is not safe at ``margin`` [m] at time ``t`` [s], or None when it is.

    Returns a phrase such as ``"distance -0.030 m between link panda_link5 and box 2"`` or
    ``"self-collision between links panda_link2 and panda_link6, distance -0.004 m"``.
    """
    scene = world.scene
    if len(scene.boxes) or scene.floor:
        c = world.clearance(q, t, gradient=False)
        if c.distance < margin:
            what = "the floor" if c.obstacle == FLOOR else f"box {c.obstacle}"
            extra = f", below the margin {margin:g} m" if margin > 0 else ""
            return f"distance {c.distance:.3f} m between link {c.link} and {what}{extra}"
    s = world.self_clearance(q, gradient=False)
    if s is not None and world.in_self_collision(q):
        other = world.robot.bodies[s.obstacle].link
        return f"self-collision between links {s.link} and {other}, distance {s.distance:.3f} m"
    return None


def _check_endpoint(robot: Robot, world: CollisionWorld, q, what: str, t: float,
                    margin: float, check_collision: bool) -> np.ndarray:
    q = robot.check_configuration(q, what)
    if not robot.within_limits(q):
        bad = np.flatnonzero((q < robot.lower - 1e-9) | (q > robot.upper + 1e-9))
        parts = [
            f"q[{i}] ({robot.joint_names[i]}) = {q[i]:.4f} not in "
            f"[{robot.lower[i]:.4f}, {robot.upper[i]:.4f}]"
            for i in bad
        ]
        raise PlanningError(f"{what} configuration is outside the joint limits: "
                            + "; ".join(parts))
    if check_collision and world.in_collision(q, t, margin=margin):
        why = describe_collision(world, q, t, margin) or "closer than the motion margin"
        raise PlanningError(f"{what} configuration is in collision ({why})")
    return q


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
    """Plan from ``start`` to the goal region around ``goal`` with RRT and ``steer``.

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
        The :class:`PlanResult`; failing to find a path is a result (``success=False``).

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
    if not isinstance(rng, np.random.Generator):
        raise InvalidInputError(
            f"rng: must be a numpy.random.Generator, got {type(rng).__name__}"
        )
    if not callable(getattr(steer, "extend", None)):
        raise InvalidInputError(f"steer: must have an extend() method, got {type(steer).__name__}")
    if isinstance(world_or_validator, MotionValidator):
        validator = world_or_validator
    elif isinstance(world_or_validator, CollisionWorld):
        validator = MotionValidator(world_or_validator)
    else:
        raise InvalidInputError(
            "world_or_validator: must be a CollisionWorld or a MotionValidator, got "
            f"{type(world_or_validator).__name__}"
        )
    world = validator.world
    if world.robot is not robot and (world.robot.name != robot.name
                                     or world.robot.n_dof != robot.n_dof):
        raise InvalidInputError(
            f"robot: '{robot.name}' ({robot.n_dof} joints) is not the world's robot "
            f"'{world.robot.name}' ({world.robot.n_dof} joints)"
        )
    t0 = float(t_start)
    if not math.isfinite(t0):
        raise InvalidInputError(f"t_start: must be finite, got {t_start!r}")
    margin = validator.settings.margin
    q_start = _check_endpoint(robot, world, start, "start", t0, margin, True)
    q_goal = _check_endpoint(robot, world, goal, "goal", t0, margin, world.scene.is_static)

    checks0 = validator.checks
    goal_tests = 0
    tol, goal_margin = settings.goal_tolerance, settings.goal_margin
    lower, upper = robot.lower, robot.upper

    def at_goal(q: np.ndarray, t: float) -> bool:
        nonlocal goal_tests
        if float(np.linalg.norm(q - q_goal)) > tol:
            return False
        goal_tests += 1
        return not world.in_collision(q, t, margin=goal_margin)

    tree = _Tree(q_start, t0)
    online = 0.0
    explored = 0
    solved = at_goal(q_start, t0)
    goal_node = 0 if solved else -1
    reason = "solved" if solved else "max_explored"
    while not solved and explored < settings.max_explored:
        if settings.time_limit is not None and time.perf_counter() - wall0 >= settings.time_limit:
            reason = "time_limit"
            break
        explored += 1
        is_goal = bool(rng.random() < settings.goal_bias)
        target = q_goal if is_goal else rng.uniform(lower, upper)
        near = tree.nearest(target)
        edge: Edge = steer.extend(tree.states[near].copy(), float(tree.time[near]), target,
                                  validator, rng, is_goal)
        online += edge.online_time
        if not edge.moved:
            continue
        cuts = edge.breaks if settings.segment_nodes else (edge.breaks[-1],)
        parent, prev = near, 0
        for b in cuts:
            q_b, t_b = edge.states[b], float(edge.times[b])
            parent = tree.add(q_b, t_b, parent, edge.states[prev + 1 : b + 1],
                              edge.times[prev + 1 : b + 1])
            prev = b
            if at_goal(q_b, t_b):
                solved, goal_node, reason = True, parent, "solved"
                break

    path = tree.path_to(goal_node) if solved else None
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
    )
