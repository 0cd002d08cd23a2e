"""Cylinders, spheres and capsules in scenes: the shapes' own geometry, the v2 file format, and the
v1 files that must not change.

The exact geometry against coal (distances, collisions, the compiled path) is in
tests/test_primitive_geometry.py; the observations' rays and samples in
tests/test_primitive_observations.py.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from cbfinc.scene import (
    Box,
    Capsule,
    Cylinder,
    Scene,
    Sphere,
    load_scene,
    save_scene,
    scene_from_dict,
    scene_to_dict,
    test_scene,
)
from cbfinc.scene.io import _dumps


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return q


def primitives(rng: np.random.Generator):
    """One of each kind at a random pose, with random dimensions."""
    c = rng.uniform(-0.5, 0.5, 3)
    yield Cylinder.from_quat(c, random_rotation(rng), radius=rng.uniform(0.02, 0.2),
                             length=rng.uniform(0.05, 0.5))
    yield Sphere.from_quat(c, random_rotation(rng), radius=rng.uniform(0.02, 0.2))
    yield Capsule.from_quat(c, random_rotation(rng), radius=rng.uniform(0.02, 0.2),
                            length=rng.uniform(0.05, 0.5))


def mixed_scene(seed: int = 0, moving: bool = False) -> Scene:
    rng = np.random.default_rng(seed)
    shapes = []
    for p in primitives(rng):
        v = rng.uniform(-0.05, 0.05, 3) if moving else np.zeros(3)
        shapes.append(type(p).from_quat(p.center, p.quat_wxyz, v, **p.dimensions()))
    return Scene(test_scene(rng, n_boxes=2).boxes, True, tuple(shapes))


# ----------------------------------------------------------------------- the shapes themselves
@pytest.mark.parametrize("seed", range(5))
def test_support_is_the_farthest_point(seed) -> None:
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((64, 3))
    for p in primitives(rng):
        s = p.local_support(d)
        # the support point is on the surface and maximises d·x over surface samples
        np.testing.assert_allclose(p.local_signed_distance(s), 0.0, atol=1e-12)
        pts, _ = p.sample_local(4000, rng)
        assert np.all(np.einsum("ij,ij->i", s, d)[:, None] >= d @ pts.T - 1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_samples_are_on_the_surface_and_uniform_by_area(seed) -> None:
    rng = np.random.default_rng(seed)
    n = 40_000
    for p in primitives(rng):
        pts, normals = p.sample_local(n, rng)
        np.testing.assert_allclose(p.local_signed_distance(pts), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(p.local_normal(pts), normals, atol=1e-9)
        if isinstance(p, Sphere):
            # uniform on a sphere: z is uniform on [-r, r] (Archimedes)
            frac = np.mean(pts[:, 2] > 0.5 * p.radius)
            assert abs(frac - 0.25) < 0.015
            continue
        r, h = p.radius, p.half_length
        side = np.abs(pts[:, 2]) < h - 1e-12 if isinstance(p, Capsule) else \
            np.abs(np.hypot(pts[:, 0], pts[:, 1]) - r) < 1e-12
        expected = 2 * math.pi * r * p.length / p.surface_area
        assert abs(np.mean(side) - expected) < 0.015, (p, np.mean(side), expected)
        if isinstance(p, Cylinder):  # on a cap, uniform on the disc: half the points within r/√2
            cap = ~side
            inner = np.hypot(pts[cap, 0], pts[cap, 1]) < r / math.sqrt(2.0)
            assert abs(np.mean(inner) - 0.5) < 0.03


def test_signed_distance_of_known_points() -> None:
    cyl = Cylinder([0.0, 0.0, 1.0], 0.1, 0.4)
    np.testing.assert_allclose(cyl.signed_distance([[0.3, 0, 1.0], [0, 0, 1.5], [0.4, 0, 1.5],
                                                    [0, 0, 1.0], [0.05, 0, 1.0]]),
                               [0.2, 0.3, math.hypot(0.3, 0.3), -0.1, -0.05])
    cap = Capsule([0.0, 0.0, 0.0], 0.1, 0.4)
    np.testing.assert_allclose(cap.signed_distance([[0, 0, 0.5], [0.3, 0, 0.1], [0, 0, 0]]),
                               [0.2, 0.2, -0.1])
    ball = Sphere([1.0, 0.0, 0.0], 0.25)
    np.testing.assert_allclose(ball.signed_distance([[2.0, 0, 0], [1.0, 0, 0]]), [0.75, -0.25])
    lo, hi = Capsule.from_quat([0, 0, 0], [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0],
                               radius=0.1, length=0.4).bounding_box()
    np.testing.assert_allclose(hi, [0.1, 0.3, 0.1], atol=1e-15)


def test_primitives_move_and_compare_exactly() -> None:
    s = Sphere([0.1, 0.2, 0.3], 0.1, velocity=[0.0, 0.01, 0.0])
    assert s.at(2.0).center.tolist() == [0.1, 0.22, 0.3] and s.at(2.0).radius == 0.1
    assert s.at(0.0) == s and hash(s.at(0.0)) == hash(s)
    assert s != Sphere([0.1, 0.2, 0.3], 0.1) and s != Cylinder([0.1, 0.2, 0.3], 0.1, 0.1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.radius = 2.0  # type: ignore[misc]
    scene = mixed_scene(0, moving=True)
    assert not scene.is_static and scene.max_speed > 0 and len(scene) == 5
    assert scene.at(1.0).shapes[0].center.tolist() == (scene.shapes[0].center
                                                       + scene.shapes[0].velocity).tolist()


# -------------------------------------------------------------------------------- the files
@pytest.mark.parametrize("seed", range(4))
def test_v2_round_trip_is_exact(seed, tmp_path) -> None:
    scene = mixed_scene(seed, moving=seed % 2 == 1)
    save_scene(scene, tmp_path / "s.json")
    back = load_scene(tmp_path / "s.json")
    assert back == scene
    for a, b in zip(back.shapes, scene.shapes, strict=True):
        np.testing.assert_array_equal(a.quat_wxyz, b.quat_wxyz)
        np.testing.assert_array_equal(a.rotation, b.rotation)
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["version"] == 2 and [s["kind"] for s in data["shapes"]] == [
        "cylinder", "sphere", "capsule"]
    assert (tmp_path / "s.json").read_text() == _dumps(scene_to_dict(back))


def test_scene_of_boxes_is_still_written_as_version_1_byte_for_byte(tmp_path) -> None:
    # the writer of before the primitives, for the same scene: v1, the same four keys
    scene = test_scene(np.random.default_rng(3), n_boxes=4)
    save_scene(scene, tmp_path / "s.json")
    text = (tmp_path / "s.json").read_text()
    data = json.loads(text)
    assert data["version"] == 1 and list(data) == ["format", "version", "floor", "boxes"]
    assert scene_from_dict(data) == scene and scene_from_dict(data).shapes == ()
    # an empty shapes list is a box-only scene: version 1 too
    assert scene_to_dict(Scene(scene.boxes, True, ())) == data
    # a v2 file of boxes only reads as the same scene
    v2 = {**data, "version": 2, "shapes": []}
    assert scene_from_dict(v2) == scene


def test_shipped_problem_scenes_read_and_write_unchanged() -> None:
    from cbfinc.planning.problem import shipped_problem

    for robot in ("magician", "panda"):
        scene = shipped_problem(robot, "easy", 0).scene
        d = scene_to_dict(scene)
        assert d["version"] == 1 and "shapes" not in d and scene_from_dict(d) == scene


def test_documented_v2_example_loads() -> None:
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    section = doc.split("## Scene files, version 2", 1)[1]
    example = re.search(r"```json\n(.*?)```", section, re.S)
    s = scene_from_dict(json.loads(example.group(1)))
    assert [type(p) for p in s.shapes] == [Cylinder, Sphere, Capsule] and not s.boxes
    np.testing.assert_allclose(s.shapes[2].rotation[:, 2], [0.0, -1.0, 0.0], atol=1e-15)


def test_problem_set_files_refuse_a_scene_with_shapes(tmp_path) -> None:
    from cbfinc.errors import InvalidInputError
    from cbfinc.planning.problem import ProblemSet, save_problem_set, shipped_problem

    p = shipped_problem("magician", "easy", 0)
    ps = ProblemSet([dataclasses.replace(p, scene=mixed_scene(0))])
    with pytest.raises(InvalidInputError, match="holds boxes only"):
        save_problem_set(ps, tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()


def test_box_offers_the_shared_names() -> None:
    b = Box([0.0, 0.0, 0.0], [0.1, 0.2, 0.3])
    assert b.kind == "box" and b.local_half_extents is b.half_extents
    assert np.allclose(b.coal_shape().halfSide, [0.1, 0.2, 0.3])


# ------------------------------------------------------------------------------ generators
@pytest.mark.parametrize("seed", range(5))
def test_generated_primitives_come_after_the_same_boxes(seed) -> None:
    from cbfinc.scene import controller_scene

    plain = test_scene(np.random.default_rng(seed))
    assert plain.shapes == () and test_scene(np.random.default_rng(seed), n_primitives=0) == plain
    mixed = test_scene(np.random.default_rng(seed), n_primitives=6)
    assert mixed.boxes == plain.boxes and len(mixed.shapes) == 6
    moving = controller_scene(np.random.default_rng(seed), True, n_primitives=2)
    assert len(moving.shapes) == 2 and all(not s.is_moving for s in moving.shapes)
    # clear of the base: no surface point below 0.3 m within 0.1 m of the z axis
    rng = np.random.default_rng(100 + seed)
    for s in mixed.shapes:
        local, _ = s.sample_local(5000, rng)
        p = s.center + local @ s.rotation.T
        low = p[:, 2] < 0.3
        assert np.all(np.hypot(p[low, 0], p[low, 1]) >= 0.1 - 1e-9)
        axis = s.rotation[:, 2]
        assert abs(axis[2]) > 1 - 1e-12 or abs(axis[2]) < 1e-12  # upright or lying


def test_generated_scenes_draw_each_kind_and_orientation() -> None:
    kinds, lying = set(), set()
    for seed in range(10):
        for s in test_scene(np.random.default_rng(seed), n_boxes=0, n_primitives=4).shapes:
            kinds.add(s.kind)
            lying.add(abs(s.rotation[2, 2]) < 0.5)
    assert kinds == {"cylinder", "sphere", "capsule"} and lying == {True, False}


@pytest.mark.parametrize("method", ["rrtc-line", "scbf-rrtc"])
def test_plan_among_generated_primitives_passes_the_dense_recheck(method, panda_robot) -> None:
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods.planner import plan

    rng = np.random.default_rng(4)
    scene = test_scene(rng, n_boxes=2, n_primitives=4)
    world = CollisionWorld(panda_robot, scene)
    free = [q for q in panda_robot.sample_uniform(rng, 300) if world.min_distance(q) > 0.01]
    res = plan(panda_robot, world, free[0], free[1], method=method, seed=0)
    assert res.success and res.dense_valid is not False
    path = res.path.resample(0.01)
    assert min(world.min_distance(q) for q in path.states) > 0.0


def test_hcbf_barrier_refuses_a_scene_with_primitives() -> None:
    from cbfinc.errors import InvalidInputError
    from cbfinc.geometry.link_ellipsoids import _SceneArrays

    _SceneArrays(Scene(mixed_scene(0).boxes))  # boxes only: fine
    with pytest.raises(InvalidInputError, match="hCBF barrier handles boxes only"):
        _SceneArrays(mixed_scene(0))


@pytest.mark.parametrize("seed", range(2))
def test_drawn_meshes_are_closed_outward_and_on_the_surface(seed) -> None:
    from collections import Counter

    for p in primitives(np.random.default_rng(seed)):
        v, f = p.local_mesh(24)
        np.testing.assert_allclose(p.local_signed_distance(v), 0.0, atol=1e-12)
        edges = Counter(tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) for t in f
                        for i in range(3))
        assert set(edges.values()) == {2}  # closed: every edge between two faces
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        normal = np.cross(b - a, c - a)
        assert np.all(np.einsum("ij,ij->i", normal, (a + b + c) / 3.0) > 0.0)  # outward
        area = 0.5 * np.linalg.norm(normal, axis=1).sum()
        assert 0.9 * p.surface_area < area <= p.surface_area
