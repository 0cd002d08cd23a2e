"""Paths a robot can execute: shortcutting, then time-optimal parameterisation (any planner).

Every planner's raw path is jagged: a random tree's corners, or a 30 Hz controller roll-out that
approaches each target exponentially (the LQR's time constant is about 1 s). Its time stamps
also assume an infinite acceleration (q̇ = u jumps). :func:`postprocess` makes it executable:

1. **Shortcutting** (seeded): the straight segment from start to end when it is free (the
   shortest path; one check, and toppra is not needed: see 2); else pick two points at random
   along the path (by arc length, so a point may lie inside a segment), and replace the path
   between them by the straight segment when the *same*
   :class:`~cbfinc.geometry.motion.MotionValidator` that checked the planner's edges accepts it
   (a discrete validator, which can miss a thin obstacle between its checked states, is backed
   by the 0.005 rad dense re-check); ``shortcut_attempts`` tries, then one greedy pass that
   drops every waypoint whose two neighbours see each other. A point inside a validated segment
   is itself free, so the path stays valid after every accepted shortcut.
2. **Time-optimal parameterisation** with toppra (TOPP-RA, Pham & Pham 2018) under the robot's
   joint velocity (``Robot.u_max``) and acceleration (``Robot.a_max``) bounds, from rest to
   rest, on a cubic spline through the waypoints (parameterised by arc length). A single
   straight segment goes straight to the rest-to-rest timing of step 4's fallback: its
   trapezoid is the exact time optimum along a straight line (toppra's grid only approaches
   it), and the ~0.6 s import of toppra (scipy, matplotlib) is saved.
3. **Resampling at the control rate** (``control_dt``, 1/30 s): the duration is stretched to a
   whole number of control steps (a slower trajectory keeps every bound) and the spline is
   sampled there. The written trajectory is that polyline.
4. **Validation of what is written**: the sampled polyline is checked with the same validator
   (every chord between two samples), inside the joint limits, and its finite-difference
   velocities and accelerations against the bounds (a uniform time stretch fixes what toppra's
   grid-point constraints let through between grid points). A spline cuts or overshoots
   corners: when the check fails, every segment is split at its midpoint (a spline through
   denser points on the same segments stays closer to them) and steps 2-4 run again, up to
   ``max_refinements`` times. Then the fallback, exact by construction: each straight segment
   is timed rest to rest (the time-optimal trapezoid of its slowest joint, rounded up to whole
   control steps so that every corner is a sample), which follows the validated polyline
   exactly (audited with the exact dense re-check: the certified check of a chord that starts
   inside a validated segment can refuse it for coming within its 1 mm contact tolerance).

The result records length and duration before and after (:meth:`PostprocessResult.summary`).
Step 1 lives in :mod:`cbfinc.planning.shortcuts`, the two timings of steps 2-4 in
:mod:`cbfinc.planning.timing` (which alone imports toppra, on first use); this module runs them
and validates what is written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cbfinc._checks import count as _count
from cbfinc._checks import positive as _positive
from cbfinc._checks import rng as check_rng
from cbfinc.errors import InvalidInputError, PlanningError
from cbfinc.geometry.motion import MotionValidator, dense_recheck
from cbfinc.planning.shortcuts import DENSE_STEP, shortcut
from cbfinc.planning.timing import limit_ratio, refine, rest_to_rest_samples, spline_samples
from cbfinc.planning.trajectory import Trajectory, timed_polyline
from cbfinc.robots.robot import Robot

#: Relative slack of the finite-difference limit test (rounding of the samples).
LIMIT_SLACK = 1e-6

@dataclass(frozen=True)
class PostprocessSettings:
    """Settings of :func:`postprocess`.

    Attributes:
        shortcut_attempts: random shortcut tries (0: no random shortcutting; the greedy pass
            still runs unless ``greedy`` is False).
        greedy: run the final greedy waypoint-removal pass.
        control_dt: sampling period of the written trajectory [s] (the control rate).
        velocity_scale: fraction of ``Robot.u_max`` used, in (0, 1].
        acceleration_scale: fraction of ``Robot.a_max`` used, in (0, 1].
        max_refinements: times the spline's waypoints are doubled before the rest-to-rest
            fallback.
        gridpoints_per_waypoint: toppra grid points per waypoint (at least 100 in all).
    """

    shortcut_attempts: int = 200
    greedy: bool = True
    control_dt: float = 1.0 / 30.0
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    max_refinements: int = 4
    gridpoints_per_waypoint: int = 20

    def __post_init__(self) -> None:
        if (isinstance(self.shortcut_attempts, bool)
                or not isinstance(self.shortcut_attempts, int | np.integer)
                or self.shortcut_attempts < 0):
            raise InvalidInputError(
                f"shortcut_attempts: must be an integer >= 0, got {self.shortcut_attempts!r}")
        if not isinstance(self.greedy, bool):
            raise InvalidInputError(f"greedy: must be a bool, got {self.greedy!r}")
        _positive(self.control_dt, "control_dt")
        for name in ("velocity_scale", "acceleration_scale"):
            v = _positive(getattr(self, name), name)
            if v > 1.0:
                raise InvalidInputError(f"{name}: must be in (0, 1], got {v!r}")
        if (isinstance(self.max_refinements, bool)
                or not isinstance(self.max_refinements, int | np.integer)
                or self.max_refinements < 0):
            raise InvalidInputError(
                f"max_refinements: must be an integer >= 0, got {self.max_refinements!r}")
        _count(self.gridpoints_per_waypoint, "gridpoints_per_waypoint")


@dataclass(frozen=True, eq=False)
class PostprocessResult:
    """A post-processed path and what post-processing did.

    Attributes:
        trajectory: the executable trajectory at the control rate (start and end at rest, at
            the raw path's start and end states, from the raw path's start time).
        raw_length, raw_duration: the planner's path: joint-space length [rad] and duration of
            its own time stamps [s] (which assume an infinite acceleration).
        shortcut_length: length of the shortcut polyline [rad].
        shortcut_duration: that polyline timed at the velocity bounds alone [s] (no
            acceleration bound: what the planners' straight edges assume).
        waypoints: waypoints of the shortcut polyline.
        shortcuts: accepted shortcuts (random and greedy).
        timing: ``"spline"`` (toppra on a spline) or ``"rest-to-rest"`` (the fallback).
        refinements: midpoint refinements of the spline's waypoints made.
        checks: validator state checks made by post-processing.
    """

    trajectory: Trajectory
    raw_length: float
    raw_duration: float
    shortcut_length: float
    shortcut_duration: float
    waypoints: int
    shortcuts: int
    timing: str
    refinements: int
    checks: int

    @property
    def length(self) -> float:
        """Joint-space length of the final trajectory [rad]."""
        return self.trajectory.length

    @property
    def duration(self) -> float:
        """Duration of the final trajectory [s]."""
        return self.trajectory.duration

    def summary(self) -> dict[str, object]:
        """The JSON-compatible numbers (the ``postprocess`` entry of a plan summary)."""
        return {
            "raw_length_rad": float(self.raw_length),
            "raw_duration_s": float(self.raw_duration),
            "shortcut_length_rad": float(self.shortcut_length),
            "shortcut_duration_s": float(self.shortcut_duration),
            "length_rad": float(self.length), "duration_s": float(self.duration),
            "waypoints": int(self.waypoints), "shortcuts": int(self.shortcuts),
            "timing": self.timing, "refinements": int(self.refinements),
            "checks": int(self.checks),
        }


# ---------------------------------------------------------------------------- bounds and checks
def _limits(robot: Robot, settings: PostprocessSettings) -> tuple[np.ndarray, np.ndarray]:
    if robot.a_max is None:
        raise InvalidInputError(
            f"robot '{robot.name}' has no acceleration bounds (Robot.a_max): post-processing "
            "needs them; give a_max= when loading it, or turn post-processing off")
    return (robot.u_max * settings.velocity_scale,
            np.asarray(robot.a_max) * settings.acceleration_scale)


def limits_ok(traj: Trajectory, robot: Robot, settings: PostprocessSettings | None = None,
              slack: float = LIMIT_SLACK) -> bool:
    """Whether a control-rate trajectory meets the velocity and acceleration bounds in finite
    differences (from rest and to rest), within relative ``slack``."""
    settings = settings or PostprocessSettings()
    v_max, a_max = _limits(robot, settings)
    dts = np.diff(traj.times)
    if len(dts) == 0:
        return True
    dt = float(np.max(dts))
    if not np.allclose(dts, dt, rtol=1e-9, atol=1e-12):
        return False
    return limit_ratio(traj.states, dt, v_max, a_max) <= 1.0 + slack


def _written_ok(validator: MotionValidator, robot: Robot, q: np.ndarray) -> bool:
    """Whether the sampled polyline (M, n) is inside the joint limits and free (every chord)."""
    if np.any(q < robot.lower) or np.any(q > robot.upper):
        return False
    if validator.path_valid(q) != len(q) - 1:
        return False
    # see shortcuts._segment_ok: a discrete validator is backed by the dense re-check
    return (validator.settings.check == "certified"
            or dense_recheck(validator.world, q, step=DENSE_STEP))


def _checked_arguments(robot: Robot, validator: MotionValidator, path: Trajectory,
                       settings: PostprocessSettings | None) -> PostprocessSettings:
    """The settings of :func:`postprocess` (None: the defaults), its arguments checked."""
    settings = settings or PostprocessSettings()
    if not isinstance(settings, PostprocessSettings):
        raise InvalidInputError(
            f"settings: must be PostprocessSettings, got {type(settings).__name__}")
    if not isinstance(validator, MotionValidator):
        raise InvalidInputError(
            f"validator: must be a MotionValidator, got {type(validator).__name__}")
    if not isinstance(path, Trajectory):
        raise InvalidInputError(f"path: must be a Trajectory, got {type(path).__name__}")
    if path.n_dof != robot.n_dof:
        raise InvalidInputError(
            f"path: must have {robot.n_dof} joints for robot '{robot.name}', got {path.n_dof}")
    if not validator.world.scene.is_static:
        raise InvalidInputError("scene: post-processing needs a static scene (a shortcut "
                                "changes when each state is reached)")
    return settings


def _rest_to_rest_fallback(validator: MotionValidator, robot: Robot, w: np.ndarray,
                           v_max: np.ndarray, a_max: np.ndarray, dt: float) -> np.ndarray:
    """The (M, n) samples every ``dt`` s of each straight segment of the shortcut polyline
    (K, n) ``w`` timed rest to rest, slowed down until they meet the bounds, and audited."""
    stretch = 1.0
    for _ in range(4):
        q = rest_to_rest_samples(w, v_max, a_max, dt, stretch)
        ratio = limit_ratio(q, dt, v_max, a_max)
        if ratio <= 1.0:
            break
        stretch *= ratio * (1.0 + 1e-6)
    # the samples lie on the validated segments and every corner is a sample, so the
    # chords are pieces of those segments: free. The certified validator cannot say so
    # itself (a chord may start inside a segment at less than its 1 mm contact tolerance,
    # which the segment's check allowed between its checked states), so the exact dense
    # re-check is the audit here
    if (np.any(q < robot.lower) or np.any(q > robot.upper)
            or not dense_recheck(validator.world, q, step=DENSE_STEP)):
        raise PlanningError("post-processing: the rest-to-rest trajectory along the "
                            "shortcut path failed its validation")
    return q


def postprocess(robot: Robot, validator: MotionValidator, path: Trajectory,
                settings: PostprocessSettings | None = None,
                rng: np.random.Generator | None = None) -> PostprocessResult:
    """Shortcut, time-parameterise and resample a planner's ``path`` (see the module docstring).

    Args:
        robot: the robot (velocity and acceleration bounds, joint limits); the validator's.
        validator: the motion validator that checked the path (static scenes: a moving scene
            would need the new times of every state, so it is refused).
        path: the planner's valid trajectory (T >= 1 states).
        settings: None for the defaults.
        rng: randomness of the shortcuts (None: ``default_rng(0)``).

    Returns:
        The :class:`PostprocessResult`; its trajectory passes the same validator.

    Raises:
        InvalidInputError: bad arguments, a robot without acceleration bounds, a moving scene.
        PlanningError: the written trajectory could not be validated (not expected: the
            rest-to-rest fallback follows the validated polyline).
    """
    settings = _checked_arguments(robot, validator, path, settings)
    rng = np.random.default_rng(0) if rng is None else check_rng(rng)
    v_max, a_max = _limits(robot, settings)
    dt = settings.control_dt
    checks0 = validator.checks

    w, accepted = shortcut(validator, path.states, rng, settings.shortcut_attempts,
                           settings.greedy)
    short = timed_polyline(w, robot.u_max)
    t0 = float(path.times[0])
    if len(w) == 1:  # start == goal: stay
        traj = Trajectory(np.array([t0]), w)
        return PostprocessResult(traj, path.length, path.duration, 0.0, 0.0, 1, accepted,
                                 "rest-to-rest", 0, validator.checks - checks0)

    timing, refinements, q = "rest-to-rest", 0, None
    ws = w
    # one straight segment: its rest-to-rest trapezoid is the time-optimal motion along it
    # (exactly, where toppra's grid only approaches it), so no spline (nor toppra) is needed
    for r in range(settings.max_refinements + 1 if len(w) > 2 else 0):
        cand = spline_samples(ws, v_max, a_max, dt, settings.gridpoints_per_waypoint)
        if cand is not None and _written_ok(validator, robot, cand):
            q, timing, refinements = cand, "spline", r
            break
        if r < settings.max_refinements:
            ws = refine(ws)
            refinements = r + 1
    if q is None:
        q = _rest_to_rest_fallback(validator, robot, w, v_max, a_max, dt)
    q[0], q[-1] = path.states[0], path.states[-1]
    traj = Trajectory(t0 + dt * np.arange(len(q)), q)
    return PostprocessResult(
        trajectory=traj, raw_length=path.length, raw_duration=path.duration,
        shortcut_length=short.length, shortcut_duration=short.duration, waypoints=len(w),
        shortcuts=accepted, timing=timing, refinements=refinements,
        checks=validator.checks - checks0)


# ---------------------------------------------------------------------------- read-outs
def barrier_readouts(controller, observation, traj: Trajectory, goal: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The barrier's read-outs along a post-processed trajectory: (T,) h and (T,) |u − u_nom|.

    A planner's read-outs (``PlanResult.path_h``, ``path_correction``) belong to its raw
    path: the states its controller chose. Shortcuts and the spline replace those states, so
    the raw values cannot be carried over (an interpolation by time or arc length would put
    the barrier's value of one state at another, possibly far from it). They are evaluated
    again instead, with the *same* controller and observation as the steer's: at each state
    ``q_k`` of ``traj``, one ``controller.step(q_k, observation.observe(q_k, t_k), goal,
    t_k)``, whose ``h`` is the barrier's value there (exactly what the barrier says about the
    executed state) and whose |u − u_nom| is the safety filter's correction of its nominal
    command toward ``goal`` from there (0 where the filter leaves the nominal alone, large
    where the barrier pushes back). As in the roll-out, a correction is recorded only where a
    barrier was evaluated (a finite h; nan elsewhere).

    Args:
        controller: the steer's :class:`~cbfinc.control.controller.Controller`.
        observation: its :class:`~cbfinc.geometry.observation.Observation`, or None (the
            controller takes no observation).
        traj: the trajectory (T states).
        goal: (n,) the plan's goal [rad] (the nominal's target).

    Returns:
        ((T,) h, (T,) |u − u_nom| [rad/s]); nan where the controller evaluates no barrier.
    """
    goal = np.asarray(goal, dtype=np.float64)
    h = np.full(len(traj.states), np.nan)
    corr = np.full(len(traj.states), np.nan)
    for k, (q, t) in enumerate(zip(traj.states, traj.times, strict=True)):
        q = np.ascontiguousarray(q, dtype=np.float64)
        t = float(t)
        obs = None if observation is None else observation.observe(q, t)
        cs = controller.step(q, obs, goal, t)
        h[k] = cs.h
        if math.isfinite(cs.h):
            corr[k] = float(np.linalg.norm(np.asarray(cs.u) - cs.u_nominal))
    return h, corr
