"""Planning problems and problem sets, and the ``cbfinc.problems`` v1 file format.

A :class:`Problem` is a robot name, a static scene, a start and a goal, graded by the BIT* expert
(``effort``: validity checks until BIT*'s first solution, see :mod:`cbfinc.planning.bitstar`).
A :class:`ProblemSet` is a list of problems of one robot and one difficulty, plus metadata.

File format (docs/formats.md, "Problem sets (cbfinc.problems v1)"): one compressed ``.npz`` per
set, written atomically by :func:`save_problem_set`, read without pickle by
:func:`cbfinc.files.read_npz` (array headers checked before any allocation) and fully validated
by :func:`load_problem_set`, scene limits included. :func:`shipped_problem_set` loads the sets
shipped as package data (``cbfinc/data/problems/{robot}_{difficulty}.npz``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import is_integer
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.npz_schema import check_arrays
from cbfinc.scene.box import MAX_COORDINATE, MAX_HALF_EXTENT, MAX_SPEED, Box
from cbfinc.scene.families import FAMILIES
from cbfinc.scene.scene import MAX_BOXES, Scene

FORMAT = "cbfinc.problems"
VERSION = 1
#: The random sets, split by BIT* effort.
DIFFICULTIES = ("easy", "hard")
#: Every set name a problem (its ``difficulty`` field), a file and the command line accept: the
#: random sets, then per structured family (:mod:`cbfinc.scene.families`) its test set and its
#: tuning set ``<family>-tune``. The one list every command validates set names against.
SET_NAMES = DIFFICULTIES + tuple(n for f in FAMILIES for n in (f, f"{f}-tune"))


def check_set_name(name: object, what: str = "difficulty") -> str:
    """``name`` if it is one of :data:`SET_NAMES`, else one clear :class:`InvalidInputError`."""
    if not isinstance(name, str) or name not in SET_NAMES:
        raise InvalidInputError(
            f"{what}: must be a problem set: easy, hard, a family ({', '.join(FAMILIES)}) or "
            f"a family's tuning set (<family>-tune), got {name!r}"
        )
    return name

#: Arrays of a v1 file: name -> (dtype kind, shape with "P", "n", "K" symbols).
ARRAYS: dict[str, tuple[str, tuple[str | int, ...]]] = {
    "problem_id": ("U", ("P",)),
    "start": ("f", ("P", "n")),
    "goal": ("f", ("P", "n")),
    "effort": ("i", ("P",)),
    "seed": ("i", ("P",)),
    "box_center": ("f", ("P", "K", 3)),
    "box_half": ("f", ("P", "K", 3)),
    "box_quat_wxyz": ("f", ("P", "K", 4)),
    "box_velocity": ("f", ("P", "K", 3)),
    "meta": ("U", ()),
}

_QUAT_TOL = 1e-6


def _readonly_vector(value: Any, name: str) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise InvalidInputError(f"{name}: must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name}: must be finite, got {arr.tolist()}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class Problem:
    """One planning problem, graded by the BIT* expert.

    Attributes:
        robot: robot name (``"panda"``, ``"magician"``), as accepted by
            :func:`cbfinc.robots.load_robot`.
        scene: the static scene.
        start, goal: (n,) configurations [rad], read-only.
        problem_id: unique name within a set (e.g. ``panda-hard-000123``, ``panda-shelf-000007``).
        effort: BIT* validity checks until its first solution (>= 0).
        difficulty: the set: ``"easy"``, ``"hard"``, a family (``"shelf"``...) or its tuning
            set (``"shelf-tune"``); one of :data:`SET_NAMES`.
        seed: the seed every random draw of this problem came from.
    """

    robot: str
    scene: Scene
    start: np.ndarray
    goal: np.ndarray
    problem_id: str
    effort: int
    difficulty: str
    seed: int

    def __post_init__(self) -> None:
        if not isinstance(self.robot, str) or not self.robot:
            raise InvalidInputError(f"robot: must be a non-empty string, got {self.robot!r}")
        if not isinstance(self.scene, Scene):
            raise InvalidInputError(f"scene: must be a Scene, got {type(self.scene).__name__}")
        start = _readonly_vector(self.start, "start")
        goal = _readonly_vector(self.goal, "goal")
        if start.shape != goal.shape:
            raise InvalidInputError(
                f"goal: shape {goal.shape} differs from the start's {start.shape}"
            )
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        if not isinstance(self.problem_id, str) or not self.problem_id:
            raise InvalidInputError(
                f"problem_id: must be a non-empty string, got {self.problem_id!r}"
            )
        for name in ("effort", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
                raise InvalidInputError(f"{name}: must be an integer >= 0, got {v!r}")
            object.__setattr__(self, name, int(v))
        check_set_name(self.difficulty)

    @property
    def n_dof(self) -> int:
        """Number of joints n."""
        return int(self.start.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Problem):
            return NotImplemented
        return (
            self.robot == other.robot
            and self.scene == other.scene
            and np.array_equal(self.start, other.start)
            and np.array_equal(self.goal, other.goal)
            and self.problem_id == other.problem_id
            and self.effort == other.effort
            and self.difficulty == other.difficulty
            and self.seed == other.seed
        )

    def __hash__(self) -> int:
        return hash((self.robot, self.problem_id, self.seed, self.start.tobytes()))


@dataclass(frozen=True)
class ProblemSet:
    """Problems of one robot and one difficulty, with the metadata of how they were made.

    Attributes:
        problems: the problems, in order (stored as a tuple).
        meta: JSON-compatible metadata (thresholds, generator settings, counts, command...).
    """

    problems: tuple[Problem, ...]
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        problems = tuple(self.problems)
        for i, p in enumerate(problems):
            if not isinstance(p, Problem):
                raise InvalidInputError(f"problems[{i}]: must be a Problem, got {type(p).__name__}")
        if problems:
            first = problems[0]
            for i, p in enumerate(problems):
                if p.robot != first.robot:
                    raise InvalidInputError(
                        f"problems[{i}].robot: {p.robot!r} differs from {first.robot!r}"
                    )
                if p.difficulty != first.difficulty:
                    raise InvalidInputError(
                        f"problems[{i}].difficulty: {p.difficulty!r} differs from "
                        f"{first.difficulty!r}"
                    )
                if p.n_dof != first.n_dof:
                    raise InvalidInputError(
                        f"problems[{i}].start: {p.n_dof} joints, the set has {first.n_dof}"
                    )
            ids = [p.problem_id for p in problems]
            if len(set(ids)) != len(ids):
                raise InvalidInputError("problems: problem_id values must be unique")
        if not isinstance(self.meta, Mapping):
            raise InvalidInputError(f"meta: must be a mapping, got {type(self.meta).__name__}")
        try:
            # strict JSON (no NaN): the file reader refuses what the writer must not write
            meta = json.loads(json.dumps(dict(self.meta), allow_nan=False))
        except (TypeError, ValueError, RecursionError) as exc:
            raise InvalidInputError(f"meta: must be strict JSON ({exc})") from None
        object.__setattr__(self, "problems", problems)
        object.__setattr__(self, "meta", meta)

    def __len__(self) -> int:
        return len(self.problems)

    def __iter__(self) -> Iterator[Problem]:
        return iter(self.problems)

    def __getitem__(self, i: int) -> Problem:
        return self.problems[i]

    @property
    def robot(self) -> str | None:
        """The robot name (from the problems, else the metadata)."""
        return self.problems[0].robot if self.problems else self.meta.get("robot")

    @property
    def difficulty(self) -> str | None:
        """``"easy"`` or ``"hard"`` (from the problems, else the metadata)."""
        return self.problems[0].difficulty if self.problems else self.meta.get("difficulty")


# ---------------------------------------------------------------------------------------- write
def _to_arrays(ps: ProblemSet) -> dict[str, np.ndarray]:
    if not ps.problems:
        raise InvalidInputError("problems: a problem set file needs at least one problem")
    P = len(ps.problems)
    K = len(ps.problems[0].scene.boxes)
    floor = ps.problems[0].scene.floor
    for i, p in enumerate(ps.problems):
        if p.scene.shapes:  # the arrays below hold boxes; a primitive would be dropped
            raise InvalidInputError(f"problems[{i}].scene: a problem set file holds boxes only; "
                                    "save a scene with cylinders, spheres or capsules with "
                                    "cbfinc.scene.save_scene")
        if len(p.scene.boxes) != K:
            raise InvalidInputError(
                f"problems[{i}].scene: {len(p.scene.boxes)} boxes; every scene of a set file "
                f"must have the same number of boxes ({K})"
            )
        if p.scene.floor != floor:
            raise InvalidInputError(
                f"problems[{i}].scene.floor: every scene of a set file must have floor={floor}"
            )
    quat = np.zeros((P, K, 4))
    for i, p in enumerate(ps.problems):
        for k, b in enumerate(p.scene.boxes):
            quat[i, k] = b.quat_wxyz
    meta = dict(ps.meta)
    meta.update(format=FORMAT, version=VERSION, robot=ps.robot, difficulty=ps.difficulty,
                n_dof=ps.problems[0].n_dof, floor=floor)
    return {
        "problem_id": np.array([p.problem_id for p in ps.problems], dtype=str),
        "start": np.stack([p.start for p in ps.problems]).astype(np.float64),
        "goal": np.stack([p.goal for p in ps.problems]).astype(np.float64),
        "effort": np.array([p.effort for p in ps.problems], dtype=np.int64),
        "seed": np.array([p.seed for p in ps.problems], dtype=np.int64),
        "box_center": np.array([p.scene.centers for p in ps.problems], dtype=np.float64)
        .reshape(P, K, 3),
        "box_half": np.array([p.scene.half_extents for p in ps.problems], dtype=np.float64)
        .reshape(P, K, 3),
        "box_quat_wxyz": quat,
        "box_velocity": np.array([p.scene.velocities for p in ps.problems], dtype=np.float64)
        .reshape(P, K, 3),
        "meta": np.array(json.dumps(meta, sort_keys=True)),
    }


def save_problem_set(ps: ProblemSet, path: str | os.PathLike[str]) -> Path:
    """Write ``ps`` to ``path`` (a ``.npz``) atomically; return the path.

    Every scene must hold the same number of boxes and the same floor flag. The metadata keys
    ``format``, ``version``, ``robot``, ``difficulty``, ``n_dof`` and ``floor`` are set here.
    A target that exists and is not a regular file is refused (:func:`cbfinc.files.atomic_output`).
    """
    arrays: dict[str, Any] = _to_arrays(ps)  # Any: numpy's stubs would bind a value to allow_pickle
    with files.atomic_output(path, name="problem set") as fh:
        np.savez_compressed(fh, **arrays)
    return Path(path)


# ----------------------------------------------------------------------------------------- read
def _fail(path: Any, what: str, message: str) -> FileFormatError:
    return FileFormatError(f"{path}: {what}: {message}")


def _parse_meta(path: Any, raw: np.ndarray) -> dict[str, Any]:
    meta = files.parse_json_meta(str(raw[()]), where=f"{path}: array 'meta'", fmt=FORMAT,
                                 version=VERSION)
    if not isinstance(meta.get("robot"), str) or not meta["robot"]:
        raise _fail(path, "meta.robot", f"must be a non-empty string, got {meta.get('robot')!r}")
    if meta.get("difficulty") not in SET_NAMES:
        raise _fail(path, "meta.difficulty",
                    f"must be one of {', '.join(SET_NAMES)}, got {meta.get('difficulty')!r}")
    if not isinstance(meta.get("floor"), bool):
        raise _fail(path, "meta.floor", f"must be true or false, got {meta.get('floor')!r}")
    return meta


def _from_arrays(path: Any, arrays: Mapping[str, np.ndarray],
                 only: int | None = None) -> ProblemSet:
    """Validate the arrays of a file and build its problems (``only``: just that index, the
    rest of the file validated all the same; building all 1000 scenes takes ~1 s)."""
    dims = check_arrays(path, arrays, ARRAYS)
    meta = _parse_meta(path, arrays["meta"])
    if not is_integer(meta.get("n_dof")) or meta["n_dof"] != dims["n"]:
        raise _fail(path, "meta.n_dof", f"must be the arrays' joint count {dims['n']}, got "
                                        f"{meta.get('n_dof')!r}")
    if dims["P"] == 0:
        raise _fail(path, "array 'start'", "holds no problems")
    for name in ("effort", "seed"):
        if np.any(arrays[name] < 0):
            raise _fail(path, f"array '{name}'", "holds a negative value")
    if np.any(arrays["box_half"] <= 0):
        raise _fail(path, "array 'box_half'", "holds a half-extent <= 0")
    _check_scene_limits(path, arrays, dims["K"])
    with np.errstate(over="ignore"):  # an overflowing norm (inf) is refused below
        qn = np.linalg.norm(arrays["box_quat_wxyz"], axis=-1)
    if np.any(np.abs(qn - 1.0) > _QUAT_TOL):
        raise _fail(path, "array 'box_quat_wxyz'", "holds a quaternion that is not of unit norm")
    ids = arrays["problem_id"].tolist()
    if len(set(ids)) != len(ids) or any(not s for s in ids):
        raise _fail(path, "array 'problem_id'", "values must be unique and non-empty")

    robot, difficulty, floor = meta["robot"], meta["difficulty"], meta["floor"]
    problems = []
    if only is not None and not 0 <= only < dims["P"]:
        raise InvalidInputError(f"index: {path} holds {dims['P']} problems (0..{dims['P'] - 1}), "
                                f"got {only}")
    for i in range(dims["P"]) if only is None else (only,):
        boxes = tuple(
            Box.from_quat(arrays["box_center"][i, k], arrays["box_half"][i, k],
                          arrays["box_quat_wxyz"][i, k], arrays["box_velocity"][i, k])
            for k in range(dims["K"])
        )
        problems.append(Problem(
            robot=robot, scene=Scene(boxes, floor=floor), start=arrays["start"][i],
            goal=arrays["goal"][i], problem_id=str(ids[i]), effort=int(arrays["effort"][i]),
            difficulty=difficulty, seed=int(arrays["seed"][i]),
        ))
    return ProblemSet(tuple(problems), meta)


def _check_scene_limits(path: Any, arrays: Mapping[str, np.ndarray], n_boxes: int) -> None:
    """The scene limits of :class:`Box` and :class:`Scene`, on whole arrays (one message)."""
    if n_boxes > MAX_BOXES:
        raise _fail(path, "array 'box_center'",
                    f"must hold at most {MAX_BOXES} boxes per scene, got {n_boxes}")
    speed = np.linalg.norm(arrays["box_velocity"], axis=-1)
    checks = [  # (array, the value held to the limit, the limit, the rule)
        ("box_center", arrays["box_center"], np.abs(arrays["box_center"]), MAX_COORDINATE,
         f"coordinates must be in [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}] m"),
        ("box_half", arrays["box_half"], arrays["box_half"], MAX_HALF_EXTENT,
         f"half-extents must be <= {MAX_HALF_EXTENT:g} m"),
        ("box_velocity", speed, speed, MAX_SPEED, f"speeds must be <= {MAX_SPEED:g} m/s"),
    ]
    for name, values, measure, limit, rule in checks:
        over = np.argwhere(measure > limit)
        if over.size:
            index = tuple(over[0].tolist())
            raise _fail(path, f"array '{name}'",
                        f"{rule}, got {float(values[index]):g} at index {list(index)}")


def load_problem_set(path: str | os.PathLike[str]) -> ProblemSet:
    """Read and validate a ``cbfinc.problems`` v1 file.

    Raises:
        FileFormatError: the file is missing, not a regular file, not an ``.npz``, over the
            size limits, or breaks a rule of the format; the message names the file and the
            offending array or metadata field.
    """
    return _from_arrays(path, files.read_npz(path, "problem set"))


def shipped_problem_set_path(robot: str, difficulty: str) -> resources.abc.Traversable:
    """Where the shipped set of ``robot`` and ``difficulty`` lives: in the package data, or
    for a robot folder loaded in this process in the problem folder its profile names."""
    from cbfinc.robots.robot_profile import SHIPPED_ROBOTS, profile_of

    check_set_name(difficulty)
    profile = profile_of(robot) if isinstance(robot, str) else None
    if profile is not None and robot not in SHIPPED_ROBOTS and profile.problem_dir is not None:
        return profile.problem_set_path(difficulty)
    if not isinstance(robot, str) or not robot.isidentifier():
        raise InvalidInputError(f"robot: must be a robot name, got {robot!r}")
    return resources.files("cbfinc") / "data" / "problems" / f"{robot}_{difficulty}.npz"


def shipped_problem_set(robot: str, difficulty: str) -> ProblemSet:
    """The problem set shipped with cbfinc for ``robot`` (``"panda"``, ``"magician"``) and
    ``difficulty`` (``"easy"``, ``"hard"``).

    Raises:
        InvalidInputError: an unknown difficulty.
        FileFormatError: no such set is shipped, or it is malformed.
    """
    ref = shipped_problem_set_path(robot, difficulty)
    if not ref.is_file():
        if difficulty in DIFFICULTIES:
            from cbfinc.robots.robot_profile import SHIPPED_ROBOTS

            out = "src/cbfinc/data/problems" if robot in SHIPPED_ROBOTS else Path(str(ref)).parent
            raise FileFormatError(
                f"no shipped problem set for robot {robot!r}, difficulty {difficulty!r} "
                f"({ref}); generate it with: cbfinc problems generate "
                f"--robot {robot} --out {out}"
            )
        from cbfinc.scene.families import FAMILY_PARAMS, NOT_FITTING

        family, tune = difficulty.removesuffix("-tune"), difficulty.endswith("-tune")
        if robot not in FAMILY_PARAMS[family]:
            why = NOT_FITTING.get((family, robot))
            raise FileFormatError(
                f"no {family} problems for robot {robot!r}: the family is made for "
                f"{', '.join(FAMILY_PARAMS[family])}" + (f" ({why})" if why else ""))
        raise FileFormatError(
            f"no shipped problem set {difficulty!r} for robot {robot!r} ({ref}); generate it "
            f"with: cbfinc problems generate --robot {robot} --family {family}"
            + (" --tune" if tune else "") + " --out src/cbfinc/data/problems"
        )
    with resources.as_file(ref) as p:
        return load_problem_set(p)


def shipped_problem(robot: str, difficulty: str, index: int) -> Problem:
    """Problem ``index`` of the shipped set of ``robot`` and ``difficulty``: the whole file is
    validated as by :func:`shipped_problem_set`, but only that one problem is built.

    Raises:
        InvalidInputError: an unknown difficulty, or ``index`` outside the set.
        FileFormatError: no such set is shipped, or it is malformed.
    """
    ref = shipped_problem_set_path(robot, difficulty)
    if not ref.is_file():
        shipped_problem_set(robot, difficulty)  # raises the message naming the generator
    with resources.as_file(ref) as p:
        return _from_arrays(p, files.read_npz(p, "problem set"), only=index).problems[0]
