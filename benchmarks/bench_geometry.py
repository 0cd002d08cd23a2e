"""Geometry benchmark: time per configuration of CollisionWorld's queries and their references.

For each robot (Panda, Magician) on 20 shipped-style 8-box test scenes (``test_scene(rng)``,
floor included), configurations are drawn two ways: ``free`` (uniform samples that are
collision-free, scene and self) and ``uniform`` (all uniform samples, mostly colliding in these
scenes). Each query is timed on its own (``time.perf_counter_ns``); median and mean over all
queries are reported in µs. Batched forms are timed per scene and divided by the batch size.

Compared, on the same configurations:

* ``distance``, ``clearance`` (witness points + gradient), ``in_collision``, ``min_distance``;
* ``distance_all_pairs`` (the Python all-pairs reference) and pinocchio's C++ all-pairs loop
  ``pin.computeDistances`` on the world's own geometry model, once with the scene pairs only
  (what ``distance`` answers) and once with scene + self pairs (what ``min_distance`` answers),
  and ``pin.computeCollisions`` (stop at first) next to ``in_collision``;
* the batched forms ``distance_batch``, ``clearance_batch``, ``in_collision_batch``;
* pybullet's ``getClosestPoints`` over all link/box pairs (same URDF, boxes and floor), if
  pybullet is installed (optional; not a project dependency);
* two settings changes (not the shipped code): GJK tolerance 1e-9 instead of 1e-6, and the
  boolean test without GJK warm start (see tests/test_geometry.py for why);
* the pure-NumPy fallback of the bound kernels (what runs when numba is not installed);
* with ``--baseline REV``: ``distance``, ``clearance`` and ``in_collision`` of the
  ``CollisionWorld`` in ``src/cbfinc/geometry/world.py`` at git revision REV (loaded from
  ``git show``), timed in the same run, scene by scene in turn with the others, and checked to
  give the same answers.

It also counts the exact coal pair calls per query (a separate, untimed pass) and times the
stages of ``clearance`` by replaying them step by step.

Run: ``.venv/bin/python benchmarks/bench_geometry.py [--baseline REV]`` (about 30-60 s on 2
cores). Writes ``benchmarks/results/geometry.csv`` and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

import cbfinc.geometry.world as world_module
from cbfinc.compiled import bound_kernels as _kernels
from cbfinc.geometry import CollisionWorld
from cbfinc.robots.panda import panda, panda_description_dir
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene, test_scene

try:
    from cbfinc.robots import magician
except ImportError:  # pragma: no cover - the Magician may not be in the tree yet
    magician = None

ROOT = Path(__file__).resolve().parents[1]
CSV_PATH = ROOT / "benchmarks" / "results" / "geometry.csv"
SEED = 20240607
N_SCENES = 20
PER_SCENE = 100  # configurations per scene and kind: 20 x 100 = 2000 queries
MAX_DRAWS = 4000  # uniform draws per scene when looking for free configurations
WARMUP = 5
#: (wall, CPU) ns that the timing itself adds to an empty call; set by calibrate_clocks()
CLOCK_OVERHEAD_NS = (0, 0)
#: (revision, module) of the baseline world for --baseline; None: no baseline rows
BASELINE: tuple[str, object] | None = None


# ----------------------------------------------------------------------------- helpers


def calibrate_clocks() -> tuple[int, int]:
    """Median (wall, thread-CPU) ns measured around an empty call, subtracted from samples."""
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    walls, cpus = [], []
    for _ in range(20000):
        c0 = cpu_clock()
        t0 = clock()
        t1 = clock()
        c1 = cpu_clock()
        walls.append(t1 - t0)
        cpus.append(c1 - c0)
    return int(np.median(walls)), int(np.median(cpus))


def load_baseline(rev: str) -> object:
    """The module ``src/cbfinc/geometry/world.py`` as of git revision ``rev``."""
    text = subprocess.run(["git", "show", f"{rev}:src/cbfinc/geometry/world.py"], cwd=ROOT,
                          capture_output=True, text=True, check=True).stdout
    path = Path(tempfile.mkdtemp(prefix="bench_geometry_base_")) / "world_baseline.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("cbfinc_world_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def git_revision() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "src/cbfinc/geometry", "src/cbfinc/robots"],
            cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


@dataclass
class Case:
    """One robot on the 20 scenes, with its configurations of both kinds."""

    robot: Robot
    scenes: list[Scene]
    worlds: list[CollisionWorld]
    configs: dict[str, list[np.ndarray]] = field(default_factory=dict)  # kind -> per scene


def build_case(robot: Robot, rng: np.random.Generator) -> Case:
    scenes = [test_scene(rng) for _ in range(N_SCENES)]
    worlds = [CollisionWorld(robot, s) for s in scenes]
    case = Case(robot, scenes, worlds)
    case.configs["uniform"] = [robot.sample_uniform(rng, PER_SCENE) for _ in scenes]
    # free configurations: up to 2.5x the per-scene share from each scene, then a fair share
    # of the 2000 so that scenes with little free space are topped up by roomier ones
    pools = []
    for w in worlds:
        pool: list[np.ndarray] = []
        for _ in range(MAX_DRAWS // 500):
            for q in robot.sample_uniform(rng, 500):
                if not w.in_collision(q):
                    pool.append(q)
            if len(pool) >= int(2.5 * PER_SCENE):
                break
        pools.append(pool[: int(2.5 * PER_SCENE)])
    take = [0] * N_SCENES
    need = N_SCENES * PER_SCENE
    while need > 0 and any(take[i] < len(pools[i]) for i in range(N_SCENES)):
        for i in range(N_SCENES):
            if need and take[i] < len(pools[i]):
                take[i] += 1
                need -= 1
    case.configs["free"] = [np.array(pools[i][: take[i]]).reshape(-1, robot.n_dof)
                            for i in range(N_SCENES)]
    return case


class CountingPin:
    """Stand-in for the ``pin`` module inside cbfinc.geometry.world that counts coal calls."""

    def __init__(self) -> None:
        self.calls = 0

    def __getattr__(self, name: str) -> object:
        return getattr(pin, name)

    def computeDistance(self, *args):  # noqa: N802 - pinocchio's name
        self.calls += 1
        return pin.computeDistance(*args)

    def computeCollision(self, *args):  # noqa: N802 - pinocchio's name
        self.calls += 1
        return pin.computeCollision(*args)


def count_calls(case: Case, kind: str, method: str) -> float:
    counter = CountingPin()
    world_module.pin = counter
    n = 0
    try:
        for w, Q in zip(case.worlds, case.configs[kind], strict=True):
            f = getattr(w, method)
            for q in Q:
                f(q)
                n += 1
    finally:
        world_module.pin = pin
    return counter.calls / max(n, 1)


# ----------------------------------------------------------------------------- pinocchio C++


def pin_geometry_data(w: CollisionWorld, with_self: bool) -> pin.GeometryData:
    """A fresh GeometryData on the world's model: scene pairs (and self pairs) active."""
    gd = pin.GeometryData(w._gm)
    scene_pairs = set(int(p) for p in w._pairs_flat if p >= 0)
    for k in range(len(w._gm.collisionPairs)):
        if k not in scene_pairs and not with_self:
            gd.deactivateCollisionPair(k)
    for req in gd.distanceRequests:
        req.enable_signed_distance = True
    return gd


