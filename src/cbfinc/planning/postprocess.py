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
toppra is imported here only, on first use.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from cbfinc._checks import count as _count
from cbfinc._checks import positive as _positive
from cbfinc._checks import rng as check_rng
from cbfinc.errors import InvalidInputError, PlanningError
from cbfinc.geometry.motion import MotionValidator, dense_recheck
from cbfinc.planning.trajectory import Trajectory, timed_polyline
from cbfinc.robots.robot import Robot

#: Relative slack of the finite-difference limit test (rounding of the samples).
LIMIT_SLACK = 1e-6

#: Step of the dense re-check that backs a discrete validator [rad] (that of
#: :func:`~cbfinc.geometry.motion.dense_recheck`).
DENSE_STEP = 0.005


#: Spacing of the collision probes that reject a blocked shortcut before the validator [rad].
PROBE_STEP = 0.1


def _probe_blocked(validator: MotionValidator, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether a state every ``PROBE_STEP`` rad along a → b (bisection order) is in collision.

    Sound for both validators (a state in collision fails the certified walk and the discrete
    check alike), so the verdicts are the same with or without it; but a shortcut through an
    obstacle is refused after a few cheap collision tests, where the certified walk would
    approach the obstacle in ever shorter steps (most random shortcuts are blocked).
    """
    from cbfinc.geometry._piece_kernels import bisection_order

    n = math.ceil(float(np.linalg.norm(b - a)) / PROBE_STEP)
    if n < 2:
        return False
    world, margin = validator.world, validator.settings.margin
    for s in bisection_order(n):
        validator.checks += 1
        if world.in_collision(a + s * (b - a), margin=margin):
            return True
    return False


def _segment_ok(validator: MotionValidator, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the straight segment a → b (n,) is free under ``validator``.

    The certified check cannot miss a collision; the discrete one checks states only every
    ``resolution`` rad, so a shortcut, which a planner never tried, could cut through a thin
    obstacle between them: there the dense re-check must agree too, so that the written
    trajectory always passes it.
    """
    if _probe_blocked(validator, a, b) or not validator.segment_valid(a, b):
        return False
    return (validator.settings.check == "certified"
            or dense_recheck(validator.world, np.stack([a, b]), step=DENSE_STEP))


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


# ---------------------------------------------------------------------------- shortcutting
def _dedupe(states: np.ndarray) -> np.ndarray:
    """Drop consecutive repeated states (zero-length segments have no direction)."""
    keep = np.ones(len(states), dtype=bool)
    keep[1:] = np.any(np.diff(states, axis=0) != 0.0, axis=1)
    return states[keep]


def shortcut(validator: MotionValidator, states: np.ndarray, rng: np.random.Generator,
             attempts: int = 200, greedy: bool = True) -> tuple[np.ndarray, int]:
    """Shorten the valid polyline ``states`` (K, n) [rad] by validated straight shortcuts.

    When the straight segment from the first state to the last is free, that segment is the
    result (one accepted shortcut, ``rng`` untouched). Otherwise the polyline must be valid
    under ``validator`` (it is what a planner returns); the result then is too: every new
    segment was accepted by ``validator.segment_valid`` and joins two points of validated
    segments (with a discrete validator, a new segment must also pass the dense re-check, which
    the discrete check alone could miss). The first and last states are kept exactly.

    Args:
        validator: the motion validator (the one that checked the planner's edges).
        states: (K, n) waypoints [rad], K >= 1.
        rng: the only source of randomness.
        attempts: random shortcut tries.
        greedy: finish with a pass that drops every waypoint whose neighbours see each other.

    Returns:
        ((K', n) waypoints with K' <= K after removing repeats, accepted shortcuts).
    """
    check_rng(rng)
    w = _dedupe(np.asarray(states, dtype=float))
    # the straight line first: where it is free it is the shortest path there is, and one
    # check replaces the random tries (an easy problem's path is often one detour)
    if len(w) >= 3 and _segment_ok(validator, w[0], w[-1]):
        return w[[0, -1]], 1
    accepted = 0
    for _ in range(attempts):
        if len(w) < 3:
            break
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        a, b = np.sort(rng.uniform(0.0, cum[-1], 2))
        i = min(int(np.searchsorted(cum, a, side="right")) - 1, len(seg) - 1)
        j = min(int(np.searchsorted(cum, b, side="right")) - 1, len(seg) - 1)
        if i == j:
            continue  # both points on one straight segment: nothing to gain
        pa = w[i] + (a - cum[i]) / seg[i] * (w[i + 1] - w[i])
        pb = w[j] + (b - cum[j]) / seg[j] * (w[j + 1] - w[j])
        if not _segment_ok(validator, pa, pb):
            continue
        # keep pa / pb only where they are not (numerically) the segment's own end points
        head = [w[: i + 1]] + ([pa[None, :]] if not np.allclose(pa, w[i], atol=1e-12) else [])
        tail = ([pb[None, :]] if not np.allclose(pb, w[j + 1], atol=1e-12) else []) + [w[j + 1:]]
        w = _dedupe(np.concatenate(head + tail))
        accepted += 1
    if greedy:
        k = 1
        while k < len(w) - 1:
            if _segment_ok(validator, w[k - 1], w[k + 1]):
                w = np.delete(w, k, axis=0)
                accepted += 1
            else:
                k += 1
    return w, accepted


# ---------------------------------------------------------------------------- timing
def _limits(robot: Robot, settings: PostprocessSettings) -> tuple[np.ndarray, np.ndarray]:
    if robot.a_max is None:
        raise InvalidInputError(
            f"robot '{robot.name}' has no acceleration bounds (Robot.a_max): post-processing "
            "needs them; give a_max= when loading it, or turn post-processing off")
    return (robot.u_max * settings.velocity_scale,
            np.asarray(robot.a_max) * settings.acceleration_scale)


def _spline_samples(w: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, dt: float,
                    gridpoints_per_waypoint: int) -> np.ndarray | None:
    """toppra on a cubic spline through (K, n) ``w``, sampled every ``dt`` s after stretching
    the duration to whole control steps: the (M, n) samples, or None if toppra fails."""
    import toppra
    import toppra.algorithm
    import toppra.constraint

    logging.getLogger("toppra").setLevel(logging.ERROR)  # it logs every solve at INFO
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
    path = toppra.SplineInterpolator(ss, w)
    constraints = [
        toppra.constraint.JointVelocityConstraint(np.column_stack([-v_max, v_max])),
        toppra.constraint.JointAccelerationConstraint(
            np.column_stack([-a_max, a_max]),
            discretization_scheme=toppra.constraint.DiscretizationType.Interpolation),
    ]
    n_grid = max(100, gridpoints_per_waypoint * len(w))
    grid = np.linspace(0.0, ss[-1], n_grid)
    algo = toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid,
                                   parametrizer="ParametrizeConstAccel")
    traj = algo.compute_trajectory(0.0, 0.0)
    if traj is None or not math.isfinite(float(traj.duration)) or traj.duration <= 0:
        return None
    T = float(traj.duration)
    stretch = 1.0
    for _ in range(4):
        steps = max(1, math.ceil(T * stretch / dt - 1e-9))
        # sampling T at steps·dt slows the motion uniformly (by steps·dt / T >= 1): velocities
        # and accelerations only shrink, so the bounds toppra met still hold
        q = np.asarray(traj(np.arange(steps + 1) * (T / steps)), dtype=float)
        q[0], q[-1] = w[0], w[-1]
        # toppra meets the bounds at its grid points; between them (and in finite differences
        # of the samples) a little more can slip through: slow down uniformly until it fits
        ratio = _limit_ratio(q, dt, v_max, a_max)
        if ratio <= 1.0:
            return q
        stretch = steps * dt / T * ratio * (1.0 + 1e-6)
    return None


