"""DDPG training of the sRL and oRL actors (stable-baselines3) with a learning curve and a
stopping rule.

``observation="state"`` (sRL): :class:`~cbfinc.rl.env.ReachEnv`, an MLP actor
(:mod:`cbfinc.rl.actor`); ``"pointcloud"`` (oRL): :class:`~cbfinc.rl.cloud_env.CloudReachEnv`,
the PointNet features extractor of :mod:`cbfinc.rl.cloud_features` under the actor's and the
critic's MLPs (:mod:`cbfinc.rl.cloud_actor`). The replay buffer stores obs and next_obs of
every transition; for the clouds (Panda: 735 float32 each) it is capped at
:data:`MAX_BUFFER_BYTES` (the cap is recorded in the checkpoint's ``train.buffer_size``).

Stopping rule: every ``eval_every`` environment steps the current actor (its exported NumPy
weights, exactly what ships) runs ``eval_episodes`` deterministic episodes of a fixed,
seeded evaluation environment. The best evaluation so far (highest success rate, ties to the
lower collision rate) is kept as the output checkpoint. Training stops at the first of: past
``min_timesteps``, the success rate has not beaten the best by ``min_delta`` for ``patience``
evaluations in a row (the curve has flattened), ``timesteps`` steps, or ``max_minutes`` of wall
time (the budget: checked at every step, and the step that reaches it is evaluated first, so a
run ends within one evaluation of its budget).
Which one stopped it is recorded in the checkpoint (``train.stopped_by``) and the curve files.

Curves (``log_dir``): ``curve.csv`` with one row per evaluation (timesteps, wall_s, the
training episodes since the last evaluation: count, mean return, success and collision rates;
the evaluation: mean return, success and collision rates) and ``curve.png``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import choice, count, in_range, positive
from cbfinc._checks import seed as check_seed
from cbfinc.cbf.inputs import CloudInputs
from cbfinc.errors import InvalidInputError
from cbfinc.rl.actor import NumpyActor, save_actor
from cbfinc.rl.env import ReachEnv, ReachEnvSettings
from cbfinc.rl.observation import StateEncoding
from cbfinc.robots.robot import Robot

CURVE_FIELDS = ("timesteps", "wall_s", "train_episodes", "train_return", "train_success",
                "train_collision", "eval_return", "eval_success", "eval_collision")
#: Largest replay buffer [bytes] (observation + next observation of every transition).
MAX_BUFFER_BYTES = 3 * 2**30
OBSERVATIONS = ("state", "pointcloud")
#: Seed offset of the evaluation environment (disjoint from the training episodes' stream).
EVAL_SEED_OFFSET = 1_000_003
#: Largest training seed: stable-baselines3 passes it to numpy.random.seed, which takes < 2**32.
MAX_RL_SEED = 2**32 - 1


@dataclass(frozen=True)
class RlTrainSettings:
    """DDPG and the stopping rule (see the module docstring).

    Attributes:
        timesteps: most environment steps (control steps) to train.
        seed: seeds the environment, the network initialisation and the exploration noise.
        actor_hidden: the actor's hidden widths (comparable to the sCBF's 3×48 MLP).
        critic_hidden: the critic's hidden widths (used in training only).
        learning_rate: Adam step of actor and critic.
        buffer_size: replay buffer transitions.
        batch_size: minibatch size.
        gamma: discount per control step.
        tau: soft target update rate.
        noise_sigma: std of the Gaussian exploration noise on the action in [-1, 1].
        learning_starts: random-action steps before learning.
        train_freq: environment steps between gradient steps (one each).
        eval_every: environment steps between evaluations.
        eval_episodes: episodes of one evaluation.
        patience: evaluations without improvement before stopping.
        min_delta: success-rate gain that counts as an improvement.
        min_timesteps: steps before the plateau rule may stop training.
        max_minutes: wall-time budget [min].
        env: the environment's episode and reward.
        observation: ``"state"`` (sRL) or ``"pointcloud"`` (oRL, the CloudInputs defaults).
    """

    timesteps: int = 300_000
    seed: int = 0
    actor_hidden: tuple[int, ...] = (64, 64, 64)
    critic_hidden: tuple[int, ...] = (256, 256)
    learning_rate: float = 1e-4
    buffer_size: int = 300_000
    batch_size: int = 256
    gamma: float = 0.95
    tau: float = 0.005
    noise_sigma: float = 0.2
    learning_starts: int = 2000
    train_freq: int = 1
    eval_every: int = 5000
    eval_episodes: int = 100
    patience: int = 5
    min_delta: float = 0.02
    min_timesteps: int = 50_000
    max_minutes: float = 25.0
    env: ReachEnvSettings = ReachEnvSettings()
    observation: str = "state"

    def __post_init__(self) -> None:
        choice(self.observation, "observation", OBSERVATIONS)
        count(self.timesteps, "timesteps")
        check_seed(self.seed, maximum=MAX_RL_SEED)
        for name in ("actor_hidden", "critic_hidden"):
            widths = tuple(getattr(self, name))
            if not widths or not all(isinstance(w, int) and w >= 1 for w in widths):
                raise InvalidInputError(f"{name}: must be layer widths >= 1, got {widths!r}")
            object.__setattr__(self, name, widths)
        positive(self.learning_rate, "learning_rate")
        count(self.buffer_size, "buffer_size")
        count(self.batch_size, "batch_size")
        in_range(self.gamma, "gamma", 0.0, 1.0)
        in_range(self.tau, "tau", 0.0, 1.0, low_open=True)
        in_range(self.noise_sigma, "noise_sigma", 0.0, 1.0)
        count(self.learning_starts, "learning_starts", 0)
        count(self.train_freq, "train_freq")
        count(self.eval_every, "eval_every")
        count(self.eval_episodes, "eval_episodes")
        count(self.patience, "patience")
        in_range(self.min_delta, "min_delta", 0.0, 1.0)
        count(self.min_timesteps, "min_timesteps", 0)
        positive(self.max_minutes, "max_minutes")
        if not isinstance(self.env, ReachEnvSettings):
            raise InvalidInputError(f"env: must be a ReachEnvSettings, got {type(self.env)}")

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain JSON."""
        d = asdict(self)
        d["actor_hidden"], d["critic_hidden"] = list(self.actor_hidden), list(self.critic_hidden)
        return d


