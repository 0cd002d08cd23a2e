"""Problem folders with one scene file per problem (``cbfinc.scene_problems`` v1).

The ``.npz`` problem sets (:mod:`cbfinc.planning.problem`) hold boxes only, the same number in
every scene, one goal each. Imported benchmarks such as MotionBenchMaker have cylinders and
spheres, a different obstacle count per problem, families and a goal list, so they are written
as a folder (docs/formats.md, "Scene problem folders"):

* ``problems.json``: the robot, its joint names, where the problems came from, and per problem
  its id, family, index, ``valid`` flag, start, goals and the relative path of its scene;
* ``scenes/<id>.json``: the problem's scene, a ``cbfinc.scene`` file (version 1 for boxes only,
  version 2 with cylinders, spheres or capsules), readable by every scene tool.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.scene import Scene, load_scene, save_scene

FORMAT_NAME = "cbfinc.scene_problems"
FORMAT_VERSION = 1
#: The index file of a problem folder.
INDEX_FILE = "problems.json"
#: The folder of the scene files, inside a problem folder.
SCENES_DIR = "scenes"
#: Most problems in one folder (the MBM Panda set has 700 in all).
MAX_PROBLEMS = 100_000
#: A problem id: a file name stem (letters, digits, ``_``, ``-``, ``.``; no leading dot).
_ID = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,127}$")

_TOP_KEYS = ("format", "version", "robot", "joints", "source", "problems")
_PROBLEM_KEYS = ("id", "family", "index", "valid", "start", "goals", "scene")


@dataclass(frozen=True, eq=False)
class SceneProblem:
    """One planning problem with its own scene.

    Attributes:
        problem_id: unique id within its set, also its scene file's stem (e.g. ``cage-7``).
        family: the problem's family (e.g. ``bookshelf_small``).
        index: its index within the family, as the source numbers it (MBM: from 1).
        valid: whether the source considers the problem well posed.
        start: (n,) start configuration [rad], read-only.
        goals: the goal configurations, each (n,) [rad], read-only; at least one. The
            planners of :mod:`cbfinc.experiments.mbm_bench` plan to the first.
        scene: the obstacles (static).
    """

    problem_id: str
    family: str
    index: int
    valid: bool
    start: np.ndarray
    goals: tuple[np.ndarray, ...]
    scene: Scene

    @property
    def goal(self) -> np.ndarray:
        """The first goal (n,) [rad]."""
        return self.goals[0]


@dataclass(frozen=True, eq=False)
class SceneProblemSet:
    """The problems of one robot, in order.

    Attributes:
        robot: the robot name for :func:`cbfinc.robots.load_robot` (e.g. ``mbm-panda``).
        joints: the n joint names the configurations are given in.
        problems: the problems, in file order.
        source: where they came from (a JSON object: e.g. the source file and its licence).
    """

    robot: str
    joints: tuple[str, ...]
    problems: tuple[SceneProblem, ...]
    source: Mapping[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.problems)

    def __iter__(self) -> Iterator[SceneProblem]:
        return iter(self.problems)

    def __getitem__(self, i: int) -> SceneProblem:
        return self.problems[i]

    @property
    def families(self) -> tuple[str, ...]:
        """The family names, in order of first appearance."""
        return tuple(dict.fromkeys(p.family for p in self.problems))

    def select(self, families: Sequence[str] | None = None, per_family: int | None = None
               ) -> SceneProblemSet:
        """The problems of ``families`` (None: all), the first ``per_family`` of each (None:
        all), in file order.

        Raises:
            InvalidInputError: a family that is not in the set.
        """
        known = self.families
        wanted = known if families is None else tuple(families)
        unknown = [f for f in wanted if f not in known]
        if unknown:
            raise InvalidInputError(f"families: must be some of {', '.join(known)}, got "
                                    f"{', '.join(unknown)}")
        taken: dict[str, int] = {}
        out = []
        for p in self.problems:
            if p.family in wanted and (per_family is None or taken.get(p.family, 0) < per_family):
                taken[p.family] = taken.get(p.family, 0) + 1
                out.append(p)
        return SceneProblemSet(self.robot, self.joints, tuple(out), self.source)


def check_problem_set(ps: SceneProblemSet) -> None:
    """Refuse a set whose ids are not unique file stems, or whose configurations do not have
    one finite value per joint (InvalidInputError naming the problem)."""
    n = len(ps.joints)
    seen: set[str] = set()
    for p in ps.problems:
        if not isinstance(p.problem_id, str) or not _ID.match(p.problem_id):
            raise InvalidInputError(f"problem id {p.problem_id!r}: must be letters, digits, "
                                    "'_', '-' or '.' (a file name)")
        if p.problem_id in seen:
            raise InvalidInputError(f"problem id {p.problem_id!r}: is repeated")
        seen.add(p.problem_id)
        for what, q in (("start", p.start), *((f"goals[{k}]", g) for k, g in enumerate(p.goals))):
            if q.shape != (n,) or not np.all(np.isfinite(q)):
                raise InvalidInputError(f"problem {p.problem_id}: {what} must be {n} finite "
                                        f"joint values, got {np.ravel(q).tolist()}")
        if not p.goals:
            raise InvalidInputError(f"problem {p.problem_id}: needs at least one goal")


def save_scene_problems(ps: SceneProblemSet, out_dir: str | os.PathLike) -> Path:
    """Write ``ps`` as a problem folder: ``out_dir/problems.json`` and one scene file per
    problem under ``out_dir/scenes/``; return the index file's path.

    Numbers are written at ``repr`` precision, so :func:`load_scene_problems` returns the same
    values bit for bit. The folder must be new or empty (nothing of the user's is replaced).

    Raises:
        InvalidInputError: ``out_dir`` is not a new or empty folder, or a problem breaks
            :func:`check_problem_set`.
    """
    check_problem_set(ps)
    out = files.check_output_folder(out_dir, "--out")
    if out.is_dir() and any(out.iterdir()):
        raise InvalidInputError(f"--out: must be a new or empty folder, got {out}, which holds "
                                "files")
    files.ensure_folder(out / SCENES_DIR, "--out")
    entries = []
    for p in ps.problems:
        rel = f"{SCENES_DIR}/{p.problem_id}.json"
        save_scene(p.scene, out / rel)
        entries.append({"id": p.problem_id, "family": p.family, "index": int(p.index),
                        "valid": bool(p.valid), "start": [float(x) for x in p.start],
                        "goals": [[float(x) for x in g] for g in p.goals], "scene": rel})
    index = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "robot": ps.robot,
             "joints": list(ps.joints), "source": dict(ps.source), "problems": entries}
    return files.write_json(out / INDEX_FILE, index, name="--out")


# ------------------------------------------------------------------------------------ reading
def _fail(where: str, message: str) -> FileFormatError:
    return FileFormatError(f"{where}: {message}")


def _keys(obj: Any, where: str, keys: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(obj, dict):
        raise _fail(where, f"must be a JSON object, got {type(obj).__name__}")
    missing = [k for k in keys if k not in obj]
    unknown = [k for k in obj if k not in keys]
    if missing or unknown:
        raise _fail(where, f"must have exactly the keys {', '.join(keys)}; "
                           f"missing {missing}, unknown {unknown}")
    return obj


def _joint_vector(value: Any, where: str, n: int) -> np.ndarray:
    if (not isinstance(value, list) or len(value) != n
            or not all(files.finite_number(x) for x in value)):
        raise _fail(where, f"must be {n} finite numbers, got {str(value)[:80]}")
    q = np.array(value, dtype=float)
    q.flags.writeable = False
    return q


def _scene_path(root: Path, rel: Any, where: str) -> Path:
    """``root/rel``, for a relative path that stays inside ``root``."""
    if not isinstance(rel, str) or not rel or Path(rel).is_absolute() or ".." in Path(rel).parts:
        raise _fail(where, f"must be a relative path inside the folder, got {rel!r}")
    return root / rel


def _problem(obj: Any, where: str, root: Path, n: int) -> SceneProblem:
    d = _keys(obj, where, _PROBLEM_KEYS)
    pid = d["id"]
    if not isinstance(pid, str) or not _ID.match(pid):
        raise _fail(f"{where}.id", f"must be letters, digits, '_', '-' or '.', got {pid!r}")
    if not isinstance(d["family"], str) or not d["family"]:
        raise _fail(f"{where}.family", f"must be a non-empty string, got {d['family']!r}")
    if not isinstance(d["index"], int) or isinstance(d["index"], bool) or d["index"] < 0:
        raise _fail(f"{where}.index", f"must be an integer >= 0, got {d['index']!r}")
    if not isinstance(d["valid"], bool):
        raise _fail(f"{where}.valid", f"must be true or false, got {d['valid']!r}")
    goals = d["goals"]
    if not isinstance(goals, list) or not goals:
        raise _fail(f"{where}.goals", "must be a non-empty array of configurations")
    scene = load_scene(_scene_path(root, d["scene"], f"{where}.scene"))
    return SceneProblem(pid, d["family"], d["index"], d["valid"],
                        _joint_vector(d["start"], f"{where}.start", n),
                        tuple(_joint_vector(g, f"{where}.goals[{k}]", n)
                              for k, g in enumerate(goals)), scene)


def load_scene_problems(path: str | os.PathLike) -> SceneProblemSet:
    """Read a problem folder (``path`` is the folder or its ``problems.json``).

    Raises:
        FileFormatError: the index or a scene file cannot be read or breaks the format; the
            message names the file and the field (e.g. ``…/problems.json: problems[3].start:
            must be 7 finite numbers, got …``).
    """
    p = files.as_path(path, "problems")
    index = p / INDEX_FILE if p.is_dir() else p
    data = files.read_json(index, "problem folder index")
    where = str(index)
    d = _keys(data, where, _TOP_KEYS)
    if d["format"] != FORMAT_NAME:
        raise _fail(f"{where}: format", f"must be {FORMAT_NAME!r}, got {d['format']!r}")
    if type(d["version"]) is not int or d["version"] != FORMAT_VERSION:
        raise _fail(f"{where}: version", f"must be {FORMAT_VERSION}, got {d['version']!r}")
    if not isinstance(d["robot"], str) or not d["robot"]:
        raise _fail(f"{where}: robot", f"must be a robot name, got {d['robot']!r}")
    joints = d["joints"]
    if (not isinstance(joints, list) or not joints
            or not all(isinstance(j, str) and j for j in joints)):
        raise _fail(f"{where}: joints", "must be a non-empty array of joint names")
    if not isinstance(d["source"], dict):
        raise _fail(f"{where}: source", "must be a JSON object")
    problems = d["problems"]
    if not isinstance(problems, list) or len(problems) > MAX_PROBLEMS:
        raise _fail(f"{where}: problems", f"must be an array of at most {MAX_PROBLEMS} "
                                          "problems")
    out = tuple(_problem(obj, f"{where}: problems[{i}]", index.parent, len(joints))
                for i, obj in enumerate(problems))
    ids = [q.problem_id for q in out]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise _fail(f"{where}: problems", f"id {dup!r} is repeated")
    return SceneProblemSet(d["robot"], tuple(joints), out, d["source"])