def make_pin_distances(case: Case, with_self: bool) -> Callable[[int], Callable]:
    def make(i: int) -> Callable[[np.ndarray], float]:
        w = case.worlds[i]
        model, data, gm = w._model, w._model.createData(), w._gm
        gd = pin_geometry_data(w, with_self)
        results = gd.distanceResults

        def f(q: np.ndarray) -> float:
            k = pin.computeDistances(model, data, gm, gd, q)
            return results[k].min_distance

        return f

    return make


def make_pin_collisions(case: Case) -> Callable[[int], Callable]:
    def make(i: int) -> Callable[[np.ndarray], bool]:
        w = case.worlds[i]
        model, data, gm = w._model, w._model.createData(), w._gm
        gd = pin.GeometryData(gm)

        def f(q: np.ndarray) -> bool:
            return pin.computeCollisions(model, data, gm, gd, q, True)

        return f

    return make


# ----------------------------------------------------------------------------- pybullet


class BulletWorld:
    """The same robot (URDF), boxes and floor in pybullet, for getClosestPoints."""

    def __init__(self, p, client: int, urdf_path: str, robot: Robot, scene: Scene,
                 joint_values: dict[str, float]) -> None:
        self.p, self.client = p, client
        self.rid = p.loadURDF(urdf_path, useFixedBase=True, physicsClientId=client)
        names = {}
        for j in range(p.getNumJoints(self.rid, physicsClientId=client)):
            info = p.getJointInfo(self.rid, j, physicsClientId=client)
            names[info[1].decode()] = j
            names["link:" + info[12].decode()] = j
        self.joints = [names[n] for n in robot.joint_names]
        for jname, value in joint_values.items():
            p.resetJointState(self.rid, names[jname], value, physicsClientId=client)
        exempt_links = {robot.bodies[i].link for i in robot.floor_exempt}
        base = p.getBodyInfo(self.rid, physicsClientId=client)[0].decode()
        self.floor_exempt = {-1 if name == base else names["link:" + name]
                             for name in exempt_links}
        self.boxes = []
        for b in scene.boxes:
            w_, x, y, z = (float(v) for v in b.quat_wxyz)
            cs = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(map(float, b.half_extents)),
                                        physicsClientId=client)
            self.boxes.append(p.createMultiBody(0, cs, -1, list(map(float, b.center)),
                                                [x, y, z, w_], physicsClientId=client))
        self.floor = None
        if scene.floor:
            cs = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
            self.floor = p.createMultiBody(0, cs, -1, [0, 0, 0], [0, 0, 0, 1],
                                           physicsClientId=client)

    def distance(self, q: np.ndarray) -> float:
        p, c, rid = self.p, self.client, self.rid
        for j, v in zip(self.joints, q.tolist(), strict=True):
            p.resetJointState(rid, j, v, physicsClientId=c)
        best = np.inf
        for b in self.boxes:
            for pt in p.getClosestPoints(rid, b, 100.0, physicsClientId=c):
                if pt[8] < best:
                    best = pt[8]
        if self.floor is not None:
            for pt in p.getClosestPoints(rid, self.floor, 100.0, physicsClientId=c):
                if pt[3] not in self.floor_exempt and pt[8] < best:
                    best = pt[8]
        return best

    def remove(self) -> None:
        for b in [self.rid, *self.boxes, *([self.floor] if self.floor is not None else [])]:
            self.p.removeBody(b, physicsClientId=self.client)


