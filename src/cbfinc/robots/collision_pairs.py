"""Which of a robot's collision bodies are checked against each other and against the floor.

The SRDF's ``<disable_collisions>`` pairs (:func:`_srdf_disabled_pairs`), the self-collision
pairs that remain (:func:`_self_pairs`), and the joints whose frames keep their height, so that
the bodies on them are never checked against the floor (:func:`_level_joints`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from typing import Protocol

import numpy as np
import pinocchio as pin

from cbfinc.errors import RobotModelError


class _Body(Protocol):
    """What the pair rules read of a :class:`~cbfinc.robots.robot.CollisionBody`."""

    @property
    def joint(self) -> int: ...

    @property
    def link(self) -> str: ...


def parse_srdf(srdf_text: str, where: str = "SRDF") -> tuple[ET.Element,
                                                              dict[tuple[str, str], str]]:
    """The SRDF document's root element and its ``<disable_collisions>`` pairs (names sorted)
    -> reason ("" if none): the one SRDF reader of the planners and of ``robot setup``.

    Raises:
        RobotModelError: not XML, a root other than ``<robot>``, or a pair without two
            different link names (``where`` names the file in the message).
    """
    try:
        root = ET.fromstring(srdf_text)
    except ET.ParseError as exc:
        raise RobotModelError(f"{where}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise RobotModelError(f"{where}: its root element is <{root.tag}>, not <robot>")
    pairs = {}
    for i, el in enumerate(root.iter("disable_collisions")):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b or a == b:
            raise RobotModelError(f"{where}: <disable_collisions> #{i + 1} must name two "
                                  f"different links (link1, link2), got {a!r} and {b!r}")
        pairs[(a, b) if a <= b else (b, a)] = el.get("reason") or ""
    return root, pairs


def check_srdf_links(pairs: Iterable[Iterable[str]], links: Iterable[str], where: str) -> None:
    """Refuse SRDF pairs that name a link the robot does not have (a typo would silently
    leave a pair checked, or the SRDF is another robot's)."""
    known = set(links)
    unknown = sorted({name for pair in pairs for name in pair} - known)
    if unknown:
        raise RobotModelError(f"{where}: <disable_collisions> names links the robot does not "
                              f"have: {', '.join(unknown[:5])}")


def _srdf_disabled_pairs(srdf_text: str, where: str = "SRDF") -> set[frozenset[str]]:
    """Link-name pairs listed as ``<disable_collisions>`` in an SRDF document."""
    return {frozenset(pair) for pair in parse_srdf(srdf_text, where)[1]}


def _level_joints(model: pin.Model) -> set[int]:
    """Pinocchio joint indices whose frame keeps its height in every configuration: joint 0
    (the world: the root link and links fixed to it) and each revolute joint about a vertical
    world axis whose parent is such a joint. Rotations about vertical axes change no point's
    z, and a vertical axis stays vertical under them, so the axis is tested at the neutral
    configuration (joints of another type, RevoluteUnaligned included, are never level)."""
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    level = {0}
    for j in range(1, model.njoints):
        short = model.joints[j].shortname()
        if model.parents[j] not in level or not short.endswith(("RX", "RY", "RZ")):
            continue
        axis = data.oMi[j].rotation[:, "XYZ".index(short[-1])]
        if abs(abs(axis[2]) - 1.0) < 1e-9:
            level.add(j)
    return level


def _self_pairs(bodies: Sequence[_Body],
                disabled_link_pairs: set[frozenset[str]]) -> np.ndarray:
    """(P, 2) indices of the body pairs checked for self-collision: bodies on different
    joints whose links' pair the SRDF does not disable."""
    pairs = []
    for i in range(len(bodies)):
        for k in range(i + 1, len(bodies)):
            a, b = bodies[i], bodies[k]
            # bodies on the same joint never move relative to each other
            if a.joint == b.joint or frozenset((a.link, b.link)) in disabled_link_pairs:
                continue
            pairs.append((i, k))
    return np.array(pairs, dtype=int).reshape(-1, 2)
