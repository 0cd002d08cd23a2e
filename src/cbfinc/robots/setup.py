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
- **Floor exemptions**: the links fixed to the world (the URDF's root and every link joined to
  it by fixed joints) stand on the floor; they are never checked against it.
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
"""

from __future__ import annotations

import os
import shutil
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import coal
import numpy as np

from cbfinc.errors import FileFormatError, InvalidInputError, RobotModelError
from cbfinc.files import (
    as_path,
    check_output_folder,
    read_json,
    read_text,
    replaced_folder,
    write_json,
    write_text,
)
from cbfinc.robots.robot import Robot, _package_share_dirs

#: Format name and version of ``profile.json``.
PROFILE_FORMAT = "cbfinc.robot_profile"
PROFILE_VERSION = 1
#: File names inside a robot folder.
URDF_NAME, SRDF_NAME, PROFILE_NAME, MESH_DIR = "robot.urdf", "robot.srdf", "profile.json", "meshes"
#: A pair in contact in at least this fraction of the samples is disabled as "Always"
#: (MoveIt's default ``min_collision_fraction``).
ALWAYS_FRACTION = 0.95
#: Samples of the "Never" test (MoveIt's default sampling density).
DEFAULT_SAMPLES = 10_000
#: Where along the chain the two LiDARs go (fractions of its length, from the root).
MOUNT_FRACTIONS = (0.5, 0.85)
#: The planner defaults written into a new profile, to tune for the arm: RRT's node limit (the
#: tree planners' default, :class:`cbfinc.planning.tree.TreeSettings`), the CBF-QP's α and slack
#: price (the tuned values of :func:`cbfinc.methods.scbf.tuned_cbf`), the goal tolerance [rad].
PLANNER_DEFAULTS: dict[str, Any] = {
    "max_explored": 500, "cbf_alpha": 1.0, "cbf_penalty": 5000.0, "goal_tolerance": 0.2,
}
_REASONS = ("Adjacent", "Always", "Never")


# ------------------------------------------------------------------------------ the URDF tree
@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: its name, type, parent and child links, origin offset length [m]."""

    name: str
    type: str
    parent: str
    child: str
    offset: float


@dataclass(frozen=True)
class UrdfTree:
    """The links and joints of a URDF, in document order.

    Attributes:
        name: the ``<robot name>``.
        links: every link name.
        joints: every joint.
        root: the one link that is no joint's child.
    """

    name: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]
    root: str

    def parent_joint(self, link: str) -> UrdfJoint | None:
        """The joint whose child is ``link`` (None for the root)."""
        return next((j for j in self.joints if j.child == link), None)

    def path_to(self, link: str) -> list[str]:
        """The links from the root to ``link``, both included."""
        path = [link]
        while (j := self.parent_joint(path[-1])) is not None:
            path.append(j.parent)
        return path[::-1]