def pybullet_setup(robot: Robot) -> tuple[str, dict[str, float]] | None:
    """(URDF path with resolved meshes, fixed joint values) for pybullet, or None."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_geometry_"))
    if robot.name == "panda":
        d = panda_description_dir()
        text = (Path(d) / "urdf" / "panda.urdf").read_text()
        text = text.replace("package://example-robot-data/robots/panda_description/", d + "/")
        fixed = {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}
    elif robot.name == "magician":
        from cbfinc.robots.magician_description import DEFAULT_SCALE, magician_urdf

        text, fixed = magician_urdf(DEFAULT_SCALE), {}
    else:
        return None
    path = tmp / f"{robot.name}.urdf"
    path.write_text(text)
    return str(path), fixed


# ----------------------------------------------------------------------------- stages


STAGES = (
    "kinematics + Jacobians (pin.computeJointJacobians)",
    "geometry placements (pin.updateGeometryPlacements)",
    "rest of _place (joint poses: a view, no copy)",
    "sphere bounds + sorted candidates (kernel _k_scene)",
    "exact coal calls (pin.computeDistance)",
    "pair search loop in Python (_search minus coal)",
    "gradient (_normal_gradient, incl. pin.getJointJacobian)",
    "witness points, normal, result object (rest of clearance)",
)


class TimingPin:
    """Stand-in for ``pin`` in cbfinc.geometry.world that accumulates time per function."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = {}

    def __getattr__(self, name: str) -> object:
        return getattr(pin, name)

    def _timed(name: str):  # noqa: N805 - a decorator factory used in the class body
        def f(self, *args):
            t0 = time.perf_counter_ns()
            out = getattr(pin, name)(*args)
            self.ns[name] = self.ns.get(name, 0) + time.perf_counter_ns() - t0
            return out

        return f

    computeJointJacobians = _timed("computeJointJacobians")  # noqa: N815
    forwardKinematics = _timed("forwardKinematics")  # noqa: N815
    updateGeometryPlacements = _timed("updateGeometryPlacements")  # noqa: N815
    computeDistance = _timed("computeDistance")  # noqa: N815


