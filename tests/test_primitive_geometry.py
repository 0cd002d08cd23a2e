"""Exact geometry of cylinders, spheres and capsules: CollisionWorld against coal, and the
compiled path (GJK with a support function per kind) against the exact one.

Tolerances: distances of separated pairs agree with coal's to 1e-8 m (curved shapes: both GJKs
converge linearly; ours stops at 1e-10 m absolute, coal at 1e-9 relative); collision verdicts
agree exactly away from contact (|d| > 1e-6 m, where neither GJK's tolerance can flip them).
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest

from cbfinc.compiled import gjk as _gjk
from cbfinc.compiled import scene_search as _scene_search
from cbfinc.geometry import (
    CollisionWorld,
    MotionCheckSettings,
    MotionValidator,
)
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Capsule, Cylinder, Scene, Sphere

needs_numba = pytest.mark.skipif(not _scene_search.USE_NUMBA, reason="numba kernels disabled")


def _quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q)


def primitive_scene(seed: int, n: int = 6, boxes: int = 1, moving: bool = False) -> Scene:
    """Random cylinders, spheres and capsules (and a box) within the Panda's reach."""
    rng = np.random.default_rng(seed)
    kinds = [Cylinder, Sphere, Capsule]
    shapes = []
    for i in range(n):
        r, phi = rng.uniform(0.3, 0.7), rng.uniform(-math.pi, math.pi)
        c = [r * math.cos(phi), r * math.sin(phi), rng.uniform(0.1, 0.9)]
        v = rng.uniform(-0.1, 0.1, 3) if moving else np.zeros(3)
        cls = kinds[i % 3]
        dims = {"radius": rng.uniform(0.03, 0.12)}
        if cls is not Sphere:
            dims["length"] = rng.uniform(0.05, 0.4)
        shapes.append(cls.from_quat(c, _quat(rng), v, **dims))
    box = tuple(Box([0.5, 0.0, 0.2], [0.05, 0.1, 0.05]) for _ in range(boxes))
    return Scene(box, True, tuple(shapes))


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _coal_pair_distances(world: CollisionWorld, q: np.ndarray, t: float = 0.0) -> np.ndarray:
    """(B, K) signed distances of every robot body against every obstacle, from coal objects
    built here from each primitive's definition (not the world's geometry model)."""
    robot = world.robot
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    scene = world.scene.at(t)
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = 1e-10
    out = np.empty((len(robot.bodies), len(scene)))
    for i, b in enumerate(robot.bodies):
        M = data.oMi[b.joint] * pin.SE3(b.placement)
        Tb = coal.Transform3s(M.rotation, M.translation)
        for k, o in enumerate(scene.obstacles):
            if isinstance(o, Box):
                shape = coal.Box(*(2.0 * o.half_extents))
            elif isinstance(o, Cylinder):
                shape = coal.Cylinder(o.radius, o.length)
            elif isinstance(o, Capsule):
                shape = coal.Capsule(o.radius, o.length)
            else:
                shape = coal.Sphere(o.radius)
            out[i, k] = coal.distance(b.shape, Tb, shape, coal.Transform3s(o.rotation, o.center),
                                      req, coal.DistanceResult())
    return out


@needs_numba
@pytest.mark.parametrize("seed", range(3))
def test_distances_and_collisions_equal_coals(panda, seed) -> None:
    """Random configurations among random primitives: the world's scene distance (compiled
    search where it answers, coal where a pair touches) is the least link-hull / primitive
    distance of coal, and its collision verdict coal's."""
    world = CollisionWorld(panda, primitive_scene(seed), t=0.0)
    assert world._search_constants is not None  # the compiled search is in use
    rng = np.random.default_rng(10 + seed)
    compiled = colliding = 0
    for q in panda.sample_uniform(rng, 120):
        ref = _coal_pair_distances(world, q)
        ref = np.where(world._scene_pair[:, :len(world.scene)] >= 0, ref, np.inf)
        d_ref = min(float(ref.min()), world.distance_all_pairs(q))  # the floor from coal too
        fast = world._compiled_clearance(q, None, True, False)
        if fast is not None:
            compiled += 1
            assert fast == pytest.approx(d_ref, abs=1e-8)
        assert world.distance(q) == pytest.approx(d_ref, abs=1e-8)
        if abs(d_ref) > 1e-6:
            hit = world.in_collision(q, self_collision=False)
            assert hit == (d_ref < 0.0)
            colliding += hit
        c = world.clearance(q)
        assert c.distance == pytest.approx(d_ref, abs=1e-8)
        if c.obstacle >= 0 and c.distance > 1e-6:
            # the witness on the obstacle lies on that primitive's surface as we define it
            o = world.scene.obstacles[c.obstacle]
            assert abs(float(o.signed_distance(c.p_other[None])[0])) < 1e-7
            np.testing.assert_allclose(c.p_robot - c.p_other, c.distance * c.normal, atol=1e-9)
    assert compiled > 40 and colliding > 5


