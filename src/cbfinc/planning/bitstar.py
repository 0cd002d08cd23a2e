"""BIT* (OMPL 2.x) as the expert planner that grades planning problems.

:func:`solve_bitstar` runs OMPL's ``BITstar`` in joint space with a Python validity checker
(joint limits + exact coal collision test, no margin) and stops at the first solution.

Effort measure: the number of validity-checker calls until the first solution (``checks``). It
is a count, not a time, so it does not depend on the machine, its load, or the speed of the
collision library: the same problem with the same seed gives the same count anywhere (tests
check this). OMPL's random numbers are seeded from ``settings.seed`` right before the planner is
built, so a solve does not depend on anything run before it in the same process.

Termination: a :class:`ompl.base.PlannerTerminationCondition` wrapping a Python callable that
ends the solve once ``max_checks`` validity checks have been made or ``time_limit`` seconds
have passed. The time limit is a safety net only: a solve it ends is not reproducible, and the
result says so (``stop_reason == "time_limit"``).

The result is the :class:`~cbfinc.planning.result.PlanResult` every planner returns: the path
ends exactly at the goal (BIT*'s goal is one state), its waypoints timed at the velocity bounds
(:func:`~cbfinc.planning.trajectory.timed_polyline`); ``collision_checks`` is the effort count.

Edges are checked by OMPL's discrete motion validator every ``resolution`` radians (OMPL takes
this as a fraction of the space's maximum extent; the conversion is done here). A discrete check
can miss a thin obstacle between two checked states, so every returned path is re-checked
densely (:func:`cbfinc.geometry.dense_recheck`, ``dense_step`` rad) and the verdict is reported
as ``PlanResult.dense_valid``; a path that fails it is no success (``success=False``, the path
kept for inspection; :mod:`cbfinc.planning.result`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from cbfinc._checks import count as _count
from cbfinc._checks import positive as _positive
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import dense_recheck
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.endpoints import check_endpoint
from cbfinc.planning.result import PlanResult
from cbfinc.planning.trajectory import timed_polyline
from cbfinc.robots.robot import Robot


def _import_ompl():
    """Import OMPL's Python modules, with OMPL's own log lowered to warnings.

    nanobind prints a "leaked instances" report when the interpreter exits after OMPL was used;
    it is harmless and the bindings offer no switch for it (the command-line entry points exit
    with ``os._exit`` after flushing their output to keep it away from users).
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    global _QUIETED
    if not _QUIETED:
        ou.setLogLevel(ou.LOG_WARN)
        _QUIETED = True
    return ob, og, ou


_QUIETED = False


@dataclass(frozen=True)
class BitStarSettings:
    """Settings of the BIT* expert.

    Attributes:
        samples_per_batch: BIT* batch size (samples per batch).
        resolution: edge-check resolution [rad] (Euclidean joint-space step between checked
            states); converted to OMPL's fraction of the maximum extent.
        max_checks: validity-check budget; the solve stops unsuccessfully beyond it.
        time_limit: wall-clock safety limit [s].
        seed: seed of OMPL's random numbers; OMPL is given ``seed + 1`` (it rejects 0).
        dense_step: joint-space step of the dense re-check of the returned path [rad].
    """

    samples_per_batch: int = 50
    resolution: float = 0.03
    max_checks: int = 20000
    time_limit: float = 10.0
    seed: int = 0
    dense_step: float = 0.005

    def __post_init__(self) -> None:
        _count(self.samples_per_batch, "samples_per_batch")
        _count(self.max_checks, "max_checks")
        if _count(self.seed, "seed", minimum=0) >= 2**31 - 1:
            raise InvalidInputError(f"seed: must be in [0, 2^31 - 1), got {self.seed}")
        for name in ("resolution", "time_limit", "dense_step"):
            _positive(getattr(self, name), name)


def solve_bitstar(robot: Robot, world: CollisionWorld, start: np.ndarray, goal: np.ndarray,
                  settings: BitStarSettings | None = None) -> PlanResult:
    """Plan from ``start`` to ``goal`` with BIT*, stopping at the first solution.

    See :func:`_solve_ompl` for the arguments, result and errors.
    """

    def make(og, si, settings):
        planner = og.BITstar(si)
        planner.setSamplesPerBatch(int(settings.samples_per_batch))
        planner.setStopOnSolnImprovement(True)
        return planner

    return _solve_ompl(robot, world, start, goal, settings, make)


def solve_rrtconnect(robot: Robot, world: CollisionWorld, start: np.ndarray, goal: np.ndarray,
                     settings: BitStarSettings | None = None) -> PlanResult:
    """Plan from ``start`` to ``goal`` with OMPL's RRTConnect (its default range), stopping at
    the first solution; the same validity checker, edge resolution, budgets and result as
    :func:`solve_bitstar` (``settings.samples_per_batch`` is not used)."""
    return _solve_ompl(robot, world, start, goal, settings,
                       lambda og, si, settings: og.RRTConnect(si))


