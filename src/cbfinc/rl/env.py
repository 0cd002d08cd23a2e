"""A gymnasium environment over our simulation: reach a sampled goal without colliding.

One episode (all randomness from the environment's seeded ``np_random``):

* **scene**: a fresh :func:`~cbfinc.scene.training_scene` (4 boxes + floor), the scenes the
  sCBF is trained in;
* **start**: a uniform collision-free configuration (the planner extends from tree nodes,
  which are collision-free);
* **goal**: a collision-free configuration, drawn like the targets the planner hands its
  steer: uniform in the joint limits (RRT's random samples) with probability
  ``1 − near_goal_prob``, else uniform within ``near_radius`` rad per joint of the start
  (the nearest tree node is usually close to the sample once the tree has grown);
* **dynamics**: q̇ = u, the action a ∈ [-1, 1]ⁿ scaled to u = a·u_max with no joint driven
  past its goal (:func:`~cbfinc.rl.action.goal_limited_command`), held for one control
  step (1/30 s) and integrated at the sim step (1/120 s), as the planner's steer rolls out a
  controller; the joints stop at their limits (clipped);
* **observation**: [q, q_goal, q_goal − q, d, ∂d/∂q], scaled into [-1, 1] by
  :class:`~cbfinc.rl.observation.StateEncoding` (d and ∂d/∂q: the exact clearance);
* **reward** per control step: the goal progress (‖q_k − g‖ − ‖q_{k+1} − g‖) / (‖u_max‖·Δt),
  in [-1, 1] (1 = the fastest possible approach); plus ``reach_bonus`` when ‖q − g‖ <=
  ``goal_tolerance`` (episode terminates, ``info["is_success"]``); minus ``collision_penalty``
  at the first sim step in collision with the scene or itself (episode terminates,
  ``info["collided"]``);
* **length**: truncated after ``horizon`` control steps.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from cbfinc._checks import count, in_range, positive
from cbfinc.control.dynamics import SimulationSettings
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.rl.action import goal_limited_command
from cbfinc.rl.observation import StateEncoding
from cbfinc.robots.robot import Robot
from cbfinc.scene import training_scene


@dataclass(frozen=True)
class ReachEnvSettings:
    """The episode and reward of :class:`ReachEnv`.

    Attributes:
        horizon: control steps per episode (60 = 2 s: a joint at u_max crosses its range).
        goal_tolerance: distance to the goal that counts as reached [rad] (0.2: the planner's
            goal radius).
        reach_bonus: reward on reaching the goal.
        collision_penalty: reward subtracted on collision (> 0).
        near_goal_prob: probability that the goal is drawn near the start, in [0, 1].
        near_radius: half-width of the box around the start of a near goal [rad].
        max_draws: draws allowed for a collision-free start or goal before a new scene.
    """

    horizon: int = 60
    goal_tolerance: float = 0.2
    reach_bonus: float = 10.0
    collision_penalty: float = 10.0
    near_goal_prob: float = 0.5
    near_radius: float = 1.0
    max_draws: int = 200

    def __post_init__(self) -> None:
        count(self.horizon, "horizon")
        positive(self.goal_tolerance, "goal_tolerance")
        in_range(self.reach_bonus, "reach_bonus", 0.0, 1e6)
        positive(self.collision_penalty, "collision_penalty")
        in_range(self.near_goal_prob, "near_goal_prob", 0.0, 1.0)
        positive(self.near_radius, "near_radius")
        count(self.max_draws, "max_draws")

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain JSON."""
        return asdict(self)