def actor_state_dict(model: Any) -> dict[str, np.ndarray]:
    """The ``linears.{i}`` weights of an sb3 DDPG/TD3 actor (``model.actor.mu``: Linear/ReLU
    layers ending in Tanh), as float32 arrays."""
    import torch

    linears = [m for m in model.actor.mu if isinstance(m, torch.nn.Linear)]
    out: dict[str, np.ndarray] = {}
    for i, layer in enumerate(linears):
        out[f"linears.{i}.weight"] = layer.weight.detach().cpu().numpy().copy()
        out[f"linears.{i}.bias"] = layer.bias.detach().cpu().numpy().copy()
    return out


def evaluate_actor(actor: Any, env: ReachEnv, episodes: int, seed: int
                   ) -> tuple[float, float, float]:
    """(mean return, success rate, collision rate) of ``episodes`` deterministic episodes;
    episode i is ``env.reset(seed=[seed, i])``-like (seed + i), so every call sees the same
    episodes."""
    returns, succ, coll = [], 0, 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            a = actor.forward(obs.astype(np.float64))
            obs, r, term, trunc, info = env.step(a)
            total += r
            done = term or trunc
        returns.append(total)
        succ += info["is_success"]
        coll += info["collided"]
    return float(np.mean(returns)), succ / episodes, coll / episodes


@dataclass(frozen=True)
class RlTrainResult:
    """What :func:`train_ddpg` did.

    Attributes:
        checkpoint: the written actor checkpoint (the best evaluation).
        timesteps: environment steps trained.
        wall_s: training wall time [s].
        stopped_by: ``"plateau"``, ``"timesteps"`` or ``"time_budget"``.
        best: the best evaluation row (``CURVE_FIELDS``).
        curve: every evaluation row.
    """

    checkpoint: Path
    timesteps: int
    wall_s: float
    stopped_by: str
    best: dict[str, float]
    curve: list[dict[str, float]]