def _rest_to_rest_samples(w: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, dt: float,
                          stretch: float = 1.0) -> np.ndarray:
    """Each straight segment of (K, n) ``w`` timed rest to rest (the time-optimal trapezoid of
    the joint that binds), its duration rounded up to whole control steps, sampled every dt.

    For a segment Δq, the path parameter s ∈ [0, 1] has the bounds v_s = min_i v_i/|Δq_i| and
    a_s = min_i a_i/|Δq_i|; the trapezoid (a triangle when v_s is not reached) is the fastest
    rest-to-rest motion along it. Stretching (to whole steps, and by ``stretch`` >= 1) only
    lowers speed and acceleration.
    """
    out = [w[:1]]
    for q0, q1 in zip(w[:-1], w[1:], strict=True):
        d = np.abs(q1 - q0)
        moving = d > 0
        vs = float(np.min(v_max[moving] / d[moving]))
        as_ = float(np.min(a_max[moving] / d[moving]))
        # a triangle when v_s is never reached (v_s² / a_s >= the whole s range), else a trapezoid
        T = 2.0 * math.sqrt(1.0 / as_) if vs * vs / as_ >= 1.0 else 1.0 / vs + vs / as_
        steps = max(1, math.ceil(T * stretch / dt - 1e-9))
        k = T / (steps * dt)  # profile time per real time, <= 1
        t = np.arange(1, steps + 1) * dt * k  # profile times of the samples
        s = _trapezoid(t, vs, as_, T)
        s[-1] = 1.0
        out.append(q0 + s[:, None] * (q1 - q0))
    return np.concatenate(out)


