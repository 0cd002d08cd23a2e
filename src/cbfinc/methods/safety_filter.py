"""``cbfinc.SafetyFilter``: the learned CBF-QP as a safety filter of any nominal command.

A robot, a learned barrier and :class:`SafetyFilterSettings`; then, at every control step,

    u, record = sf.filter(q, u_nominal, observation, t)

returns the command closest to ``u_nominal`` that meets the CBF condition (a priced slack where
unattainable) and a :class:`FilterRecord`: :class:`~cbfinc.control.safety_filter.QpSafetyCore`,
the filter of the planner's steer and ``bench controller``, with the user-side checks around it.

Barriers (``barrier=``): ``"state"`` (the robot's shipped sCBF-INF: h(q, d) on the exact
signed distance d and ∂d/∂q), ``"pointcloud"`` (the shipped oCBF-INF: h(q, cloud) on the
points the arm sees), or the path of a checkpoint of either kind (``cbfinc train``); a loaded
checkpoint (:class:`~cbfinc.cbf.checkpoint.LoadedCbf`) or a state model in NumPy form is taken
as it is. A checkpoint of another robot (name, joints or limits) is refused.

Observations (units: metres, seconds; world frame = the robot's base frame, in which the
forward kinematics of q are computed):

==============  =========================================================================
barrier         ``observation``
==============  =========================================================================
state           the scene, a :class:`~cbfinc.scene.Scene` (boxes placed at time t), or a
                :class:`~cbfinc.geometry.CollisionWorld` of the filter's robot
pointcloud      a :class:`CloudObservation`: (N, 3) points and outward normals in the
                ``"world"`` frame, optional (N,) ``valid`` mask (LiDAR padding) and (N, 3)
                point velocities [m/s]; its ``frame`` is checked, so a cloud in a sensor or
                link frame is refused rather than silently misread
==============  =========================================================================

:meth:`SafetyFilter.sensor` simulates a scene's observation (full cloud or the two LiDARs).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cbfinc import _checks
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import _MAX_Q_NORM
from cbfinc.methods.filter_types import (  # re-exported: the public names of the filter
    WORLD_FRAME,
    CloudObservation,
    FilterRecord,
    SafetyFilterSettings,
)

if TYPE_CHECKING:
    from cbfinc.control.controller import ControlStep, Nominal
    from cbfinc.robots.robot import Robot

#: Names of the shipped barriers (``SafetyFilter(barrier=...)``) and their registry artefacts.
SHIPPED_BARRIERS = {"state": "scbf_model", "pointcloud": "ocbf_model"}
#: Simulated observations of :meth:`SafetyFilter.sensor` (``"lidar-exact"``: the LiDAR's hits
#: with the true velocity of the obstacle each lies on, a reference no real LiDAR gives).
SENSORS = ("full", "lidar", "lidar-exact")




class _MovingClearance:
    """The state barrier's observation with the rate of the distance: ``distance`` [m],
    ``grad_q`` (n,) [m/rad] and ``d_dot`` [m/s] (−n·v of the closest box; 0 for the floor)."""

    __slots__ = ("distance", "grad_q", "d_dot")

    def __init__(self, distance: float, grad_q: np.ndarray, d_dot: float) -> None:
        self.distance, self.grad_q, self.d_dot = distance, grad_q, d_dot


class _DriftStateBarrier:
    """The state barrier with the exact drift of moving boxes, L_f h = ∂h/∂d · ḋ."""

    def __init__(self, model: Any) -> None:
        self.model = model
        n = model.n_dof
        self._zeros = np.zeros(n)
        self._e0 = np.zeros(n)
        self._e0[0] = 1.0

    def value_and_grad(self, q: np.ndarray, obs: _MovingClearance) -> tuple[float, np.ndarray]:
        return self.model.value_and_grad(q, obs.distance, obs.grad_q)

    def lie_f(self, q: np.ndarray, obs: _MovingClearance, t: float) -> float:
        if obs.d_dot == 0.0:
            return 0.0
        # ∂h/∂d from two passes: dh/dq with ∂d/∂q = e_0 minus dh/dq with ∂d/∂q = 0, entry 0
        _, g0 = self.model.value_and_grad(q, obs.distance, self._zeros)
        _, g1 = self.model.value_and_grad(q, obs.distance, self._e0)
        return float(g1[0] - g0[0]) * obs.d_dot


class _Sensor:
    """A simulated observation of a scene: ``observe(q, t)`` returns what the filter takes."""

    def __init__(self, kind: str, model: Any) -> None:
        self.kind = kind
        self.model = model
        self.floor = bool(model.scene.floor)
        # "lidar-exact": every obstacle's velocity, a last row of zeros for floor and sentinel
        self._speeds = (np.vstack([model.scene.velocities.reshape(-1, 3), np.zeros((1, 3))])
                        if kind == "lidar-exact" else None)

    def observe(self, q: np.ndarray, t: float = 0.0) -> CloudObservation:
        """The world cloud at (n,) ``q`` [rad] and time ``t`` [s]."""
        cloud = self.model.cloud(t) if self.kind == "full" else self.model.cloud(q, t)
        if self._speeds is not None:
            hit = cloud.valid & (cloud.obstacle >= 0)
            index = np.where(hit, cloud.obstacle, len(self._speeds) - 1)
            cloud = replace(cloud, velocities=self._speeds[index])
        return CloudObservation.from_point_cloud(cloud, floor=self.floor)


class _WorldSensor:
    """The state barrier's observation: the world itself (the filter computes d and ∂d/∂q)."""

    def __init__(self, world: Any) -> None:
        self.world = world

    def observe(self, q: np.ndarray, t: float = 0.0) -> Any:
        return self.world


