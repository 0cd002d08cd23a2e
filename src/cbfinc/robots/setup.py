"""``cbfinc robot setup``: a robot folder (URDF, SRDF, profile) from a user's URDF.

What :func:`setup_robot` chooses, and why:

- **Self-collision matrix**, the way MoveIt's setup assistant computes it: pairs of links with
  collision geometry are disabled as ``Adjacent`` (rigidly joined through fixed joints, or
  joined by one joint, links without geometry in between being skipped as MoveIt does),
  ``Always`` (in contact in at least :data:`ALWAYS_FRACTION` = 95 % of the sampled
  configurations: MoveIt's ``min_collision_fraction``) or ``Never`` (in contact in none of the
  samples: 10,000 uniform samples in the joint limits by default, MoveIt's default density).
  Pairs an SRDF already disables are read first and kept with their reason, and not sampled.
  Contact is coal's exact test on the convex collision bodies that :class:`Robot` checks
  (``coal.collide``, after an exact bounding-sphere cull), so the matrix is about the same
  shapes the planners see.
- **Floor exemptions**: the links whose height no motion changes (the URDF's root, every link
  joined to it by fixed joints, links turned only about vertical axes), as :class:`Robot`
  itself decides for every command: they are never checked against the floor.
- **Tool frame**: the last link of the chain (the deepest leaf of the URDF's tree, by joints
  from the root; on a tie one fixed to its parent, a frame like ``tool0`` rather than a
  finger, then the one written last) unless named.
- **LiDAR mounts**: two moving links of the chain from the root to the tool frame, the ones
  whose frame origins are nearest to 50 % and 85 % of the chain's length (the sum of the joint
  origin offsets): one on the forearm, which sees the obstacles around the elbow, one on the
  wrist, which sees what the hand approaches; measured by length rather than by joint count
  because wrists gather several joints in a few centimetres (the UR5's last three).

The folder holds ``robot.urdf`` (mesh references rewritten to the copies in ``meshes/``),
``robot.srdf`` (the computed ``<disable_collisions>``, plus any other element of the given
SRDF) and ``profile.json`` (``cbfinc.robot_profile`` v1, docs/formats.md). It is built in a
hidden sibling folder and renamed into place, so an error leaves nothing half-written.

This module is the command; its parts live beside it and their names are re-exported here:
the URDF tree and the default choices in :mod:`cbfinc.robots.urdf_tree`, the matrix and its
SRDF in :mod:`cbfinc.robots.collision_matrix`, the profile in :mod:`cbfinc.robots.profile`,
the folder's files in :mod:`cbfinc.robots.robot_folder`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cbfinc.errors import InvalidInputError, RobotModelError
from cbfinc.files import as_path, read_text
from cbfinc.robots.collision_matrix import (
    ALWAYS_FRACTION,
    DEFAULT_SAMPLES,
    CollisionMatrix,
    colliding_pairs,
    collision_matrix,
    find_srdf,
    read_srdf,
    srdf_text,
)
from cbfinc.robots.collision_pairs import check_srdf_links
from cbfinc.robots.profile import (
    PLANNER_DEFAULTS,
    PROFILE_FORMAT,
    PROFILE_VERSION,
    profile_dict,
    read_profile,
)
from cbfinc.robots.robot import Robot
from cbfinc.robots.robot_folder import (
    MESH_DIR,
    PROFILE_NAME,
    SRDF_NAME,
    URDF_NAME,
    check_out_dir,
    write_robot_folder,
)
from cbfinc.robots.urdf_tree import (
    MOUNT_FRACTIONS,
    UrdfJoint,
    UrdfTree,
    adjacent_pairs,
    default_mounts,
    default_tool,
    parse_urdf_tree,
    rigid_groups,
)

# the names this module has always offered; their code lives in the modules above
__all__ = [
    "ALWAYS_FRACTION", "DEFAULT_SAMPLES", "MESH_DIR", "MOUNT_FRACTIONS", "PLANNER_DEFAULTS",
    "PROFILE_FORMAT", "PROFILE_NAME", "PROFILE_VERSION", "SRDF_NAME", "URDF_NAME",
    "CollisionMatrix", "SetupResult", "UrdfJoint", "UrdfTree", "adjacent_pairs",
    "colliding_pairs", "collision_matrix", "default_mounts", "default_tool", "find_srdf",
    "parse_urdf_tree", "profile_dict", "read_profile", "read_srdf", "report", "rigid_groups",
    "setup_robot", "srdf_text",
]

# ------------------------------------------------------------------------------ the command
@dataclass(frozen=True)
class SetupResult:
    """What :func:`setup_robot` chose and wrote (see :func:`report`)."""

    name: str
    out: Path
    urdf: Path
    srdf_in: Path | None
    n_links: int
    n_joints: int
    n_dof: int
    matrix: CollisionMatrix
    tool: str
    tool_named: bool
    floor_exempt: tuple[str, ...]
    mounts: tuple[str, ...]
    mounts_named: bool
    meshes_copied: int
    meshes_missing: tuple[str, ...]
    notes: tuple[str, ...] = field(default=())


def _check_link(name: str, tree: UrdfTree, what: str) -> str:
    if name not in tree.links:
        raise InvalidInputError(f"{what}: {name!r} is not a link of robot '{tree.name}' "
                                f"(links: {', '.join(tree.links)})")
    return name


def _srdf_input(srdf: str | os.PathLike | bool | None, urdf_path: Path) -> Path | None:
    """The SRDF to read: ``srdf`` itself, one found beside the URDF (None) or none (False)."""
    if srdf is False:
        return None
    srdf_path = find_srdf(urdf_path) if srdf is None else as_path(srdf, "SRDF")
    if srdf_path is not None and not srdf_path.is_file():
        raise RobotModelError(f"SRDF file not found: {srdf_path}")
    return srdf_path


def _tool_and_mounts(tree: UrdfTree, tool: str | None, mounts: Sequence[str] | None
                     ) -> tuple[str, tuple[str, ...]]:
    """The tool frame's link and the LiDARs' links: those named (checked) or the defaults."""
    tool = _check_link(tool, tree, "tool") if tool is not None else default_tool(tree)
    if mounts is None:
        return tool, default_mounts(tree, tool)
    named = tuple(_check_link(m, tree, "mounts") for m in mounts)
    if not named:
        raise InvalidInputError("mounts: name at least one link")
    return tool, named


def _out_dir(out: str | os.PathLike | None, tree: UrdfTree, urdf_path: Path) -> Path:
    """The folder to write: ``out``, else ``./<robot name>``, or the URDF's stem where the
    name is no folder name."""
    if out is not None:
        return as_path(out, "out")
    plain = tree.name and "/" not in tree.name and tree.name not in (".", "..")
    return Path(tree.name if plain else urdf_path.stem)


def _zero_collision_note(robot: Robot, matrix: CollisionMatrix) -> str | None:
    """A note where the zero configuration (clipped into the limits: zero may lie outside
    them) self-collides in the pairs still checked, else None: it is the configuration a user
    tries first, and a collision there would make every later command refuse it."""
    q0 = np.clip(np.zeros(robot.n_dof), robot.lower, robot.upper)
    stuck = colliding_pairs(robot, q0, matrix.enabled)
    if not stuck:
        return None
    names = ", ".join("-".join(p) for p in stuck)
    return (f"the zero configuration self-collides ({names}): check these links' collision "
            "geometry, or disable the pairs in an SRDF (--srdf)")


def setup_robot(urdf: str | os.PathLike, srdf: str | os.PathLike | bool | None = None, *,
                out: str | os.PathLike | None = None, tool: str | None = None,
                mounts: Sequence[str] | None = None, samples: int = DEFAULT_SAMPLES,
                seed: int = 0, force: bool = False, progress: bool = False,
                package_dirs: Sequence[str | os.PathLike] = ()) -> SetupResult:
    """Write a robot folder for ``urdf`` (module docstring).

    Args:
        urdf: the URDF file.
        srdf: an SRDF whose disabled pairs are kept; None: one found beside the URDF
            (:func:`find_srdf`), if any; False: none.
        out: the folder to write (default ``./<robot name>``); an existing one only with
            ``force`` (then replaced as a whole).
        tool: the tool frame's link (default :func:`default_tool`).
        mounts: the LiDARs' links (default :func:`default_mounts`).
        samples: configurations of the self-collision sampling (>= 0; MoveIt's 10,000 by
            default; fewer make "Never" less certain).
        seed: seed of the samples.
        progress: show a progress bar.
        package_dirs: extra folders for ``package://`` URIs.

    Raises:
        RobotModelError: the URDF or SRDF is missing, not one, or cannot be loaded.
        InvalidInputError: a named link is unknown, or the folder exists without ``force``.
    """
    urdf_path = as_path(urdf, "URDF")
    if not urdf_path.is_file():
        raise RobotModelError(f"URDF file not found: {urdf_path}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise InvalidInputError(f"samples: must be an integer >= 0, got {samples!r}")
    urdf_text = read_text(urdf_path, "URDF")
    tree = parse_urdf_tree(urdf_text, str(urdf_path))
    srdf_path = _srdf_input(srdf, urdf_path)
    given, srdf_pairs = read_srdf(srdf_path) if srdf_path is not None else (None, {})
    check_srdf_links(srdf_pairs, tree.links, f"SRDF {srdf_path}")
    tool_named, mounts_named = tool is not None, mounts is not None
    tool, mount_links = _tool_and_mounts(tree, tool, mounts)
    out_dir = _out_dir(out, tree, urdf_path)
    check_out_dir(out_dir, force, [urdf_path] + ([srdf_path] if srdf_path else []))
    # the robot as the planners load it, but with every pair (no SRDF): the matrix decides
    robot = Robot.from_urdf(urdf_path, package_dirs=package_dirs)
    name = robot.name
    # the loader's own rule (links whose height no motion changes), so the folder says what
    # every command will do
    floor_exempt = tuple(dict.fromkeys(robot.bodies[i].link for i in robot.floor_exempt))
    notes = []
    if samples < DEFAULT_SAMPLES:
        notes.append(f"{samples} samples, fewer than MoveIt's {DEFAULT_SAMPLES}: a pair marked "
                     "Never is less certain")
    matrix = collision_matrix(robot, tree, srdf_pairs, samples=samples, seed=seed,
                              progress=progress)
    if (note := _zero_collision_note(robot, matrix)) is not None:
        notes.append(note)
    out_dir = out_dir.absolute()
    profile = profile_dict(robot, tree, tool=tool, tool_named=tool_named,
                           floor_exempt=floor_exempt, mounts=mount_links,
                           mounts_named=mounts_named, samples=samples, seed=seed)
    copied, missing = write_robot_folder(out_dir, urdf_path, urdf_text,
                                         srdf_text(tree.name or name, matrix, given), profile,
                                         floor_exempt=floor_exempt, package_dirs=package_dirs)
    if missing:
        notes.append(f"{len(missing)} mesh file(s) not found, references kept: "
                     f"{', '.join(missing[:3])}")
    return SetupResult(name, out_dir, urdf_path, srdf_path, len(tree.links), len(tree.joints),
                       robot.n_dof, matrix, tool, tool_named, floor_exempt, mount_links,
                       mounts_named, copied, tuple(missing), tuple(notes))


def report(r: SetupResult) -> str:
    """The one-screen report of a setup: what was chosen and why, and where it went."""
    m = r.matrix
    lines = [
        f"robot {r.name}: {r.n_links} links ({len(m.links)} with collision geometry), "
        f"{r.n_joints} joints, {r.n_dof} moving",
        f"SRDF read: {r.srdf_in if r.srdf_in else 'none (none given or found beside the URDF)'}"
        + (f" ({len(m.from_srdf)} disabled pairs kept)" if r.srdf_in else ""),
        f"self-collision: {m.n_pairs} link pairs; {m.sampled} sampled in {m.samples} "
        f"uniform configurations ({m.seconds:.1f} s)",
        f"  disabled: {m.count('Adjacent')} Adjacent (joined), {m.count('Always')} Always "
        f"(in contact in >= {ALWAYS_FRACTION:.0%} of the samples), {m.count('Never')} Never "
        f"(in contact in none); {len(m.from_srdf)} from the SRDF; {len(m.enabled)} pairs "
        "still checked",
        f"floor exemptions: {', '.join(r.floor_exempt) or 'none'} (their height no motion changes)",
        f"tool frame: {r.tool} ({'named' if r.tool_named else 'the last link of the chain'})",
        f"LiDAR mounts: {', '.join(r.mounts)} ("
        + ("named" if r.mounts_named else "nearest to 50 % and 85 % of the chain's length: "
           "forearm and wrist") + ")",
        f"planner defaults (to tune): {', '.join(f'{k} {v}' for k, v in PLANNER_DEFAULTS.items())}",
        *[f"note: {n}" for n in r.notes],
        f"wrote {r.out}: {URDF_NAME}, {SRDF_NAME}, {PROFILE_NAME}, {r.meshes_copied} mesh "
        f"file(s) in {MESH_DIR}/",
    ]
    return "\n".join(lines)