def profile_clearance(case: Case, kind: str = "free") -> tuple[np.ndarray, np.ndarray, float]:
    """Stage times [µs] of the real ``clearance`` (median and mean over queries, and the median
    total with the timing wrappers in place), measured by wrapping the pinocchio calls and the
    world's own steps (each wrapper adds ~0.1-0.2 µs)."""
    rows, totals = [], []
    timer = TimingPin()
    spent: dict[str, int] = {}

    def wrap(fn: Callable, key: str) -> Callable:
        def f(*args, **kwargs):
            t0 = time.perf_counter_ns()
            out = fn(*args, **kwargs)
            spent[key] = spent.get(key, 0) + time.perf_counter_ns() - t0
            return out

        return f

    world_module.pin = timer
    try:
        for w, Q in zip(case.worlds, case.configs[kind], strict=True):
            kernel = w._k_scene
            w._place = wrap(w._place, "place")
            w._k_scene = wrap(kernel, "bounds")
            w._search = wrap(w._search, "search")
            w._normal_gradient = wrap(w._normal_gradient, "grad")
            try:
                for q in Q[:WARMUP]:
                    w.clearance(q)
                for q in Q:
                    timer.ns.clear()
                    spent.clear()
                    t0 = time.perf_counter_ns()
                    w.clearance(q)
                    total = time.perf_counter_ns() - t0
                    kin = timer.ns.get("computeJointJacobians", 0)
                    plc = timer.ns.get("updateGeometryPlacements", 0)
                    coal_ns = timer.ns.get("computeDistance", 0)
                    place, bounds = spent.get("place", 0), spent.get("bounds", 0)
                    search, grad = spent.get("search", 0), spent.get("grad", 0)
                    rows.append([kin, plc, place - kin - plc, bounds, coal_ns, search - coal_ns,
                                 grad, total - place - bounds - search - grad])
                    totals.append(total)
            finally:
                for name in ("_place", "_search", "_normal_gradient"):
                    del w.__dict__[name]
                w._k_scene = kernel
    finally:
        world_module.pin = pin
    a = np.array(rows, dtype=float) / 1e3
    return np.median(a, axis=0), np.mean(a, axis=0), float(np.median(totals)) / 1e3


# ----------------------------------------------------------------------------- main


