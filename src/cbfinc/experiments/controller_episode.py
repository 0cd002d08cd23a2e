"""One controller-only episode (paper Fig. 6): a controller rolled out alone, no planner.

The episode (:func:`run_episode`; :class:`EpisodeProtocol` holds its numbers):

* q̇ = u under zero-order hold: a command every control step (1/30 s), integrated at the sim
  step (1/120 s) by the one roll-out, :class:`~cbfinc.control.rollout.ZohRollout`, with the
  joint stops saturating (``at_limit="clip"``, as in the data collection);
* the controller gets ``obs = observation.observe(q, t)`` of its method (None for the LQR) at
  every control step, the scene placed at the time t;
* every *simulation* state is checked with the world at its time: unsafe when the scene
  signed distance is below ``collision_margin`` (0: contact) or the robot self-collides;
* the goal is reached when ``‖q − goal‖₂ <= goal_tolerance`` (0.2 rad, the planner's goal
  radius) at a control step; the episode ends there, or after ``horizon`` control steps (600);
* after a collision the roll-out goes on (the kinematic simulation has no contact): the
  per-state safety rate, "the ratio of collision-free states along the entire trajectory"
  (paper), is only informative that way. Goal-reaching and per-episode safety do not depend
  on it (both look only up to the first collision); ``stop_at_collision=True`` ends the
  episode at the first unsafe state instead.

Seeds: a roll-out of these controllers is deterministic, so the seed makes the noise. Trial
``seed`` perturbs the start by ``U(−start_noise, start_noise)`` per joint (0.02 rad; the
perturbed start must be collision-free, else it is redrawn) from
``default_rng([seed, index])``, the same in both settings and for every variant (paired), and
optionally adds uniform action noise (``action_noise`` × u_max, default 0).

The learned-CBF variants roll out the public :class:`cbfinc.SafetyFilter` over the LQR
(:func:`trial_controller`), the filter a user runs; the other variants their method's own
stand-alone controller.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from cbfinc._checks import count, nonnegative
from cbfinc.control.dynamics import SimulationSettings, clip_control
from cbfinc.control.rollout import ZohRollout
from cbfinc.errors import InvalidInputError


# ---------------------------------------------------------------------------------- protocol
@dataclass(frozen=True)
class EpisodeProtocol:
    """The numbers of one episode (stored in every row; a resume refuses another protocol).

    Attributes:
        horizon: control steps at most (600 = 20 s at 30 Hz).
        goal_tolerance: ‖q − goal‖₂ at which the goal is reached [rad].
        collision_margin: scene distance below which a state is unsafe [m] (0: contact).
        start_noise: half-width of the uniform per-joint start perturbation [rad].
        action_noise: half-width of the uniform per-joint action noise, as a fraction of u_max.
        stop_at_collision: end the episode at the first unsafe state.
        sim_dt, control_dt: the simulation and control steps [s].
    """

    horizon: int = 600
    goal_tolerance: float = 0.2
    collision_margin: float = 0.0
    start_noise: float = 0.02
    action_noise: float = 0.0
    stop_at_collision: bool = False
    sim_dt: float = 1.0 / 120.0
    control_dt: float = 1.0 / 30.0

    def __post_init__(self) -> None:
        count(self.horizon, "horizon", maximum=10**6)  # 9 h at 30 Hz: arrays stay small
        for name in ("goal_tolerance", "collision_margin", "start_noise", "action_noise"):
            object.__setattr__(self, name, nonnegative(getattr(self, name), name))
        if not isinstance(self.stop_at_collision, bool):
            raise InvalidInputError(f"stop_at_collision: must be true or false, got "
                                    f"{self.stop_at_collision!r}")
        _ = self.sim  # checks the time steps

    @property
    def sim(self) -> SimulationSettings:
        """The time steps as :class:`SimulationSettings`."""
        return SimulationSettings(sim_dt=self.sim_dt, control_dt=self.control_dt)

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible form (the ``protocol`` of a row)."""
        return asdict(self)


# ---------------------------------------------------------------------------------- episode
@dataclass(frozen=True)
class Episode:
    """What one roll-out did.

    Attributes:
        reached: the goal was reached (whether or not a collision came first).
        success: reached with no unsafe state before (the paper's goal-reaching).
        collided: some visited state was unsafe.
        first_collision_step: sim step of the first unsafe state (None: none).
        steps: control steps run; sim_steps: sim steps integrated.
        n_states: sim states visited (sim_steps + 1, the start included); n_unsafe: unsafe ones.
        min_clearance: smallest scene signed distance over the visited states [m].
        final_goal_distance: ‖q − goal‖₂ at the end [rad].
        online_time: wall time in observation and controller calls [s].
        active_fraction: share of control steps where the filter changed the command.
    """

    reached: bool
    success: bool
    collided: bool
    first_collision_step: int | None
    steps: int
    sim_steps: int
    n_states: int
    n_unsafe: int
    min_clearance: float
    final_goal_distance: float
    online_time: float
    active_fraction: float

    @property
    def safe_fraction(self) -> float:
        """Per-state safety: the share of visited states that are safe."""
        return 1.0 - self.n_unsafe / self.n_states


