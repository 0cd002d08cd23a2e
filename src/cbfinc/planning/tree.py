"""The tree core that every steered tree planner shares (:mod:`.rrt`, :mod:`.connect`).

* :class:`TreeSettings` - the settings every tree planner has (exploration limit, goal
  tolerance, time limit, node placement), their checks, and :meth:`TreeSettings.for_robot`;
* :class:`Tree` - the nodes in growable arrays, nearest-neighbour queries, edge insertion
  (:meth:`Tree.edge_nodes`, :meth:`Tree.add_edge`) and the path and read-out back to the root;
* :func:`start_query` - the argument checks of a query (settings, rng, steer, validator, start,
  goal) and its :class:`Query`, which keeps the clock and builds the :class:`PlanResult`;
* :class:`TreePlannerSpec` - what a planner module exports as ``PLANNER`` for the planner
  registry (:mod:`cbfinc.methods.planners`).

A new tree planner is a module with a settings subclass, a search loop over these (see
:func:`~cbfinc.planning.rrt.plan_rrt`) and its ``PLANNER``.

The tree lives in preallocated NumPy arrays (states, parent, time) that double when full, so
the nearest-neighbour query is one vectorised argmin. Each node also keeps the states of the
edge piece that leads to it, so a solution is the concatenation of those pieces: a
time-stamped trajectory at the roll-out's simulation rate.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self, TypeVar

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
from cbfinc.planning.trajectory import Trajectory
from cbfinc.robots.limits import max_explored_for
from cbfinc.robots.robot import Robot

if TYPE_CHECKING:
    from cbfinc.planning.extensions import ExtensionStats
    from cbfinc.planning.steer import Edge, Steer

S = TypeVar("S", bound="TreeSettings")
#: (h, |u − u_nom|) per state of an edge piece, or None where no controller chose the steps.
Readout = tuple[np.ndarray, np.ndarray] | None


@dataclass(frozen=True, kw_only=True)
class TreeSettings:
    """The settings every tree planner shares (subclassed by each planner's settings).

    Attributes:
        max_explored: steer calls allowed (the paper's node limit: 500 for the Panda, 200 for
            the Magician; see :meth:`for_robot`).
        goal_tolerance: r_goal [rad]: a node this close (Euclidean in joint space) to the goal
            (RRT) or to the other tree's node (RRT-Connect) triggers a straight join attempt.
        time_limit: wall-clock limit [s], or None. A limit makes the result depend on the
            machine; the exploration count is the reproducible limit.
        segment_nodes: add a tree node at every segment end of an edge (True) or only at its
            last state (False).
    """

    max_explored: int = 500
    goal_tolerance: float = 0.2
    time_limit: float | None = None
    segment_nodes: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_explored", _count(self.max_explored, "max_explored"))
        _positive(self.goal_tolerance, "goal_tolerance")
        if self.time_limit is not None:
            _positive(self.time_limit, "time_limit")
        if not isinstance(self.segment_nodes, bool):
            raise InvalidInputError(f"segment_nodes: must be a bool, got {self.segment_nodes!r}")

    @classmethod
    def for_robot(cls, robot: Robot | str, **overrides: Any) -> Self:
        """Defaults with ``robot``'s exploration limit (a name or a Robot; the authors'
        limits, the ``max_explored`` of its profile; robots without one keep the default of
        500); ``overrides`` are passed to the constructor."""
        overrides.setdefault("max_explored", max_explored_for(robot, cls.max_explored))
        return cls(**overrides)


class Tree:
    """Tree nodes in growable arrays; node i's incoming edge piece excludes its parent state.

    Attributes:
        states: (capacity, n) node configurations [rad]; rows ``[:size]`` are the nodes.
        parent: (capacity,) parent index of each node (−1 for the root).
        time: (capacity,) scene time of each node [s].
        size: the number of nodes.
    """

    def __init__(self, root: np.ndarray, t: float, capacity: int = 256) -> None:
        n = len(root)
        self.states = np.empty((capacity, n))
        self.parent = np.empty(capacity, dtype=np.int64)
        self.time = np.empty(capacity)
        self.piece_states: list[np.ndarray] = []
        self.piece_times: list[np.ndarray] = []
        # per piece state: (h, |u - u_nom|) of the control step that led to it, or None
        self.piece_readout: list[Readout] = []
        self.size = 0
        self.add(root, t, -1, np.empty((0, n)), np.empty(0))

    def add(self, q: np.ndarray, t: float, parent: int, piece_states: np.ndarray,
            piece_times: np.ndarray, readout: Readout = None) -> int:
        """Add node ``q`` at time ``t`` [s] under ``parent``, reached through the (m, n)
        ``piece_states`` at (m,) ``piece_times`` (``q`` the last one); its index."""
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

    def edge_nodes(self, near: int, edge: Edge, segment_nodes: bool) -> Iterator[int]:
        """Add the motion ``edge`` kept from node ``near`` as new nodes, yielding each one's
        index as it is added: one per segment end (``segment_nodes``) or only its last state.
        A caller that stops iterating adds no further nodes (RRT stops at a goal node).
        ``edge`` must have moved."""
        breaks = edge.breaks
        assert breaks is not None  # Edge.__post_init__ fills it
        cuts = breaks if segment_nodes else (breaks[-1],)
        parent, prev = near, 0
        for b in cuts:
            readout = (None if edge.h is None or edge.correction is None
                       else (edge.h[prev:b], edge.correction[prev:b]))
            parent = self.add(edge.states[b], float(edge.times[b]), parent,
                              edge.states[prev + 1 : b + 1], edge.times[prev + 1 : b + 1],
                              readout)
            prev = b
            yield parent

    def add_edge(self, near: int, edge: Edge, segment_nodes: bool) -> int:
        """Add all of :meth:`edge_nodes`; the index of the edge's last node."""
        last = near
        for node in self.edge_nodes(near, edge, segment_nodes):
            last = node
        return last

    def nearest(self, q: np.ndarray) -> int:
        """The node nearest ``q`` (Euclidean in joint space; the first of ties)."""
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
        """(size,) distances of every node to ``q`` [rad]."""
        return np.linalg.norm(self.states[: self.size] - q, axis=1)

    def chain(self, i: int) -> list[int]:
        """The node indices from the root to node ``i``."""
        chain = []
        while i >= 0:
            chain.append(i)
            i = int(self.parent[i])
        chain.reverse()
        return chain

    def path_to(self, i: int) -> Trajectory:
        """The trajectory from the root to node ``i``: the root, then every edge piece."""
        chain = self.chain(i)
        states = [self.states[chain[0]][None, :]]
        times = [self.time[chain[:1]]]
        for j in chain[1:]:
            states.append(self.piece_states[j])
            times.append(self.piece_times[j])
        return Trajectory(np.concatenate(times), np.concatenate(states))

    def readout_to(self, i: int) -> Readout:
        """(h, |u − u_nom|) along :meth:`path_to` ``i`` (nan where no controller chose the
        step: the root, straight segments, the goal join), or None if no piece has any."""
        chain = self.chain(i)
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


