"""MotionBenchMaker (MBM) problems: the importer of MBM's JSON and the shipped Panda set.

MBM (Chamzas et al., RA-L 2022) in the JSON of KavrakiLab/vamp's ``resources/panda/``
(Apache-2.0): ``{"robot", "joints": [names], "problems": {FAMILY: [problem, ...]}}``, a problem
with ``start``, ``goals`` (a list), ``valid``, ``index`` and the obstacles ``box``
(``half_extents``), ``cylinder`` (``radius``, ``length``: the full height along the local z
axis), ``sphere`` (``radius``), each with ``position`` [m] and ``orientation_quat_xyzw``
(scalar **last**; the project's quaternions are scalar first). MBM has no floor plane: the
robot's base and the tables are boxes. Cylinders and spheres stay exact primitives.

The 350 development problems (the first 50 of each of the 7 Panda families) are shipped as
``cbfinc/data/mbm_panda/problems_dev.json`` (see its ``PROVENANCE.md``); the other 50 per
family are MBM's test half and are not shipped.
"""

from __future__ import annotations

import hashlib
import os
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import CbfincError, FileFormatError
from cbfinc.experiments.scene_problems import SceneProblem, SceneProblemSet
from cbfinc.scene import Box, Cylinder, Primitive, Scene, Sphere

#: The robot MBM's Panda problems were generated for (:mod:`cbfinc.robots.mbm_panda`).
MBM_ROBOT = "mbm-panda"
#: MBM's obstacle lists and the fields each obstacle has besides its pose.
_OBSTACLE_FIELDS = {"box": ("half_extents",), "cylinder": ("radius", "length"),
                    "sphere": ("radius",)}
_PROBLEM_KEYS = ("start", "goals", "valid", "index", "box", "cylinder", "sphere")

#: VAMP's figures for the MBM Panda problems (README of the shared benchmark folder): its MBM
#: evaluation script, RRT-Connect and its path simplification, all 700 problems (both halves),
#: on a 2-core AMD EPYC like this project's machine, the robot as its sphere decomposition.
#: family -> (solved, problems, median planning time [s], p95 [s]).
VAMP_REFERENCE: dict[str, tuple[int, int, float, float]] = {
    "bookshelf_small": (100, 100, 73e-6, 567e-6),
    "bookshelf_tall": (100, 100, 60e-6, 271e-6),
    "bookshelf_thin": (100, 100, 83e-6, 275e-6),
    "box": (100, 100, 142e-6, 330e-6),
    "cage": (100, 100, 582e-6, 2132e-6),
    "table_pick": (99, 99, 43e-6, 104e-6),
    "table_under_pick": (100, 100, 80e-6, 171e-6),
    "all": (699, 699, 97e-6, 1188e-6),
}
#: Where :data:`VAMP_REFERENCE` comes from, in words.
VAMP_REFERENCE_NOTE = ("VAMP (SIMD sphere checks, compiled RRT-Connect + simplification), all "
                       "700 MBM Panda problems, valid ones only, 2-core AMD EPYC, Python 3.11")


def shipped_mbm_path() -> Path:
    """The shipped MBM Panda development problems (``problems_dev.json``)."""
    return Path(str(resources.files("cbfinc") / "data" / "mbm_panda" / "problems_dev.json"))


def _xyzw_to_wxyz(q: list[float]) -> list[float]:
    return [q[3], q[0], q[1], q[2]]