def perturbed_start(world, start: np.ndarray, protocol: EpisodeProtocol,
                    rng: np.random.Generator, attempts: int = 100) -> np.ndarray:
    """``start`` + U(−start_noise, start_noise) per joint, inside the joint limits and
    collision-free at t = 0; after ``attempts`` unsafe draws, ``start`` itself."""
    robot = world.robot
    if protocol.start_noise == 0:
        return np.array(start, dtype=float)
    for _ in range(attempts):
        q = np.clip(start + rng.uniform(-protocol.start_noise, protocol.start_noise,
                                        len(start)), robot.lower, robot.upper)
        if not world.in_collision(q, 0.0, margin=protocol.collision_margin):
            return q
    return np.array(start, dtype=float)


def run_episode(world, controller, observation, start: np.ndarray, goal: np.ndarray,
                protocol: EpisodeProtocol, rng: np.random.Generator | None = None) -> Episode:
    """Roll ``controller`` out from ``start`` toward ``goal`` in ``world`` (module docstring).

    Args:
        world: the :class:`~cbfinc.geometry.world.CollisionWorld` (moving boxes are placed at
            each state's time).
        controller: a :class:`~cbfinc.control.controller.Controller`.
        observation: the controller's observation model (``observe(q, t)``) or None.
        start, goal: (n,) joint angles [rad].
        protocol: horizon, tolerance, margin, noise, time steps.
        rng: draws the action noise (needed when ``protocol.action_noise > 0``).
    """
    robot = world.robot
    sim = protocol.sim
    goal = np.asarray(goal, dtype=float)
    if protocol.action_noise > 0 and rng is None:
        raise InvalidInputError("rng: must be a Generator when action_noise > 0, got None")
    rollout = ZohRollout(start, sim, protocol.horizon * sim.substeps,
                         limits=(robot.lower, robot.upper), at_limit="clip")
    states, times = rollout.states, rollout.times
    margin, tol = protocol.collision_margin, protocol.goal_tolerance
    distance, self_hit = world.distance, world.in_self_collision

    def check(k: int) -> tuple[float, bool]:
        d = distance(states[k], float(times[k]))
        return d, bool(d < margin or self_hit(states[k]))

    min_d, bad = check(0)
    first = 0 if bad else None
    n_unsafe = int(bad)
    online = 0.0
    steps = active = 0
    reached = False
    while True:
        k = rollout.steps
        q, t = states[k], float(times[k])
        if float(np.linalg.norm(q - goal)) <= tol:
            reached = True
            break
        if steps >= protocol.horizon or (first is not None and protocol.stop_at_collision):
            break
        c0 = time.perf_counter()
        obs = observation.observe(q, t) if observation is not None else None
        cs = controller.step(q, obs, goal, t)
        online += time.perf_counter() - c0
        u = cs.u
        if protocol.action_noise > 0 and rng is not None:  # rng: refused above if None
            u = clip_control(u + rng.uniform(-1.0, 1.0, len(u)) * protocol.action_noise
                             * robot.u_max, robot.u_max)
        piece = rollout.hold(u)
        steps += 1
        active += bool(cs.active)
        for j in range(piece.start + 1, piece.start + piece.inside + 1):
            d, bad = check(j)
            min_d = min(min_d, d)
            if bad:
                n_unsafe += 1
                if first is None:
                    first = j
                    if protocol.stop_at_collision:
                        break
    n_states = rollout.steps + 1
    if first is not None and protocol.stop_at_collision:
        n_states = first + 1  # the states after the first unsafe one were never "visited"
    final = states[min(rollout.steps, n_states - 1)]
    return Episode(
        reached=reached, success=reached and first is None, collided=first is not None,
        first_collision_step=first, steps=steps, sim_steps=n_states - 1, n_states=n_states,
        n_unsafe=n_unsafe, min_clearance=float(min_d),
        final_goal_distance=float(np.linalg.norm(final - goal)), online_time=online,
        active_fraction=active / steps if steps else 0.0,
    )


def trial_controller(method: str, robot, world, *, artefacts=None, settings=None,
                     filter_tweak=None, sensor=None) -> tuple[Any, Any]:
    """(controller, observation model) of ``method`` for an episode in ``world``.

    A learned-CBF method (sCBF, oCBF with the exact Lie derivative) is its
    :class:`~cbfinc.methods.safety_filter.SafetyFilter` over the nominal LQR, observing through
    :meth:`SafetyFilter.sensor <cbfinc.methods.safety_filter.SafetyFilter.sensor>`; any other
    method its registered stand-alone controller and observation (none for the plain LQR).
    ``filter_tweak`` changes the filter's settings (a variant's, e.g. ``scbf-safe``);
    ``sensor`` its simulated observation (:data:`~cbfinc.methods.safety_filter.SENSORS`;
    None: the method's).
    """
    from cbfinc.methods import make_controller, make_observation
    from cbfinc.methods.safety_filter import method_filter

    built = method_filter(method, robot, artefacts=artefacts, settings=settings,
                          tweak=filter_tweak)
    if built is not None:
        safety_filter, nominal, kind = built
        observed = safety_filter.sensor(world, sensor if sensor is not None else kind)
        return safety_filter.controller(nominal), observed
    if filter_tweak is not None or sensor is not None:
        name = "filter_tweak" if filter_tweak is not None else "sensor"
        raise InvalidInputError(f"{name}: method {method} has no safety filter")
    controller = make_controller(method, robot, artefacts=artefacts, settings=settings)
    observation = (make_observation(method, world, settings=settings)
                   if method != "rrt" else None)  # the plain LQR observes nothing
    return controller, observation