@needs_numba
def test_compiled_gjk_loads_each_kind_as_coal_does(panda) -> None:
    """The kernels' own loader (set_box, a kind code in the packed row) against coal, each
    Panda hull against each kind at random poses: separated pairs to 1e-8 m, certified lower
    bounds, overlaps only where coal finds contact."""
    from test_gjk import _Shapes

    shapes = [b.shape for b in panda.bodies]
    packed = _Shapes(shapes)
    rng = np.random.default_rng(4)
    seen = {"cylinder": 0, "sphere": 0, "capsule": 0, "box": 0}
    for k in range(240):
        scene = primitive_scene(k, n=3, boxes=1)
        o = scene.obstacles[1 + k % 3] if k % 4 else scene.obstacles[0]
        i = int(rng.integers(len(shapes)))
        Ra = pin.Quaternion(*_quat(rng)).normalized().matrix()
        ta = o.center + rng.normal(size=3) * 0.12
        packed.load(0, i, Ra, ta)
        row = np.zeros((1, 22))
        row[0, 0:3] = o.center
        row[0, 6:15] = o.rotation.T.ravel()
        row[0, 15:18] = o.local_half_extents
        kind, params, _, _ = _gjk.shape_constants(o.coal_shape())
        row[0, 18], row[0, 19:22] = kind, params
        _gjk.set_box(packed.F, packed.I, 1, row, 0, 0.0)
        status, d, lower = _gjk.gjk_distance(packed.F, packed.I, packed.verts, packed.adj,
                                             math.inf)
        req = coal.DistanceRequest()
        req.enable_signed_distance = True
        req.gjk_tolerance = 1e-10
        d_coal = coal.distance(shapes[i], coal.Transform3s(Ra, ta), o.coal_shape(),
                               coal.Transform3s(o.rotation, o.center), req,
                               coal.DistanceResult())
        assert lower <= max(d_coal, 0.0) + 1e-9
        if status == _gjk.OVERLAP:
            assert d_coal < 1e-6
            continue
        assert abs(d - d_coal) < 1e-8, (o, d, d_coal)
        seen[o.kind] += 1
    assert min(seen.values()) > 10, seen


@needs_numba
def test_first_collision_equals_state_by_state_among_primitives(panda) -> None:
    """The many-state kernel (bounds through the primitives' bounding boxes, GJK on the exact
    shapes) gives the verdicts of the per-state exact check, moving primitives included."""
    rng = np.random.default_rng(7)
    hits = compared = 0
    for seed in range(3):
        world = CollisionWorld(panda, primitive_scene(seed, moving=seed == 2))
        assert world._batch is not None
        for _ in range(12):
            q0, q1 = panda.sample_uniform(rng), panda.sample_uniform(rng)
            X = np.ascontiguousarray(q0 + np.linspace(0.0, 1.0, 30)[:, None] * (q1 - q0))
            tx = np.linspace(0.0, 1.0, 30)
            for margin in (0.0, 0.02):
                expected = next((i for i in range(len(X)) if world.in_collision(
                    X[i], float(tx[i]), margin=margin)), len(X))
                assert world.first_collision(X, tx, margin=margin) == expected
                compared += 1
                hits += expected < len(X)
    assert compared == 72 and 10 < hits < 72


@needs_numba
def test_certified_motion_check_compiled_equals_the_python_loop(panda) -> None:
    """The certified segment check (compiled) and its Python loop: same verdicts and query
    counts among primitives; and a segment straight through a cylinder is refused."""
    scene = primitive_scene(1)
    validator = MotionValidator(CollisionWorld(panda, scene), MotionCheckSettings(margin=0.0))
    world = validator.world
    rng = np.random.default_rng(8)
    outcomes = []
    starts = [q for q in panda.sample_uniform(rng, 200) if world.min_distance(q) > 0.01]
    for q0 in starts[:30]:
        for length in (0.1, 1.0):
            step = rng.normal(size=panda.n_dof)
            q1 = np.clip(q0 + length * step / np.linalg.norm(step), panda.lower, panda.upper)
            world._memo = None
            c0 = validator.checks
            fast = validator._segment_certified(q0, q1, 0.0, 0.0)
            c1 = validator.checks
            slow = validator._segment_certified_python(q0, q1, 0.0, 0.0)
            assert (fast, c1 - c0) == (slow, validator.checks - c1)
            outcomes.append(fast)
            if fast:  # a certified-free segment is free on a dense exact re-check
                for s in np.linspace(0.0, 1.0, 40):
                    assert world.min_distance(q0 + s * (q1 - q0)) > 0.0
    assert True in outcomes and False in outcomes


def test_a_thin_post_is_not_its_bounding_box(magician_robot) -> None:
    """A configuration inside a cylinder's bounding box but outside the cylinder is free, and
    the distance is the cylinder's (a box stand-in would call it a collision)."""
    robot = magician_robot
    world0 = CollisionWorld(robot, Scene((), False))
    rng = np.random.default_rng(3)
    found = 0
    for q in robot.sample_uniform(rng, 400):
        if world0.in_collision(q):
            continue
        # put a vertical cylinder so that the corner of its bounding box reaches the robot's
        # closest-point direction: its box would overlap the robot, the cylinder does not
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, q)
        b = robot.bodies[-1]
        p = (data.oMi[b.joint] * pin.SE3(b.placement)).translation
        r = 0.05
        centre = p + np.array([r + 0.01, r + 0.01, 0.0]) * 1.0
        cyl = Cylinder(centre, r, 0.05)
        world = CollisionWorld(robot, Scene((), False, (cyl,)))
        boxed = CollisionWorld(robot, Scene((Box(centre, [r, r, 0.025]),), False))
        d, d_box = world.distance(q), boxed.distance(q)
        if d > 1e-3 and d_box < 0.0:
            found += 1
            assert not world.in_collision(q) and boxed.in_collision(q)
            assert d == pytest.approx(world.distance_all_pairs(q), abs=1e-8)
    assert found > 0


def test_collision_report_names_the_primitive(magician_robot) -> None:
    from cbfinc.geometry.collision_report import describe_collision

    robot = magician_robot
    q = np.zeros(robot.n_dof)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    b = robot.bodies[-1]
    p = (data.oMi[b.joint] * pin.SE3(b.placement)).translation
    scene = Scene((Box([5.0, 5.0, 1.0], [0.1, 0.1, 0.1]),), False, (Sphere(p, 0.03),))
    text = describe_collision(CollisionWorld(robot, scene), q)
    assert text is not None and "and sphere 1" in text, text