@dataclass
class Query:
    """One checked query of a tree planner, with its clock and effort counters.

    Attributes:
        validator: the motion validator every edge and join is checked by.
        q_start, q_goal: (n,) checked start and goal [rad].
        t0: scene time of the start [s].
        wall0: :func:`time.perf_counter` when the query began [s].
        time_limit: the wall-clock limit [s], or None.
        checks0: the validator's check counter at the start.
        online: time spent in observation and controller calls so far [s].
        explored: steer calls made so far.
    """

    validator: MotionValidator
    q_start: np.ndarray
    q_goal: np.ndarray
    t0: float
    wall0: float
    time_limit: float | None
    checks0: int
    online: float = 0.0
    explored: int = 0

    @property
    def world(self) -> CollisionWorld:
        """The validator's world."""
        return self.validator.world

    def out_of_time(self) -> bool:
        """Whether the time limit (if any) has passed."""
        return (self.time_limit is not None
                and time.perf_counter() - self.wall0 >= self.time_limit)

    def extend(self, steer: Steer, tree: Tree, near: int, target: np.ndarray,
               rng: np.random.Generator, is_goal: bool) -> Edge:
        """One steer call (one exploration) from node ``near`` of ``tree`` toward ``target``;
        its online time is counted."""
        self.explored += 1
        edge = steer.extend(tree.states[near].copy(), float(tree.time[near]), target,
                            self.validator, rng, is_goal)
        self.online += edge.online_time
        return edge

    def result(self, *, success: bool, path: Trajectory | None, readout: Readout,
               tree_size: int, stop_reason: str, goal_distance: float, goal_criterion: str,
               region_reached: bool, join_attempts: int, tree: SearchTree,
               extra_checks: int = 0, extensions: ExtensionStats | None = None) -> PlanResult:
        """The :class:`PlanResult` of the query now (times from :attr:`wall0`; collision
        checks: the validator's since :attr:`checks0` plus ``extra_checks``)."""
        wall = time.perf_counter() - self.wall0
        return PlanResult(
            success=success, path=path, explored_nodes=self.explored, tree_size=tree_size,
            planning_time=wall - self.online, online_time=self.online, wall_time=wall,
            collision_checks=self.validator.checks - self.checks0 + extra_checks,
            stop_reason=stop_reason, goal_distance=goal_distance,
            goal_criterion=goal_criterion, region_reached=region_reached,
            join_attempts=join_attempts, tree=tree,
            path_h=None if readout is None else readout[0],
            path_correction=None if readout is None else readout[1],
            extensions=extensions,
        )


