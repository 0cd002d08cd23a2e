"""The compiled GJK (cbfinc.compiled.gjk) against coal, on the robots' own shapes."""

from __future__ import annotations

import math

import coal
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cbfinc.compiled import gjk as _gjk
from cbfinc.robots import load_robot

needs_numba = pytest.mark.skipif(not _gjk.USE_NUMBA, reason="numba kernels disabled")


def _rotation(rng: np.random.Generator) -> np.ndarray:
    return Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()


class _Shapes:
    """Packed shapes with a Python loader for the work arrays (as set_body does in kernels)."""

    def __init__(self, shapes: list) -> None:
        self.shapes = shapes
        self.kinds, self.params, self.spans, self.verts, self.adj = _gjk.pack_shapes(shapes)
        self.F, self.I = _gjk.scratch()

    def load(self, s: int, i: int, R: np.ndarray, t: np.ndarray) -> None:
        self.I[_gjk.SHAPE_INTS * s] = self.kinds[i]
        self.I[_gjk.SHAPE_INTS * s + 1: _gjk.SHAPE_INTS * (s + 1)] = self.spans[i]
        self.F[_gjk.PRM + s] = self.params[i]
        self.F[_gjk.ROT + 4 * s: _gjk.ROT + 4 * s + 3] = R
        self.F[_gjk.ROT + 4 * s + 3] = t

    def load_against_random_box(self, i: int, rng: np.random.Generator) -> tuple:
        """Load shape ``i`` and the last shape (a box, re-sized) at random poses near the
        origin; returns ((Ra, ta), (Rb, tb), half extents) for the reference query."""
        Ra, ta = _rotation(rng), rng.normal(size=3) * 0.1
        Rb, tb = _rotation(rng), rng.normal(size=3) * 0.15
        half = rng.uniform(0.02, 0.2, size=3)
        self.load(0, i, Ra, ta)
        self.load(1, len(self.shapes) - 1, Rb, tb)
        self.F[_gjk.PRM + 1] = half
        return (Ra, ta), (Rb, tb), half

    def distance(self) -> tuple[int, float, float, np.ndarray, np.ndarray]:
        status, d, lower = _gjk.gjk_distance(self.F, self.I, self.verts, self.adj, math.inf)
        return (status, d, lower, self.F[_gjk.WITNESS_A].copy(), self.F[_gjk.WITNESS_B].copy())


def _coal_distance(a, Ta, b, Tb) -> float:
    req = coal.DistanceRequest()
    req.gjk_tolerance = 1e-10
    req.enable_signed_distance = True
    return coal.distance(a, coal.Transform3s(*Ta), b, coal.Transform3s(*Tb), req,
                         coal.DistanceResult())


def _contains(shape, R, t, p, tol=1e-9) -> bool:
    """Whether world point p lies in the shape (a hull: every face's half-space)."""
    x = R.T @ (p - t)
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    d = coal.distance(shape, coal.Transform3s(np.eye(3), np.zeros(3)), coal.Sphere(1e-12),
                      coal.Transform3s(np.eye(3), x), req, coal.DistanceResult())
    return d <= tol


ROBOT_SHAPES = {name: [b.shape for b in load_robot(name).bodies] for name in ("panda", "magician")}
EXTRA_SHAPES = [coal.Sphere(0.07), coal.Capsule(0.04, 0.3), coal.Cylinder(0.05, 0.2),
                coal.Box(0.1, 0.2, 0.05)]


@needs_numba
@pytest.mark.parametrize("name", ["panda", "magician", "extra"])
def test_distance_to_a_box_equals_coals(name: str) -> None:
    """Every shape against random oriented boxes: separated pairs give coal's distance (to
    1e-8 m), witness points on the shapes |pa − pb| = d, and a lower bound that is certified
    (<= coal's distance) and tight; pairs coal finds in contact are never called separated."""
    shapes = ROBOT_SHAPES.get(name, EXTRA_SHAPES)
    packed = _Shapes([*shapes, coal.Box(1.0, 1.0, 1.0)])  # the last one is re-sized below
    rng = np.random.default_rng(0)
    separated = overlapping = deep = 0
    for i, shape in enumerate(shapes):
        for _ in range(120):
            (Ra, ta), (Rb, tb), half = packed.load_against_random_box(i, rng)
            status, d, lower, pa, pb = packed.distance()
            box = coal.Box(*(2.0 * half))
            d_coal = _coal_distance(shape, (Ra, ta), box, (Rb, tb))
            assert lower <= max(d_coal, 0.0) + 1e-9
            if status == _gjk.OVERLAP:
                overlapping += 1
                assert d_coal < 1e-6
                # minus a certified depth: coal's EPA finds at least that much penetration
                assert d <= 0.0 and d_coal <= d + 1e-8
                deep += d < -1e-6
                continue
            separated += 1
            assert d_coal > 0.0
            assert abs(d - d_coal) < 1e-8
            assert d - lower < 1e-8
            assert abs(np.linalg.norm(pa - pb) - d) < 1e-9
            assert _contains(shape, Ra, ta, pa) and _contains(box, Rb, tb, pb)
    assert separated > 100 and overlapping > 20 and deep > 10  # every branch was exercised


