"""Training-data collection for sCBF-INF (paper Sec. IV-A): uniform samples and LQR roll-outs.

In each seeded training scene (4 fixed-size boxes) we gather

(i)  uniform samples of the joint-limit box, kept in a balanced mix (about half safe, half
     unsafe/boundary, as the authors did) so that both hinge terms of the loss see data, and
(ii) roll-outs of the LQR nominal controller from boundary starts towards random safe goals,
     with uniform action noise of ±``action_noise``·u_max (the authors' state-model roll-outs lost
     this noise: a defect we do not copy), simulated at the sim rate with the command held for
     each control step (:class:`~cbfinc.control.rollout.ZohRollout`), recorded at the control
     rate.

Each sample carries q, the observation d(q) (minimum signed distance to the scene, floor included),
its exact gradient ∂d/∂q = nᵀJ, and the label: UNSAFE for penetration or self-collision, SAFE
for no self-collision and d ≥ ``safe_clearance`` (r_thres), BOUNDARY otherwise.

Collection is parallel over scenes (one process per worker), and resumable: every scene is
written to its own shard file as soon as it is done, and a rerun skips finished shards.
Scene i's randomness comes from ``np.random.default_rng([seed, i])`` only, so the result does not
depend on the number of workers or on interruptions.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cbfinc._atomic import atomic_output
from cbfinc.cbf.dataset import (
    BOUNDARY,
    SAFE,
    SOURCE_ROLLOUT,
    SOURCE_UNIFORM,
    UNSAFE,
    CbfDataset,
)
from cbfinc.control.dynamics import SimulationSettings, clip_control
from cbfinc.control.lqr import LqrController
from cbfinc.control.rollout import ZohRollout
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.robots import load_robot
from cbfinc.robots.robot import Robot
from cbfinc.scene import training_scene


@dataclass(frozen=True)
class CollectSettings:
    """Settings of :func:`collect_dataset` (defaults: FACTS.md / the authors' state model).

    Attributes:
        n_scenes: number of training scenes.
        samples_per_scene: uniform configuration samples kept per scene.
        safe_fraction: target fraction of SAFE among the uniform samples.
        rollouts_per_scene: LQR roll-outs per scene.
        rollout_steps: control steps per roll-out (at ``control_dt``).
        action_noise: uniform noise on the LQR command, as a fraction of u_max.
        safe_clearance: r_thres [m] that separates SAFE from BOUNDARY.
        fd_step: if set, also store d(q + δ e_i) for the paper's numeric Lie derivative [rad].
        max_draws_factor: give up balancing after this many draws per kept sample.
        seed: base seed.
    """

    n_scenes: int = 100
    samples_per_scene: int = 750
    safe_fraction: float = 0.5
    rollouts_per_scene: int = 8
    rollout_steps: int = 60
    action_noise: float = 0.3
    safe_clearance: float = 0.05
    fd_step: float | None = None
    max_draws_factor: int = 20
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("n_scenes", "samples_per_scene", "rollout_steps", "max_draws_factor"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v > 0):
                raise InvalidInputError(f"{name} must be a positive integer, got {v!r}")
        if not (isinstance(self.rollouts_per_scene, int) and self.rollouts_per_scene >= 0):
            raise InvalidInputError(
                f"rollouts_per_scene must be an integer >= 0, got {self.rollouts_per_scene!r}"
            )
        if not 0.0 <= self.safe_fraction <= 1.0:
            raise InvalidInputError(f"safe_fraction must be in [0, 1], got {self.safe_fraction}")
        if not (math.isfinite(self.action_noise) and self.action_noise >= 0):
            raise InvalidInputError(f"action_noise must be >= 0, got {self.action_noise}")
        if not (math.isfinite(self.safe_clearance) and self.safe_clearance > 0):
            raise InvalidInputError(f"safe_clearance must be > 0 m, got {self.safe_clearance}")
        if self.fd_step is not None and not (math.isfinite(self.fd_step) and self.fd_step > 0):
            raise InvalidInputError(f"fd_step must be > 0 rad or None, got {self.fd_step}")


def label_of(distance: float, self_collision: bool, safe_clearance: float) -> int:
    """The paper's label of one state: UNSAFE, SAFE or BOUNDARY (see the module docstring)."""
    if self_collision or distance < 0.0:
        return UNSAFE
    if distance >= safe_clearance:
        return SAFE
    return BOUNDARY


class _SceneSampler:
    """Observations and labels of configurations in one scene."""

    def __init__(self, robot: Robot, world: CollisionWorld, settings: CollectSettings):
        self.robot, self.world, self.settings = robot, world, settings
        self.rows: dict[str, list] = {"q": [], "obs": [], "grad": [], "label": [], "source": [],
                                      "pert": []}

    def observe(self, q: np.ndarray) -> tuple[float, np.ndarray, int]:
        c = self.world.clearance(q)
        selfc = self.world.in_self_collision(q)
        return c.distance, c.grad_q, label_of(c.distance, selfc, self.settings.safe_clearance)

    def add(self, q: np.ndarray, d: float, grad: np.ndarray, label: int, source: int) -> None:
        r = self.rows
        r["q"].append(q)
        r["obs"].append(d)
        r["grad"].append(grad)
        r["label"].append(label)
        r["source"].append(source)
        if self.settings.fd_step is not None:
            step = self.settings.fd_step
            r["pert"].append([self.world.distance(q + step * e) for e in np.eye(len(q))])


def _collect_scene(robot: Robot, scene_index: int, settings: CollectSettings) -> dict:
    """All samples of one training scene, as a dict of arrays."""
    rng = np.random.default_rng([settings.seed, scene_index])
    scene = training_scene(rng)
    world = CollisionWorld(robot, scene)
    sampler = _SceneSampler(robot, world, settings)

    # (i) balanced uniform samples
    n_total = settings.samples_per_scene
    n_safe_target = round(settings.safe_fraction * n_total)
    quota = {True: n_safe_target, False: n_total - n_safe_target}
    boundary_pool: list[np.ndarray] = []
    safe_pool: list[np.ndarray] = []
    draws = 0
    while (quota[True] > 0 or quota[False] > 0) and draws < settings.max_draws_factor * n_total:
        q = robot.sample_uniform(rng)
        draws += 1
        d, grad, label = sampler.observe(q)
        is_safe = label == SAFE
        if label == BOUNDARY:
            boundary_pool.append(q)
        elif is_safe:
            safe_pool.append(q)
        if quota[is_safe] > 0:
            quota[is_safe] -= 1
            sampler.add(q, d, grad, label, SOURCE_UNIFORM)

    # (ii) noisy LQR roll-outs from boundary starts towards random safe goals
    sim = SimulationSettings()
    lqr = LqrController(robot.u_max, control_dt=sim.control_dt)
    for _ in range(settings.rollouts_per_scene):
        if not boundary_pool or not safe_pool:
            break
        start = boundary_pool[int(rng.integers(len(boundary_pool)))]
        goal = safe_pool[int(rng.integers(len(safe_pool)))]
        # the simulator's joint stops saturate the joints at their limits
        rollout = ZohRollout(start, sim, settings.rollout_steps * sim.substeps,
                             limits=(robot.lower, robot.upper), at_limit="clip")
        for _step in range(settings.rollout_steps):
            q = rollout.state.copy()
            d, grad, label = sampler.observe(q)
            sampler.add(q, d, grad, label, SOURCE_ROLLOUT)
            if label == UNSAFE:
                break  # the roll-out ends at the first collision, as a simulator would
            noise = rng.uniform(-1.0, 1.0, robot.n_dof) * settings.action_noise * robot.u_max
            rollout.hold(clip_control(lqr.command(q, goal) + noise, robot.u_max))

    r = sampler.rows
    n = robot.n_dof
    out = {
        "q": np.array(r["q"], dtype=float).reshape(-1, n),
        "obs": np.array(r["obs"], dtype=float).reshape(-1, 1),
        "obs_grad": np.array(r["grad"], dtype=float).reshape(-1, n),
        "label": np.array(r["label"], dtype=np.int8),
        "source": np.array(r["source"], dtype=np.int8),
        "scene_id": np.full(len(r["q"]), scene_index, dtype=np.int32),
    }
    if settings.fd_step is not None:
        out["obs_perturbed"] = np.array(r["pert"], dtype=float).reshape(-1, n)
    return out


def _shard_path(shard_dir: Path, i: int) -> Path:
    return shard_dir / f"scene_{i:05d}.npz"


def _worker(args: tuple[str, int, CollectSettings, str]) -> int:
    robot_name, i, settings, shard_dir = args
    robot = _worker_robot(robot_name)
    arrays = _collect_scene(robot, i, settings)
    with atomic_output(_shard_path(Path(shard_dir), i)) as fh:
        np.savez(fh, **arrays)
    return i


_ROBOT_CACHE: dict[str, Robot] = {}


def _worker_robot(name: str) -> Robot:
    if name not in _ROBOT_CACHE:
        _ROBOT_CACHE[name] = load_robot(name)
    return _ROBOT_CACHE[name]


def _check_manifest(shard_dir: Path, robot_name: str, settings: CollectSettings) -> None:
    """Shards are only reused by a run with the same robot and settings (resuming); any other
    run is refused, so a dataset never mixes samples of different settings."""
    import json

    manifest = shard_dir / "manifest.json"
    want = {"robot": robot_name, "settings": asdict(settings)}
    if manifest.exists():
        have = json.loads(manifest.read_text())
        if have != want:
            raise InvalidInputError(
                f"{shard_dir} holds shards of another collection (robot {have.get('robot')!r}, "
                f"settings {have.get('settings')}); use another --out or delete that folder"
            )
        return
    if any(shard_dir.glob("scene_*.npz")):
        raise InvalidInputError(
            f"{shard_dir} holds shards without a manifest; use another --out or delete it"
        )
    manifest.write_text(json.dumps(want, indent=1))


def collect_dataset(robot_name: str, settings: CollectSettings, out_path: str | os.PathLike,
                    *, workers: int = 2, progress: bool = True) -> CbfDataset:
    """Collect, merge and save a dataset; resumable through ``<out_path>.shards/``.

    Args:
        robot_name: a registered robot (``panda``, ``magician``).
        settings: what to collect.
        out_path: the ``.npz`` dataset file to write (format ``cbfinc.cbfdata`` v1).
        workers: processes to use (1: in this process).
        progress: show a progress bar.

    Returns:
        The merged dataset (also written to ``out_path``).
    """
    from tqdm import tqdm

    if not (isinstance(workers, int) and workers >= 1):
        raise InvalidInputError(f"workers must be a positive integer, got {workers!r}")
    robot = load_robot(robot_name)
    out_path = Path(out_path)
    shard_dir = out_path.with_name(out_path.name + ".shards")
    shard_dir.mkdir(parents=True, exist_ok=True)
    _check_manifest(shard_dir, robot_name, settings)
    todo = [i for i in range(settings.n_scenes) if not _shard_path(shard_dir, i).exists()]
    jobs = [(robot_name, i, settings, str(shard_dir)) for i in todo]
    bar = tqdm(total=settings.n_scenes, initial=settings.n_scenes - len(todo), unit="scene",
               desc=f"collect {robot_name}", disable=not progress)
    if workers == 1:
        for job in jobs:
            _worker(job)
            bar.update()
    else:
        with mp.get_context("spawn").Pool(workers) as pool:
            for _ in pool.imap_unordered(_worker, jobs):
                bar.update()
    bar.close()

    parts = []
    for i in range(settings.n_scenes):
        with np.load(_shard_path(shard_dir, i), allow_pickle=False) as z:
            parts.append({k: z[k] for k in z.files})
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    meta = {
        "robot": robot.name,
        "n_dof": robot.n_dof,
        "safe_clearance": settings.safe_clearance,
        "fd_step": settings.fd_step,
        "seed": settings.seed,
        "collect_settings": asdict(settings),
    }
    ds = CbfDataset(
        q=merged["q"], obs=merged["obs"], obs_grad=merged["obs_grad"], label=merged["label"],
        scene_id=merged["scene_id"], source=merged["source"], meta=meta,
        obs_perturbed=merged.get("obs_perturbed"),
    )
    ds.save(out_path)
    return ds
