"""Structured scene families: workcells built from boxes, with the task regions of their problems.

The shipped easy / hard sets are random box piles (:func:`cbfinc.scene.test_scene`). A user plans
in workcells; these families follow MotionBenchMaker (Chamzas et al., RA-L 2022): a bookshelf
with the goal in a slot, an open box (cage) to reach into, a table with clutter to reach over or
under, a wall with a window to reach through, and a dense random pile.

Every generator returns a :class:`FamilyScene`: the scene plus two :class:`Region` s, oriented
boxes in which the robot's *tool point* (its profile's tool frame) must lie at the start and at the
goal (``None``: anywhere). The problem generator (:mod:`cbfinc.experiments.family_sets`) samples
joint configurations by rejection on the tool point.

Conventions (shared with :mod:`cbfinc.scene.generate`):

* the robot base stands at the origin on the floor z = 0 (``Scene.floor``);
* a structure is built in a local frame whose x axis points away from the robot (``radial``),
  y is lateral and z is up, then turned about the world z axis by an azimuth drawn uniformly
  in [-pi, pi); every box gets that yaw (no roll or pitch);
* every generator draws from the given :class:`numpy.random.Generator` only, so the result is
  a deterministic function of its state, the family and the robot;
* a family has a fixed box count per robot (a ``cbfinc.problems`` file stores one count).

Parameter ranges (metres; ``U[a, b]`` uniform) are per robot, in its profile (``scene_families``;
:data:`FAMILY_PARAMS` for the shipped robots), and are
documented in docs/problems.md. The Magician (scaled x2) reaches a tool-point radius of about
0.25-0.58 m at heights -0.05-0.75 m; the Panda about 0.15-0.85 m at 0-1.1 m.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from cbfinc._checks import rng as check_rng
from cbfinc.errors import InvalidInputError
from cbfinc.robots.robot_profile import SHIPPED_ROBOTS, profile_of, shipped_profile
from cbfinc.scene.box import Box, FloatArray
from cbfinc.scene.generate import _sample_test_boxes, _yaw_quat
from cbfinc.scene.scene import Scene

__all__ = [
    "FAMILIES",
    "FAMILY_PARAMS",
    "NOT_FITTING",
    "Family",
    "FamilyScene",
    "Region",
    "family_scene",
    "check_family",
]

def _rot_z(yaw: float) -> FloatArray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Region:
    """An oriented box of tool-point positions (yaw about world z only).

    Attributes:
        center: (3,) world centre [m].
        half: (3,) half-extents along the region's own axes [m], all > 0.
        yaw: rotation about the world z axis [rad].
    """

    center: FloatArray
    half: FloatArray
    yaw: float

    def contains(self, points: FloatArray) -> np.ndarray:
        """Whether each of the (N, 3) (or (3,)) world points lies in the region: (N,) or ()."""
        p = np.asarray(points, dtype=float)
        local = (p - self.center) @ _rot_z(self.yaw)  # R^T (p - c), row-wise
        return np.all(np.abs(local) <= self.half, axis=-1)

    def sample(self, rng: np.random.Generator) -> FloatArray:
        """A (3,) world point uniform in the region."""
        local = rng.uniform(-self.half, self.half)
        return self.center + _rot_z(self.yaw) @ local

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible form."""
        return {"center": [float(x) for x in self.center], "half": [float(x) for x in self.half],
                "yaw": float(self.yaw)}


@dataclass(frozen=True)
class FamilyScene:
    """A family's scene and the tool-point regions of its start and goal.

    Attributes:
        scene: the static scene (floor on).
        start_region: where the start's tool point must lie (None: anywhere).
        goal_region: where the goal's tool point must lie (None: anywhere).
        params: the drawn parameters (JSON-compatible, metres / radians), for the record.
    """

    scene: Scene
    start_region: Region | None
    goal_region: Region | None
    params: Mapping[str, Any]