class SafetyFilter:
    """A learned CBF-QP safety filter of one robot: the safe command closest to any nominal one.

    Args:
        robot: a robot name (``"panda"``, ``"magician"``) or a :class:`~cbfinc.robots.Robot`.
        barrier: ``"state"``, ``"pointcloud"`` (the robot's shipped models), the path of a
            checkpoint, a :class:`~cbfinc.cbf.checkpoint.LoadedCbf`, or a state model in NumPy
            form (:class:`~cbfinc.cbf.numpy_mlp.NumpyStateCbf`).
        settings: α, the slack price, the box, the velocity term.

    Raises:
        InvalidInputError: an unknown robot or barrier name, a checkpoint of another robot, bad
            settings.
        FileFormatError: a checkpoint that cannot be read.
    """

    def __init__(self, robot: str | Robot, barrier: Any = "state",
                 settings: SafetyFilterSettings | None = None) -> None:
        from cbfinc.control.safety_filter import QpSafetyCore
        from cbfinc.robots import load_robot
        from cbfinc.robots.robot import Robot

        if isinstance(robot, str):
            robot = load_robot(robot)
        elif not isinstance(robot, Robot):
            raise InvalidInputError(f"robot: must be a robot name or a Robot, got "
                                    f"{type(robot).__name__}")
        if settings is None:
            settings = SafetyFilterSettings()
        elif not isinstance(settings, SafetyFilterSettings):
            raise InvalidInputError(f"settings: must be a SafetyFilterSettings, got "
                                    f"{type(settings).__name__}")
        self.robot = robot
        self.settings = settings
        self.n = robot.n_dof
        u_max = robot.u_max if settings.u_max is None else np.array(settings.u_max)
        if u_max.shape != (self.n,):
            raise InvalidInputError(f"settings.u_max: robot '{robot.name}' needs {self.n} "
                                    f"bounds, got {u_max.shape[0]}")
        self.kind, self._inputs, model = self._load(barrier)
        if self.kind == "state" and settings.velocity_term:
            self.barrier: Any = _DriftStateBarrier(model)
        elif self.kind == "state":
            from cbfinc.cbf.barrier import StateCbfBarrier

            self.barrier = StateCbfBarrier(model)
        elif settings.distance_margin is not None:
            raise InvalidInputError("settings.distance_margin: the exact distance condition "
                                    "needs the state barrier (barrier='state')")
        else:
            self.barrier = self._inputs.barrier(model, None,
                                                velocity_term=settings.velocity_term)
        if self.kind != "state" and settings.velocity_preview > 0.0:
            raise InvalidInputError("settings.velocity_preview: needs the state barrier "
                                    "(barrier='state')")
        if self.kind == "state" and settings.velocity_estimate != "difference":
            raise InvalidInputError("settings.velocity_estimate: the state barrier uses the "
                                    "scene's exact velocities; an estimate needs "
                                    "barrier='pointcloud'")
        self._tracker: Any = None  # the velocity tracker of a cloud without velocities
        if self.kind == "pointcloud" and settings.velocity_term \
                and settings.velocity_estimate == "tracked":
            from cbfinc.control.cloud_velocity import CloudVelocityTracker

            self._tracker = CloudVelocityTracker()
        self._core = QpSafetyCore(self.barrier, u_max, settings.alpha, settings.slack_weight)
        self._builders: dict[bool, Any] = {}  # the link-cloud builder per floor flag
        self._world: Any = None  # the last (scene, CollisionWorld) of the state barrier
        self._last_world: Any = None  # the world of the last state call (the look-ahead's)

    # ------------------------------------------------------------------ construction
    def _load(self, barrier: Any) -> tuple[str, Any, Any]:
        """(kind, inputs, NumPy model) of the ``barrier`` argument."""
        from cbfinc.cbf.checkpoint import LoadedCbf, load_checkpoint
        from cbfinc.cbf.inputs import CloudInputs, StateInputs
        from cbfinc.cbf.numpy_mlp import NumpyStateCbf

        robot = self.robot
        if isinstance(barrier, str) and barrier in SHIPPED_BARRIERS:
            from cbfinc.methods.profiles import get_profile

            path = get_profile(robot).model_path(SHIPPED_BARRIERS[barrier])
            if not path.is_file():
                raise InvalidInputError(f"barrier: robot '{robot.name}' has no shipped "
                                        f"{barrier} model ({path})")
            barrier = path
        elif isinstance(barrier, str) and not barrier.endswith(".pt"):
            raise InvalidInputError(f"barrier: must be one of {', '.join(SHIPPED_BARRIERS)} or "
                                    f"a checkpoint path (.pt), got {barrier!r}")
        if isinstance(barrier, str | os.PathLike):
            barrier = load_checkpoint(Path(barrier), robot=robot)
        if isinstance(barrier, NumpyStateCbf):
            if barrier.n_dof != self.n:
                raise InvalidInputError(f"barrier: the model has {barrier.n_dof} joints but "
                                        f"robot '{robot.name}' has {self.n}")
            return "state", StateInputs(), barrier
        if not isinstance(barrier, LoadedCbf):
            raise InvalidInputError(f"barrier: must be a name, a checkpoint path, a LoadedCbf "
                                    f"or a NumpyStateCbf, got {type(barrier).__name__}")
        model = barrier.numpy_model
        if model.n_dof != self.n or barrier.meta.get("robot") != robot.name:
            raise InvalidInputError(f"barrier: the model is of robot "
                                    f"'{barrier.meta.get('robot')}' ({model.n_dof} joints), "
                                    f"the filter's robot is '{robot.name}' ({self.n})")
        if isinstance(barrier.inputs, StateInputs):
            return "state", barrier.inputs, model
        if not isinstance(barrier.inputs, CloudInputs):
            raise InvalidInputError(f"barrier: a checkpoint of unknown kind "
                                    f"{type(barrier.inputs).__name__}")
        return "pointcloud", barrier.inputs, model

    # ------------------------------------------------------------------ observations
    def sensor(self, scene_or_world: Any, observation: str = "full") -> Any:
        """A simulated observation of a scene for this filter: ``observe(q, t)`` returns the
        world (state barrier) or a :class:`CloudObservation` (point-cloud barrier: the full
        cloud of the model's N surface points, ``observation="full"``, or the two arm LiDARs,
        ``"lidar"``)."""
        from cbfinc.geometry.world import CollisionWorld
        from cbfinc.scene import Scene

        world = scene_or_world
        if isinstance(world, Scene):
            world = CollisionWorld(self.robot, world)
        elif not isinstance(world, CollisionWorld):
            raise InvalidInputError(f"scene_or_world: must be a Scene or a CollisionWorld, got "
                                    f"{type(world).__name__}")
        elif world.robot is not self.robot and world.robot.name != self.robot.name:
            raise InvalidInputError(f"scene_or_world: a CollisionWorld of robot "
                                    f"'{world.robot.name}', the filter's robot is "
                                    f"'{self.robot.name}'")
        if self.kind == "state":
            return _WorldSensor(world)
        _checks.choice(observation, "observation", SENSORS)
        kind = "lidar" if observation == "lidar-exact" else observation
        return _Sensor(observation, self._inputs.observation(self.robot, world, kind=kind))

    def _state_observation(self, observation: Any, q: np.ndarray, t: float) -> Any:
        from cbfinc.geometry.world import CollisionWorld
        from cbfinc.scene import Scene

        if isinstance(observation, CollisionWorld):
            if observation.robot is not self.robot and observation.robot.name != self.robot.name:
                raise InvalidInputError(f"observation: a CollisionWorld of robot "
                                        f"'{observation.robot.name}', the filter's robot is "
                                        f"'{self.robot.name}'")
            world = observation
        elif isinstance(observation, Scene):
            cached = self._world
            if cached is None or cached[0] is not observation:
                cached = self._world = (observation, CollisionWorld(self.robot, observation))
            world = cached[1]
        else:
            hint = (" (a point cloud needs barrier='pointcloud')"
                    if isinstance(observation, CloudObservation) else "")
            raise InvalidInputError(f"observation: the state barrier needs the scene (a Scene) "
                                    f"or a CollisionWorld, got {type(observation).__name__}"
                                    f"{hint}")
        self._last_world = world
        s = self.settings
        c = world.clearance(q, t)
        if s.velocity_preview > 0.0:
            # the worse of now and the obstacles advanced by the preview (the barrier sees a
            # box where it will be, not only where it is); the world is left at time t
            ahead = world.clearance(q, t + s.velocity_preview)
            world.set_time(t)
            if ahead.distance < c.distance:
                c = ahead
        assert c.grad_q is not None  # gradient=True, the default
        if not (s.velocity_term or s.distance_margin is not None):
            return c
        d_dot = 0.0
        if s.velocity_term and c.obstacle >= 0 and not c.is_self:
            # the obstacle moves its witness point: d changes at −n·v (n points toward the
            # robot); obstacles are numbered boxes first, then the round primitives
            d_dot = -float(c.normal @ world.scene.obstacles[c.obstacle].velocity)
        return _MovingClearance(c.distance, c.grad_q, d_dot)

    def _cloud_observation(self, observation: Any, q: np.ndarray, t: float) -> Any:
        if not isinstance(observation, CloudObservation):
            raise InvalidInputError(f"observation: the point-cloud barrier needs a "
                                    f"CloudObservation (world-frame points and normals), got "
                                    f"{type(observation).__name__}")
        if observation.frame != WORLD_FRAME:
            raise InvalidInputError(f"observation.frame: the cloud must be in the "
                                    f"'{WORLD_FRAME}' frame (the robot's base frame), got "
                                    f"{observation.frame!r}; transform it first")
        builder = self._builders.get(observation.floor)
        if builder is None:
            from cbfinc.geometry.link_frames import LinkCloudBuilder

            builder = self._builders[observation.floor] = LinkCloudBuilder(
                self.robot, self._inputs.link_settings(), floor=observation.floor,
                rng=np.random.default_rng(0))
        cloud = observation.point_cloud()
        if self._tracker is not None and cloud.velocities is None:
            # the tracked estimate: each point its cluster's velocity, then the exact term
            cloud = replace(cloud, velocities=self._tracker.update(
                cloud.points, cloud.normals, t, cloud.valid))
        return builder.build(q, cloud)

    # ------------------------------------------------------------------ the filter
    def filter(self, q: Any, u_nominal: Any, observation: Any, t: float = 0.0
               ) -> tuple[np.ndarray, FilterRecord]:
        """The safe command at (n,) ``q`` [rad] for the (n,) nominal command [rad/s].

        Args:
            q: joint angles [rad], (n,) real numbers.
            u_nominal: the command to filter [rad/s], (n,) real numbers (clipped to the box
                when the condition does not bind).
            observation: what the barrier needs (module docstring).
            t: time [s] (moving obstacles; the LiDAR's velocity estimate differences
                consecutive calls: call :meth:`reset` when a new episode starts).

        Returns:
            (u, record): the (n,) command [rad/s] inside the box, and the :class:`FilterRecord`.

        Raises:
            InvalidInputError: a wrong shape, dtype or a non-finite value, an observation of
                the wrong kind, frame or robot.
        """
        t0 = time.perf_counter()
        n = self.n
        q_arr = self.robot.check_configuration(q)
        if not math.hypot(*q_arr.tolist()) <= _MAX_Q_NORM:  # as the world's queries
            raise InvalidInputError(f"q: must be joint values [rad] of norm at most "
                                    f"{_MAX_Q_NORM:g}, got {q_arr.tolist()}")
        # a sum of Python floats: inf or nan where an entry is, and no numpy overflow warning
        if not (type(u_nominal) is np.ndarray and u_nominal.dtype == np.float64
                and u_nominal.shape == (n,) and math.isfinite(sum(u_nominal.tolist()))):
            u_nominal = _checks.vector(u_nominal, "u_nominal", n)
        t_s = _checks.real(t, "t", " [s]")
        obs = (self._state_observation(observation, q_arr, t_s) if self.kind == "state"
               else self._cloud_observation(observation, q_arr, t_s))
        margin = self.settings.distance_margin
        if margin is None:
            out = self._core.apply(q_arr, u_nominal, obs, t_s)
        else:
            # −∂d/∂q·u <= γ_d (d − m)/Δt + ḋ (settings)
            s = self.settings
            rhs = s.distance_gamma * (obs.distance - margin) / s.control_dt + obs.d_dot
            out = self._core.apply_then(q_arr, u_nominal, obs, t_s, -obs.grad_q, rhs)
            if s.lookahead:
                out = self._looked_ahead(q_arr, out, obs, t_s)
        diff = out.u - u_nominal
        return out.u, FilterRecord(out.h, out.lie_f, out.active, out.slack,
                                   math.hypot(*diff.tolist()), out.status,  # no overflow
                                   u_nominal, time.perf_counter() - t0)

    def _looked_ahead(self, q: np.ndarray, out: Any, obs: Any, t: float) -> Any:
        """``out`` with its command shortened until the exact look-ahead passes (settings)."""
        s, world = self.settings, self._last_world
        k, dt = s.sim_substeps, s.control_dt
        lower, upper = self.robot.lower, self.robot.upper
        # the times of the checked states: the obstacles' motion only with the velocity term
        # (without it the filter takes the scene as standing still at t)
        ti = [t + i * dt / k if s.velocity_term else t for i in range(k + 1)]

        def clearance(u: np.ndarray) -> float:
            """The smallest clearance over the period (−1 for a self-collision), stopping
            at the first state below the margin."""
            worst = math.inf
            for i in range(1, k + 1):
                qi = np.clip(q + (i / k) * dt * u, lower, upper)
                d = -1.0 if world.in_self_collision(qi) else world.distance(qi, ti[i])
                worst = min(worst, d)
                if worst < s.lookahead_margin:
                    break
            return worst

        # the command, then shorter ones, standing still, and (a box may come at a standing
        # arm) the steepest ascent of the distance at full speed
        grad = obs.grad_q
        peak = float(np.max(np.abs(grad) / self._core.u_max))
        candidates = [out.u * (0.5 ** j) for j in range(6)] + [np.zeros(self.n)]
        if peak > 0.0:
            candidates.append(grad / peak)
        best_u, best_d = out.u, -math.inf
        for j, u in enumerate(candidates):
            d = clearance(u)
            if d >= s.lookahead_margin:
                if j == 0:
                    return out
                best_u = u
                break
            if d > best_d:
                best_u, best_d = u, d
        if best_u is out.u:
            return out
        return out._replace(u=best_u, active=True,
                            status=out.status if out.status != "nominal" else "corrected")

    def reset(self) -> None:
        """Forget the previous call (the LiDAR's velocity estimate starts again)."""
        reset = getattr(self.barrier, "reset", None)
        if reset is not None:
            reset()
        if self._tracker is not None:
            self._tracker.reset()

    def controller(self, nominal: Nominal) -> FilteredController:
        """A :class:`~cbfinc.control.controller.Controller` (``step(q, obs, q_goal, t)``) that
        filters ``nominal``'s command: what ``cbfinc bench controller`` rolls out."""
        return FilteredController(self, nominal)


