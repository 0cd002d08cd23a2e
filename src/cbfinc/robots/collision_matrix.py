"""The self-collision matrix of a robot, and its SRDF form (``<disable_collisions>``).

Computed the way MoveIt's setup assistant computes it: pairs of links with collision geometry
are disabled as ``Adjacent`` (:func:`~cbfinc.robots.urdf_tree.adjacent_pairs`), ``Always`` (in
contact in at least :data:`ALWAYS_FRACTION` = 95 % of the sampled configurations: MoveIt's
``min_collision_fraction``) or ``Never`` (in contact in none of the samples: 10,000 uniform
samples in the joint limits by default, MoveIt's default density). Pairs an SRDF already
disables are read first and kept with their reason, and not sampled. Contact is coal's exact
test on the convex collision bodies that :class:`Robot` checks (``coal.collide``, after an
exact bounding-sphere cull), so the matrix is about the same shapes the planners see.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np

from cbfinc.files import read_text
from cbfinc.robots.collision_pairs import parse_srdf
from cbfinc.robots.robot import Robot
from cbfinc.robots.urdf_tree import UrdfTree, adjacent_pairs

#: A pair in contact in at least this fraction of the samples is disabled as "Always"
#: (MoveIt's default ``min_collision_fraction``).
ALWAYS_FRACTION = 0.95
#: Samples of the "Never" test (MoveIt's default sampling density).
DEFAULT_SAMPLES = 10_000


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



# ------------------------------------------------------------------------------ SRDF
def find_srdf(urdf: Path) -> Path | None:
    """An SRDF beside ``urdf``: ``<stem>.srdf`` in its folder or in ``../srdf/`` (the layout
    of ROS description packages), else None."""
    for cand in (urdf.with_suffix(".srdf"), urdf.parent.parent / "srdf" / f"{urdf.stem}.srdf"):
        if cand.is_file():
            return cand
    return None


def read_srdf(path: Path) -> tuple[ET.Element, dict[tuple[str, str], str]]:
    """The SRDF's root element and its disabled pairs (key sorted) -> reason ("" if none)."""
    return parse_srdf(read_text(path, "SRDF"), f"SRDF {path}")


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
