"""The controller-only problem sets of Fig. 6 (``cbfinc.controller_problems`` v1 files).

A controller-only problem is a 6-box :func:`cbfinc.scene.controller_scene` (static) plus a
start and a goal configuration. Problem i of a set is drawn entirely from
``numpy.random.default_rng([base_seed, i])``, so a problem depends only on its index:

1. draw the scene ``controller_scene(rng, moving=False, n_boxes=6)``;
2. draw the start uniformly within the joint limits until it has scene clearance
   >= ``clearance`` (0.05 m, FACTS' r_thres for problem generation) and no self-collision;
3. draw the goal the same way, also at least ``min_separation`` rad (0.7, Euclidean in joint
   space, FACTS) from the start, so that no goal is reached at the first step (the goal
   tolerance of the benchmark is 0.2 rad);
4. if either has no valid draw within ``max_sample_attempts``, draw a new scene from the same
   generator and start again (a 6-box layout sometimes engulfs the robot, notably the scaled
   Magician; ``scene_draws`` records how many scenes were drawn).

Unlike the planning sets (:mod:`.problem_sets`), no expert grades a problem: the controller-only
evaluation measures how a controller alone trades goal-reaching for safety, and the paper does
not say that its 1000 controller problems were filtered by solvability.

The *moving* variant of problem i (:meth:`ControllerProblem.scene_at`) holds the same boxes at
t = 0, box k moving at ``speed`` (0.03 m/s) along world axis k mod 3, exactly what
``controller_scene(rng, moving=True)`` draws from the same generator state (it draws nothing
extra for the velocities).

Command line (docs/formats.md, docs/results.md)::

    cbfinc problems controller --robot panda --out src/cbfinc/data/controller_problems
"""

from __future__ import annotations

import json
import math
import os
import shlex
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import count, is_integer
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.npz_schema import check_arrays
from cbfinc.scene import Box, Scene

FORMAT = "cbfinc.controller_problems"
VERSION = 1
#: The two scene settings of Fig. 6: (i) static, (ii) boxes moving at constant speed.
SCENE_SETTINGS = ("static", "moving")
_QUAT_TOL = 1e-6