def start_query(robot: Robot, world_or_validator: CollisionWorld | MotionValidator,
                start: np.ndarray, goal: np.ndarray, steer: Steer, settings: S | None,
                settings_type: type[S], rng: np.random.Generator, t_start: float, *,
                check_world: Callable[[CollisionWorld], None] | None = None
                ) -> tuple[Query, S]:
    """Check a tree planner's arguments and start its :class:`Query` (the clock starts now).

    Args:
        robot, world_or_validator, start, goal, steer, rng, t_start: the planner's arguments
            (see :func:`~cbfinc.planning.rrt.plan_rrt`).
        settings: the planner's settings, or None for the defaults of ``settings_type``.
        settings_type: the planner's :class:`TreeSettings` subclass.
        check_world: refuses a world the planner cannot plan in (RRT-Connect: a moving scene).

    Returns:
        (the query, the settings).

    Raises:
        InvalidInputError: settings of another type; a bad rng, steer, validator, time or
            endpoint shape.
        PlanningError: start or goal outside the joint limits or in collision (the goal is
            checked for collision only in a static scene: in a moving one it may be free later).
    """
    wall0 = time.perf_counter()
    if settings is None:
        settings = settings_type()
    elif not isinstance(settings, settings_type):
        raise InvalidInputError(
            f"settings: must be {settings_type.__name__}, got {type(settings).__name__}")
    check_rng(rng)
    if not callable(getattr(steer, "extend", None)):
        raise InvalidInputError(f"steer: must have an extend() method, got {type(steer).__name__}")
    validator = validator_for(robot, world_or_validator)
    world = validator.world
    if check_world is not None:
        check_world(world)
    t0 = _real(t_start, "t_start", " [s]")
    margin = validator.settings.margin
    q_start = check_endpoint(robot, world, start, "start", t=t0, margin=margin)
    q_goal = check_endpoint(robot, world, goal, "goal", t=t0, margin=margin,
                            check_collision=world.scene.is_static)
    return (Query(validator, q_start, q_goal, t0, wall0, settings.time_limit, validator.checks),
            settings)


@dataclass(frozen=True)
class TreePlannerSpec:
    """A tree planner as the planner registry uses it (a planner module's ``PLANNER``).

    Attributes:
        plan: ``plan(robot, validator, start, goal, steer, settings, rng) -> PlanResult``
            (:func:`~cbfinc.planning.rrt.plan_rrt`'s signature).
        settings_type: its :class:`TreeSettings` subclass.
        check_world: refuses a world it cannot plan in (InvalidInputError), or None.
    """

    plan: Callable[..., PlanResult]
    settings_type: type[TreeSettings]
    check_world: Callable[[CollisionWorld], None] | None = None