def compare_with_baseline(case: Case, kind: str, base: object) -> tuple[int, int, float]:
    """(identical answers, answers, max |difference|) of the world and the baseline world.

    A fresh pair of worlds per scene answers the same queries in the same order (``clearance``,
    ``self_clearance``, ``in_collision``, ``in_collision`` with a 2 cm margin, ``min_distance``
    per configuration), so that pinocchio's GJK warm starts stay in step; an answer counts as
    identical when every field (distance, body, obstacle, witness points, normal, gradient; the
    boolean) is bitwise equal. The difference is the largest over those numbers.
    """
    same = total = 0
    worst = 0.0
    for scene, Q in zip(case.scenes, case.configs[kind], strict=True):
        new, old = CollisionWorld(case.robot, scene), base.CollisionWorld(case.robot, scene)
        for q in Q:
            for query in ("clearance", "self_clearance", "in_collision", "in_collision 0.02",
                          "min_distance"):
                if query.startswith("in_collision"):
                    margin = float(query.split()[1]) if " " in query else 0.0
                    a, b = new.in_collision(q, margin=margin), old.in_collision(q, margin=margin)
                    fields_a, fields_b = [float(a)], [float(b)]
                elif query == "min_distance":
                    fields_a, fields_b = [new.min_distance(q)], [old.min_distance(q)]
                else:
                    a, b = getattr(new, query)(q), getattr(old, query)(q)
                    if a is None and b is None:
                        continue
                    names = ("distance", "body", "obstacle", "p_robot", "p_other", "normal",
                             "grad_q")
                    fields_a = [np.asarray(getattr(a, f), dtype=float) for f in names]
                    fields_b = [np.asarray(getattr(b, f), dtype=float) for f in names]
                total += 1
                diff = max(float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
                           for x, y in zip(fields_a, fields_b, strict=True))
                same += all(np.array_equal(x, y) for x, y in zip(fields_a, fields_b,
                                                                   strict=True))
                worst = max(worst, diff)
    return same, total, worst


def settings_variant(w: CollisionWorld, variant: str) -> CollisionWorld:
    """A copy of the world (same robot and scene) with one coal setting changed."""
    v = CollisionWorld(w.robot, w.scene)
    if variant == "tol":
        for r in v._gd.distanceRequests:
            r.gjk_tolerance = 1e-9
    elif variant == "nowarm":
        for r in v._gd.collisionRequests:
            r.enable_cached_gjk_guess = False
    elif variant == "numpy":
        v._use_kernels(_kernels.NUMPY)
    return v