class ReachEnv(gym.Env):
    """Goal reaching among the training scenes' boxes (see the module docstring).

    Args:
        robot: the arm.
        settings: episode and reward (None: the defaults).
        sim: the sim and control steps (None: 1/120 s and 1/30 s).
    """

    metadata = {"render_modes": []}

    def __init__(self, robot: Robot, settings: ReachEnvSettings | None = None,
                 sim: SimulationSettings | None = None) -> None:
        if not isinstance(robot, Robot):
            raise InvalidInputError(f"robot: must be a Robot, got {type(robot).__name__}")
        if settings is not None and not isinstance(settings, ReachEnvSettings):
            raise InvalidInputError(
                f"settings: must be a ReachEnvSettings, got {type(settings).__name__}")
        if sim is not None and not isinstance(sim, SimulationSettings):
            raise InvalidInputError(
                f"sim: must be a SimulationSettings, got {type(sim).__name__}")
        self.robot = robot
        self.settings = settings or ReachEnvSettings()
        self.sim = sim or SimulationSettings()
        self.encoding = StateEncoding.of_robot(robot)
        n = robot.n_dof
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (self.encoding.size,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (n,), np.float32)
        self._offsets = self.sim.sim_dt * np.arange(1, self.sim.substeps + 1)[:, None]
        self._progress_scale = 1.0 / (float(np.linalg.norm(robot.u_max)) * self.sim.control_dt)
        self.world: CollisionWorld | None = None
        self.q = np.zeros(n)
        self.q_goal = np.zeros(n)
        self._steps = 0

    # ------------------------------------------------------------------ sampling
    def _free(self, world: CollisionWorld, q: np.ndarray) -> bool:
        return not world.in_collision(q)

    def _draw_episode(self) -> None:
        rng, robot, cfg = self.np_random, self.robot, self.settings
        lower, upper = robot.lower, robot.upper
        while True:
            world = CollisionWorld(robot, training_scene(rng))
            start = next((q for q in (rng.uniform(lower, upper) for _ in range(cfg.max_draws))
                          if self._free(world, q)), None)
            if start is None:
                continue
            near = bool(rng.random() < cfg.near_goal_prob)
            for _ in range(cfg.max_draws):
                if near:
                    goal = np.clip(start + rng.uniform(-cfg.near_radius, cfg.near_radius,
                                                       robot.n_dof), lower, upper)
                else:
                    goal = rng.uniform(lower, upper)
                if (np.linalg.norm(goal - start) > cfg.goal_tolerance
                        and self._free(world, goal)):
                    self.world, self.q, self.q_goal = world, start, goal
                    return

    def _observe(self) -> np.ndarray:
        assert self.world is not None  # drawn with the episode, before any observation
        c = self.world.clearance(self.q)
        assert c.grad_q is not None  # gradient=True, the default
        return self.encoding.encode(self.q, self.q_goal, c.distance, c.grad_q).astype(np.float32)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict]:
        """Draw a scene, a start and a goal; return the first observation and ``{}``."""
        super().reset(seed=seed)
        self._draw_episode()
        self._steps = 0
        return self._observe(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Hold the goal-limited command of ``action`` for one control step.

        Returns:
            (observation, reward, terminated, truncated, info) with ``info["is_success"]``
            and ``info["collided"]``.
        """
        if self.world is None:
            raise InvalidInputError("step: call reset() first")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.robot.n_dof,) or not np.all(np.isfinite(a)):
            raise InvalidInputError(
                f"action: must be {self.robot.n_dof} finite numbers, got {np.shape(action)}")
        u = goal_limited_command(a, self.q, self.q_goal, self.robot.u_max, self.sim.control_dt)
        cfg = self.settings
        e0 = float(np.linalg.norm(self.q - self.q_goal))
        states = np.clip(self.q + self._offsets * u, self.robot.lower, self.robot.upper)
        collided = False
        for q in states:
            self.q = q
            if self.world.in_collision(q):
                collided = True
                break
        self._steps += 1
        e1 = float(np.linalg.norm(self.q - self.q_goal))
        reward = (e0 - e1) * self._progress_scale
        reached = not collided and e1 <= cfg.goal_tolerance
        if collided:
            reward -= cfg.collision_penalty
        elif reached:
            reward += cfg.reach_bonus
        terminated = collided or reached
        truncated = not terminated and self._steps >= cfg.horizon
        info = {"is_success": reached, "collided": collided}
        return self._observe(), float(reward), terminated, truncated, info