class FilteredController:
    """``nominal.command(q, q_goal)`` through a :class:`SafetyFilter`, as a
    :class:`~cbfinc.control.controller.Controller` (the observation is the filter's)."""

    def __init__(self, safety_filter: SafetyFilter, nominal: Nominal) -> None:
        from cbfinc.control.controller import Nominal

        if not isinstance(nominal, Nominal):
            raise InvalidInputError(f"nominal: must provide u_max and command(q, q_goal), got "
                                    f"{type(nominal).__name__}")
        self.filter = safety_filter
        self.nominal = nominal

    def step(self, q: np.ndarray, obs: Any, q_goal: np.ndarray, t: float = 0.0) -> ControlStep:
        """The filtered nominal command at (n,) ``q`` toward (n,) ``q_goal`` [rad]."""
        from cbfinc.control.controller import control_step

        u_nom = self.nominal.command(q, q_goal)
        u, rec = self.filter.filter(q, u_nom, obs, t)
        return control_step(u, u_nom, rec.h, rec.slack, rec.active,
                            {"barrier": rec.time, "nominal": 0.0, "qp": 0.0})


def method_filter(method: str, robot: Robot, *, artefacts: Any = None, settings: Any = None,
                  tweak: Callable[[SafetyFilterSettings], SafetyFilterSettings] | None = None
                  ) -> tuple[SafetyFilter, Nominal, str] | None:
    """The stand-alone controller of a learned-CBF method as (filter, nominal LQR, sensor kind):
    ``scbf-rrt``-like methods (the sCBF steer) and ``ocbf-rrt``-like ones (the oCBF steer with
    the exact Lie derivative); None for any other method (its controller is not a CBF-QP
    filter of a learned barrier, or needs the observation model: ``lie_mode="numeric"``).

    Args:
        method: a registered method name.
        robot: the robot.
        artefacts: the method's loaded artefacts (None: the shipped ones).
        settings: the method's settings object (None: its defaults for ``robot``).
        tweak: changes the filter's settings (from the method's α, slack price and velocity
            term) into a variant's, e.g. ``lambda s: replace(s, distance_margin=0.02)``.
    """
    from cbfinc.control.lqr import LqrController
    from cbfinc.methods.ocbf import OCBF_MODEL, OCBF_STEER
    from cbfinc.methods.registry import get_method, load_artefacts
    from cbfinc.methods.scbf import SCBF_MODEL, SCBF_STEER

    m = get_method(method)
    if m.kind != "rrt-steer" or m.steer not in (SCBF_STEER, OCBF_STEER):
        return None
    m.check_settings(settings)
    cfg = m.settings_for(robot.name, settings)
    if m.steer is OCBF_STEER and cfg.lie_mode != "exact":
        return None
    if artefacts is None:
        artefacts = load_artefacts(m, robot)
    cbf = cfg.cbf
    state = m.steer is SCBF_STEER
    base = SafetyFilterSettings(alpha=cbf.alpha, slack_weight=cbf.penalty,
                                velocity_term=False if state else cfg.velocity_term)
    if tweak is not None:
        base = tweak(base)
    if state:
        sf = SafetyFilter(robot, artefacts[SCBF_MODEL.name], base)
        return sf, LqrController(robot.u_max, saturation=cfg.saturation), "state"
    sf = SafetyFilter(robot, artefacts[OCBF_MODEL.name], base)
    return sf, LqrController(robot.u_max), cfg.observation
