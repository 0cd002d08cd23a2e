"""Training-data collection for sCBF-INF (paper Sec. IV-A): uniform samples and LQR roll-outs.

In each seeded training scene (4 fixed-size boxes) we gather

(i)  uniform samples of the joint-limit box, kept in a balanced mix (about half safe, half
     unsafe/boundary, as the authors did) so that both hinge terms of the loss see data, and
(ii) roll-outs of the LQR nominal controller from boundary starts towards random safe goals,
     with uniform action noise of ±``action_noise``·u_max (the authors' state-model roll-outs lost
     this noise: a defect we do not copy), simulated at the sim rate with the command held for
     each control step (:class:`~cbfinc.control.rollout.ZohRollout`), recorded at the control
     rate.

The dataset's metadata holds every scene (``meta["scenes"]``), so that a point-cloud barrier's
observation is rebuilt from (scene, q) when it is trained instead of being stored per sample.

Each sample carries q, the observation d(q) (minimum signed distance to the scene, floor included),
its exact gradient ∂d/∂q = nᵀJ, and the label: UNSAFE for penetration or self-collision, SAFE
for no self-collision and d ≥ ``safe_clearance`` (r_thres), BOUNDARY otherwise.

Collection runs on the executor (:mod:`cbfinc.infra.executor`: a local spawn pool or Ray),
one task per scene, and is resumable: every scene is written to its own shard file as soon as it
is done, and a rerun skips finished shards. Scene i's randomness comes from
``np.random.default_rng([seed, i])`` only, so the result does not depend on the backend, the
number of workers or on interruptions.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import choice, count, in_range, positive
from cbfinc._checks import seed as check_seed
from cbfinc.cbf.dataset import (
    BOUNDARY,
    LABEL_NAMES,
    MAX_FD_STEP,
    SAFE,
    SOURCE_ROLLOUT,
    SOURCE_UNIFORM,
    UNSAFE,
    CbfDataset,
)
from cbfinc.control.dynamics import SimulationSettings, clip_control
from cbfinc.control.lqr import LqrController
from cbfinc.control.rollout import ZohRollout
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.geometry.robot_checks import check_default_configuration
from cbfinc.geometry.world import CollisionWorld
from cbfinc.infra.executor import ExecutorSettings, Job, run_job
from cbfinc.infra.output_lock import folder_lock
from cbfinc.robots import is_urdf_path, load_robot
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene, test_scene, training_scene
from cbfinc.scene.io import scene_to_dict

#: Largest ``action_noise`` (fraction of u_max).
MAX_ACTION_NOISE = 1.0
#: Largest share of one label in a dataset that is written, and the smallest share of SAFE:
#: beyond them the data cannot train a barrier (the loss's safe and unsafe hinge terms need
#: samples; BOUNDARY ones only enter the descent rates), and collection is refused.
MAX_LABEL_SHARE = 0.95
MIN_SAFE_SHARE = 0.05
#: Fewest samples whose label shares are checked: a few dozen samples of a few scenes (the
#: tests' and smoke runs' collections) say little about the data: the Magician's first 3
#: training scenes at 60 samples each give 0 % safe, its 100 scenes 38 %.
MIN_CHECKED_SAMPLES = 500


@dataclass(frozen=True)
class CollectSettings:
    """Settings of :func:`collect_dataset` (defaults: FACTS.md / the authors' state model).

    Attributes:
        n_scenes: number of training scenes.
        samples_per_scene: uniform configuration samples kept per scene.
        safe_fraction: target fraction of SAFE among the uniform samples.
        rollouts_per_scene: LQR roll-outs per scene.
        rollout_steps: control steps per roll-out (at ``control_dt``).
        action_noise: uniform noise on the LQR command, as a fraction of u_max, in [0, 1]
            (beyond 1 the noise alone would exceed the velocity bound).
        safe_clearance: r_thres [m] that separates SAFE from BOUNDARY, > 0.
        fd_step: if set, also store d(q + δ e_i) for the paper's numeric Lie derivative [rad],
            in (0, 0.1] (a finite difference over more than 0.1 rad is no derivative).
        max_draws_factor: give up balancing after this many draws per kept sample.
        seed: base seed, in [0, 2**63 - 1].
        scene_family: ``"training"`` (default: the paper's 4 fixed-size boxes in every scene) or
            ``"mixed"`` (even scenes as ``"training"``, odd ones drawn like the test scenes:
            6 boxes of random sizes, thin plates included). A barrier that sees the scene as
            points learns the shapes it was shown; see docs/models.md. Use a ``seed`` other
            than the problem sets' (the controller problems draw scene i from
            ``default_rng([0, i])``, as collection does with seed 0).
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
    scene_family: str = "training"

    def __post_init__(self) -> None:
        for name in ("n_scenes", "samples_per_scene", "rollout_steps", "max_draws_factor"):
            count(getattr(self, name), name)
        count(self.rollouts_per_scene, "rollouts_per_scene", minimum=0)
        in_range(self.safe_fraction, "safe_fraction", 0.0, 1.0)
        in_range(self.action_noise, "action_noise", 0.0, MAX_ACTION_NOISE,
                 suffix=" (a fraction of u_max)")
        positive(self.safe_clearance, "safe_clearance")
        if self.fd_step is not None:
            in_range(self.fd_step, "fd_step", 0.0, MAX_FD_STEP, low_open=True,
                     suffix=" rad or None")
        check_seed(self.seed)
        choice(self.scene_family, "scene_family", SCENE_FAMILIES)


#: The scene families of :class:`CollectSettings`.
SCENE_FAMILIES = ("training", "mixed")
#: Boxes of a test-like scene of the ``"mixed"`` family (the controller problems' count).
MIXED_TEST_BOXES = 6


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
        assert c.grad_q is not None  # gradient=True, the default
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


def _scene_rng(scene_index: int, settings: CollectSettings) -> tuple[np.random.Generator, Scene]:
    """Scene ``scene_index``'s generator and its training scene, the scene's first draws."""
    rng = np.random.default_rng([settings.seed, scene_index])
    if settings.scene_family == "mixed" and scene_index % 2 == 1:
        return rng, test_scene(rng, n_boxes=MIXED_TEST_BOXES)
    return rng, training_scene(rng)


def _collect_scene(robot: Robot, scene_index: int, settings: CollectSettings) -> dict:
    """All samples of one training scene, as a dict of arrays."""
    rng, scene = _scene_rng(scene_index, settings)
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


# ------------------------------------------------------------------------------ shards
#: Arrays of every shard (plus ``obs_perturbed`` when ``fd_step`` is set).
SHARD_ARRAYS = ("q", "obs", "obs_grad", "label", "source", "scene_id")
MANIFEST = "manifest.json"


def _shard_path(shard_dir: Path, i: int) -> Path:
    return shard_dir / f"scene_{i:05d}.npz"


# Per-worker robot and settings (set by _init_collect, read by _collect_one).
_WORKER: dict[str, Any] = {}


def _init_collect(robot_name: str, settings: CollectSettings,
                  robot_options: Mapping | None = None) -> None:
    _WORKER.update(robot=load_robot(robot_name, **dict(robot_options or {})), settings=settings)


def _collect_one(i: int) -> dict:
    """Scene ``i``'s arrays (run by a worker; the driver writes the shard)."""
    return _collect_scene(_WORKER["robot"], i, _WORKER["settings"])


def _save_shard(path: Path, arrays: dict) -> None:
    with files.atomic_output(path, name="collect shard") as fh:
        np.savez(fh, **arrays)


def _read_shard(path: Path, i: int, settings: CollectSettings) -> dict | None:
    """Shard ``i``'s arrays, or None (with a warning) if it is damaged: then the scene is
    collected again. Shards are written atomically, so damage means the file was changed
    after the run wrote it (a copy cut short, a bad disk); redoing a scene is cheap and its
    samples depend on (seed, i) only."""
    want = SHARD_ARRAYS + (("obs_perturbed",) if settings.fd_step is not None else ())
    try:
        arrays = files.read_npz(path, "collect shard")
        if sorted(arrays) != sorted(want):
            raise FileFormatError(f"collect shard {path}: holds arrays {sorted(arrays)}, "
                                  f"expected {sorted(want)}")
        if len({len(a) for a in arrays.values()}) != 1 \
                or not np.all(arrays["scene_id"] == i):
            raise FileFormatError(f"collect shard {path}: arrays of different lengths or "
                                  f"another scene's samples")
    except FileFormatError as exc:
        warnings.warn(f"{exc}; collecting scene {i} again", stacklevel=3)
        return None
    return arrays


def _check_manifest(shard_dir: Path, robot_name: str, settings: CollectSettings,
                    robot_options: Mapping | None = None) -> None:
    """Shards are only reused by a run with the same robot and settings (resuming); any other
    run is refused, so a dataset never mixes samples of different settings."""
    manifest = shard_dir / MANIFEST
    want: dict = {"robot": robot_name, "settings": asdict(settings)}
    if robot_options:  # a URDF's SRDF; absent for the built-in robots (manifests unchanged)
        want["robot_options"] = dict(robot_options)
    if manifest.exists():
        have = files.read_json(manifest, "collect manifest")
        # compared as canonical JSON text: Python's == takes true for 1 and 1.0 for 1
        if json.dumps(have, sort_keys=True) != json.dumps(want, sort_keys=True):
            robot = have.get("robot") if isinstance(have, dict) else None
            settings_had = have.get("settings") if isinstance(have, dict) else have
            raise InvalidInputError(
                f"{shard_dir} holds shards of another collection (robot {robot!r}, "
                f"settings {settings_had}); use another --out or delete that folder"
            )
        return
    if any(shard_dir.glob("scene_*.npz")):
        raise InvalidInputError(
            f"{shard_dir} holds shards without a manifest; use another --out or delete it"
        )
    files.write_json(manifest, want, name="collect manifest")


def label_share_problem(label: np.ndarray) -> str | None:
    """Why (N,) labels make a useless dataset (more than :data:`MAX_LABEL_SHARE` of them one
    label, fewer than :data:`MIN_SAFE_SHARE` SAFE, or none at all), as one phrase with what to
    check; None when they do not, or when N < :data:`MIN_CHECKED_SAMPLES`."""
    n = len(label)
    if n == 0:
        return "no samples were collected"
    if n < MIN_CHECKED_SAMPLES:
        return None
    counts = np.bincount(np.asarray(label, dtype=np.intp), minlength=3)
    top = int(np.argmax(counts))
    share = counts[top] / n
    if share > MAX_LABEL_SHARE:
        what = (f"{100 * share:.1f} % of the {n} samples are labelled {LABEL_NAMES[top]} (at "
                f"most {100 * MAX_LABEL_SHARE:.0f} % of one label can train a barrier)")
    elif counts[SAFE] / n < MIN_SAFE_SHARE:
        what = (f"only {100 * counts[SAFE] / n:.1f} % of the {n} samples are labelled safe "
                f"(clear of everything by the safe clearance; at least "
                f"{100 * MIN_SAFE_SHARE:.0f} % are needed to train a barrier)")
    else:
        return None
    return (what + "; check the floor (a link resting on or next to it), the self-collision "
            "pairs (--srdf: adjacent links whose hulls overlap) and the scene (boxes around "
            "the robot)")


def _merged_dataset(robot: Robot, settings: CollectSettings, merged: dict) -> CbfDataset:
    """The dataset of the scenes' concatenated arrays ``merged``, with its meta."""
    meta = {
        "robot": robot.name,
        "n_dof": robot.n_dof,
        "safe_clearance": settings.safe_clearance,
        "fd_step": settings.fd_step,
        "seed": settings.seed,
        "collect_settings": asdict(settings),
        # the scenes themselves, so that observations other than d (point clouds) are
        # rebuilt from (scene, q) at training time instead of being stored per sample
        "scenes": {str(i): scene_to_dict(_scene_rng(i, settings)[1])
                   for i in range(settings.n_scenes)},
    }
    return CbfDataset(
        q=merged["q"], obs=merged["obs"], obs_grad=merged["obs_grad"],
        label=merged["label"], scene_id=merged["scene_id"], source=merged["source"],
        meta=meta,
        obs_perturbed=merged.get("obs_perturbed"),
    )


def collect_dataset(robot_name: str, settings: CollectSettings, out_path: str | os.PathLike,
                    *, executor: ExecutorSettings | None = None,
                    progress: bool = True,
                    robot_options: Mapping | None = None) -> CbfDataset:
    """Collect, merge and save a dataset; resumable through ``<out_path>.shards/``.

    Every scene is one task of the executor; its arrays come back to this process, which
    writes them atomically as ``scene_NNNNN.npz``. A rerun skips the scenes whose shard reads
    back complete (a damaged one is collected again), and the merge concatenates the scenes in
    index order, so the dataset does not depend on the backend, the workers or interruptions.
    The shard folder is locked (``cbfinc.lock``) while the run writes there.

    Args:
        robot_name: a registered robot (``panda``, ``magician``) or a ``.urdf`` path.
        settings: what to collect.
        out_path: the ``.npz`` dataset file to write (format ``cbfinc.cbfdata`` v1).
        executor: backend and workers (default: a local pool of 2).
        progress: show a progress bar.
        robot_options: keyword arguments of :func:`cbfinc.robots.load_robot` (a URDF's
            ``srdf=``), given to every worker too.

    Returns:
        The merged dataset (also written to ``out_path``).

    Raises:
        OutputLockedError: another live run is writing into the shard folder.
        InvalidInputError: the shard folder holds another collection, or ``out_path`` is a
            folder or a device, or the samples are degenerate (:func:`label_share_problem`):
            then nothing is written (``out_path`` is left as it was) and the shard folder is
            removed, so that a rerun after a fix does not reuse the useless shards.
        RobotModelError: a URDF robot collides with itself at its default configuration.
    """
    options = dict(robot_options or {})
    robot = load_robot(robot_name, **options)
    if is_urdf_path(robot_name):  # every sample would be unsafe: refused before any work
        check_default_configuration(robot)
    # refused before anything is made: a device or folder at --out would fail the final
    # write only after every scene was collected into the shard folder
    out_path = files.check_writable_target(out_path, "out")
    shard_dir = out_path.with_name(out_path.name + ".shards")
    shard_dir.mkdir(parents=True, exist_ok=True)
    with folder_lock(shard_dir):
        _check_manifest(shard_dir, robot_name, settings, options)
        parts: dict[int, dict] = {}
        for i in range(settings.n_scenes):
            path = _shard_path(shard_dir, i)
            if path.exists():
                arrays = _read_shard(path, i, settings)
                if arrays is not None:
                    parts[i] = arrays
        todo = [i for i in range(settings.n_scenes) if i not in parts]

        def sink(i: int, arrays: dict) -> None:
            _save_shard(_shard_path(shard_dir, i), arrays)
            parts[i] = arrays

        job = Job(_collect_one, _init_collect, (robot_name, settings, options),
                  desc=f"collect {robot_name}")
        run_job(job, todo, sink, executor, progress=progress, total=settings.n_scenes,
                initial=len(parts))

        ordered = [parts[i] for i in range(settings.n_scenes)]
        merged = {k: np.concatenate([p[k] for p in ordered]) for k in ordered[0]}
        # checked before the final write, so a useless dataset never replaces a good file
        degenerate = label_share_problem(merged["label"])
        if degenerate is None:
            ds = _merged_dataset(robot, settings, merged)
            ds.save(out_path)
    if degenerate is not None:
        # the lock is released: the folder (lock file included) goes, so that a rerun after a
        # fix (an SRDF, a scene) collects afresh instead of reusing these shards
        shutil.rmtree(shard_dir, ignore_errors=True)
        raise InvalidInputError(f"collect: {degenerate}; nothing was written to {out_path}")
    return ds