@needs_numba
def test_distance_between_robot_bodies_equals_coals() -> None:
    """Body against body (the self pairs' query), Panda hulls and boxes, Magician cylinders."""
    rng = np.random.default_rng(1)
    for shapes in ROBOT_SHAPES.values():
        packed = _Shapes(shapes)
        for _ in range(300):
            i, j = rng.integers(len(shapes), size=2)
            Ra, ta = _rotation(rng), rng.normal(size=3) * 0.12
            Rb, tb = _rotation(rng), rng.normal(size=3) * 0.12
            packed.load(0, i, Ra, ta)
            packed.load(1, j, Rb, tb)
            status, d, lower, _, _ = packed.distance()
            d_coal = _coal_distance(shapes[i], (Ra, ta), shapes[j], (Rb, tb))
            assert lower <= max(d_coal, 0.0) + 1e-9
            if status == _gjk.SEPARATED:
                assert abs(d - d_coal) < 1e-8
            else:
                assert d_coal < 1e-6


@needs_numba
def test_stop_above_answers_the_threshold_question_as_the_full_distance() -> None:
    """With ``stop_above`` = x, GJK stops at a separating plane of gap >= x (status ABOVE) only
    where the full distance is >= x, and otherwise returns exactly the full call's answer:
    the callers' tests (``lower >= x`` to skip a pair; ``d < best`` to take one) decide alike."""
    shapes = [*ROBOT_SHAPES["panda"], *ROBOT_SHAPES["magician"]]
    packed = _Shapes([*shapes, coal.Box(1.0, 1.0, 1.0)])
    rng = np.random.default_rng(3)
    stopped = full = 0
    for _ in range(600):
        i = int(rng.integers(len(shapes)))
        packed.load_against_random_box(i, rng)
        status, d, lower, _, _ = packed.distance()
        x = float(rng.uniform(-0.01, 0.1))
        cut = _gjk.gjk_distance(packed.F, packed.I, packed.verts, packed.adj, x)
        if cut[0] == _gjk.ABOVE:
            stopped += 1
            assert status == _gjk.SEPARATED and x <= cut[2] <= d + 1e-12 and cut[2] > 0.0
            assert cut[1] >= d - 1e-12  # GJK's upper bound at the stop
        else:
            full += 1
            assert cut == (status, d, lower)
            assert not (status == _gjk.SEPARATED and lower >= x and lower > 0.0)
    assert stopped > 50 and full > 50


@needs_numba
def test_hill_climbing_support_equals_the_brute_force_maximum() -> None:
    """The support of a hull found on its vertex graph is the maximum over all its vertices,
    from the axis start and from every vertex."""
    packed = _Shapes(ROBOT_SHAPES["panda"][:4])
    rng = np.random.default_rng(2)
    for i in range(4):
        v0, v1 = packed.spans[i, :2]
        R, t = _rotation(rng), rng.normal(size=3)
        packed.load(0, i, R, t)
        world = packed.verts[v0:v1] @ R.T + t
        for d in rng.normal(size=(50, 3)):
            best = float(np.max(world @ d))
            for hint in (-1, int(rng.integers(v0, v1))):
                x, y, z, at = _gjk.support(packed.F, packed.I, 0, packed.verts, packed.adj,
                                           d[0], d[1], d[2], hint)
                assert v0 <= at < v1
                assert float(np.dot([x, y, z], d)) == pytest.approx(best, abs=1e-12)


def test_every_robot_shape_is_modelled() -> None:
    """Both robots are made only of shapes GJK models (else the worlds keep coal's search)."""
    for shapes in ROBOT_SHAPES.values():
        assert _gjk.pack_shapes(shapes) is not None
    assert _gjk.shape_constants(coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)) is None


@needs_numba
def test_triangle_with_a_repeated_vertex() -> None:
    """A simplex with a repeated vertex (found by a Table I run: numba raised
    ZeroDivisionError on 0 / 0 in an edge region): the closest point of the remaining edge."""
    F, _ = _gjk.scratch()
    F[0], F[1], F[2] = (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    weights = np.array(_gjk._closest_on_triangle(F, 0, 1, 2))
    assert np.all(np.isfinite(weights)) and weights.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(weights @ F[0:3], [0.5, 0.5, 0.0], atol=1e-15)
    F[2] = F[0]  # all three the same point
    assert _gjk._closest_on_triangle(F, 0, 1, 2) == (1.0, 0.0, 0.0)