class _Frame:
    """The structure frame: local (radial x, lateral y, up z) coordinates turned by ``yaw``."""

    def __init__(self, yaw: float) -> None:
        self.yaw = float(yaw)
        self.R = _rot_z(self.yaw)
        self.quat = _yaw_quat(self.yaw)
        self.boxes: list[Box] = []

    def box(self, center: Any, half: Any) -> None:
        """Add a box of local ``center`` (3,) and ``half`` (3,) half-extents [m]."""
        self.boxes.append(Box.from_quat(self.R @ np.asarray(center, float),
                                        np.asarray(half, float), self.quat))

    def region(self, low: Any, high: Any) -> Region:
        """The region spanning the local corners ``low``, ``high`` (3,) [m]."""
        lo, hi = np.asarray(low, float), np.asarray(high, float)
        if np.any(hi <= lo):
            raise InvalidInputError(f"region: empty local range {lo.tolist()}..{hi.tolist()}")
        return Region(self.R @ (0.5 * (lo + hi)), 0.5 * (hi - lo), self.yaw)


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _rounded(params: dict[str, Any]) -> dict[str, Any]:
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in params.items()}


# ------------------------------------------------------------------------------------ shelf
def _shelf(rng: np.random.Generator, p: Mapping[str, Any]) -> FamilyScene:
    """Bookshelf, open towards the robot: bottom, ``slots - 1`` middle boards, top, two sides
    and a back panel. Goal: tool point inside one slot (drawn uniformly); start: in another
    slot with probability 1/2, else in the open space in front of the shelf."""
    fr = _Frame(rng.uniform(-math.pi, math.pi))
    near = _u(rng, p["distance"])  # radial distance of the open front [m]
    depth = _u(rng, p["depth"])
    width = _u(rng, p["width"])
    z0 = _u(rng, p["bottom"])
    n = int(p["slots"])
    heights = [_u(rng, p["slot_height"]) for _ in range(n)]
    t = float(p["board"])  # board half-thickness
    xc = near + 0.5 * depth
    levels = [z0]
    for h in heights:
        levels.append(levels[-1] + h)
    top = levels[-1]
    for z in levels:  # horizontal boards, centred on the slot boundaries
        fr.box((xc, 0.0, max(z, t)), (0.5 * depth, 0.5 * width, t))
    for side in (-1.0, 1.0):
        fr.box((xc, side * (0.5 * width + t), 0.5 * (top + t)), (0.5 * depth, t, 0.5 * (top + t)))
    fr.box((near + depth + t, 0.0, 0.5 * (top + t)), (t, 0.5 * width + 2 * t, 0.5 * (top + t)))
    m = float(p["inset"])  # how far inside the slot walls the tool point must stay

    def slot(k: int) -> Region:
        return fr.region((near + m, -0.5 * width + m, levels[k] + t + m),
                         (near + depth - m, 0.5 * width - m, levels[k + 1] - t - m))

    goal_slot = int(rng.integers(n))
    if n > 1 and rng.uniform() < float(p["start_in_slot"]):
        start_slot = int((goal_slot + 1 + rng.integers(n - 1)) % n)
        start = slot(start_slot)
    else:
        start_slot = -1
        f = p["front"]  # the open space in front: radial range, lateral +-, height range
        start = fr.region((f[0], -f[1], f[2]), (near - f[3], f[1], f[4]))
    return FamilyScene(Scene(tuple(fr.boxes), floor=True), start, slot(goal_slot), _rounded({
        "azimuth": fr.yaw, "distance": near, "depth": depth, "width": width, "bottom": z0,
        "slot_heights": [round(h, 6) for h in heights], "goal_slot": goal_slot,
        "start_slot": start_slot}))