@dataclass(frozen=True)
class _ObservationKind:
    """What differs between sRL and oRL: the environment, the networks, the export and the
    checkpoint."""

    label: str
    make_env: Any
    policy_kwargs: Any
    export: Any
    numpy_actor: Any
    save: Any

    @classmethod
    def of(cls, robot: Robot, cfg: RlTrainSettings) -> _ObservationKind:
        arch = {"net_arch": {"pi": list(cfg.actor_hidden), "qf": list(cfg.critic_hidden)}}
        if cfg.observation == "state":
            return cls(
                "sRL", lambda: ReachEnv(robot, cfg.env), lambda env: arch, actor_state_dict,
                lambda w: NumpyActor(w, StateEncoding.of_robot(robot)),
                lambda out, w, **kw: save_actor(out, w, robot=robot, **kw))
        from cbfinc.rl.cloud_actor import NumpyCloudActor, save_cloud_actor
        from cbfinc.rl.cloud_env import CloudReachEnv
        from cbfinc.rl.cloud_features import cloud_actor_state_dict, cloud_policy_kwargs

        inputs = CloudInputs()
        return cls(
            "oRL", lambda: CloudReachEnv(robot, cfg.env, inputs=inputs),
            lambda env: cloud_policy_kwargs(env, cfg.actor_hidden, cfg.critic_hidden),
            cloud_actor_state_dict, lambda w: NumpyCloudActor(w),
            lambda out, w, **kw: save_cloud_actor(out, w, robot=robot, inputs=inputs, **kw))


