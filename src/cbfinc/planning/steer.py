"""Steer functions: how a tree planner grows an edge from a node toward a sampled configuration.

The planner knows nothing about control; it calls :meth:`Steer.extend` and gets an :class:`Edge`
back (:mod:`cbfinc.planning.edge`). Two steers:

* :class:`StraightLineSteer` - vanilla RRT as OMPL runs it: move toward the sample by at most
  ``range`` rad, check the straight segment, and keep it whole or not at all.
* :class:`ControllerSteer` - the paper's steer: roll a controller (the nominal LQR, or a
  CBF-QP filter over it) out toward the sample in simulation, checking every simulation step,
  and keep the motion up to the last safe state. The authors' numbers are the defaults:
  segments of 30 simulation steps (0.25 s at 120 Hz), 6 segments toward the goal sample, 4
  toward a random one, a segment ending early on collision or when stuck.

Time: every edge carries absolute scene times, so the same code plans among moving boxes. A
roll-out advances time by ``sim_dt`` per step. A straight-line edge is given the shortest
duration the velocity bounds allow, max_i |Δq_i| / u_max_i
(:func:`cbfinc.planning.trajectory.segment_duration`), so a straight-line path is also an
executable, time-stamped trajectory (and a moving scene is checked at the right times).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cbfinc._checks import count as _count
from cbfinc._checks import instance
from cbfinc._checks import positive as _positive
from cbfinc._checks import real as _real
from cbfinc._checks import vector as _vector
from cbfinc.compiled import NotCompiled
from cbfinc.compiled.cloud_rollout import compiled_rollout
from cbfinc.compiled.fused_rollout import ASK_PYTHON, COLLIDED, FusedRollout
from cbfinc.compiled.piece_kernels import warm_up_once as warm_piece_kernels
from cbfinc.compiled.rollout_kernels import NO_EVENT, STALLED, STUCK, first_event
from cbfinc.compiled.rollout_kernels import warm_up_once as warm_rollout_kernels
from cbfinc.control.controller import Controller
from cbfinc.control.dynamics import SimulationSettings
from cbfinc.control.lqr import LqrController
from cbfinc.control.rollout import ZohRollout
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionValidator
from cbfinc.planning.edge import Edge  # re-exported: steers and planners import it from here
from cbfinc.planning.trajectory import segment_duration
from cbfinc.robots.robot import Robot

#: Fraction of the joint box's diagonal used as the straight-line range when none is given
#: (OMPL's RRT default: 0.2 × the state space's maximum extent).
DEFAULT_RANGE_FRACTION = 0.2

#: Signature of an observation hook: (q (n,) [rad], t [s]) -> observation for the controller.
ObserveFn = Callable[[np.ndarray, float], Any]


# ---------------------------------------------------------------------------- the protocol
@runtime_checkable
class Steer(Protocol):
    """Grows one edge from a tree node toward a target configuration."""

    def extend(self, q_from: np.ndarray, t_from: float, target: np.ndarray,
               validator: MotionValidator, rng: np.random.Generator, is_goal: bool = False
               ) -> Edge:
        """Extend from ``q_from`` toward ``target``.

        Args:
            q_from: (n,) start joint angles [rad] (a tree node, assumed valid).
            t_from: scene time at ``q_from`` [s].
            target: (n,) the sampled configuration [rad].
            validator: checks states and motions; carries the world (robot + scene).
            rng: randomness for steers that need it (the two steers here are deterministic).
            is_goal: whether ``target`` is the goal sample (a roll-out then gets more time).

        Returns:
            The :class:`Edge`, whose ``states[0]`` is ``q_from``.
        """
        ...


# ---------------------------------------------------------------------------- straight line
def default_range(robot: Robot) -> float:
    """OMPL's default RRT range for ``robot``: 0.2 × the joint box's diagonal [rad]."""
    return DEFAULT_RANGE_FRACTION * float(np.linalg.norm(robot.upper - robot.lower))


def _extension_inputs(validator: MotionValidator, q_from: Any, t_from: Any, target: Any
                      ) -> tuple[Robot, np.ndarray, np.ndarray, float]:
    """The checked arguments of :meth:`Steer.extend`: (robot, (n,) q_from, (n,) target, t_from)."""
    robot = validator.world.robot
    n = robot.n_dof
    return (robot, _vector(q_from, "q_from", n), _vector(target, "target", n),
            _real(t_from, "t_from"))


class StraightLineSteer:
    """Vanilla RRT's steer, as OMPL's ``RRT`` does it.

    Move from ``q_from`` toward ``target`` by at most ``range`` rad (Euclidean in joint space),
    check the straight segment with ``validator.segment_valid`` (certified or discrete, as the
    validator is set) and keep it whole or not at all: on failure the edge holds only the start
    state (``collided=True``), exactly as OMPL's RRT discards the motion.

    Args:
        range: the largest step [rad], > 0; None: :func:`default_range` of the robot (0.2 × the
            joint box's diagonal, OMPL's default).
    """

    def __init__(self, range: float | None = None) -> None:  # "range": OMPL's name
        self.range = None if range is None else _positive(range, "range")

    def __repr__(self) -> str:
        return f"StraightLineSteer(range={self.range!r})"

    def extend(self, q_from: np.ndarray, t_from: float, target: np.ndarray,
               validator: MotionValidator, rng: np.random.Generator, is_goal: bool = False
               ) -> Edge:
        """One straight-line extension; see :class:`Steer` for the arguments."""
        robot, q0, goal, t0 = _extension_inputs(validator, q_from, t_from, target)
        step = self.range if self.range is not None else default_range(robot)
        d = goal - q0
        dist = float(np.linalg.norm(d))
        if dist == 0.0:
            return Edge.stay(q0, t0, collided=False, reached=True)
        reached = dist <= step
        q1 = goal.copy() if reached else q0 + d * (step / dist)
        # the fastest motion the velocity box allows: the slowest joint sets the duration
        dq = q1 - q0
        duration = segment_duration(q0, q1, robot.u_max)
        t1 = t0 + duration
        if not robot.within_limits(q1) or not validator.segment_valid(q0, q1, t0, t1):
            return Edge.stay(q0, t0, collided=True)
        return Edge(
            states=np.stack([q0, q1]),
            controls=(dq / duration)[None, :],
            times=np.array([t0, t1]),
            reached=reached,
            collided=False,
        )


# ---------------------------------------------------------------------------- roll-out
class ControllerSteer:
    """The paper's steer: roll a controller out toward the target, in simulation.

    The roll-out integrates q̇ = u at ``sim.sim_dt`` and recomputes the command every
    ``sim.control_dt`` (zero-order hold: 4 sim steps at the defaults), continuously across
    segments. It lasts up to ``segments_goal`` (goal sample) or ``segments_random`` (random
    sample) segments of ``segment_steps`` sim steps, and ends early:

    * on collision: at the first simulation step whose motion the validator rejects (or that
      leaves the joint limits); the edge keeps the states up to the last safe one;
    * when stuck: the net joint-space displacement over the last ``stuck_window`` sim steps is
      below ``stuck_tol`` rad (displacement rather than path length, so that a chattering
      filter also counts as stuck). The next segment would start from the same state toward
      the same target, so a deterministic controller would stay stuck: the roll-out stops;
    * when reached: the state is within ``goal_tolerance`` rad of the target.

    Every simulation step is checked, one zero-order-hold piece (one control step, motion
    exactly linear in q and t) at a time, by ``validator.piece_valid``. With the certified
    validator the piece is first validated as one segment, and only when that fails are its
    simulation steps checked one by one to find the last safe one (exact, and about 4× cheaper
    than checking each step). With the discrete validator (which can miss what lies between
    its checked states) every simulated state is checked, as ``path_valid`` does; where the
    observation just computed the exact scene clearance at the piece's start (a learned
    controller's), that clearance proves the scene part of the checks near it, which are then
    not repeated (see :meth:`~cbfinc.geometry.motion.MotionValidator.piece_valid`): same
    verdicts, less work. Set ``coarse_check=False`` to check step by step always.

    The per-step bookkeeping (integration, joint limits, goal / stuck / stall tests) runs in
    compiled kernels (``compiled/rollout_kernels.py``), the same for every controller. Where
    the controller, its observation and the validator each have a compiled form (their
    ``compiled_spec()``: the nominal LQR, or the learned CBF-QP filter on the signed distance
    observation, with either validator), whole runs of control steps go through one compiled
    loop (``compiled/fused_rollout.py``) that calls the same kernels, handing back to the
    step-by-step code wherever coal must decide: the same edges and counts. Elsewhere
    :attr:`fallback_reason` names the part that keeps the steer off it.

    Args:
        controller: any :class:`~cbfinc.control.Controller`; None: the nominal LQR for the
            validator's robot (built on first use, ``control_dt = sim.control_dt``).
        sim: simulation and control steps.
        segment_steps: sim steps per segment (30 = 0.25 s at 120 Hz).
        segments_goal: segments when the target is the goal sample.
        segments_random: segments when the target is a random sample.
        stuck_window: sim steps over which stuck motion is measured.
        stuck_tol: displacement below which the roll-out is stuck [rad].
        stall_window: sim steps over which progress toward the target is measured; None: no
            stall test (the authors' roll-out).
        stall_ratio: the stall test's threshold: progress / path length over the window.
        goal_tolerance: distance to the target at which the roll-out has reached it [rad].
            The default (0.05) is below the planner's 0.2 rad goal radius so that a goal
            roll-out goes on through the goal region instead of stopping on its rim.
        observe: hook ``observe(q, t) -> obs`` called at every control step for learned
            controllers (a point cloud, LiDAR hits...); None passes ``obs=None`` (LQR).
        coarse_check: validate each control step as one segment first (see above).

    Online time: the wall time of the observation and controller calls (network, Lie
    derivative, nominal, QP and their bookkeeping), as the paper defines it.

    Attributes:
        control_steps: control steps run by :meth:`extend` so far (every call of the
            controller, or its compiled equivalent).
    """

    def __init__(
        self,
        controller: Controller | None = None,
        sim: SimulationSettings | None = None,
        *,
        segment_steps: int = 30,
        segments_goal: int = 6,
        segments_random: int = 4,
        stuck_window: int = 9,
        stuck_tol: float = 1e-3,
        stall_window: int | None = None,
        stall_ratio: float = 0.25,
        goal_tolerance: float = 0.05,
        observe: ObserveFn | None = None,
        coarse_check: bool = True,
    ) -> None:
        if controller is not None and not callable(getattr(controller, "step", None)):
            raise InvalidInputError(
                f"controller: must have a step(q, obs, q_goal, t) method, got "
                f"{type(controller).__name__}"
            )
        sim = instance(sim, SimulationSettings, "sim", default=SimulationSettings)
        if observe is not None and not callable(observe):
            raise InvalidInputError(f"observe: must be callable or None, got {observe!r}")
        self.controller = controller
        self.sim = sim
        self.segment_steps = _count(segment_steps, "segment_steps")
        self.segments_goal = _count(segments_goal, "segments_goal")
        self.segments_random = _count(segments_random, "segments_random")
        self.stuck_window = _count(stuck_window, "stuck_window")
        self.stuck_tol = _real(stuck_tol, "stuck_tol")
        if self.stuck_tol < 0:
            raise InvalidInputError(f"stuck_tol: must be >= 0 rad, got {self.stuck_tol}")
        self.stall_window = None if stall_window is None else _count(stall_window,
                                                                      "stall_window")
        self.stall_ratio = _real(stall_ratio, "stall_ratio")
        if not 0.0 <= self.stall_ratio <= 1.0:
            raise InvalidInputError(f"stall_ratio: must be in [0, 1], got {self.stall_ratio}")
        self.goal_tolerance = _real(goal_tolerance, "goal_tolerance")
        if self.goal_tolerance < 0:
            raise InvalidInputError(
                f"goal_tolerance: must be >= 0 rad, got {self.goal_tolerance}"
            )
        self.observe = observe
        self.coarse_check = bool(coarse_check)
        self._lqr: tuple[Robot, LqrController] | None = None
        # (key, the loop or why there is none, the loop or None): see compiled_loop
        self._fused: tuple[tuple, FusedRollout | NotCompiled, FusedRollout | None] | None = None
        self._events: tuple[tuple, np.ndarray, np.ndarray] | None = None
        self.control_steps = 0
        # the roll-out's compiled kernels, loaded before the first timed extension
        warm_rollout_kernels()
        warm_piece_kernels()

    def __repr__(self) -> str:
        name = "LQR" if self.controller is None else type(self.controller).__name__
        return (
            f"ControllerSteer({name}, segment_steps={self.segment_steps}, "
            f"segments_goal={self.segments_goal}, segments_random={self.segments_random}, "
            f"stall_window={self.stall_window})"
        )

    def _controller_for(self, robot: Robot) -> Controller:
        if self.controller is not None:
            return self.controller
        if self._lqr is None or self._lqr[0] is not robot:
            self._lqr = (robot, LqrController(robot.u_max, control_dt=self.sim.control_dt))
        return self._lqr[1]

    def _event_constants(self, stall_w: int) -> tuple[np.ndarray, np.ndarray]:
        """The goal / stuck / stall settings as the compiled loop takes them (made once)."""
        key = (self.goal_tolerance, self.stuck_tol, self.stall_ratio, self.stuck_window, stall_w)
        if self._events is None or self._events[0] != key:
            self._events = (key, np.array(key[:3]), np.array(key[3:], dtype=np.int64))
        return self._events[1], self._events[2]

    def compiled_loop(self, validator: MotionValidator) -> FusedRollout | NotCompiled:
        """The compiled roll-out loop this steer runs with ``validator``
        (:class:`~cbfinc.compiled.fused_rollout.FusedRollout`, composed from the controller's,
        the observation's and the validator's ``compiled_spec()``), or a
        :class:`~cbfinc.compiled.NotCompiled` naming the part without a compiled form (then
        every control step runs in Python). Kept while the controller, hook, validator, world,
        robot and settings stay the same objects."""
        self._fused_loop(validator.world.robot, validator)
        assert self._fused is not None  # _fused_loop set it
        return self._fused[1]

    @property
    def fallback_reason(self) -> str | None:
        """Why the last validator this steer extended with (see :meth:`compiled_loop`) keeps
        its control steps off the compiled loop, e.g. ``"observation: ..."``; None where the
        loop runs (or before the first extension)."""
        if self._fused is None or self._fused[2] is not None:
            return None
        return str(self._fused[1])

    def _fused_loop(self, robot: Robot, validator: MotionValidator) -> FusedRollout | None:
        """The compiled loop for this steer with ``validator``, None where it does not apply
        (the reason: :attr:`fallback_reason`)."""
        key = (self.controller, self.observe, validator, validator.world, robot,
               validator.settings)
        if self._fused is None or any(a is not b for a, b in zip(self._fused[0], key,
                                                                  strict=True)):
            found = compiled_rollout(self._controller_for(robot), self.observe, validator)
            self._fused = (key, found, None if isinstance(found, NotCompiled) else found)
        return self._fused[2]

    def extend(self, q_from: np.ndarray, t_from: float, target: np.ndarray,
               validator: MotionValidator, rng: np.random.Generator, is_goal: bool = False
               ) -> Edge:
        """Roll the controller out from ``q_from`` toward ``target``; see :class:`Steer`."""
        robot, q0, goal, t0 = _extension_inputs(validator, q_from, t_from, target)
        controller = self._controller_for(robot)
        fused = self._fused_loop(robot, validator)
        observe = self.observe
        n_seg = self.segments_goal if is_goal else self.segments_random
        total = n_seg * self.segment_steps
        window, stuck_tol, tol = self.stuck_window, self.stuck_tol, self.goal_tolerance
        stall_w, stall_ratio = self.stall_window, self.stall_ratio
        coarse = self.coarse_check

        to_goal = float(np.linalg.norm(q0 - goal))
        if to_goal <= tol:
            return Edge.stay(q0, t0, collided=False, reached=True)
        # q̇ = u under zero-order hold; a piece keeps only its steps inside the joint limits
        # (arguments checked by _extension_inputs and the steer's own settings)
        rollout = ZohRollout._checked_inputs(q0, self.sim, total, t0, robot.lower, robot.upper)
        states, times = rollout.states, rollout.times
        h_steps, corr_steps = np.full(total, np.nan), np.full(total, np.nan)
        # distance to the target and path length travelled, per kept state (stall test only)
        dist, arc = np.empty(total + 1), np.empty(total + 1)
        dist[0], arc[0] = to_goal, 0.0
        stall_w = 0 if stall_w is None else stall_w
        step, hold, piece_valid = controller.step, rollout.hold, validator.piece_valid
        clock = time.perf_counter
        online = 0.0
        k = 0
        collided = stuck = stalled = False
        if fused is not None:
            ev_f, ev_i = self._event_constants(stall_w)
        while k < total:
            if fused is not None:
                # compiled control steps until the roll-out ends or a step needs coal
                k, code, spent, decided = fused.run(k, total, self.sim.substeps, rollout,
                                                    h_steps, corr_steps, dist, arc, goal, ev_f,
                                                    ev_i, coarse)
                online += spent
                self.control_steps += decided
                if code != ASK_PYTHON:
                    collided = code == COLLIDED
                    stuck, stalled = code == STUCK, code == STALLED
                    break
            q, t = states[k], float(times[k])  # a Python float for the controller
            c0 = clock()
            obs = observe(q, t) if observe is not None else None
            cs = step(q, obs, goal, t)
            self.control_steps += 1
            # online time = the whole observation and controller calls (network, Lie
            # derivative, nominal, QP and their bookkeeping), as the paper defines it
            online += clock() - c0
            _, m, last = hold(cs.u)
            h = cs.h
            h_steps[k : k + m] = h
            # a correction only where a safety filter looked at a barrier: a controller without
            # one (LQR, a cloned policy, the bare actor) reports u_nominal = u, not a correction
            if math.isfinite(h):
                du = np.asarray(cs.u) - cs.u_nominal
                corr_steps[k : k + m] = math.sqrt(float(du @ du))  # = np.linalg.norm(du)

            # last safe index in the piece: joint limits first (``last``), then the validator
            safe = piece_valid(states[k : k + last + 1], times[k : k + last + 1],
                               coarse=coarse) if last > 0 else 0
            # the first reached / stuck / stalled step among the safe ones ends the roll-out
            end, event = first_event(states, k, safe, goal, tol, window, stuck_tol, stall_w,
                                     stall_ratio, dist, arc)
            k += end
            if event != NO_EVENT:
                stuck, stalled = event == STUCK, event == STALLED
                break
            if safe < m:
                collided = True
                break

        return self._edge(q0, t0, rollout, k, n_seg, goal, h_steps, corr_steps, online,
                          collided, stuck, stalled)

    def _edge(self, q0: np.ndarray, t0: float, rollout: ZohRollout, k: int, n_seg: int,
              goal: np.ndarray, h_steps: np.ndarray, corr_steps: np.ndarray, online: float,
              collided: bool, stuck: bool, stalled: bool) -> Edge:
        """The edge of the roll-out from ``q0`` at ``t0`` [s] that kept its first ``k`` steps
        (of ``n_seg`` segments toward ``goal``), with the per-step read-outs and why it ended."""
        states, controls, times = rollout.states, rollout.controls, rollout.times
        T = k + 1
        final = states[k]
        # an edge that never left its start (a vetoed or fully blocked command) adds no node:
        # its states would only fill the tree with copies of q_from
        if T == 1 or float(np.max(np.abs(states[1:T] - q0))) <= self.stuck_tol:
            return Edge.stay(q0, t0, collided=collided, online_time=online)
        breaks = [s * self.segment_steps for s in range(1, n_seg + 1) if s * self.segment_steps < k]
        breaks.append(k)
        return Edge._from_rollout(
            states[:T], controls[: T - 1], times[:T],
            float(np.linalg.norm(final - goal)) <= self.goal_tolerance, collided, online, k,
            stuck, stalled, tuple(breaks), h_steps[: T - 1], corr_steps[: T - 1])
