"""The sphere covers of :mod:`cbfinc.geometry.sphere_cover`: conservative (every vertex, surface
point and interior point of every body inside its cover), deterministic, sized as asked, and
their slack figure right on a case with a known answer."""

from __future__ import annotations

import coal
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from cbfinc.errors import InvalidInputError
from cbfinc.geometry.sphere_cover import (
    build_robot_sphere_cover,
    cover_body,
    cover_polytope,
    estimate_slack,
    inside_body,
    robot_sphere_cover,
)
from cbfinc.robots import magician, panda
from cbfinc.robots.robot import CollisionBody

SEED = 20261225


@pytest.fixture(scope="module", params=["panda", "magician"])
def robot_and_cover(request):
    robot = panda() if request.param == "panda" else magician()
    return robot, robot_sphere_cover(robot)


def _covered(X: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(P,) whether each point lies in some ball."""
    d2 = np.sum((X[:, None, :] - centers[None]) ** 2, axis=2)
    return np.any(d2 <= radii[None] ** 2, axis=1)


def _boundary_points(body: CollisionBody, rng: np.random.Generator, n: int) -> np.ndarray:
    """The body's vertices (a polytope's; a cylinder's cap rims) and ``n`` random points on its
    surface, in the joint frame."""
    s = body.shape
    M = body.placement
    if isinstance(s, coal.Cylinder):
        ang = rng.uniform(0, 2 * np.pi, n)
        z = rng.choice([-1.0, 1.0], n) * s.halfLength
        local = np.c_[s.radius * np.cos(ang), s.radius * np.sin(ang), z]
        return local @ M[:3, :3].T + M[:3, 3]
    hull = ConvexHull(body.points)
    tri = body.points[hull.simplices[rng.integers(len(hull.simplices), size=n)]]
    w = rng.dirichlet(np.ones(3), size=n)
    return np.concatenate([body.points[hull.vertices], np.einsum("nk,nkd->nd", w, tri)])


def _interior_points(body: CollisionBody, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` random points inside the body (rejection in its points' bounding box)."""
    lo, hi = body.points.min(axis=0), body.points.max(axis=0)
    out = []
    while sum(len(o) for o in out) < n:
        X = rng.uniform(lo, hi, size=(4 * n, 3))
        out.append(X[inside_body(body, X)])
    return np.concatenate(out)[:n]


def test_every_body_inside_its_cover(robot_and_cover):
    robot, cover = robot_and_cover
    rng = np.random.default_rng(SEED)
    assert len(cover.bodies) == len(robot.bodies)
    for body, bc in zip(robot.bodies, cover.bodies, strict=True):
        assert (bc.body, bc.link, bc.joint) == (body.name, body.link, body.joint)
        X = np.concatenate([_boundary_points(body, rng, 3000), _interior_points(body, rng, 3000)])
        inside = _covered(X, bc.centers, bc.radii)
        assert inside.all(), f"{body.name}: {np.count_nonzero(~inside)} points outside"


def test_the_check_sees_a_cover_too_small(robot_and_cover):
    """The containment check can fail (and the cover is tight): shrinking every radius by 5 %
    leaves surface points out, on every body."""
    robot, cover = robot_and_cover
    rng = np.random.default_rng(SEED)
    for body, bc in zip(robot.bodies, cover.bodies, strict=True):
        X = _boundary_points(body, rng, 2000)
        assert not _covered(X, bc.centers, 0.95 * bc.radii).all(), body.name


def test_flat_arrays_match_the_bodies(robot_and_cover):
    robot, cover = robot_and_cover
    k = 0
    for i, bc in enumerate(cover.bodies):
        S = len(bc.radii)
        assert np.array_equal(cover.centers[k:k + S], bc.centers)
        assert np.array_equal(cover.radii[k:k + S], bc.radii)
        assert np.all(cover.body_index[k:k + S] == i)
        assert np.all(cover.joint[k:k + S] == robot.bodies[i].joint)
        assert (cover.body_start[i], cover.body_start[i + 1]) == (k, k + S)
        # the body's bound holds each of its balls (the triangle inequality's margin: 1e-12 m)
        reach = np.linalg.norm(bc.centers - cover.bound_centers[i], axis=1) + bc.radii
        assert np.all(reach <= cover.bound_radii[i] + 1e-12)
        assert cover.bound_radii[i] >= robot.bodies[i].sphere_radius - 1e-12
        k += S
    assert k == len(cover.radii)


def test_cover_is_deterministic_and_cached():
    robot = panda()
    a, b = build_robot_sphere_cover(robot), build_robot_sphere_cover(robot)
    assert np.array_equal(a.centers, b.centers) and np.array_equal(a.radii, b.radii)
    c = build_robot_sphere_cover(panda())  # another robot object: the same cover
    assert np.array_equal(a.centers, c.centers) and np.array_equal(a.radii, c.radii)
    assert robot_sphere_cover(robot) is robot_sphere_cover(robot)


def test_sphere_count_as_asked():
    body = panda().bodies[3]
    for n in (1, 5, 12, 40):
        centers, radii = cover_body(body, n)
        assert centers.shape == (n, 3) and radii.shape == (n,)
    # many spheres add far less volume than the one bounding ball
    one, many = (estimate_slack(body, *cover_body(body, n), samples=50_000)[0] for n in (1, 32))
    assert many < 0.4 * one


def test_slack_figure_of_a_cube_in_its_circumsphere():
    """One ball around the unit cube: slack = 4/3·π·(√3/2)³ − 1 ≈ 1.7207 m³."""
    body = CollisionBody("cube", "cube", 0, coal.Box(1.0, 1.0, 1.0), np.eye(4), np.zeros(3),
                         float(np.sqrt(3) / 2),
                         np.array([[x, y, z] for x in (-.5, .5) for y in (-.5, .5)
                                   for z in (-.5, .5)]))
    centers, radii = cover_body(body, 1)
    assert np.allclose(centers, 0.0, atol=1e-9)
    assert radii[0] == pytest.approx(np.sqrt(3) / 2, abs=1e-8)
    slack, err = estimate_slack(body, centers, radii, samples=400_000, seed=1)
    exact = 4 / 3 * np.pi * (np.sqrt(3) / 2) ** 3 - 1.0
    assert abs(slack - exact) < 4 * err
    assert estimate_slack(body, centers, radii, seed=1) == estimate_slack(body, centers, radii,
                                                                          seed=1)


def test_slack_per_body_is_bounded(robot_and_cover):
    """A regression guard on the cover's quality: the added volume of the bigger bodies stays
    under 1.2 × their own (measured 0.6-1.0 ×, docs/performance.md)."""
    robot, cover = robot_and_cover
    for body, bc in zip(robot.bodies, cover.bodies, strict=True):
        if len(bc.radii) < 8:
            continue
        slack, _ = estimate_slack(body, bc.centers, bc.radii, samples=50_000)
        assert 0 < slack < 1.2 * bc.body_volume, body.name


@pytest.mark.parametrize("shape", [coal.Sphere(0.05), coal.Capsule(0.04, 0.3)])
def test_round_primitives_covered(shape):
    M = np.eye(4)
    M[:3, :3] = coal.Quaternion(0.9, 0.1, 0.3, 0.2).normalized().toRotationMatrix()
    M[:3, 3] = [0.1, -0.2, 0.3]
    body = CollisionBody("p", "p", 1, shape, M, M[:3, 3].copy(), 0.2,
                         np.zeros((8, 3)))  # points unused by these shapes
    centers, radii = cover_body(body, 6)
    rng = np.random.default_rng(SEED)
    # points in the shape's bounding box, kept where inside the shape, plus its surface points
    R = shape.radius
    half = R + (shape.halfLength if isinstance(shape, coal.Capsule) else 0.0)
    L = rng.uniform(-1, 1, size=(40_000, 3)) * [R, R, half]
    X = L @ M[:3, :3].T + M[:3, 3]
    X = X[inside_body(body, X)]
    assert len(X) > 10_000 and _covered(X, centers, radii).all()
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    z = np.zeros((2000, 3))
    if isinstance(shape, coal.Capsule):
        z[:, 2] = rng.uniform(-shape.halfLength, shape.halfLength, 2000)
    S = (z + R * u) @ M[:3, :3].T + M[:3, 3]
    assert _covered(S, centers, radii).all()


def test_bad_inputs():
    with pytest.raises(InvalidInputError):
        cover_polytope(np.zeros((4, 3)), 0)
    with pytest.raises(InvalidInputError):
        cover_polytope(np.full((4, 3), np.nan), 3)
    with pytest.raises(InvalidInputError):
        robot_sphere_cover("panda")
