"""BIT* demonstrations for behaviour cloning (the sIL baseline): problems, paths, (o, a) pairs.

Problem i is drawn from ``np.random.default_rng([seed, i])`` only: its training scene
(:func:`~cbfinc.scene.training_scene`, the paper's 4 boxes), then a collision-free start and a
collision-free goal, each uniform over the joint-limit box (at most ``max_draws`` draws each;
some Magician training scenes cover the whole arm and yield no problem), then BIT*'s seed.
BIT* (:func:`~cbfinc.planning.bitstar.solve_bitstar`, batch 50, 0.03 rad resolution, the
authors' settings) solves it; a path that fails the dense re-check is dropped like an unsolved
problem. The goals are uniform collision-free configurations, often far and behind boxes: the
role of the random samples an RRT steer is sent toward.

A path becomes observation-action pairs at the controller rate (``control_dt``, 30 Hz; the
simulation is q̇ = u): the path timed at the velocity bounds
(:func:`~cbfinc.planning.trajectory.timed_polyline`) is sampled every ``control_dt`` and the action
at ``q_k = p(k dt)`` is the velocity that reaches the path point one control step ahead,
``u_k = (p((k + 1) dt) − q_k) / dt`` (within the bounds by construction: the timed path never
exceeds them); the last step lands on the goal, and the goal itself is one more sample with u = 0.
Behaviour cloning drifts off the demonstrated states at run time, so every path state also
gives ``perturbations`` states ``q̃ = q_k + ε`` (ε ~ N(0, ``perturbation_std``² I), kept only if
within the limits and collision-free) labelled with the velocity toward the same point one step
ahead, ``(p((k + 1) dt) − q̃) / dt`` scaled down into the box (direction kept): a correction back
onto the path (as in DART-style noise injection).

Every sample stores q, q_goal, d(q), ∂d/∂q (the state observation of sCBF-INF) and u. The scenes
are not stored: scene i is the first draw of problem i's generator, so :func:`demo_scene` rebuilds
it from the set's seed (the oIL baseline rebuilds its point clouds from them). Problems run
on the executor (:mod:`cbfinc.infra.executor`), one task per problem; the result does not
depend on the backend or the worker count.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import array, count, in_range
from cbfinc._checks import seed as check_seed
from cbfinc.control.dynamics import SimulationSettings
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.infra.executor import ExecutorSettings, Job, run_job
from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
from cbfinc.planning.trajectory import timed_polyline
from cbfinc.robots import load_robot
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene, training_scene

FORMAT = "cbfinc.ildata"
VERSION = 1
#: ``source`` of a sample: a state of the demonstrated path (the goal included), or a
#: perturbed copy of one.
SOURCE_PATH, SOURCE_PERTURBED = 0, 1
#: Largest perturbation standard deviation [rad].
MAX_PERTURBATION_STD = 0.5
#: The arrays of a dataset file and their dtypes (``meta`` is the JSON string).
ARRAYS: dict[str, np.dtype] = {
    "q": np.dtype(np.float64), "q_goal": np.dtype(np.float64), "obs": np.dtype(np.float64),
    "obs_grad": np.dtype(np.float64), "u": np.dtype(np.float64),
    "scene_id": np.dtype(np.int32), "source": np.dtype(np.int8),
}


@dataclass(frozen=True)
class DemoSettings:
    """Settings of :func:`make_demos`.

    Attributes:
        n_problems: problems drawn (one training scene each).
        seed: base seed, in [0, 2**63 - 1].
        max_draws: draws allowed for a collision-free start, and again for the goal.
        max_checks: BIT*'s validity-check budget per problem (the profiles' E2 is 6000 for
            the Panda, 3000 for the Magician).
        time_limit: BIT*'s wall-clock safety limit per problem [s].
        perturbations: perturbed copies per path state (0: the path states only).
        perturbation_std: standard deviation of each joint's perturbation [rad], in [0, 0.5].
        control_dt: the controller step the path is sampled at [s].
    """

    n_problems: int = 2000
    seed: int = 0
    max_draws: int = 200
    max_checks: int = 6000
    time_limit: float = 10.0
    perturbations: int = 1
    perturbation_std: float = 0.03
    control_dt: float = SimulationSettings().control_dt

    def __post_init__(self) -> None:
        for name in ("n_problems", "max_draws", "max_checks"):
            count(getattr(self, name), name)
        count(self.perturbations, "perturbations", minimum=0)
        in_range(self.perturbation_std, "perturbation_std", 0.0, MAX_PERTURBATION_STD,
                 suffix=" rad")
        in_range(self.time_limit, "time_limit", 0.0, 3600.0, low_open=True, suffix=" s")
        in_range(self.control_dt, "control_dt", 0.0, 1.0, low_open=True, suffix=" s")
        check_seed(self.seed)


@dataclass(frozen=True)
class DemoDataset:
    """Observation-action pairs of BIT* demonstrations (format ``cbfinc.ildata`` v1).

    Attributes:
        q: (N, n) configurations [rad].
        q_goal: (N, n) the demonstration's goal [rad].
        obs: (N,) signed distance d(q) to the scene [m].
        obs_grad: (N, n) ∂d/∂q [m/rad].
        u: (N, n) the expert's action [rad/s], |u_i| <= u_max_i.
        scene_id: (N,) the problem (and scene) index the sample comes from.
        source: (N,) :data:`SOURCE_PATH` or :data:`SOURCE_PERTURBED`.
        meta: JSON metadata: ``format``, ``version``, ``robot``, ``n_dof``, ``u_max``,
            ``settings`` (:class:`DemoSettings`), ``command``, ``n_problems``, ``n_solved``,
            ``n_skipped`` (no free start/goal), ``n_samples``, ``wall_time`` [s].
    """

    q: np.ndarray
    q_goal: np.ndarray
    obs: np.ndarray
    obs_grad: np.ndarray
    u: np.ndarray
    scene_id: np.ndarray
    source: np.ndarray
    meta: dict[str, Any]

    def __post_init__(self) -> None:
        n = self.q.shape[1] if self.q.ndim == 2 else -1
        for name, dtype in ARRAYS.items():
            arr = getattr(self, name)
            if not isinstance(arr, np.ndarray) or arr.dtype != dtype:
                raise InvalidInputError(f"{name}: must be a {dtype} array")
            want = (len(self.q), n) if name in ("q", "q_goal", "obs_grad", "u") else \
                (len(self.q),)
            if arr.shape != want or (arr.dtype.kind == "f" and not np.all(np.isfinite(arr))):
                raise InvalidInputError(f"{name}: must be finite of shape {want}, got "
                                        f"{arr.shape}")
        if not isinstance(self.meta.get("robot"), str) or self.meta.get("n_dof") != n:
            raise InvalidInputError(f"meta: must name the robot and n_dof = {n}")
        u_max = array(self.meta.get("u_max", ()), "meta['u_max']", 1)  # a text is refused
        if u_max.shape != (n,) or np.any(np.abs(self.u) > u_max * (1 + 1e-9)):
            raise InvalidInputError("u: must be within meta['u_max'] joint by joint")

    def __len__(self) -> int:
        return len(self.q)

    def scenes(self) -> dict[int, Scene]:
        """Every sample's training scene by ``scene_id`` (:func:`demo_scene` of the set's
        seed)."""
        seed = self.meta.get("settings", {}).get("seed")
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise InvalidInputError("meta: must record settings.seed to rebuild the scenes")
        return {int(i): demo_scene(seed, int(i)) for i in np.unique(self.scene_id)}

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the dataset to ``path`` atomically (a partial file is never left)."""
        arrays = {name: getattr(self, name) for name in ARRAYS}
        arrays["meta"] = np.array(json.dumps(self.meta, sort_keys=True))
        with files.atomic_output(path, name="demonstration set") as fh:
            np.savez(fh, **arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DemoDataset:
        """Read a dataset written by :meth:`save` (no pickle; headers checked first).

        Raises:
            FileFormatError: unreadable, arrays missing, extra or of other dtypes or shapes,
                or metadata that is not ``cbfinc.ildata`` v1.
        """
        where = f"demonstration set {path}"
        raw = files.read_npz(path, "demonstration set")
        if set(raw) != {*ARRAYS, "meta"}:
            raise FileFormatError(f"{where}: must hold arrays {sorted({*ARRAYS, 'meta'})}, got "
                                  f"{sorted(raw)}")
        meta_raw = raw.pop("meta")
        if meta_raw.ndim != 0 or meta_raw.dtype.kind != "U":
            raise FileFormatError(f"{where}: array 'meta' must be a 0-d unicode string")
        meta = files.parse_json_meta(str(meta_raw[()]), where=f"{where}: 'meta'", fmt=FORMAT,
                                     version=VERSION)
        try:
            return cls(meta=meta, **raw)
        except InvalidInputError as exc:
            raise FileFormatError(f"{where}: {exc}") from None


def path_samples(traj_states: np.ndarray, u_max: np.ndarray, control_dt: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The path's states at the control rate and the actions that track it (module docstring).

    Args:
        traj_states: (K, n) waypoints [rad], K >= 2, ending at the goal.
        u_max: (n,) velocity bounds [rad/s].
        control_dt: control step [s].
    Returns:
        ``(Q, U, ahead)``: (M, n) states [rad] (the last one the goal), (M, n) actions [rad/s]
        (the last one zero) and (M, n) the path point one step ahead of each state (the goal
        for the last two) [rad].
    """
    traj = timed_polyline(traj_states, u_max)
    end = float(traj.times[-1])
    k = int(np.ceil(end / control_dt - 1e-9))
    times = np.minimum(np.arange(k + 1) * control_dt, end)
    Q = traj.at(times)
    ahead = traj.at(np.minimum(times + control_dt, end))
    U = (ahead - Q) / control_dt
    U[-1] = 0.0
    return Q, np.clip(U, -u_max, u_max), ahead


def scale_into_box(u: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """(m, n) commands [rad/s] each scaled down (direction kept) to satisfy |u_i| <= u_max_i."""
    excess = np.max(np.abs(u) / u_max, axis=-1, keepdims=True)
    return u / np.maximum(excess, 1.0)


def _free_configuration(robot: Robot, world: CollisionWorld, rng: np.random.Generator,
                        max_draws: int) -> np.ndarray | None:
    for _ in range(max_draws):
        q = robot.sample_uniform(rng)
        if not world.in_collision(q):
            return q
    return None


def demo_scene(seed: int, index: int) -> Scene:
    """The training scene of problem ``index`` of a set drawn with ``seed`` (the first draw of
    ``np.random.default_rng([seed, index])``, as in :func:`demo_problem`)."""
    return training_scene(np.random.default_rng([seed, index]))


def demo_problem(robot: Robot, index: int, settings: DemoSettings) -> dict[str, Any]:
    """Problem ``index``'s samples (module docstring).

    Returns:
        ``{"status": "solved" | "unsolved" | "skipped", "arrays": {name: array} | None}``.
    """
    rng = np.random.default_rng([settings.seed, index])
    world = CollisionWorld(robot, training_scene(rng))  # = demo_scene(settings.seed, index)
    start = _free_configuration(robot, world, rng, settings.max_draws)
    goal = None if start is None else _free_configuration(robot, world, rng, settings.max_draws)
    if start is None or goal is None:
        return {"status": "skipped", "arrays": None}
    bit = BitStarSettings(max_checks=settings.max_checks, time_limit=settings.time_limit,
                          seed=int(rng.integers(2**31 - 1)))
    result = solve_bitstar(robot, world, start, goal, bit)
    if not result.success or not result.dense_valid or result.path is None:
        return {"status": "unsolved", "arrays": None}
    Q, U, ahead = path_samples(result.path.states, robot.u_max, settings.control_dt)
    source = [np.full(len(Q), SOURCE_PATH, dtype=np.int8)]
    states, actions = [Q], [U]
    for _ in range(settings.perturbations):
        noisy = Q + rng.normal(0.0, settings.perturbation_std, Q.shape)
        keep = np.array([robot.within_limits(q) and not world.in_collision(q) for q in noisy],
                        dtype=bool)
        states.append(noisy[keep])
        actions.append(scale_into_box((ahead[keep] - noisy[keep]) / settings.control_dt,
                                      robot.u_max))
        source.append(np.full(int(keep.sum()), SOURCE_PERTURBED, dtype=np.int8))
    q = np.concatenate(states)
    clearances = [world.clearance(x) for x in q]
    arrays = {
        "q": q, "q_goal": np.tile(goal, (len(q), 1)),
        "obs": np.array([c.distance for c in clearances], dtype=np.float64),
        "obs_grad": np.array([c.grad_q for c in clearances], dtype=np.float64).reshape(q.shape),
        "u": np.concatenate(actions), "scene_id": np.full(len(q), index, dtype=np.int32),
        "source": np.concatenate(source),
    }
    return {"status": "solved", "arrays": arrays}


# Per-worker robot and settings (set by _init_demos, read by _demo_one).
_WORKER: dict[str, Any] = {}


def _init_demos(robot_name: str, settings: DemoSettings) -> None:
    _WORKER.update(robot=load_robot(robot_name), settings=settings)


def _demo_one(index: int) -> dict[str, Any]:
    return demo_problem(_WORKER["robot"], index, _WORKER["settings"])


def make_demos(robot_name: str, settings: DemoSettings, out_path: str | os.PathLike[str], *,
               executor: ExecutorSettings | None = None, progress: bool = True,
               command: str | None = None) -> DemoDataset:
    """Solve ``settings.n_problems`` problems with BIT* and save their samples to ``out_path``.

    Args:
        robot_name: a registered robot (``panda``, ``magician``).
        settings: what to draw and how to sample the paths.
        out_path: the ``.npz`` file to write (``cbfinc.ildata`` v1); checked writable first.
        executor: backend and workers (default: a local pool of 2).
        progress: show a progress bar.
        command: the command line that made the set, recorded in the metadata.

    Raises:
        InvalidInputError: an unknown robot, an unwritable target, or no problem solved.
    """
    robot = load_robot(robot_name)
    out_path = files.check_writable_target(files.as_path(out_path, "out"), "out")
    t0 = time.perf_counter()
    records: dict[int, dict[str, Any]] = {}
    job = Job(_demo_one, _init_demos, (robot_name, settings), desc=f"demos {robot_name}")
    run_job(job, range(settings.n_problems), records.__setitem__, executor, progress=progress,
            total=settings.n_problems)
    solved = [records[i]["arrays"] for i in range(settings.n_problems)
              if records[i]["status"] == "solved"]
    if not solved:
        raise InvalidInputError(f"n_problems: none of the {settings.n_problems} problems was "
                                "solved by BIT*; draw more")
    merged = {name: np.concatenate([a[name] for a in solved]) for name in ARRAYS}
    statuses = [records[i]["status"] for i in range(settings.n_problems)]
    meta = {
        "format": FORMAT, "version": VERSION, "robot": robot.name, "n_dof": robot.n_dof,
        "u_max": robot.u_max.tolist(), "settings": asdict(settings), "command": command,
        "n_problems": settings.n_problems, "n_solved": statuses.count("solved"),
        "n_skipped": statuses.count("skipped"), "n_samples": int(len(merged["q"])),
        "wall_time": time.perf_counter() - t0,
    }
    ds = DemoDataset(meta=meta, **merged)
    ds.save(out_path)
    return ds