def run_robot(case: Case, rows: list[dict], rev: str, bullet) -> dict:
    robot = case.robot
    name = robot.name
    extra: dict = {"agreement": {}, "stages": None, "free_counts": None, "baseline": {}}
    extra["free_counts"] = [len(Q) for Q in case.configs["free"]]

    def add(bench: str, kind: str, us: np.ndarray, cpu_us: np.ndarray,
            calls: float | None = None, n: int | None = None) -> None:
        if len(us) == 0:
            return
        rows.append({"benchmark": bench, "robot": name, "configs": kind,
                     "median_us": float(np.median(us)), "mean_us": float(np.mean(us)),
                     "n": int(len(us)) if n is None else n, "git_rev": rev,
                     "cpu_median_us": float(np.median(cpu_us)),
                     "coal_calls_per_query": "" if calls is None else f"{calls:.2f}"})

    setup = pybullet_setup(robot) if bullet is not None else None
    for kind in ("free", "uniform"):
        W = case.worlds
        if not any(len(Q) for Q in case.configs[kind]):
            continue
        tol_worlds = [settings_variant(w, "tol") for w in W]
        nowarm = [settings_variant(w, "nowarm") for w in W]
        # name -> per-scene factory of the timed callable; all are timed scene by scene, in
        # turn, so that a colleague's load burst does not land on one benchmark only
        benches: dict[str, Callable[[int], Callable[[np.ndarray], object]]] = {}
        for method in ("distance", "clearance", "in_collision", "min_distance",
                       "distance_all_pairs"):
            benches[method] = lambda i, m=method, W=W: getattr(W[i], m)
        benches["pin.computeDistances (scene pairs, C++)"] = make_pin_distances(case, False)
        benches["pin.computeDistances (scene+self pairs, C++)"] = make_pin_distances(case, True)
        benches["pin.computeCollisions (scene+self, stop at first, C++)"] = (
            make_pin_collisions(case))
        benches["distance [gjk_tolerance 1e-9]"] = lambda i, v=tol_worlds: v[i].distance
        benches["clearance [gjk_tolerance 1e-9]"] = lambda i, v=tol_worlds: v[i].clearance
        benches["in_collision [no GJK warm start]"] = lambda i, v=nowarm: v[i].in_collision
        numpy_worlds = [settings_variant(w, "numpy") for w in W]
        for method in ("clearance", "in_collision"):
            benches[f"{method} [NumPy fallback kernels]"] = (
                lambda i, m=method, v=numpy_worlds: getattr(v[i], m))
        base_worlds = []
        if BASELINE is not None:
            base_rev, base = BASELINE
            base_worlds = [base.CollisionWorld(w.robot, w.scene) for w in W]
            for method in ("distance", "clearance", "in_collision"):
                benches[f"{method} [baseline {base_rev}]"] = (
                    lambda i, m=method, v=base_worlds: getattr(v[i], m))
        batched = ("distance_batch", "clearance_batch", "in_collision_batch")
        times: dict[str, list[float]] = {k: [] for k in [*benches, *batched, "pybullet"]}
        cpu: dict[str, list[float]] = {k: [] for k in times}
        n_batched = 0
        ours, theirs = [], []
        clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
        wall0, cpu0 = CLOCK_OVERHEAD_NS
        for i, Q in enumerate(case.configs[kind]):
            if len(Q) == 0:
                continue
            for key, make in benches.items():
                f = make(i)
                for q in Q[:WARMUP]:
                    f(q)
                for q in Q:
                    c0 = cpu_clock()
                    t0 = clock()
                    f(q)
                    t1 = clock()
                    c1 = cpu_clock()
                    times[key].append((t1 - t0 - wall0) / 1e3)
                    cpu[key].append((c1 - c0 - cpu0) / 1e3)
            for key in batched:
                f = getattr(W[i], key)
                f(Q[:WARMUP])
                c0 = cpu_clock()
                t0 = clock()
                f(Q)
                t1 = clock()
                c1 = cpu_clock()
                times[key].append((t1 - t0) / 1e3 / len(Q))
                cpu[key].append((c1 - c0) / 1e3 / len(Q))
            n_batched += len(Q)
            if setup is not None:
                p, client = bullet
                bw = BulletWorld(p, client, setup[0], robot, case.scenes[i], setup[1])
                for q in Q[:WARMUP]:
                    bw.distance(q)
                for q in Q:
                    c0 = cpu_clock()
                    t0 = clock()
                    db = bw.distance(q)
                    t1 = clock()
                    c1 = cpu_clock()
                    times["pybullet"].append((t1 - t0 - wall0) / 1e3)
                    cpu["pybullet"].append((c1 - c0 - cpu0) / 1e3)
                    theirs.append(db)
                    ours.append(W[i].distance(q))
                bw.remove()

        n_scene_pairs = int(np.sum(W[0]._pairs_flat >= 0))
        n_all_pairs = len(W[0]._gm.collisionPairs)
        for key in benches:
            calls: float | None = None
            if key in ("distance", "clearance", "in_collision", "min_distance",
                       "distance_all_pairs"):
                calls = count_calls(case, kind, key)
            elif key.startswith("pin.computeDistances (scene pairs"):
                calls = n_scene_pairs
            elif key.startswith("pin.computeDistances (scene+self"):
                calls = n_all_pairs
            add(key, kind, np.array(times[key]), np.array(cpu[key]), calls)
        for key in batched:
            add(key + " (per config; median over scenes)", kind, np.array(times[key]),
                np.array(cpu[key]), n=n_batched)

        # agreement of the references with `distance` (untimed)
        diffs_pin, diffs_all = [], []
        for i, Q in enumerate(case.configs[kind]):
            fpin = make_pin_distances(case, False)(i)
            for q in Q:
                d = W[i].distance(q)
                diffs_pin.append(abs(fpin(q) - d))
                diffs_all.append(abs(W[i].distance_all_pairs(q) - d))
        if BASELINE is not None:
            extra["baseline"][kind] = compare_with_baseline(case, kind, BASELINE[1])
        if diffs_pin:
            extra["agreement"][(kind, "pin.computeDistances")] = (np.max(diffs_pin),
                                                                  np.median(diffs_pin))
            extra["agreement"][(kind, "distance_all_pairs")] = (np.max(diffs_all),
                                                                np.median(diffs_all))

        if times["pybullet"]:
            add("pybullet getClosestPoints (all link/box pairs)", kind,
                np.array(times["pybullet"]), np.array(cpu["pybullet"]))
            ours_a, theirs_a = np.array(ours), np.array(theirs)
            free = ours_a > 0
            diff = np.abs(ours_a - theirs_a)
            nan = float("nan")
            extra["agreement"][(kind, "pybullet")] = {
                "n": len(ours_a),
                "free_max": float(diff[free].max()) if free.any() else nan,
                "free_median": float(np.median(diff[free])) if free.any() else nan,
                "free_p99": float(np.percentile(diff[free], 99)) if free.any() else nan,
                "sign_agree": float(np.mean((ours_a < 0) == (theirs_a < 0))),
                "signed_median": float(np.median((ours_a - theirs_a)[free]))
                if free.any() else nan,
                "all_max": float(diff.max()),
            }

    # stage breakdown of clearance on the free configurations
    extra["stages"] = profile_clearance(case)
    return extra