def train_ddpg(robot: Robot, settings: RlTrainSettings, out: str | Path, log_dir: str | Path
               ) -> RlTrainResult:
    """Train the sRL actor for ``robot`` with DDPG; write the checkpoint ``out`` and the curve
    into ``log_dir`` (see the module docstring)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    files.check_writable_target(out, "out")
    log = files.ensure_folder(log_dir, "log dir")
    torch.set_num_threads(1)
    cfg = settings
    kind = _ObservationKind.of(robot, cfg)
    env, eval_env = kind.make_env(), kind.make_env()
    eval_seed = cfg.seed + EVAL_SEED_OFFSET
    model, buffer_size = _ddpg_model(robot, cfg, kind, env)
    t_start = time.perf_counter()
    curve: list[dict[str, float]] = []
    state: dict[str, Any] = {"best": None, "stale": 0, "stopped_by": "timesteps"}

    class Curve(BaseCallback):
        def __init__(self) -> None:
            super().__init__(verbose=0)
            self._ret = 0.0
            self._eps: list[tuple[float, bool, bool]] = []

        def _on_step(self) -> bool:
            self._ret += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                info = self.locals["infos"][0]
                self._eps.append((self._ret, bool(info.get("is_success")),
                                  bool(info.get("collided"))))
                self._ret = 0.0
            over = time.perf_counter() - t_start >= 60.0 * cfg.max_minutes
            if self.num_timesteps % cfg.eval_every and not over:
                return True
            weights = kind.export(self.model)
            actor = kind.numpy_actor(weights)
            ret, succ, coll = evaluate_actor(actor, eval_env, cfg.eval_episodes, eval_seed)
            row = _curve_row(self.num_timesteps, time.perf_counter() - t_start, self._eps,
                             ret, succ, coll)
            self._eps = []
            curve.append(row)
            files.write_csv_rows(log / "curve.csv", curve, CURVE_FIELDS, name="curve")
            best = state["best"]
            if best is None or (succ, -coll) > (best["eval_success"], -best["eval_collision"]):
                state["best"], state["weights"] = row, weights
                kind.save(out, weights, settings_dict=cfg.to_dict(),
                          train_info={"best": row, "buffer_size": buffer_size})
            improved = best is None or succ >= best["eval_success"] + cfg.min_delta
            state["stale"] = 0 if improved else state["stale"] + 1
            if state["stale"] >= cfg.patience and self.num_timesteps >= cfg.min_timesteps:
                state["stopped_by"] = "plateau"
                return False
            if row["wall_s"] >= 60.0 * cfg.max_minutes:
                state["stopped_by"] = "time_budget"
                return False
            return True

    model.learn(total_timesteps=cfg.timesteps, callback=Curve(), progress_bar=False)
    wall = time.perf_counter() - t_start
    if state["best"] is None:
        raise InvalidInputError(f"timesteps: must reach one evaluation (eval_every = "
                                f"{cfg.eval_every}), got {cfg.timesteps}")
    # the final record: how it stopped, with the best weights
    kind.save(out, state["weights"], settings_dict=cfg.to_dict(), train_info={
        "best": state["best"], "timesteps": int(model.num_timesteps), "wall_s": wall,
        "stopped_by": state["stopped_by"], "evaluations": len(curve),
        "buffer_size": buffer_size, "torch": torch.__version__})
    _plot_curve(log, curve, f"{kind.label} (DDPG) learning curve, {robot.name}")
    return RlTrainResult(Path(out), int(model.num_timesteps), wall, state["stopped_by"],
                         state["best"], curve)


def _ddpg_model(robot: Robot, cfg: RlTrainSettings, kind: _ObservationKind, env: Any
                ) -> tuple[Any, int]:
    """The untrained DDPG agent on ``env`` (seeded by ``cfg.seed``) and its replay buffer's
    size: ``cfg.buffer_size`` transitions, capped at :data:`MAX_BUFFER_BYTES` of float32
    observations (two per transition)."""
    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise

    n = robot.n_dof
    obs_bytes = 2 * env.observation_space.shape[0] * 4
    buffer_size = int(min(cfg.buffer_size, MAX_BUFFER_BYTES // obs_bytes))
    model = DDPG(
        "MlpPolicy", env, learning_rate=cfg.learning_rate, buffer_size=buffer_size,
        learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau,
        gamma=cfg.gamma, train_freq=cfg.train_freq, gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(n), cfg.noise_sigma * np.ones(n)),
        policy_kwargs=kind.policy_kwargs(env), seed=cfg.seed, verbose=0, device="cpu",
    )
    return model, buffer_size


def _curve_row(timesteps: int, wall_s: float, eps: list[tuple[float, bool, bool]],
               ret: float, succ: float, coll: float) -> dict[str, float]:
    """One evaluation's row of the curve (:data:`CURVE_FIELDS`): the training episodes ended
    since the last one (``eps``: return, success, collision each; nan means when none) and the
    evaluation's return and success and collision rates."""
    return {
        "timesteps": timesteps, "wall_s": wall_s,
        "train_episodes": len(eps),
        "train_return": float(np.mean([e[0] for e in eps])) if eps else math.nan,
        "train_success": float(np.mean([e[1] for e in eps])) if eps else math.nan,
        "train_collision": float(np.mean([e[2] for e in eps])) if eps else math.nan,
        "eval_return": ret, "eval_success": succ, "eval_collision": coll,
    }


def _plot_curve(log: Path, curve: list[dict[str, float]], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["timesteps"] for r in curve]
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(10, 3.6))
    ax_r.plot(steps, [r["train_return"] for r in curve], label="training episodes")
    ax_r.plot(steps, [r["eval_return"] for r in curve], label="evaluation")
    ax_r.set_xlabel("environment steps")
    ax_r.set_ylabel("episode return")
    ax_r.legend()
    for key, label in (("eval_success", "success (eval)"), ("eval_collision", "collision (eval)"),
                       ("train_success", "success (train)"),
                       ("train_collision", "collision (train)")):
        ax_s.plot(steps, [r[key] for r in curve], label=label,
                  linestyle="-" if key.startswith("eval") else ":")
    ax_s.set_xlabel("environment steps")
    ax_s.set_ylabel("rate")
    ax_s.set_ylim(0, 1)
    ax_s.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    files.save_figure(fig, log / "curve.png")
    plt.close(fig)