def _fields(obj: Any, where: str, required: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(obj, dict):
        raise FileFormatError(f"{where}: must be a JSON object, got {type(obj).__name__}")
    missing = [k for k in required if k not in obj]
    if missing:
        raise FileFormatError(f"{where}: misses {', '.join(missing)}")
    return obj


def _numbers(value: Any, where: str, n: int | None = None) -> list[float]:
    if (not isinstance(value, list) or (n is not None and len(value) != n)
            or not all(files.finite_number(x) for x in value)):
        size = "" if n is None else f"{n} "
        raise FileFormatError(f"{where}: must be {size}finite numbers, got {str(value)[:80]}")
    return [float(x) for x in value]


def _number(value: Any, where: str) -> float:
    if not files.finite_number(value):
        raise FileFormatError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def _obstacle(kind: str, obj: Any, where: str) -> Box | Primitive:
    """One MBM obstacle as the project's exact solid."""
    d = _fields(obj, where, ("position", "orientation_quat_xyzw", *_OBSTACLE_FIELDS[kind]))
    center = _numbers(d["position"], f"{where}.position", 3)
    quat = _xyzw_to_wxyz(_numbers(d["orientation_quat_xyzw"], f"{where}.orientation_quat_xyzw",
                                  4))
    try:
        if kind == "box":
            return Box.from_quat(center, _numbers(d["half_extents"], f"{where}.half_extents", 3),
                                 quat)
        if kind == "cylinder":
            return Cylinder.from_quat(center, quat, radius=_number(d["radius"], f"{where}.radius"),
                                      length=_number(d["length"], f"{where}.length"))
        return Sphere.from_quat(center, quat, radius=_number(d["radius"], f"{where}.radius"))
    except CbfincError as e:  # a zero quaternion, a size <= 0, a centre beyond ±100 m
        raise FileFormatError(f"{where}: {e}") from None


def mbm_scene(problem: dict[str, Any], where: str = "problem") -> Scene:
    """The scene of one MBM problem: its boxes, then its cylinders and spheres, no floor."""
    boxes: list[Box] = []
    shapes: list[Primitive] = []
    for kind in _OBSTACLE_FIELDS:
        items = problem.get(kind, [])
        if not isinstance(items, list):
            raise FileFormatError(f"{where}.{kind}: must be an array of obstacles")
        for i, obj in enumerate(items):
            solid = _obstacle(kind, obj, f"{where}.{kind}[{i}]")
            if isinstance(solid, Box):
                boxes.append(solid)
            else:
                shapes.append(solid)
    try:
        return Scene(tuple(boxes), floor=False, shapes=tuple(shapes))
    except CbfincError as e:  # more than 256 obstacles of a kind
        raise FileFormatError(f"{where}: {e}") from None


def mbm_problems_from_dict(data: Any, where: str, *, source: dict[str, Any] | None = None
                           ) -> SceneProblemSet:
    """The :class:`SceneProblemSet` of a decoded MBM JSON document, families in file order,
    each problem's id ``<family>-<index>``.

    Raises:
        FileFormatError: ``<where>: <field path>: <problem>``.
    """
    d = _fields(data, where, ("joints", "problems"))
    joints = d["joints"]
    if (not isinstance(joints, list) or not joints
            or not all(isinstance(j, str) and j for j in joints)):
        raise FileFormatError(f"{where}: joints: must be a non-empty array of joint names")
    families = d["problems"]
    if not isinstance(families, dict):
        raise FileFormatError(f"{where}: problems: must be an object of families")
    n = len(joints)
    out = []
    for family, items in families.items():
        if not isinstance(items, list):
            raise FileFormatError(f"{where}: problems.{family}: must be an array of problems")
        for i, obj in enumerate(items):
            at = f"{where}: problems.{family}[{i}]"
            p = _fields(obj, at, _PROBLEM_KEYS)
            index = p["index"]
            if not isinstance(index, int) or isinstance(index, bool) or index < 0:
                raise FileFormatError(f"{at}.index: must be an integer >= 0, got {index!r}")
            if not isinstance(p["valid"], bool):
                raise FileFormatError(f"{at}.valid: must be true or false, got {p['valid']!r}")
            goals = p["goals"]
            if not isinstance(goals, list) or not goals:
                raise FileFormatError(f"{at}.goals: must be a non-empty array of "
                                      "configurations")

            def q(value: Any, what: str, at: str = at) -> np.ndarray:
                a = np.array(_numbers(value, f"{at}.{what}", n))
                a.flags.writeable = False
                return a

            out.append(SceneProblem(
                f"{family}-{index}", family, index, p["valid"], q(p["start"], "start"),
                tuple(q(g, f"goals[{k}]") for k, g in enumerate(goals)), mbm_scene(p, at)))
    ids = [p.problem_id for p in out]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise FileFormatError(f"{where}: problem {dup!r} appears twice (family and index)")
    return SceneProblemSet(MBM_ROBOT, tuple(joints), tuple(out), source or {})


def read_mbm(path: str | os.PathLike | None = None) -> SceneProblemSet:
    """The MBM problems of the JSON file ``path`` (None: the shipped development set).

    The set's ``source`` records the file's name and SHA-256, and MBM's licence and citation.

    Raises:
        FileFormatError: the file cannot be read or is not MBM JSON (naming the field).
    """
    p = shipped_mbm_path() if path is None else files.as_path(path, "MBM file")
    raw = files.read_bytes(p, "MBM file")
    source = {"kind": "mbm", "file": p.name, "sha256": hashlib.sha256(raw).hexdigest(),
              "licence": "Apache-2.0 (KavrakiLab/vamp resources/panda)",
              "cite": "Chamzas et al., MotionBenchMaker, RA-L 2022"}
    return mbm_problems_from_dict(files.loads_json(raw, str(p)), str(p), source=source)


def check_joints(ps: SceneProblemSet, robot: Any) -> None:
    """Refuse a set whose joint names are not ``robot``'s, in order (InvalidInputError)."""
    from cbfinc.errors import InvalidInputError

    if tuple(ps.joints) != tuple(robot.joint_names):
        raise InvalidInputError(f"--robot: the problems' joints {list(ps.joints)} are not robot "
                                f"{robot.name!r}'s {list(robot.joint_names)}")


def posable(ps: SceneProblemSet, robot: Any) -> list[tuple[bool, bool]]:
    """Per problem, whether its start and its first goal are within ``robot``'s joint limits
    and collision-free (scene and self-collision, exact geometry)."""
    from cbfinc.geometry import CollisionWorld

    out = []
    for p in ps:
        world = CollisionWorld(robot, p.scene)
        start_ok, goal_ok = (bool(robot.within_limits(q) and not world.in_collision(q))
                             for q in (p.start, p.goal))
        out.append((start_ok, goal_ok))
    return out