def parse_urdf_tree(text: str, where: str) -> UrdfTree:
    """The tree of the URDF document ``text`` (RobotModelError naming ``where`` if it is not
    a URDF of one tree)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotModelError(f"{where}: not a URDF (not valid XML: {exc})") from None
    if root.tag != "robot":
        raise RobotModelError(f"{where}: not a URDF (its root element is <{root.tag}>, "
                              "not <robot>)")
    links = tuple(el.get("name", "") for el in root.findall("link"))
    if not links or not all(links):
        raise RobotModelError(f"{where}: not a URDF (no named <link>)")
    joints = []
    for el in root.findall("joint"):
        parent, child, origin = el.find("parent"), el.find("child"), el.find("origin")
        if parent is None or child is None:
            raise RobotModelError(f"{where}: joint {el.get('name')!r} lacks <parent> or <child>")
        xyz = [0.0, 0.0, 0.0] if origin is None else origin.get("xyz", "0 0 0").split()
        try:
            offset = float(np.linalg.norm(np.array(xyz, dtype=float)))
        except ValueError:
            raise RobotModelError(f"{where}: joint {el.get('name')!r} has a bad origin "
                                  f"xyz {xyz}") from None
        joints.append(UrdfJoint(el.get("name", ""), el.get("type", ""), parent.get("link", ""),
                                child.get("link", ""), offset))
    known = set(links)
    for j in joints:
        if j.parent not in known or j.child not in known:
            raise RobotModelError(f"{where}: joint {j.name!r} joins a link that is not defined "
                                  f"({j.parent!r} -> {j.child!r})")
    children = {j.child for j in joints}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise RobotModelError(f"{where}: a URDF must have one root link, got {roots}")
    return UrdfTree(root.get("name", ""), links, tuple(joints), roots[0])


def rigid_groups(tree: UrdfTree) -> dict[str, int]:
    """Link -> group id: links joined by fixed joints share a group (one rigid body)."""
    up = {name: name for name in tree.links}

    def find(x: str) -> str:
        while up[x] != x:
            x = up[x]
        return x

    for j in tree.joints:
        if j.type == "fixed":
            up[find(j.child)] = find(j.parent)
    return {name: tree.links.index(find(name)) for name in tree.links}


def adjacent_pairs(tree: UrdfTree, geometry_links: Sequence[str]) -> set[frozenset[str]]:
    """MoveIt's "Adjacent" pairs among ``geometry_links``: links of one rigid group, or of two
    groups joined by a joint once the groups without geometry are skipped (their neighbours
    become each other's neighbours)."""
    geo = set(geometry_links)
    gid = rigid_groups(tree)
    members: dict[int, list[str]] = {}
    for link in tree.links:
        members.setdefault(gid[link], []).append(link)
    has_geo = {g: any(m in geo for m in ms) for g, ms in members.items()}
    nbrs: dict[int, set[int]] = {g: set() for g in members}
    for j in tree.joints:
        a, b = gid[j.parent], gid[j.child]
        if a != b:
            nbrs[a].add(b)
            nbrs[b].add(a)
    pairs: set[frozenset[str]] = set()
    for g, ms in members.items():
        if not has_geo[g]:
            continue
        # groups reachable from g through groups without geometry only
        seen, stack, reach = {g}, [g], set()
        while stack:
            for h in nbrs[stack.pop()]:
                if h in seen:
                    continue
                seen.add(h)
                if has_geo[h]:
                    reach.add(h)
                else:
                    stack.append(h)
        mine = [m for m in ms if m in geo]
        for link in mine:
            pairs.update(frozenset((link, other)) for other in mine if other != link)
            for h in reach:
                pairs.update(frozenset((link, other)) for other in members[h] if other in geo)
    return pairs


def default_tool(tree: UrdfTree) -> str:
    """The last link of the chain: the leaf farthest from the root in joints; on a tie one
    fixed to its parent (a tool frame such as ``tool0`` rather than a moving finger), then the
    one written last in the URDF."""
    parents = {j.parent for j in tree.joints}
    leaves = [name for name in tree.links if name not in parents]

    def rank(i: int) -> tuple[int, bool, int]:
        j = tree.parent_joint(leaves[i])
        return len(tree.path_to(leaves[i])), j is not None and j.type == "fixed", i

    return leaves[max(range(len(leaves)), key=rank)]


def default_mounts(tree: UrdfTree, tool: str) -> tuple[str, ...]:
    """The two moving links of the chain to ``tool`` nearest to :data:`MOUNT_FRACTIONS` of
    its length (the sum of the joint origin offsets; see the module docstring)."""
    gid = rigid_groups(tree)
    path = tree.path_to(tool)
    s, along = 0.0, {}
    for link in path[1:]:
        s += tree.parent_joint(link).offset  # type: ignore[union-attr]
        if gid[link] != gid[tree.root]:
            along[link] = s
    if len(along) < 2 or s <= 0.0:
        raise RobotModelError(f"robot '{tree.name}': the chain to {tool} has fewer than two "
                              "moving links to carry the LiDARs; name them with --mounts")
    chosen: list[str] = []
    for frac in MOUNT_FRACTIONS:
        free = [link for link in along if link not in chosen]
        chosen.append(min(free, key=lambda link: abs(along[link] - frac * s)))
    return tuple(chosen)


# ------------------------------------------------------------------------------ the matrix
@dataclass(frozen=True)
class CollisionMatrix:
    """The self-collision matrix of a robot, over its links with collision geometry.

    Attributes:
        links: the links with collision geometry, in body order.
        disabled: (link1, link2) -> reason (``Adjacent``, ``Always``, ``Never`` or the SRDF's
            reason for the pairs read from it), sorted.
        from_srdf: the disabled pairs that came from the SRDF given.
        sampled: how many pairs were sampled (neither adjacent nor in the SRDF).
        samples: configurations sampled.
        seconds: wall time of the sampling [s].
    """

    links: tuple[str, ...]
    disabled: dict[tuple[str, str], str]
    from_srdf: frozenset[tuple[str, str]]
    sampled: int
    samples: int
    seconds: float

    @property
    def n_pairs(self) -> int:
        """All link pairs."""
        return len(self.links) * (len(self.links) - 1) // 2

    def count(self, reason: str) -> int:
        """Disabled pairs with this reason that were computed (not read from the SRDF)."""
        return sum(1 for k, r in self.disabled.items() if r == reason and k not in self.from_srdf)

    @property
    def enabled(self) -> list[tuple[str, str]]:
        """The pairs still checked (names sorted within a pair, pairs sorted)."""
        pairs = {_key(a, b) for i, a in enumerate(self.links) for b in self.links[i + 1:]}
        return sorted(pairs - set(self.disabled))


def _key(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a <= b else (b, a)


def _transform(H: np.ndarray) -> coal.Transform3s:
    return coal.Transform3s(H[:3, :3].copy(), H[:3, 3].copy())


class _PairTest:
    """Contact of link pairs of ``robot`` at a configuration: coal's exact test on the convex
    bodies after an exact bounding-sphere cull (convex bodies inside disjoint spheres cannot
    touch), the same bodies and the same request settings as
    :class:`~cbfinc.geometry.CollisionWorld`."""

    def __init__(self, robot: Robot, pairs: Sequence[tuple[str, str]]) -> None:
        self.robot = robot
        by_link: dict[str, list[int]] = {}
        for i, b in enumerate(robot.bodies):
            by_link.setdefault(b.link, []).append(i)
        self.body_pairs = [[(i, k) for i in by_link[a] for k in by_link[b]] for a, b in pairs]
        self.shapes = [b.shape for b in robot.bodies]
        self.placements = np.array([b.placement for b in robot.bodies])
        self.centers = np.array([b.sphere_center for b in robot.bodies])
        self.radii = np.array([b.sphere_radius for b in robot.bodies])
        self.joints = np.array([b.joint for b in robot.bodies])
        self.request = coal.CollisionRequest()
        # as CollisionWorld: a tight tolerance and no warm start from an earlier query
        self.request.gjk_tolerance = 1e-9
        self.request.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess

    def touching(self, q: np.ndarray, which: Sequence[int]) -> list[bool]:
        """Whether each pair ``which[m]`` (indices into the pairs) touches at (n,) ``q``."""
        H = self.robot.joint_poses(q)[self.joints]  # (B, 4, 4) joint pose of each body
        world_c = np.einsum("bij,bj->bi", H[:, :3, :3], self.centers) + H[:, :3, 3]
        tfs: dict[int, coal.Transform3s] = {}
        out = []
        for p in which:
            hit = False
            for i, k in self.body_pairs[p]:
                if np.sum((world_c[i] - world_c[k]) ** 2) > (self.radii[i] + self.radii[k]) ** 2:
                    continue
                for m in (i, k):
                    if m not in tfs:
                        tfs[m] = _transform(H[m] @ self.placements[m])
                if coal.collide(self.shapes[i], tfs[i], self.shapes[k], tfs[k], self.request,
                                coal.CollisionResult()):
                    hit = True
                    break
            out.append(hit)
        return out


def colliding_pairs(robot: Robot, q: np.ndarray, pairs: Sequence[tuple[str, str]]
                    ) -> list[tuple[str, str]]:
    """The link pairs among ``pairs`` in contact at (n,) ``q``."""
    hit = _PairTest(robot, pairs).touching(np.asarray(q, dtype=float), range(len(pairs)))
    return [pair for pair, h in zip(pairs, hit, strict=True) if h]


def collision_matrix(robot: Robot, tree: UrdfTree, srdf_pairs: dict[tuple[str, str], str],
                     *, samples: int = DEFAULT_SAMPLES, seed: int = 0,
                     always_fraction: float = ALWAYS_FRACTION, progress: bool = False
                     ) -> CollisionMatrix:
    """The self-collision matrix of ``robot`` (loaded without an SRDF: every pair present).

    Args:
        robot: the robot; its bodies and kinematics are those the planners check.
        tree: its URDF tree (for the adjacency).
        srdf_pairs: pairs already disabled (key sorted) -> reason (or ""); kept and not
            sampled.
        samples: uniform configurations in the joint limits.
        seed: seed of the samples (the matrix is a function of the seed).
        always_fraction: contact in at least this fraction of the samples: "Always".
        progress: show a tqdm bar over the samples.
    """
    t0 = time.perf_counter()
    links = robot.link_names
    link_set = set(links)
    adjacent = {_key(*pair) for pair in adjacent_pairs(tree, links)}
    # the SRDF's pairs are kept; one it gives no reason for is "Adjacent" where it is, else
    # "User" (MoveIt's reason for a pair a person disabled)
    disabled = {k: r or ("Adjacent" if k in adjacent else "User")
                for k, r in srdf_pairs.items() if k[0] in link_set and k[1] in link_set}
    from_srdf = frozenset(disabled)
    for k in sorted(adjacent):
        disabled.setdefault(k, "Adjacent")
    todo = [_key(a, b) for i, a in enumerate(links) for b in links[i + 1:]
            if _key(a, b) not in disabled]
    hits = np.zeros(len(todo), dtype=np.int64)
    seen = np.zeros(len(todo), dtype=np.int64)  # samples decided for the pair
    active = list(range(len(todo)))
    test = _PairTest(robot, [(a, b) for a, b in todo])
    # a pair that has been both in and out of contact often enough can be neither "Always"
    # nor "Never": it is dropped, which keeps the cost on the pairs still undecided
    max_free = int(np.floor((1.0 - always_fraction) * samples))
    rng = np.random.default_rng(seed)
    Q = robot.sample_uniform(rng, samples) if samples else np.zeros((0, robot.n_dof))
    from tqdm import tqdm

    with tqdm(total=samples, desc=f"self-collision {robot.name}", unit="sample",
              disable=not progress or not todo, mininterval=0.5) as bar:
        for s in range(samples):
            if not active:
                break
            touch = test.touching(Q[s], active)
            still = []
            for p, hit in zip(active, touch, strict=True):
                hits[p] += hit
                seen[p] += 1
                if not (hits[p] > 0 and seen[p] - hits[p] > max_free):
                    still.append(p)
            active = still
            bar.update(1)
    for p, k in enumerate(todo):
        if samples and hits[p] == 0 and seen[p] == samples:
            disabled[k] = "Never"
        elif samples and seen[p] == samples and hits[p] >= always_fraction * samples:
            disabled[k] = "Always"
    return CollisionMatrix(tuple(links), dict(sorted(disabled.items())), from_srdf, len(todo),
                           samples, time.perf_counter() - t0)


# ------------------------------------------------------------------------------ SRDF, files
def find_srdf(urdf: Path) -> Path | None:
    """An SRDF beside ``urdf``: ``<stem>.srdf`` in its folder or in ``../srdf/`` (the layout
    of ROS description packages), else None."""
    for cand in (urdf.with_suffix(".srdf"), urdf.parent.parent / "srdf" / f"{urdf.stem}.srdf"):
        if cand.is_file():
            return cand
    return None


def read_srdf(path: Path) -> tuple[ET.Element, dict[tuple[str, str], str]]:
    """The SRDF's root element and its disabled pairs (key sorted) -> reason ("" if none)."""
    text = read_text(path, "SRDF")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotModelError(f"SRDF {path}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise RobotModelError(f"SRDF {path}: its root element is <{root.tag}>, not <robot>")
    pairs = {}
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if a and b and a != b:
            pairs[_key(a, b)] = el.get("reason") or ""
    return root, pairs


def srdf_text(name: str, matrix: CollisionMatrix, given: ET.Element | None) -> str:
    """An SRDF with every disabled pair of ``matrix``, after the other elements of ``given``
    (groups, end effectors: kept as they were)."""
    root = ET.Element("robot", {"name": name})
    if given is not None:
        for el in given:
            if el.tag != "disable_collisions":
                root.append(el)
    for (a, b), reason in matrix.disabled.items():
        ET.SubElement(root, "disable_collisions", {"link1": a, "link2": b, "reason": reason})
    ET.indent(root)
    note = (f"<!-- written by cbfinc robot setup: {matrix.samples} samples; Adjacent = joined, "
            f"Always = in contact in >= {ALWAYS_FRACTION:.0%} of the samples, Never = in "
            "none -->\n")
    return '<?xml version="1.0" ?>\n' + note + ET.tostring(root, encoding="unicode") + "\n"


def _resolve_mesh(uri: str, urdf_dir: Path, dirs: Sequence[str]) -> tuple[Path, str] | None:
    """A mesh URI -> (its file, its path under ``meshes/``), found as pinocchio finds it
    (``package://`` in the package folders), or None where it is not found."""
    if uri.startswith("package://"):
        rest = uri[len("package://"):]
        for d in dirs:
            if (Path(d) / rest).is_file():
                return Path(d) / rest, rest
        return None
    p = Path(uri[len("file://"):] if uri.startswith("file://") else uri)
    p = p if p.is_absolute() else urdf_dir / p
    return (p, p.name) if p.is_file() else None


def _copy_meshes(urdf_text: str, urdf_dir: Path, dirs: Sequence[str], out: Path,
                 replacing: Path) -> tuple[str, int, list[str]]:
    """Copy the meshes ``urdf_text`` references into ``out/meshes``; return the URDF text with
    the references rewritten, the number copied and the URIs not found (kept as they were).
    A mesh inside ``replacing`` (the folder ``out`` will replace) is refused."""
    root = ET.fromstring(urdf_text)
    uris = list(dict.fromkeys(el.get("filename", "") for el in root.iter("mesh")))
    missing: list[str] = []
    used: dict[str, Path] = {}
    text = urdf_text
    for uri in uris:
        found = _resolve_mesh(uri, urdf_dir, dirs) if uri else None
        if found is None:
            missing.append(uri)
            continue
        src, rel = found
        if _inside(src, replacing):
            raise InvalidInputError(f"out: mesh {src} lies in the folder being replaced; write "
                                    "the robot folder elsewhere")
        rel = rel.replace("\\", "/").lstrip("/")
        parts = [p for p in rel.split("/") if p not in ("", ".", "..")]
        rel = "/".join(parts)
        base, n = rel, 1
        while rel in used and used[rel] != src:
            n += 1
            rel = f"{Path(base).with_suffix('')}_{n}{Path(base).suffix}"
        used[rel] = src
        dst = out / MESH_DIR / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        new = f"{MESH_DIR}/{rel}"
        for q in ('"', "'"):
            text = text.replace(f"filename={q}{uri}{q}", f"filename={q}{new}{q}")
    return text, len(used), missing


# ------------------------------------------------------------------------------ the profile
def profile_dict(robot: Robot, tree: UrdfTree, *, tool: str, tool_named: bool,
                 floor_exempt: Sequence[str], mounts: Sequence[str], mounts_named: bool,
                 samples: int, seed: int) -> dict[str, Any]:
    """The ``cbfinc.robot_profile`` v1 object (docs/formats.md)."""
    types = {j.name: j.type for j in tree.joints}
    return {
        "format": PROFILE_FORMAT,
        "version": PROFILE_VERSION,
        "name": robot.name,
        "urdf": URDF_NAME,
        "srdf": SRDF_NAME,
        "joints": [{"name": n, "type": types.get(n, ""), "lower": float(lo),
                    "upper": float(hi), "velocity": float(v)}
                   for n, lo, hi, v in zip(robot.joint_names, robot.lower, robot.upper,
                                           robot.u_max, strict=True)],
        "acceleration": None,
        "tool_frame": {"link": tool, "offset": [0.0, 0.0, 0.0],
                       "chosen": "named" if tool_named else "default: last link of the chain"},
        "floor_exempt_links": list(floor_exempt),
        "lidar_mounts": {"links": list(mounts),
                         "chosen": "named" if mounts_named else
                         "default: links nearest to 50 % and 85 % of the chain's length"},
        "planner": {**PLANNER_DEFAULTS, "tuned": False},
        "self_collision": {"samples": samples, "seed": seed, "always_fraction": ALWAYS_FRACTION},
    }


def read_profile(path: str | os.PathLike) -> dict[str, Any]:
    """Read a ``profile.json`` (FileFormatError on a wrong format, version or field)."""
    p = as_path(path, "profile")
    obj = read_json(p, "profile")
    if not isinstance(obj, dict) or obj.get("format") != PROFILE_FORMAT:
        raise FileFormatError(f"{p}: not a {PROFILE_FORMAT} file")
    v = obj.get("version")
    if type(v) is not int or v != PROFILE_VERSION:
        raise FileFormatError(f"{p}: version must be {PROFILE_VERSION}, got {v!r}")
    for key in ("name", "urdf", "srdf", "joints", "tool_frame", "floor_exempt_links",
                "lidar_mounts", "planner"):
        if key not in obj:
            raise FileFormatError(f"{p}: field '{key}' is missing")
    return obj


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


def _inside(path: Path, folder: Path) -> bool:
    """Whether ``path`` is ``folder`` or lies below it (both resolved)."""
    return path.resolve().is_relative_to(folder.resolve())


def _check_out(out_dir: Path, force: bool, inputs: Sequence[Path]) -> None:
    """Refuse an output folder that exists (without ``force``), is not a folder, holds one of
    the ``inputs`` or the current folder (``--force`` would delete them)."""
    if out_dir.exists() or out_dir.is_symlink():
        if not force:
            raise InvalidInputError(f"out: {out_dir} exists; pass --force to replace it")
        if not out_dir.is_dir() or out_dir.is_symlink():
            raise InvalidInputError(f"out: {out_dir} exists and is not a folder; not replaced")
        for p in [*inputs, Path.cwd()]:
            if _inside(p, out_dir):
                raise InvalidInputError(f"out: {out_dir} holds {p}, which replacing it would "
                                        "delete; write the robot folder elsewhere")
    check_output_folder(out_dir.parent if str(out_dir.parent) else Path("."), "out")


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
    if srdf is False:
        srdf_path = None
    else:
        srdf_path = find_srdf(urdf_path) if srdf is None else as_path(srdf, "SRDF")
    if srdf_path is not None and not srdf_path.is_file():
        raise RobotModelError(f"SRDF file not found: {srdf_path}")
    given, srdf_pairs = read_srdf(srdf_path) if srdf_path is not None else (None, {})
    tool_named, mounts_named = tool is not None, mounts is not None
    tool = _check_link(tool, tree, "tool") if tool is not None else default_tool(tree)
    if mounts is not None:
        mounts = tuple(_check_link(m, tree, "mounts") for m in mounts)
        if not mounts:
            raise InvalidInputError("mounts: name at least one link")
    else:
        mounts = default_mounts(tree, tool)
    if out is None:  # ./<robot name>, or the URDF's stem where the name is no folder name
        plain = tree.name and "/" not in tree.name and tree.name not in (".", "..")
        out_dir = Path(tree.name if plain else urdf_path.stem)
    else:
        out_dir = as_path(out, "out")
    _check_out(out_dir, force, [urdf_path] + ([srdf_path] if srdf_path else []))
    # the robot as the planners load it, but with every pair (no SRDF): the matrix decides
    robot = Robot.from_urdf(urdf_path, package_dirs=package_dirs)
    name = robot.name
    gid = rigid_groups(tree)
    geo = set(robot.link_names)
    floor_exempt = tuple(k for k in robot.link_names if gid[k] == gid[tree.root] and k in geo)
    notes = []
    if samples < DEFAULT_SAMPLES:
        notes.append(f"{samples} samples, fewer than MoveIt's {DEFAULT_SAMPLES}: a pair marked "
                     "Never is less certain")
    matrix = collision_matrix(robot, tree, srdf_pairs, samples=samples, seed=seed,
                              progress=progress)
    # the configuration a user tries first: a collision there would make every later command
    # refuse it, so say so now (the clipped zero: zero may lie outside the limits)
    q0 = np.clip(np.zeros(robot.n_dof), robot.lower, robot.upper)
    stuck = colliding_pairs(robot, q0, matrix.enabled)
    if stuck:
        names = ", ".join("-".join(p) for p in stuck)
        notes.append(f"the zero configuration self-collides ({names}): check these links' "
                     "collision geometry, or disable the pairs in an SRDF (--srdf)")
    dirs = [str(p) for p in package_dirs] + _package_share_dirs() + [str(urdf_path.parent)]
    out_dir = out_dir.absolute()
    with replaced_folder(out_dir) as tmp:
        text, copied, missing = _copy_meshes(urdf_text, urdf_path.parent.absolute(), dirs, tmp,
                                             out_dir)
        write_text(tmp / URDF_NAME, text, name="URDF")
        write_text(tmp / SRDF_NAME, srdf_text(tree.name or name, matrix, given), name="SRDF")
        write_json(tmp / PROFILE_NAME,
                   profile_dict(robot, tree, tool=tool, tool_named=tool_named,
                                floor_exempt=floor_exempt, mounts=mounts,
                                mounts_named=mounts_named, samples=samples, seed=seed),
                   name="profile")
        # the folder must load back as written (a mesh reference broken by the rewrite, an
        # SRDF the loader refuses) before it replaces anything
        Robot.from_urdf(tmp / URDF_NAME, tmp / SRDF_NAME, floor_exempt_links=floor_exempt)
    if missing:
        notes.append(f"{len(missing)} mesh file(s) not found, references kept: "
                     f"{', '.join(missing[:3])}")
    return SetupResult(name, out_dir, urdf_path, srdf_path, len(tree.links), len(tree.joints),
                       robot.n_dof, matrix, tool, tool_named, floor_exempt, tuple(mounts),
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
        f"floor exemptions: {', '.join(r.floor_exempt) or 'none'} (fixed to the world)",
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