def _solve_ompl(robot: Robot, world: CollisionWorld, start: np.ndarray, goal: np.ndarray,
                settings: BitStarSettings | None, make_planner) -> PlanResult:
    """Plan from ``start`` to ``goal`` with the OMPL planner ``make_planner(og, si, settings)``
    builds, stopping at the first solution.

    Args:
        robot: the robot (limits, number of joints).
        world: the robot in its scene; validity is ``not world.in_collision(q)`` within limits.
        start, goal: (n,) configurations [rad].
        settings: planner settings (defaults: :class:`BitStarSettings`).

    Returns:
        The :class:`PlanResult`; ``success`` is False (not an exception) when the budget ends
        the solve first, or when the path found fails the dense re-check (``dense_valid``
        False, ``stop_reason`` ``"solved"``, the path kept). ``explored_nodes`` is None,
        ``tree_size`` the planner data's vertices, ``goal_distance`` 0.0 when a path was
        found and nan otherwise.

    Raises:
        InvalidInputError: a malformed start or goal.
        PlanningError: start or goal outside the joint limits or in collision.
    """
    settings = settings or BitStarSettings()
    n = robot.n_dof
    q_start = check_endpoint(robot, world, start, "start")
    q_goal = check_endpoint(robot, world, goal, "goal")

    ob, og, ou = _import_ompl()
    # Seed first: RNGs created from here on (space sampler, BIT*'s samplers) draw their seeds
    # from this one. OMPL logs an error when seeds were generated before in the process, but
    # it still reseeds its seed generator, so later RNGs are deterministic; silence the message.
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(settings.seed) + 1)
    ou.setLogLevel(level)

    counter = [0]
    space, si = _space_information(ob, robot, world, settings, counter)  # both kept alive
    pdef = ob.ProblemDefinition(si)
    s = si.allocState()
    s[0:n] = [float(v) for v in q_start]
    g = si.allocState()
    g[0:n] = [float(v) for v in q_goal]
    pdef.setStartAndGoalStates(s, g)

    planner = make_planner(og, si, settings)
    planner.setProblemDefinition(pdef)
    planner.setup()
    wall, reason = _solve_within(ob, planner, settings, counter)
    checks = counter[0]

    pd = ob.PlannerData(si)
    planner.getPlannerData(pd)
    vertices = int(pd.numVertices())

    found = bool(pdef.hasExactSolution())
    traj, dense = None, None
    if found:
        sol = pdef.getSolutionPath()
        path = np.array(
            [[sol.getState(k)[i] for i in range(n)] for k in range(sol.getStateCount())],
            dtype=float,
        )
        traj = timed_polyline(path, robot.u_max)
        dense = bool(dense_recheck(world, path, step=settings.dense_step))
    return PlanResult(
        success=found and bool(dense), path=traj, explored_nodes=None, tree_size=vertices,
        planning_time=wall, online_time=0.0, wall_time=wall, collision_checks=checks,
        stop_reason="solved" if found else reason,
        goal_distance=(float(np.linalg.norm(traj.states[-1] - q_goal)) if traj is not None
                       else math.nan),
        goal_criterion="exact", region_reached=found, join_attempts=0, dense_valid=dense,
    )


def _space_information(ob, robot: Robot, world: CollisionWorld, settings: BitStarSettings,
                       counter: list[int]):
    """OMPL's joint space of ``robot`` and its space information, set up with the validity
    checker (joint limits + exact collision test; each call counted in ``counter[0]``) and the
    edge resolution. Returns (space, si): the caller keeps both alive."""
    n = robot.n_dof
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(robot.lower[i]))
        bounds.setHigh(i, float(robot.upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    lower, upper = robot.lower, robot.upper

    def is_valid(state) -> bool:
        counter[0] += 1
        q = np.fromiter((state[i] for i in range(n)), dtype=float, count=n)
        if np.any(q < lower) or np.any(q > upper):
            return False
        return not world.in_collision(q)

    si.setStateValidityChecker(is_valid)
    si.setStateValidityCheckingResolution(settings.resolution / si.getMaximumExtent())
    si.setup()
    return space, si


def _solve_within(ob, planner, settings: BitStarSettings, counter: list[int]
                  ) -> tuple[float, str]:
    """Run ``planner`` until its first solution, ``settings.max_checks`` validity checks
    (``counter[0]``) or ``settings.time_limit`` seconds; (wall time [s], the reason it would
    stop without a solution: ``"exhausted"``, ``"check_budget"`` or ``"time_limit"``)."""
    t0 = time.perf_counter()
    deadline = t0 + settings.time_limit
    reason = ["exhausted"]

    def should_stop() -> bool:
        if counter[0] >= settings.max_checks:
            reason[0] = "check_budget"
            return True
        if time.perf_counter() > deadline:
            reason[0] = "time_limit"
            return True
        return False

    ptc = ob.PlannerTerminationCondition(should_stop)
    planner.solve(ptc)
    return time.perf_counter() - t0, reason[0]