def markdown(rows: list[dict], robot: str) -> str:
    lines = ["| benchmark | free: median µs | free: mean µs | free: CPU median µs | "
             "uniform: median µs | uniform: mean µs | uniform: CPU median µs | "
             "n (free/uniform) | coal calls/query (free/uniform) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    names = list(dict.fromkeys(r["benchmark"] for r in rows if r["robot"] == robot))
    for b in names:
        r = {r["configs"]: r for r in rows if r["robot"] == robot and r["benchmark"] == b}
        f, u = r.get("free"), r.get("uniform")

        def cell(x: dict | None, key: str) -> str:
            if x is None:
                return "-"
            v = x[key]
            return f"{v:.1f}" if isinstance(v, float) else (str(v) if v != "" else "-")

        lines.append(f"| {b} | {cell(f, 'median_us')} | {cell(f, 'mean_us')} | "
                     f"{cell(f, 'cpu_median_us')} | {cell(u, 'median_us')} | "
                     f"{cell(u, 'mean_us')} | {cell(u, 'cpu_median_us')} | {cell(f, 'n')}/"
                     f"{cell(u, 'n')} | {cell(f, 'coal_calls_per_query')}/"
                     f"{cell(u, 'coal_calls_per_query')} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", nargs="*", default=["panda", "magician"])
    parser.add_argument("--no-pybullet", action="store_true")
    parser.add_argument("--quick", action="store_true",
                        help="4 scenes x 20 configurations, for trying the script out "
                        "(writes the CSV too)")
    parser.add_argument("--baseline", metavar="REV",
                        help="also time distance/clearance/in_collision of world.py at git "
                        "revision REV, in the same run")
    args = parser.parse_args()
    if args.quick:
        global N_SCENES, PER_SCENE
        N_SCENES, PER_SCENE = 4, 20

    start = time.time()
    load_start = load()
    rev = git_revision()
    print(f"# bench_geometry  rev {rev}  python {platform.python_version()}  "
          f"pinocchio {pin.__version__}  cpus {os.cpu_count()}  {platform.processor()}")
    print(f"load average at start (1/5/15 min): {load_start}")
    bullet = None
    if not args.no_pybullet:
        try:
            import pybullet as p

            bullet = (p, p.connect(p.DIRECT))
            print(f"pybullet {p.getAPIVersion()} available")
        except ImportError:
            print("pybullet not installed: comparison skipped")

    global CLOCK_OVERHEAD_NS, BASELINE
    if args.baseline:
        BASELINE = (args.baseline, load_baseline(args.baseline))
        print(f"baseline: world.py at {args.baseline}")
    print(f"bound kernels: {'numba' if _kernels.USE_NUMBA else 'NumPy fallback'}")
    CLOCK_OVERHEAD_NS = calibrate_clocks()
    print(f"timer overhead subtracted: wall {CLOCK_OVERHEAD_NS[0]} ns, thread CPU "
          f"{CLOCK_OVERHEAD_NS[1]} ns")
    rows: list[dict] = []
    extras = {}
    factories = {"panda": panda, "magician": magician}
    for name in args.robots:
        factory = factories.get(name)
        if factory is None:
            print(f"robot {name} not available: skipped")
            continue
        robot = factory()
        rng = np.random.default_rng([SEED, len(name)])
        t0 = time.time()
        case = build_case(robot, rng)
        print(f"{name}: scenes and configurations ready in {time.time() - t0:.1f} s; free "
              f"configurations per scene: {[len(Q) for Q in case.configs['free']]}")
        t0 = time.time()
        extras[name] = run_robot(case, rows, rev, bullet)
        print(f"{name}: measured in {time.time() - t0:.1f} s")

    CSV_PATH.parent.mkdir(parents=True, exist_ok=True)
    with CSV_PATH.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.3f}" if isinstance(v, float) else v)
                             for k, v in r.items()})

    for name, extra in extras.items():
        print(f"\n## {name}\n")
        print(markdown(rows, name))
        get = {(r["benchmark"], r["configs"]): r for r in rows if r["robot"] == name}
        pairs = [("distance_all_pairs", "distance", "distance_all_pairs"),
                 ("pin.computeDistances (scene pairs, C++)", "distance", "pin.computeDistances"),
                 ("pin.computeDistances (scene pairs, C++)", "clearance", "pin.computeDistances"),
                 ("pin.computeDistances (scene+self pairs, C++)", "min_distance",
                  "pin.computeDistances(+self)"),
                 ("pin.computeCollisions (scene+self, stop at first, C++)", "in_collision",
                  "pin.computeCollisions"),
                 ("pybullet getClosestPoints (all link/box pairs)", "distance", "pybullet"),
                 ("pybullet getClosestPoints (all link/box pairs)", "clearance", "pybullet"),
                 ("pybullet getClosestPoints (all link/box pairs)", "in_collision", "pybullet")]
        for col, label in (("median_us", "wall-clock"), ("cpu_median_us", "CPU-time")):
            print(f"\nratios of {label} medians (reference / ours; > 1: ours is faster):")
            for kind in ("free", "uniform"):
                parts = []
                for ref, ours, short in pairs:
                    if (ref, kind) in get and (ours, kind) in get:
                        ratio = get[(ref, kind)][col] / get[(ours, kind)][col]
                        parts.append(f"{short}/{ours} {ratio:.2f}")
                print(f"  {kind}: " + ", ".join(parts))
        print("\nagreement with `distance` (max / median |difference|, m):")
        for key, val in extra["agreement"].items():
            if isinstance(val, dict):
                print(f"  {key[0]} {key[1]}: n={val['n']}, free configs max {val['free_max']:.2e}"
                      f", median {val['free_median']:.2e}, p99 {val['free_p99']:.2e}, "
                      f"median of (ours - pybullet) {val['signed_median']:+.2e}; "
                      f"collision verdict (d<0) agrees on {100 * val['sign_agree']:.1f}%; "
                      f"max over all {val['all_max']:.2e}")
            else:
                print(f"  {key[0]} {key[1]}: max {val[0]:.2e}, median {val[1]:.2e}")
        for kind, (same, total, worst) in extra["baseline"].items():
            print(f"  {kind} baseline {BASELINE[0]}, same queries in lockstep: {same}/{total} "
                  f"answers bitwise identical, max |difference| {worst:.2e}")
        med, mean, wrapped = extra["stages"]
        total = get[("clearance", "free")]["median_us"]
        print(f"\nclearance stages, free configurations (clearance median {total:.1f} µs "
              f"unwrapped, {wrapped:.1f} µs with the timing wrappers):")
        print("| stage | median µs | mean µs | share of summed medians |")
        print("|---|---:|---:|---:|")
        for s, a, b in zip(STAGES, med, mean, strict=True):
            print(f"| {s} | {a:.1f} | {b:.1f} | {100 * a / med.sum():.0f}% |")
        print(f"| sum | {med.sum():.1f} | {mean.sum():.1f} | |")

    if bullet is not None:
        bullet[0].disconnect(bullet[1])
    print(f"\nwrote {CSV_PATH.relative_to(ROOT)} ({len(rows)} rows)")
    print(f"load average at end (1/5/15 min): {load()}; total {time.time() - start:.0f} s")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
