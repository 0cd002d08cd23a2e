"""The typed profile of a robot folder: everything the project knows about one arm.

A robot folder holds ``profile.json`` (``cbfinc.robot_profile``, docs/formats.md) beside the
URDF, the SRDF and the arm's trained models. :func:`load_profile` reads it into one
:class:`RobotProfile` with typed fields and checks every value's range, so a bad folder is one
clear :class:`~cbfinc.errors.FileFormatError` before any work. Version 1 is what ``cbfinc robot
setup`` writes (the URDF's joints, the tool frame, floor exemptions, LiDAR mounts, planner
defaults); version 2 adds the optional sections of a benchmark robot (locked joints, the
problem-set split, shipped models, scene-family parameters, the hCBF link groups, the viewer
camera, the demo problem). A section a version-1 file lacks takes the default listed in
:data:`DEFAULTS`.

The Panda, the Magician and the MotionBenchMaker Panda are shipped as folders under
``cbfinc/robots/folders/<name>/`` (:func:`shipped_profile`); their URDFs stay where they
were (``package://`` in ``example-robot-data``, or a file of ``cbfinc/robots/data``), named by
the profile. Paths in a profile are relative to its folder.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.files import read_json
from cbfinc.robots.profile_fields import (
    DEFAULTS,
    Reader,
    extras_fields,
    joints_fields,
    planner_fields,
    problem_sets_fields,
    viewer_fields,
)

#: Format name and the versions :func:`load_profile` reads.
PROFILE_FORMAT = "cbfinc.robot_profile"
PROFILE_VERSIONS = (1, 2)
#: The profile's file name inside a robot folder.
PROFILE_FILE = "profile.json"
#: The folder of the shipped robot folders, and their names (in listing order).
FOLDERS_DIR = Path(__file__).resolve().parent / "folders"
SHIPPED_ROBOTS: tuple[str, ...] = ("panda", "magician", "mbm-panda")


@dataclass(frozen=True, eq=False)
class RobotProfile:
    """One arm's profile (every length in metres, angle in radians, time in seconds); compared
    and hashed by identity (its mappings are read-only views).

    Attributes:
        name: the robot's name (rows, checkpoints and problem sets record it).
        folder: the robot folder (absolute).
        version: the file's schema version.
        urdf, srdf: the URDF and SRDF, relative to ``folder`` or ``package://PKG/...`` (the
            installed packages' share folders); srdf None: none.
        joint_names: (n,) the planned joints, in order.
        lower, upper: (n,) joint limits [rad or m] as the URDF gives them.
        velocity: (n,) velocity bounds u_max [rad/s or m/s], > 0.
        acceleration: (n,) acceleration bounds [rad/s² or m/s²], > 0, or None.
        locked_joints: URDF joints held fixed [rad or m] and removed from q.
        floor_exempt_links: links never checked against the floor.
        tool_link, tool_offset: the tool point: a frame and its (3,) offset in it [m].
        lidar_links: the links the arm's LiDARs are mounted on.
        max_explored: RRT's node limit (> 0).
        cbf_alpha, cbf_penalty: the CBF-QP's α (> 0) and slack price (> 0).
        goal_tolerance: the goal region's radius [rad] (> 0).
        robust_steer: the ``scbf-rrt-robust`` variant, one of :data:`ROBUST_STEERS`.
        effort_thresholds: (E1, E2) of the easy / hard split [collision checks], 0 < E1 <= E2,
            or None (no benchmark split).
        bitstar_max_checks: BIT*'s check budget when grading candidates (>= E2), or None.
        problem_dir: the folder of the robot's problem sets (``<name>_<set>.npz``), or None.
        problem_seed: the base seed the problem sets were made with (``cbfinc robot train``
            records it), or None.
        models: trained files by artefact name (paths relative to ``folder``).
        scene_families: scene-family name -> its parameter ranges for this arm (lists read as
            tuples).
        not_fitting: scene-family name -> why the arm does not fit it.
        hcbf_links: the hand-crafted CBF's ellipsoid name -> links it bounds, or None.
        replay_target, replay_distance: the replay page's camera target [m] and distance [m].
        live_target: the live viewer's camera target [m].
        slice_joints: the two joints (0-based) ``bench slices`` sweeps by default.
        demo_problem: the controller demo's tuning-problem index.
    """

    name: str
    folder: Path
    version: int
    urdf: str
    srdf: str | None
    joint_names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...] | None
    locked_joints: Mapping[str, float]
    floor_exempt_links: tuple[str, ...]
    tool_link: str
    tool_offset: tuple[float, float, float]
    lidar_links: tuple[str, ...]
    max_explored: int
    cbf_alpha: float
    cbf_penalty: float
    goal_tolerance: float
    robust_steer: str
    effort_thresholds: tuple[int, int] | None
    bitstar_max_checks: int | None
    problem_dir: str | None
    problem_seed: int | None = None
    models: Mapping[str, str] = field(default_factory=dict)
    scene_families: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    not_fitting: Mapping[str, str] = field(default_factory=dict)
    hcbf_links: Mapping[str, tuple[str, ...]] | None = None
    replay_target: tuple[float, float, float] = DEFAULTS["replay_target"]
    replay_distance: float = DEFAULTS["replay_distance"]
    live_target: tuple[float, float, float] = DEFAULTS["live_target"]
    slice_joints: tuple[int, int] = DEFAULTS["slice_joints"]
    demo_problem: int = DEFAULTS["demo_problem"]

    @property
    def robot(self) -> str:
        """The robot's name (the benchmark profiles' older field name)."""
        return self.name

    def resolve(self, ref: str) -> Path:
        """The file a profile path names: ``package://PKG/...`` in the installed packages'
        share folders, else relative to :attr:`folder`.

        Raises:
            FileFormatError: a ``package://`` file that is not installed.
        """
        if ref.startswith("package://"):
            from cbfinc.robots.robot import _package_share_dirs

            rest = ref[len("package://"):]
            for share in _package_share_dirs():
                if (Path(share) / rest).is_file():
                    return Path(share) / rest
            raise FileFormatError(f"{self.folder / PROFILE_FILE}: {ref} is not installed "
                                  f"(install the package {rest.split('/')[0]!r})")
        return (self.folder / ref).resolve()

    def model_path(self, artefact: str) -> Path:
        """The trained file of ``artefact`` (it may not exist yet: train it).

        Raises:
            InvalidInputError: the profile lists no such artefact.
        """
        if artefact not in self.models:
            raise InvalidInputError(
                f"artefact: must be one of {', '.join(self.models) or '(none listed)'} for "
                f"robot {self.name}, got {artefact!r}")
        return (self.folder / self.models[artefact]).resolve()

    def problem_set_path(self, set_name: str) -> Path:
        """Where the problem set ``set_name`` (``easy``, ``hard``, a family) of this arm lives.

        Raises:
            InvalidInputError: the profile names no problem folder.
        """
        if self.problem_dir is None:
            raise InvalidInputError(f"robot {self.name}: its profile names no problem-set "
                                    "folder (problem_sets.folder)")
        return (self.folder / self.problem_dir / f"{self.name}_{set_name}.npz").resolve()


def parse_profile(obj: Any, folder: Path, where: Path | None = None) -> RobotProfile:
    """A decoded ``profile.json`` of the robot folder ``folder`` -> its :class:`RobotProfile`
    (``where``: the file named in messages, default ``folder/profile.json``).

    Raises:
        FileFormatError: a wrong format or version, a missing field or a value out of range
            (the message names the file and the field).
    """
    r = Reader(folder / PROFILE_FILE if where is None else where)
    if not isinstance(obj, dict) or obj.get("format") != PROFILE_FORMAT:
        raise FileFormatError(f"{r.where}: not a {PROFILE_FORMAT} file")
    v = obj.get("version")
    if type(v) is not int or v not in PROFILE_VERSIONS:
        raise FileFormatError(f"{r.where}: version must be one of "
                              f"{', '.join(map(str, PROFILE_VERSIONS))}, got {v!r}")
    for key in ("name", "urdf", "srdf", "joints", "tool_frame", "floor_exempt_links",
                "lidar_mounts", "planner"):
        if key not in obj:
            raise r.fail(key, "is missing")
    joints = joints_fields(r, obj)
    tool = r.obj(obj["tool_frame"], "tool_frame")
    mounts = r.obj(obj["lidar_mounts"], "lidar_mounts")
    srdf = obj["srdf"]
    offset = r.numbers(tool.get("offset", [0.0, 0.0, 0.0]), "tool_frame.offset", 3)
    return RobotProfile(
        name=r.string(obj["name"], "name"), folder=folder, version=v,
        urdf=r.relpath(obj["urdf"], "urdf"),
        srdf=None if srdf is None else r.relpath(srdf, "srdf"),
        **joints,
        floor_exempt_links=r.strings(obj["floor_exempt_links"], "floor_exempt_links"),
        tool_link=r.string(tool.get("link"), "tool_frame.link"),
        tool_offset=(offset[0], offset[1], offset[2]),
        lidar_links=r.strings(mounts.get("links"), "lidar_mounts.links"),
        **planner_fields(r, obj), **problem_sets_fields(r, obj), **viewer_fields(r, obj),
        **extras_fields(r, obj, len(joints["joint_names"])),
    )


def is_robot_folder(value: object) -> bool:
    """Whether ``value`` names a folder (a robot folder, or a folder that should be one). A
    shipped robot's bare name is that robot even where a folder of that name exists in the
    current folder (write ``./panda`` for the folder)."""
    if isinstance(value, str) and value.lower() in SHIPPED_ROBOTS:
        return False
    return isinstance(value, (str, os.PathLike)) and os.path.isdir(value)


def load_profile(folder: str | os.PathLike) -> RobotProfile:
    """The profile of the robot folder ``folder``.

    Raises:
        FileFormatError: ``folder`` holds no ``profile.json``, or a bad one.
    """
    d = Path(folder).absolute()
    if not (d / PROFILE_FILE).is_file():
        raise FileFormatError(f"{d}: not a robot folder (no {PROFILE_FILE}; make one with "
                              "`cbfinc robot setup ARM.urdf`)")
    return parse_profile(read_json(d / PROFILE_FILE, "profile"), d)


@cache
def shipped_profile(name: str) -> RobotProfile:
    """The profile of the shipped robot ``name`` (one of :data:`SHIPPED_ROBOTS`).

    Raises:
        InvalidInputError: no shipped robot of that name.
    """
    if name not in SHIPPED_ROBOTS:
        raise InvalidInputError(f"robot: must be one of {', '.join(SHIPPED_ROBOTS)}, got "
                                f"{name!r}")
    return load_profile(FOLDERS_DIR / name)


#: Profiles of the robot folders loaded in this process, by robot name (the shipped ones are
#: read on demand): a command that loads ``--robot FOLDER`` registers it here, so that every
#: part that asks for the profile of "the robot called X" finds it.
_LOADED: dict[str, RobotProfile] = {}
#: The environment variable that carries the registered folders (os.pathsep-separated) into
#: the worker processes a command spawns, which look robots up by name.
FOLDERS_ENV = "CBFINC_ROBOT_FOLDERS"


def register_profile(profile: RobotProfile) -> RobotProfile:
    """Make ``profile`` the one :func:`profile_of` returns for its robot name, in this process
    and in the processes it starts (:data:`FOLDERS_ENV`).

    Raises:
        InvalidInputError: the name is a shipped robot's (its folder is not that robot's) or
            another folder's of this process.
    """
    name = profile.name
    if name in SHIPPED_ROBOTS:
        if profile.folder.resolve() != (FOLDERS_DIR / name).resolve():
            raise InvalidInputError(
                f"robot folder {profile.folder}: its name {name!r} is a shipped robot's; give "
                "it another name in profile.json")
        return profile
    old = _LOADED.get(name)
    if old is not None and old.folder.resolve() != profile.folder.resolve():
        raise InvalidInputError(f"robot folder {profile.folder}: robot {name!r} was already "
                                f"loaded from {old.folder}; give it another name")
    _LOADED[name] = profile
    folders = [f for f in os.environ.get(FOLDERS_ENV, "").split(os.pathsep) if f]
    if str(profile.folder) not in folders:
        os.environ[FOLDERS_ENV] = os.pathsep.join([*folders, str(profile.folder)])
    return profile


def _inherited(name: str) -> RobotProfile | None:
    """The profile of ``name`` among the folders a parent process registered, or None."""
    for folder in os.environ.get(FOLDERS_ENV, "").split(os.pathsep):
        if folder and (Path(folder) / PROFILE_FILE).is_file():
            profile = load_profile(folder)
            if profile.name == name:
                return register_profile(profile)
    return None


def registered_names() -> tuple[str, ...]:
    """The names of the robot folders registered in this process or its parent, sorted."""
    for folder in os.environ.get(FOLDERS_ENV, "").split(os.pathsep):
        if folder and (Path(folder) / PROFILE_FILE).is_file():
            p = load_profile(folder)
            if p.name not in _LOADED:
                register_profile(p)
    return tuple(sorted(_LOADED))


def profile_of(robot: Any) -> RobotProfile | None:
    """The profile of ``robot`` (a name or a Robot): a shipped robot's, a loaded folder's, or
    None (a robot loaded from a bare URDF)."""
    name = robot if isinstance(robot, str) else getattr(robot, "name", None)
    if name in SHIPPED_ROBOTS:
        return shipped_profile(name)
    if not isinstance(name, str):
        return None
    return _LOADED.get(name) or _inherited(name)


# ------------------------------------------------------------------------- the robot itself
def robot_keywords(profile: RobotProfile) -> dict[str, Any]:
    """The keyword arguments of :meth:`cbfinc.robots.Robot.from_urdf` that ``profile`` sets:
    the name, locked joints, floor exemptions, velocity and acceleration bounds."""
    return {"name": profile.name, "locked_joints": dict(profile.locked_joints),
            "floor_exempt_links": profile.floor_exempt_links, "u_max": profile.velocity,
            "a_max": profile.acceleration}


def _check_joints(profile: RobotProfile, robot: Any) -> None:
    """Refuse a profile whose joints are not the loaded URDF's (names, order, limits)."""
    where = profile.folder / PROFILE_FILE
    if tuple(robot.joint_names) != profile.joint_names:
        raise FileFormatError(f"{where}: joints: {list(profile.joint_names)} are not the "
                              f"URDF's planned joints {list(robot.joint_names)}")
    for i, (lo, hi) in enumerate(zip(profile.lower, profile.upper, strict=True)):
        if abs(lo - robot.lower[i]) > 1e-9 or abs(hi - robot.upper[i]) > 1e-9:
            raise FileFormatError(
                f"{where}: joints[{i}]: limits [{lo}, {hi}] differ from the URDF's "
                f"[{robot.lower[i]}, {robot.upper[i]}] (the URDF is the reference; edit it)")


def robot_from_profile(profile: RobotProfile, **kwargs: Any):
    """Load the robot of ``profile`` from its URDF and SRDF (``kwargs``: more arguments of
    :meth:`~cbfinc.robots.Robot.from_urdf`, e.g. ``package_dirs=``), checked against the
    profile's joints.

    Raises:
        RobotModelError: the URDF or SRDF cannot be loaded.
        FileFormatError: the profile's joints are not the URDF's.
    """
    from cbfinc.robots.robot import Robot

    srdf = None if profile.srdf is None else profile.resolve(profile.srdf)
    robot = Robot.from_urdf(profile.resolve(profile.urdf), srdf, **robot_keywords(profile),
                            **kwargs)
    _check_joints(profile, robot)
    return robot
