"""The link-and-joint tree of a URDF, and the choices ``cbfinc robot setup`` makes from it.

- **Adjacent pairs**, as MoveIt's setup assistant finds them: links rigidly joined through
  fixed joints, or joined by one joint once the links without collision geometry in between
  are skipped (:func:`adjacent_pairs`).
- **Tool frame**: the last link of the chain (the deepest leaf of the URDF's tree, by joints
  from the root; on a tie one fixed to its parent, a frame like ``tool0`` rather than a
  finger, then the one written last; :func:`default_tool`).
- **LiDAR mounts**: two moving links of the chain from the root to the tool frame, the ones
  whose frame origins are nearest to 50 % and 85 % of the chain's length (the sum of the joint
  origin offsets): one on the forearm, which sees the obstacles around the elbow, one on the
  wrist, which sees what the hand approaches; measured by length rather than by joint count
  because wrists gather several joints in a few centimetres (the UR5's last three;
  :func:`default_mounts`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cbfinc.errors import RobotModelError

#: Where along the chain the two LiDARs go (fractions of its length, from the root).
MOUNT_FRACTIONS = (0.5, 0.85)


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

