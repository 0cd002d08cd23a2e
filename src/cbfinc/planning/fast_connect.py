"""``rrtc-fast``: straight-line RRT-Connect with the search loop compiled.

The algorithm of :mod:`cbfinc.planning.connect` with :class:`~cbfinc.planning.steer.
StraightLineSteer` (``rrtc-line``), run by :func:`cbfinc.compiled.fast_connect.rrtc_iterate`:
trees as arrays, a linear nearest-neighbour scan, every motion checked at the validator's
resolution (end state first, then bisection order, as the discrete validator does) by the
sphere-cover-first compiled check (:mod:`cbfinc.compiled.sphere_check`, the exact hull GJK as
the final word). Python runs only between chunks of iterations, to read the wall clock.

What differs from ``rrtc-line``:

* the random stream: the kernel's SplitMix64 stream, seeded by one draw of the query's
  generator (deterministic per seed, but not the trees of ``rrtc-line``);
* motions are always checked discretely at ``validator.settings.resolution`` (a certified
  validator's resolution included), and a state the compiled check cannot decide (a pair within
  1 µm of contact) counts as a collision;
* a connection is accepted only when its path passes the dense re-check (the compiled check
  at the 0.005 rad states of :func:`~cbfinc.geometry.motion.dense_recheck`); a failing edge
  is removed with its subtree and the search goes on, so no returned path fails the re-check;
* the time limit is read between chunks (16 iterations at first, doubling to 1024), so a run may
  pass it by one chunk.

Static scenes only (the goal tree has no times), like every RRT-Connect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbfinc._checks import positive
from cbfinc.compiled import fast_connect as _kernel
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.fast_check import FastStateCheck
from cbfinc.geometry.motion import MotionValidator
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.connect import ConnectSettings, check_static_scene
from cbfinc.planning.result import PlanResult, SearchTree
from cbfinc.planning.steer import Steer, default_range
from cbfinc.planning.trajectory import timed_polyline
from cbfinc.planning.tree import TreePlannerSpec, start_query
from cbfinc.robots.robot import Robot

#: The step of :func:`~cbfinc.geometry.motion.dense_recheck` [rad], which every path passes.
DENSE_STEP = 0.005

#: Iterations of the first kernel call, and the most of one call (doubling in between).
FIRST_CHUNK, LARGEST_CHUNK = 16, 1024


@dataclass(frozen=True, kw_only=True)
class FastConnectSettings(ConnectSettings):
    """Settings of :func:`plan_rrt_connect_fast`: those of
    :class:`~cbfinc.planning.connect.ConnectSettings` (``segment_nodes`` has no effect: an
    edge is one segment), and

    Attributes:
        range: the longest extension [rad]; None: the steer's ``range`` if it has one, else
            :func:`~cbfinc.planning.steer.default_range` (OMPL's default, as ``rrtc-line``).

        dense_step: the step of the dense re-check a connection must pass before it is
            accepted [rad] (:func:`~cbfinc.geometry.motion.dense_recheck`'s); an edge that
            fails it is removed with its subtree and the search goes on.
    """

    range: float | None = None
    dense_step: float = DENSE_STEP

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.range is not None:
            positive(self.range, "range")
        positive(self.dense_step, "dense_step")


class _Trees:
    """The kernel's arrays: both trees, the random state and the counters."""

    def __init__(self, q_start: np.ndarray, q_goal: np.ndarray, seed: int,
                 capacity: int = 1024) -> None:
        n = len(q_start)
        self.X = np.empty((2, capacity, n))
        self.parent = np.full((2, capacity), -1, dtype=np.int64)
        self.X[0, 0], self.X[1, 0] = q_start, q_goal
        self.size = np.ones(2, dtype=np.int64)
        self.rng = np.array([seed], dtype=np.uint64)
        self.counters = np.zeros(_kernel.N_COUNTERS, dtype=np.int64)

    def reserve(self, more: int) -> None:
        """Grow the arrays (doubling) until ``more`` nodes fit in each tree."""
        cap = self.X.shape[1]
        need = int(self.size.max()) + more
        if need <= cap:
            return
        while cap < need:
            cap *= 2
        X = np.empty((2, cap, self.X.shape[2]))
        parent = np.full((2, cap), -1, dtype=np.int64)
        X[:, : self.X.shape[1]] = self.X
        parent[:, : self.parent.shape[1]] = self.parent
        self.X, self.parent = X, parent

    def chain(self, t: int, i: int) -> np.ndarray:
        """The states from tree ``t``'s root to its node ``i``."""
        idx = []
        while i >= 0:
            idx.append(i)
            i = int(self.parent[t, i])
        return self.X[t, idx[::-1]]

    def alive(self, t: int) -> np.ndarray:
        """(size,) whether each node of tree ``t`` is in it (not removed)."""
        return self.parent[t, : int(self.size[t])] != _kernel.DEAD

    def search_tree(self) -> SearchTree:
        """Both trees' live nodes as one :class:`SearchTree` (tree B's after tree A's)."""
        states, parents, base = [], [], 0
        for t in (0, 1):
            keep = self.alive(t)
            new_index = np.cumsum(keep) - 1 + base
            p = self.parent[t, : len(keep)][keep]
            parents.append(np.where(p >= 0, new_index[np.maximum(p, 0)], -1))
            states.append(self.X[t, : len(keep)][keep])
            base += int(keep.sum())
        return SearchTree(np.concatenate(states), np.concatenate(parents), np.zeros(base))


def plan_rrt_connect_fast(
    robot: Robot,
    world_or_validator: CollisionWorld | MotionValidator,
    start: np.ndarray,
    goal: np.ndarray,
    steer: Steer,
    settings: FastConnectSettings | None,
    rng: np.random.Generator,
    *,
    t_start: float = 0.0,
) -> PlanResult:
    """Plan from ``start`` to exactly ``goal`` with the compiled straight-line RRT-Connect.

    Args: those of :func:`~cbfinc.planning.connect.plan_rrt_connect`; ``steer`` only lends its
    ``range`` (a :class:`~cbfinc.planning.steer.StraightLineSteer`'s) when the settings have
    none; ``rng`` gives the kernel's seed (one draw).

    Returns:
        The :class:`PlanResult` (``goal_criterion="exact"``; ``collision_checks``: the states
        the kernel examined; ``tree``: both trees, times 0).

    Raises:
        InvalidInputError: bad arguments, a moving scene, or a world without compiled kernels.
        PlanningError: start or goal outside the joint limits or in collision.
    """
    query, settings = start_query(robot, world_or_validator, start, goal, steer, settings,
                                  FastConnectSettings, rng, t_start,
                                  check_world=check_static_scene)
    check = FastStateCheck(query.world)
    step = settings.range
    if step is None:
        steer_range = getattr(steer, "range", None)
        step = float(steer_range) if steer_range is not None else default_range(robot)
    vs = query.validator.settings
    trees = _Trees(query.q_start, query.q_goal, int(rng.integers(0, 2**63)))
    lower = np.ascontiguousarray(robot.lower, dtype=np.float64)
    upper = np.ascontiguousarray(robot.upper, dtype=np.float64)
    per_iter = _kernel.nodes_per_iteration(settings.connect_steps)
    chunk, status = FIRST_CHUNK, _kernel.RUNNING
    while True:
        trees.reserve(chunk * per_iter + 1)
        status = _kernel.rrtc_iterate(
            trees.X, trees.parent, trees.size, trees.rng, lower, upper, float(step),
            float(settings.goal_tolerance), int(settings.connect_steps),
            int(settings.max_explored), chunk, float(vs.resolution), float(settings.dense_step),
            float(vs.margin),
            check.constants, check.cover_f, check.cover_start, trees.counters)
        if status != _kernel.RUNNING or query.out_of_time():
            break
        chunk = min(2 * chunk, LARGEST_CHUNK)
    c = trees.counters
    query.explored = int(c[_kernel.EXPLORED])
    solved = status == _kernel.SOLVED
    path = None
    if solved:
        head = trees.chain(0, int(c[_kernel.NODE_A]))
        tail = trees.chain(1, int(c[_kernel.NODE_B]))[::-1]
        if np.array_equal(head[-1], tail[0]):
            tail = tail[1:]  # no join segment: drop the repeated state
        path = timed_polyline(np.concatenate([head, tail]), robot.u_max, query.t0)
        goal_distance = 0.0
    else:
        live = trees.X[0, : int(trees.size[0])][trees.alive(0)]
        goal_distance = float(np.min(np.linalg.norm(live - query.q_goal, axis=1)))
    reason = ("solved" if solved else "max_explored" if status == _kernel.EXHAUSTED
              else "time_limit")
    return query.result(
        success=solved, path=path, readout=None,
        tree_size=int(trees.alive(0).sum() + trees.alive(1).sum()),
        stop_reason=reason, goal_distance=goal_distance, goal_criterion="exact",
        region_reached=int(c[_kernel.JOINS]) > 0, join_attempts=int(c[_kernel.JOINS]),
        tree=trees.search_tree(), extra_checks=int(c[_kernel.CHECKS]))


def _check_compiled(world: CollisionWorld) -> None:
    """Refuse a moving scene, or a world without compiled kernels (one line each)."""
    check_static_scene(world)
    if not _kernel.USE_NUMBA:
        raise InvalidInputError("planner rrtc-fast: needs numba (CBFINC_KERNELS=numpy "
                                "switches it off); use rrtc-line")


#: The compiled RRT-Connect for the planner registry (:mod:`cbfinc.methods.planners`).
PLANNER = TreePlannerSpec(plan_rrt_connect_fast, FastConnectSettings, check_world=_check_compiled)