# ------------------------------------------------------------------------------------- cage
def _cage(rng: np.random.Generator, p: Mapping[str, Any]) -> FamilyScene:
    """An open-top box (bin) on a pedestal, with bars across its top (a cage): pedestal, four
    walls, ``bars`` bars. Goal: tool point inside the bin, below the rim; start: above and in
    front of it, outside."""
    fr = _Frame(rng.uniform(-math.pi, math.pi))
    d = _u(rng, p["distance"])  # radial distance of the bin centre
    lx, ly = _u(rng, p["inner_depth"]), _u(rng, p["inner_width"])
    h = _u(rng, p["wall_height"])
    zb = _u(rng, p["pedestal"])  # top of the pedestal = floor of the bin
    t = float(p["wall"])
    fr.box((d, 0.0, 0.5 * zb), (0.5 * lx + 2 * t, 0.5 * ly + 2 * t, 0.5 * zb))
    zc = zb + 0.5 * h
    for s in (-1.0, 1.0):
        fr.box((d + s * (0.5 * lx + t), 0.0, zc), (t, 0.5 * ly + 2 * t, 0.5 * h))
        fr.box((d, s * (0.5 * ly + t), zc), (0.5 * lx, t, 0.5 * h))
    nb = int(p["bars"])
    # bars across the opening, along the radial axis, at random lateral positions
    ys = np.sort(rng.uniform(-0.5 * ly + 0.05, 0.5 * ly - 0.05, size=nb))
    for y in ys:
        fr.box((d, float(y), zb + h + t), (0.5 * lx + 2 * t, t, t))
    m = float(p["inset"])
    goal = fr.region((d - 0.5 * lx + m, -0.5 * ly + m, zb + m), (d + 0.5 * lx - m,
                                                              0.5 * ly - m, zb + h - 0.02))
    if "above" in p:  # start: above the opening (a height range over the rim)
        a = p["above"]
        start = fr.region((d - 0.5 * lx, -0.5 * ly, zb + h + a[0]),
                          (d + 0.5 * lx, 0.5 * ly, zb + h + a[1]))
    else:  # start: radial range before the bin, lateral +-, height above the rim
        f = p["front"]
        start = fr.region((f[0], -f[1], zb + h + f[2]),
                          (d - 0.5 * lx - f[3], f[1], zb + h + f[4]))
    return FamilyScene(Scene(tuple(fr.boxes), floor=True), start, goal, _rounded({
        "azimuth": fr.yaw, "distance": d, "inner_depth": lx, "inner_width": ly,
        "wall_height": h, "pedestal": zb, "bars_y": [round(float(y), 6) for y in ys]}))


# ------------------------------------------------------------------------------------ table
def _table(rng: np.random.Generator, p: Mapping[str, Any]) -> FamilyScene:
    """A table (top and four legs) with ``clutter`` boxes standing on it. Goal: reach *over*
    (tool point just above the top, among the clutter) or, where the robot allows, *under*
    (below the top, between the legs), with probability ``under`` of the latter; start: on
    the near side, above the table height."""
    fr = _Frame(rng.uniform(-math.pi, math.pi))
    near = _u(rng, p["distance"])  # radial distance of the near edge
    lx, ly = _u(rng, p["depth"]), _u(rng, p["width"])
    zt = _u(rng, p["height"])  # top surface height
    t, leg = float(p["top"]), float(p["leg"])
    xc = near + 0.5 * lx
    fr.box((xc, 0.0, zt - t), (0.5 * lx, 0.5 * ly, t))
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            fr.box((xc + sx * (0.5 * lx - leg), sy * (0.5 * ly - leg), 0.5 * (zt - 2 * t)),
                   (leg, leg, 0.5 * (zt - 2 * t)))
    lo_h, hi_h = p["clutter_half"], p["clutter_height"]
    for _ in range(int(p["clutter"])):
        half = np.array([_u(rng, lo_h), _u(rng, lo_h), _u(rng, hi_h)])
        c = (_u(rng, (near + 0.06, near + lx - 0.06)), _u(rng, (-0.5 * ly + 0.06,
                                                                 0.5 * ly - 0.06)), zt + half[2])
        yaw = rng.uniform(0.0, 2 * math.pi)
        # a clutter box turns about its own vertical axis on top of the structure's yaw
        fr.boxes.append(Box.from_quat(fr.R @ np.asarray(c), half, _yaw_quat(fr.yaw + yaw)))
    under = rng.uniform() < float(p["under"])
    m = float(p["inset"])
    if under:
        goal = fr.region((near + 2 * leg + m, -0.5 * ly + 2 * leg + m, m),
                         (near + lx - 2 * leg - m, 0.5 * ly - 2 * leg - m, zt - 2 * t - m))
    else:
        goal = fr.region((near + m, -0.5 * ly + m, zt + m),
                         (near + lx - m, 0.5 * ly - m, zt + p["over"]))
    if "above" in p:  # start: high over the table's near half
        a = p["above"]
        start = fr.region((near, -0.5 * ly, zt + a[0]), (near + 0.5 * lx, 0.5 * ly, zt + a[1]))
    else:
        f = p["front"]
        start = fr.region((f[0], -f[1], zt + f[2]), (near - f[3], f[1], zt + f[4]))
    return FamilyScene(Scene(tuple(fr.boxes), floor=True), start, goal, _rounded({
        "azimuth": fr.yaw, "distance": near, "depth": lx, "width": ly, "height": zt,
        "goal": "under" if under else "over"}))