def _trapezoid(t: np.ndarray, vs: float, as_: float, T: float) -> np.ndarray:
    """s(t) ∈ [0, 1] of the rest-to-rest trapezoid of duration T (peak speed min(vs, ...))."""
    v = min(vs, math.sqrt(as_))  # the triangle's peak speed for s = 1 is sqrt(a_s)
    ta = v / as_
    s = np.empty_like(t)
    acc = t <= ta
    dec = t >= T - ta
    cruise = ~acc & ~dec
    s[acc] = 0.5 * as_ * t[acc] ** 2
    s[cruise] = 0.5 * as_ * ta**2 + v * (t[cruise] - ta)
    s[dec] = 1.0 - 0.5 * as_ * (T - t[dec]) ** 2
    return np.clip(s, 0.0, 1.0)


def _limit_ratio(q: np.ndarray, dt: float, v_max: np.ndarray, a_max: np.ndarray) -> float:
    """The time stretch the samples (M, n) every dt need to meet the bounds in finite
    differences: max over steps of |Δq|/(dt v), sqrt(|Δv|/(dt a)) (from and to rest)."""
    if len(q) < 2:
        return 0.0
    v = np.diff(q, axis=0) / dt
    vr = float(np.max(np.abs(v) / v_max))
    vel = np.concatenate([np.zeros((1, q.shape[1])), v, np.zeros((1, q.shape[1]))])
    ar = float(np.max(np.abs(np.diff(vel, axis=0)) / dt / a_max))
    return max(vr, math.sqrt(ar))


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
    return _limit_ratio(traj.states, dt, v_max, a_max) <= 1.0 + slack


def _written_ok(validator: MotionValidator, robot: Robot, q: np.ndarray) -> bool:
    """Whether the sampled polyline (M, n) is inside the joint limits and free (every chord)."""
    if np.any(q < robot.lower) or np.any(q > robot.upper):
        return False
    if validator.path_valid(q) != len(q) - 1:
        return False
    # see _segment_ok: a discrete validator is backed by the dense re-check
    return (validator.settings.check == "certified"
            or dense_recheck(validator.world, q, step=DENSE_STEP))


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
        cand = _spline_samples(ws, v_max, a_max, dt, settings.gridpoints_per_waypoint)
        if cand is not None and _written_ok(validator, robot, cand):
            q, timing, refinements = cand, "spline", r
            break
        if r < settings.max_refinements:
            ws = _refine(ws)
            refinements = r + 1
    if q is None:
        stretch = 1.0
        for _ in range(4):
            q = _rest_to_rest_samples(w, v_max, a_max, dt, stretch)
            ratio = _limit_ratio(q, dt, v_max, a_max)
            if ratio <= 1.0:
                break
            stretch *= ratio * (1.0 + 1e-6)
        assert q is not None  # the loop ran (four tries)
        # the samples lie on the validated segments and every corner is a sample, so the
        # chords are pieces of those segments: free. The certified validator cannot say so
        # itself (a chord may start inside a segment at less than its 1 mm contact tolerance,
        # which the segment's check allowed between its checked states), so the exact dense
        # re-check is the audit here
        if (np.any(q < robot.lower) or np.any(q > robot.upper)
                or not dense_recheck(validator.world, q, step=DENSE_STEP)):
            raise PlanningError("post-processing: the rest-to-rest trajectory along the "
                                "shortcut path failed its validation")
    q[0], q[-1] = path.states[0], path.states[-1]
    traj = Trajectory(t0 + dt * np.arange(len(q)), q)
    return PostprocessResult(
        trajectory=traj, raw_length=path.length, raw_duration=path.duration,
        shortcut_length=short.length, shortcut_duration=short.duration, waypoints=len(w),
        shortcuts=accepted, timing=timing, refinements=refinements,
        checks=validator.checks - checks0)


def _refine(w: np.ndarray) -> np.ndarray:
    """(K, n) waypoints with every segment's midpoint inserted: (2K − 1, n)."""
    mid = 0.5 * (w[:-1] + w[1:])
    out = np.empty((2 * len(w) - 1, w.shape[1]))
    out[0::2], out[1::2] = w, mid
    return out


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
