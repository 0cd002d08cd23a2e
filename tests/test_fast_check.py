"""The compiled sphere-cover-first state check (cbfinc.compiled.sphere_check) against
CollisionWorld's exact check, on random and near-contact configurations of every robot."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.compiled import gjk as _gjk
from cbfinc.compiled import sphere_check as sc
from cbfinc.geometry import CollisionWorld
from cbfinc.geometry.fast_check import FastStateCheck
from cbfinc.methods import get_profile
from cbfinc.robots import load_robot

pytestmark = pytest.mark.skipif(not sc.USE_NUMBA, reason="the compiled check needs numba")


def _scenes(name: str) -> tuple:
    robot = load_robot(name)
    if name == "mbm-panda":
        from cbfinc.experiments.mbm import read_mbm

        ps = list(read_mbm())
        return robot, [p.scene for p in ps[::70]]  # one per family: boxes and cylinders
    return robot, [p.scene for p in get_profile(robot).problem_set("hard").problems[:2]]


@pytest.fixture(scope="module", params=["panda", "magician", "mbm-panda"])
def robot_scenes(request):
    return _scenes(request.param)


def _boundary(world: CollisionWorld, free: np.ndarray, hit: np.ndarray, steps: int = 40
              ) -> np.ndarray:
    """A configuration within ~|hit - free| / 2**steps of the contact between the two."""
    a, b = free.copy(), hit.copy()
    for _ in range(steps):
        m = 0.5 * (a + b)
        if world.in_collision(m):
            b = m
        else:
            a = m
    return np.array([a, b])


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_verdicts_equal_the_exact_check(robot_scenes, margin):
    robot, scenes = robot_scenes
    rng = np.random.default_rng(7)
    n_near = 0
    for scene in scenes:
        world = CollisionWorld(robot, scene)
        check = FastStateCheck(world)
        Q = robot.sample_uniform(rng, 1500)
        exact = np.array([world.in_collision(q, margin=margin) for q in Q])
        # near contact: the boundary between free and colliding configurations
        free, hit = Q[~exact][:15], Q[exact][:15]
        near = [_boundary(world, f, h) for f, h in zip(free, hit, strict=False)]
        if near and margin == 0.0:
            Qn = np.concatenate(near)
            Q = np.concatenate([Q, Qn])
            exact = np.concatenate([exact, [world.in_collision(q) for q in Qn]])
            n_near += len(Qn)
        v = check.verdicts(Q, margin=margin)
        decided = v != sc.UNDECIDED
        # every decided verdict is the exact one; the undecided go to coal
        assert np.array_equal(v[decided] == sc.HIT, exact[decided])
        assert np.array_equal(check.in_collision_batch(Q, margin=margin), exact)
        assert exact.any() and not exact.all()
    assert margin > 0.0 or n_near > 0


@pytest.mark.parametrize("kind", [_gjk.BOX, _gjk.SPHERE, _gjk.CAPSULE, _gjk.CYLINDER])
def test_point_distance_matches_reference(kind):
    rng = np.random.default_rng(kind)
    row = np.zeros(22)
    row[0:3] = rng.normal(size=3)
    Rm = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    row[6:15] = Rm.T.ravel()  # column by column
    row[18] = kind
    row[19:22] = [0.3, 0.5, 0.2] if kind == _gjk.BOX else [0.3, 0.5, 0.0]
    box_f = row[None, :].copy()
    for p in row[0:3] + rng.normal(scale=0.6, size=(300, 3)):
        d = sc.point_obstacle_distance(p[0], p[1], p[2], box_f, 0, 0.0)
        assert d == pytest.approx(sc.point_obstacle_distance_py(p, row), abs=1e-12)
    # a point on the surface along the local x axis: distance 0
    surface = row[0:3] + Rm[:, 0] * 0.3
    assert sc.point_obstacle_distance(*surface, box_f, 0, 0.0) == pytest.approx(0.0, abs=1e-12)


def test_point_distance_against_coal():
    """A tiny sphere's distance to each primitive, by coal, equals the point distance."""
    import coal

    rng = np.random.default_rng(3)
    shapes = {_gjk.BOX: coal.Box(0.6, 1.0, 0.4), _gjk.SPHERE: coal.Sphere(0.3),
              _gjk.CAPSULE: coal.Capsule(0.3, 1.0), _gjk.CYLINDER: coal.Cylinder(0.3, 1.0)}
    for kind, shape in shapes.items():
        row = np.zeros(22)
        row[6:15] = np.eye(3).ravel()
        row[18] = kind
        row[19:22] = _gjk.shape_constants(shape)[1]
        for p in rng.uniform(-1.5, 1.5, size=(50, 3)):
            d = sc.point_obstacle_distance_py(p, row)
            if d < 0.01:
                continue
            req, res = coal.DistanceRequest(), coal.DistanceResult()
            t = coal.Transform3s()
            t.setTranslation(p)
            dc = coal.distance(shape, coal.Transform3s(), coal.Sphere(1e-9), t, req, res)
            assert d == pytest.approx(dc, abs=1e-6)


def test_bisection_fill_is_ompls_order():
    from cbfinc.compiled.piece_kernels import bisection_order

    for n in (2, 3, 7, 16, 51):
        out = np.zeros(3 * n, dtype=np.int64)
        sc.bisection_fill(n, out)
        assert np.array_equal(out[: n - 1] / n, bisection_order(n))