# ------------------------------------------------------------------------------------- wall
def _wall(rng: np.random.Generator, p: Mapping[str, Any]) -> FamilyScene:
    """A wall across the robot's front with a rectangular window, as four boxes (left and right
    of the window, above it, below it down to the floor). Goal: tool point behind the wall,
    facing the window; start: in front of the wall."""
    fr = _Frame(rng.uniform(-math.pi, math.pi))
    d = _u(rng, p["distance"])  # radial distance of the wall's near face
    t = 0.5 * _u(rng, p["thickness"])
    width, height = _u(rng, p["width"]), _u(rng, p["height"])
    ww, wh = _u(rng, p["window_width"]), _u(rng, p["window_height"])
    yc, zc = _u(rng, p["window_y"]), _u(rng, p["window_z"])
    x = d + t
    y0, y1 = yc - 0.5 * ww, yc + 0.5 * ww
    z0, z1 = zc - 0.5 * wh, zc + 0.5 * wh
    left, right = -0.5 * width, 0.5 * width
    fr.box((x, 0.5 * (left + y0), 0.5 * height), (t, 0.5 * (y0 - left), 0.5 * height))
    fr.box((x, 0.5 * (y1 + right), 0.5 * height), (t, 0.5 * (right - y1), 0.5 * height))
    fr.box((x, yc, 0.5 * (z1 + height)), (t, 0.5 * ww, 0.5 * (height - z1)))
    fr.box((x, yc, 0.5 * z0), (t, 0.5 * ww, 0.5 * z0))
    b = p["behind"]  # radial depth range behind the wall, lateral/vertical slack around window
    goal = fr.region((d + 2 * t + b[0], y0 - b[2], max(z0 - b[2], 0.05)),
                     (d + 2 * t + b[1], y1 + b[2], z1 + b[2]))
    f = p["front"]
    start = fr.region((f[0], -f[1], f[2]), (d - f[3], f[1], f[4]))
    return FamilyScene(Scene(tuple(fr.boxes), floor=True), start, goal, _rounded({
        "azimuth": fr.yaw, "distance": d, "thickness": 2 * t, "width": width, "height": height,
        "window_width": ww, "window_height": wh, "window_y": yc, "window_z": zc}))


# ------------------------------------------------------------------------------------- pile
def _pile(rng: np.random.Generator, p: Mapping[str, Any]) -> FamilyScene:
    """A dense random pile: ``n_boxes`` boxes of the test-scene kinds (full box, pad, stick) in
    the test scenes' centre range, with the same base-clearance rule; start and goal anywhere
    (uniform in the joint limits)."""
    boxes = _sample_test_boxes(rng, int(p["n_boxes"]), p["half_extent"], p["thin"],
                               p["center_low"], p["center_high"], 0.1, 0.3, 1000)
    return FamilyScene(Scene(tuple(boxes), floor=True), None, None, {})