# ------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class ControllerProblemSettings:
    """How the problems of a set are drawn (everything a problem depends on, with its index).

    Attributes:
        robot: robot name for :func:`cbfinc.robots.load_robot`.
        n_boxes: boxes per scene (6 in the paper).
        speed: box speed of the moving variant [m/s] (the authors': 0.03).
        clearance: minimum scene clearance of start and goal at t = 0 [m].
        min_separation: minimum Euclidean joint-space distance from start to goal [rad].
        max_sample_attempts: draws for the start, then the goal, before the scene is redrawn.
        max_scene_draws: scenes drawn for one problem before giving up (InvalidInputError).
        base_seed: problem i draws from ``default_rng([base_seed, i])``.
    """

    robot: str
    n_boxes: int = 6
    speed: float = 0.03
    clearance: float = 0.05
    min_separation: float = 0.7
    max_sample_attempts: int = 200
    max_scene_draws: int = 100
    base_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.robot, str) or not self.robot:
            raise InvalidInputError(f"robot: must be a robot name, got {self.robot!r}")
        for name in ("speed", "clearance", "min_separation"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v)
                                           and v >= 0):
                raise InvalidInputError(f"{name}: must be a finite number >= 0, got {v!r}")
        for name in ("n_boxes", "max_sample_attempts", "max_scene_draws"):
            count(getattr(self, name), name)
        if not is_integer(self.base_seed) or self.base_seed < 0:
            raise InvalidInputError(f"base_seed: must be an integer >= 0, got {self.base_seed!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible form (stored in the file's metadata)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


# ------------------------------------------------------------------------------- problems
@dataclass(frozen=True, eq=False)
class ControllerProblem:
    """One controller-only problem.

    Attributes:
        index: its index in the set (its seed is ``[base_seed, index]``).
        scene: the static scene (the boxes at t = 0).
        start, goal: (n,) configurations [rad], read-only.
        speed: box speed of the moving variant [m/s].
        scene_draws: scenes drawn until a valid start and goal were found (>= 1).
    """

    index: int
    scene: Scene
    start: np.ndarray
    goal: np.ndarray
    speed: float = 0.03
    scene_draws: int = 1
    _moving: list = field(default_factory=list, repr=False)  # the moving scene, built once

    def __post_init__(self) -> None:
        for name in ("start", "goal"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def problem_id(self) -> str:
        """``c{index:06d}`` (unique in a set)."""
        return f"c{self.index:06d}"

    def scene_at(self, setting: str) -> Scene:
        """The scene of a Fig. 6 setting: ``"static"`` (the boxes as stored) or ``"moving"``
        (box k at ``speed`` m/s along world axis k mod 3, the boxes of ``"static"`` at t = 0)."""
        if setting == "static":
            return self.scene
        if setting != "moving":
            raise InvalidInputError(
                f"setting: must be one of {', '.join(SCENE_SETTINGS)}, got {setting!r}")
        if not self._moving:
            self._moving.append(moving_variant(self.scene, self.speed))
        return self._moving[0]


def moving_variant(scene: Scene, speed: float) -> Scene:
    """``scene`` with box k moving at ``speed`` [m/s] along the positive world axis k mod 3
    (x, y, z): the rule of :func:`cbfinc.scene.controller_scene` with ``moving=True``."""
    boxes = []
    for k, b in enumerate(scene.boxes):
        velocity = np.zeros(3)
        velocity[k % 3] = speed
        boxes.append(Box.from_quat(b.center, b.half_extents, b.quat_wxyz, velocity))
    return Scene(tuple(boxes), floor=scene.floor)


def draw_problem(robot, settings: ControllerProblemSettings, index: int) -> ControllerProblem:
    """Draw problem ``index`` (see the module docstring for the procedure).

    Args:
        robot: the loaded :class:`cbfinc.robots.Robot` named ``settings.robot``.
        settings: the set's settings.
        index: problem index, >= 0.

    Raises:
        InvalidInputError: no valid start and goal in ``settings.max_scene_draws`` scenes.
    """
    from cbfinc.experiments.grading import sample_safe  # the planning sets' sampler
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.scene import controller_scene

    rng = np.random.default_rng([int(settings.base_seed), int(index)])
    for draw in range(1, settings.max_scene_draws + 1):
        scene = controller_scene(rng, moving=False, n_boxes=settings.n_boxes,
                                 speed=settings.speed)
        world = CollisionWorld(robot, scene)
        start = sample_safe(robot, world, rng, settings.clearance,
                             settings.max_sample_attempts)
        if start is None:
            continue
        goal = sample_safe(robot, world, rng, settings.clearance,
                            settings.max_sample_attempts, start, settings.min_separation)
        if goal is None:
            continue
        return ControllerProblem(int(index), scene, start, goal, float(settings.speed), draw)
    raise InvalidInputError(
        f"max_scene_draws: {settings.max_scene_draws} scenes gave problem {index} of robot "
        f"{settings.robot!r} no valid start and goal; raise it or lower the clearance")


@dataclass(frozen=True)
class ControllerProblemSet:
    """The problems of one robot, in index order, with the metadata of how they were made.

    Attributes:
        robot: robot name.
        problems: the problems (``problems[i].index == i``).
        meta: JSON-compatible metadata (settings, command, timing...).
    """

    robot: str
    problems: tuple[ControllerProblem, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.problems)

    def __getitem__(self, i: int) -> ControllerProblem:
        return self.problems[i]


def generate_controller_problems(settings: ControllerProblemSettings, n: int = 1000, *,
                                 progress: bool = False, command: str | None = None
                                 ) -> ControllerProblemSet:
    """Draw problems 0 .. n-1 of ``settings.robot`` (in this process: a problem takes
    milliseconds, see docs/results.md for the measured time)."""
    from tqdm import tqdm

    from cbfinc.robots import load_robot

    n = count(n, "n")
    robot = load_robot(settings.robot)
    t0 = time.perf_counter()
    problems = tuple(draw_problem(robot, settings, i)
                     for i in tqdm(range(n), desc=f"{settings.robot} problems",
                                   disable=not progress, dynamic_ncols=True))
    meta = {
        "generator": {"scene": "cbfinc.scene.controller_scene", **settings.to_dict()},
        "wall_time_s": round(time.perf_counter() - t0, 3),
        "command": command or "cbfinc problems controller " + shlex.join(
            ["--robot", settings.robot, "--n", str(n), "--seed", str(settings.base_seed)]),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    return ControllerProblemSet(settings.robot, problems, meta)


# ------------------------------------------------------------------------------- file format
#: Arrays of a v1 file: name -> (dtype kind, shape with "P" problems, "n" joints, "K" boxes).
ARRAYS: dict[str, tuple[str, tuple[str | int, ...]]] = {
    "start": ("f", ("P", "n")),
    "goal": ("f", ("P", "n")),
    "box_center": ("f", ("P", "K", 3)),
    "box_half": ("f", ("P", "K", 3)),
    "box_quat_wxyz": ("f", ("P", "K", 4)),
    "scene_draws": ("i", ("P",)),
    "meta": ("U", ()),
}


def save_controller_problems(ps: ControllerProblemSet, path: str | os.PathLike) -> Path:
    """Write ``ps`` to ``path`` (a compressed ``.npz``) atomically; return the path.

    The static boxes are stored (float64: the problems are exactly those drawn); the moving
    variant is rebuilt from ``meta.speed`` on reading. ``format``, ``version``, ``robot``,
    ``n_dof``, ``n_problems``, ``floor`` and ``speed`` are set in the metadata here.
    """
    if not ps.problems:
        raise InvalidInputError("problems: a controller problem file needs at least one problem")
    first = ps.problems[0]
    for i, p in enumerate(ps.problems):
        if p.index != i:
            raise InvalidInputError(f"problems[{i}].index: must be {i}, got {p.index}")
        if p.scene.shapes:
            raise InvalidInputError(f"problems[{i}].scene: a controller problem file holds "
                                    "boxes only")
        if len(p.scene.boxes) != len(first.scene.boxes) or p.scene.floor != first.scene.floor:
            raise InvalidInputError(f"problems[{i}].scene: every scene of a file must have "
                                    f"{len(first.scene.boxes)} boxes and floor={first.scene.floor}")
        if p.speed != first.speed:
            raise InvalidInputError(f"problems[{i}].speed: must be the set's {first.speed}, "
                                    f"got {p.speed}")
    meta = dict(ps.meta)
    meta.update(format=FORMAT, version=VERSION, robot=ps.robot, n_dof=int(first.start.shape[0]),
                n_problems=len(ps.problems), floor=bool(first.scene.floor),
                speed=float(first.speed))
    arrays: dict[str, Any] = {  # Any: numpy's stubs would bind a value to allow_pickle
        "start": np.stack([p.start for p in ps.problems]),
        "goal": np.stack([p.goal for p in ps.problems]),
        "box_center": np.stack([p.scene.centers for p in ps.problems]),
        "box_half": np.stack([p.scene.half_extents for p in ps.problems]),
        "box_quat_wxyz": np.array([[b.quat_wxyz for b in p.scene.boxes] for p in ps.problems],
                                  dtype=np.float64),
        "scene_draws": np.array([p.scene_draws for p in ps.problems], dtype=np.int64),
        "meta": np.array(json.dumps(meta, sort_keys=True, allow_nan=False)),
    }
    with files.atomic_output(path, name="controller problem set") as fh:
        np.savez_compressed(fh, **arrays)
    return Path(path)


def _fail(path: Any, what: str, message: str) -> FileFormatError:
    return FileFormatError(f"{path}: {what}: {message}")


def load_controller_problems(path: str | os.PathLike) -> ControllerProblemSet:
    """Read and validate a ``cbfinc.controller_problems`` v1 file.

    Raises:
        FileFormatError: missing, unreadable, or breaking a rule of the format (the message
            names the file and the array or metadata field).
    """
    arrays = files.read_npz(path, "controller problem set")
    dims = check_arrays(path, arrays, ARRAYS)
    meta = files.parse_json_meta(str(arrays["meta"][()]), where=f"{path}: array 'meta'",
                                 fmt=FORMAT, version=VERSION)
    robot = meta.get("robot")
    if not isinstance(robot, str) or not robot:
        raise _fail(path, "meta.robot", f"must be a robot name, got {robot!r}")
    if not is_integer(meta.get("n_dof")) or meta["n_dof"] != dims["n"]:
        raise _fail(path, "meta.n_dof", f"must be the arrays' joint count {dims['n']}, got "
                                        f"{meta.get('n_dof')!r}")
    if not isinstance(meta.get("floor"), bool):
        raise _fail(path, "meta.floor", f"must be true or false, got {meta.get('floor')!r}")
    speed = meta.get("speed")
    if not files.finite_number(speed) or speed < 0:
        raise _fail(path, "meta.speed", f"must be a finite number >= 0, got {speed!r}")
    if dims["P"] == 0:
        raise _fail(path, "array 'start'", "must hold at least one problem")
    if np.any(arrays["scene_draws"] < 1):
        raise _fail(path, "array 'scene_draws'", "must be >= 1")
    qn = np.linalg.norm(arrays["box_quat_wxyz"], axis=-1)
    if np.any(np.abs(qn - 1.0) > _QUAT_TOL):
        raise _fail(path, "array 'box_quat_wxyz'", "must hold unit quaternions")
    problems = []
    try:
        for i in range(dims["P"]):
            boxes = tuple(Box.from_quat(arrays["box_center"][i, k], arrays["box_half"][i, k],
                                        arrays["box_quat_wxyz"][i, k])
                          for k in range(dims["K"]))
            problems.append(ControllerProblem(i, Scene(boxes, floor=meta["floor"]),
                                              arrays["start"][i], arrays["goal"][i],
                                              float(speed), int(arrays["scene_draws"][i])))
    except InvalidInputError as exc:  # a box outside the scene limits
        raise _fail(path, f"problem {i}", str(exc)) from None
    return ControllerProblemSet(robot, tuple(problems), meta)


def shipped_controller_problems_path(robot: str) -> resources.abc.Traversable:
    """Where the shipped set of ``robot`` lives in the package data."""
    if not isinstance(robot, str) or not robot.isidentifier():
        raise InvalidInputError(f"robot: must be a robot name, got {robot!r}")
    return resources.files("cbfinc") / "data" / "controller_problems" / f"{robot}.npz"


def load_shipped_controller_problems(robot: str, problem_dir: str | os.PathLike | None = None
                                     ) -> ControllerProblemSet:
    """The controller problem set of ``robot``: shipped, or ``problem_dir``'s ``{robot}.npz``.

    Raises:
        FileFormatError: the set is missing, malformed, or of another robot.
    """
    if problem_dir is None:
        ref = shipped_controller_problems_path(robot)
        if not ref.is_file():
            raise FileFormatError(
                f"no shipped controller problem set for robot {robot!r} ({ref}); generate it "
                f"with: cbfinc problems controller --robot {robot} "
                f"--out src/cbfinc/data/controller_problems")
        with resources.as_file(ref) as p:
            ps = load_controller_problems(p)
        where = f"the shipped {robot} controller set"
    else:
        where = str(Path(problem_dir) / f"{robot}.npz")
        ps = load_controller_problems(where)
    if ps.robot != robot:
        raise FileFormatError(f"{where}: holds {ps.robot} problems, expected {robot}")
    return ps


def controller_set_summary(ps: ControllerProblemSet, path: Path) -> dict[str, Any]:
    """What ``cbfinc problems controller`` prints of a generated set written to ``path`` (one
    JSON line): robot, size, file, wall time [s] and the scenes drawn per problem."""
    draws = [q.scene_draws for q in ps.problems]
    return {"robot": ps.robot, "problems": len(ps), "path": str(path),
            "bytes": path.stat().st_size, "wall_time_s": ps.meta["wall_time_s"],
            "scene_draws_mean": round(float(np.mean(draws)), 3),
            "scene_draws_max": int(max(draws))}