# ----------------------------------------------------------------------------- parameters
# The parameter ranges are the robot profiles' ``scene_families`` (cbfinc/robots/folders/<name>/
# profile.json). The Panda's: tool-point reach about 0.85 m from the axis, shoulder at 0.333 m.
# The Magician's (x2): wrist radius about 0.25-0.58 m, heights -0.05-0.75 m, shoulder at 0.28 m,
# a 0.4 m long link-1 body around the shoulder; every structure is smaller and closer, starts
# are above the bin / over the table (its tool cannot reach in front of a structure it can
# reach into). No "under" reach: its arm cannot fold below a table top in its radius band. No
# shelf: its profile's ``not_fitting`` says why.

#: family -> shipped robot -> parameter ranges (read-only, from the shipped profiles; see the
#: generators' docstrings). A robot missing under a family does not fit it (:data:`NOT_FITTING`
#: says why).
FAMILY_PARAMS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType({
    fam: MappingProxyType({robot: shipped_profile(robot).scene_families[fam]
                           for robot in SHIPPED_ROBOTS
                           if fam in shipped_profile(robot).scene_families})
    for fam in ("shelf", "cage", "table", "wall", "pile")
})

#: (family, shipped robot) pairs without parameters, and why (the profiles' ``not_fitting``).
NOT_FITTING: Mapping[tuple[str, str], str] = MappingProxyType({
    (fam, robot): why for robot in SHIPPED_ROBOTS
    for fam, why in shipped_profile(robot).not_fitting.items()})


@dataclass(frozen=True)
class Family:
    """A scene family.

    Attributes:
        name: the family name (also the name of its test set; ``<name>-tune`` is the tuning set).
        summary: one line for listings.
        generator: ``(rng, params) -> FamilyScene``.
        index: the family's place in :data:`FAMILIES`, which fixes its seed ranges.
    """

    name: str
    summary: str
    generator: Callable[[np.random.Generator, Mapping[str, Any]], FamilyScene]
    index: int


FAMILIES: Mapping[str, Family] = MappingProxyType({f.name: f for f in (
    Family("shelf", "bookshelf of 3 slots, goal with the tool inside a slot (Panda only)",
           _shelf, 0),
    Family("cage", "open-top bin on a pedestal with a bar across, goal inside the bin", _cage, 1),
    Family("table", "table with clutter on it, goal over the clutter or under the top",
           _table, 2),
    Family("wall", "wall with a window, goal reached through the window", _wall, 3),
    Family("pile", "dense random pile: 12 boxes of the test-scene distribution (1.5 x its 8)",
           _pile, 4),
)})


def check_family(name: Any, what: str = "family") -> Family:
    """The :class:`Family` called ``name``, else one clear :class:`InvalidInputError`."""
    fam = FAMILIES.get(name) if isinstance(name, str) else None
    if fam is None:
        raise InvalidInputError(
            f"{what}: unknown family {name!r}; choose from {', '.join(FAMILIES)}")
    return fam


def family_scene(family: str, robot: str, rng: np.random.Generator) -> FamilyScene:
    """Draw one scene of ``family`` sized for the robot called ``robot`` (the parameters of
    its profile: a shipped robot's or a loaded robot folder's).

    Raises:
        InvalidInputError: an unknown family or a robot without parameters for it.
    """
    fam = check_family(family)
    profile = profile_of(robot)
    params = None if profile is None else profile.scene_families.get(fam.name)
    if params is None:
        why = None if profile is None else profile.not_fitting.get(fam.name)
        raise InvalidInputError(
            f"robot: family {fam.name!r} is made for {', '.join(FAMILY_PARAMS[fam.name])}, not "
            f"{robot!r}" + (f" ({why})" if why else ""))
    return fam.generator(check_rng(rng), params)
