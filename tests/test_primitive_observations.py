"""Observations of cylinders, spheres and capsules: exact ray intersections (analytic cases, and
random rays checked against the solids' signed distances), the LiDAR, and the full cloud's
area-uniform surface samples (a scene of boxes only draws what it drew before)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cbfinc.geometry.lidar import LidarObservation, LidarSettings, cast_primitives
from cbfinc.geometry.point_cloud import FullCloudObservation, sample_surfaces
from cbfinc.scene import Box, Capsule, Cylinder, Scene, Sphere, test_scene

S2 = math.sqrt(0.5)


def _hit(shape, origin, direction, max_range=10.0):
    t, n = shape.ray_hit(np.array([origin], dtype=float), np.array([direction], dtype=float),
                         max_range)
    return float(t[0]), n[0]


@pytest.mark.parametrize("shape, origin, direction, t, normal", [
    # a ball: from outside, from its centre (leaves, normal along the ray), grazing, missing
    (Sphere([0, 0, 0], 0.5), (-2, 0, 0), (1, 0, 0), 1.5, (-1, 0, 0)),
    (Sphere([0, 0, 0], 0.5), (0, 0, 0), (1, 0, 0), 0.5, (1, 0, 0)),
    (Sphere([0, 0, 0], 0.5), (-2, 0.5, 0), (1, 0, 0), 2.0, (0, 1, 0)),
    (Sphere([0, 0, 0], 0.5), (-2, 0.6, 0), (1, 0, 0), math.inf, (0, 0, 0)),
    (Sphere([1, 1, 1], 0.5), (1, 1, 3), (0, 0, -1), 1.5, (0, 0, 1)),
    # a cylinder r 0.2, length 1: its cap, its side, above the side, along the axis from inside
    (Cylinder([0, 0, 0], 0.2, 1.0), (0, 0, 2), (0, 0, -1), 1.5, (0, 0, 1)),
    (Cylinder([0, 0, 0], 0.2, 1.0), (0.1, 0, 2), (0, 0, -1), 1.5, (0, 0, 1)),
    (Cylinder([0, 0, 0], 0.2, 1.0), (1, 0, 0), (-1, 0, 0), 0.8, (1, 0, 0)),
    (Cylinder([0, 0, 0], 0.2, 1.0), (1, 0, 0.6), (-1, 0, 0), math.inf, (0, 0, 0)),
    (Cylinder([0, 0, 0], 0.2, 1.0), (0, 0, 0), (0, 0, 1), 0.5, (0, 0, 1)),
    (Cylinder([0, 0, 0], 0.2, 1.0), (1, 1, 0), (-S2, -S2, 0), math.sqrt(2) - 0.2, (S2, S2, 0)),
    # the cap of a cylinder is flat, a capsule's is round
    (Cylinder([0, 0, 0], 0.2, 1.0), (0.3, 0, 0.45), (-1, 0, 0), 0.1, (1, 0, 0)),
    (Capsule([0, 0, 0], 0.2, 1.0), (0, 0, 2), (0, 0, -1), 1.3, (0, 0, 1)),
    (Capsule([0, 0, 0], 0.2, 1.0), (1, 0, 0.6), (-1, 0, 0), 1 - math.sqrt(0.03),
     (math.sqrt(0.03) / 0.2, 0, 0.5)),
    (Capsule([0, 0, 0], 0.2, 1.0), (1, 0, 0.75), (-1, 0, 0), math.inf, (0, 0, 0)),
    (Capsule([0, 0, 0], 0.2, 1.0), (0, 0, 0.5), (0, 0, 1), 0.2, (0, 0, 1)),
    # turned and moved: a capsule along the world y axis
    (Capsule.from_quat([0.5, 0, 0.3], [S2, S2, 0, 0], radius=0.2, length=1.0), (0.5, 2, 0.3),
     (0, -1, 0), 1.3, (0, 1, 0)),
    # beyond the range
    (Sphere([0, 0, 0], 0.5), (-20, 0, 0), (1, 0, 0), math.inf, (0, 0, 0)),
])
def test_ray_hits_of_analytic_cases(shape, origin, direction, t, normal) -> None:
    got_t, got_n = _hit(shape, origin, direction)
    assert got_t == pytest.approx(t, abs=1e-12)
    np.testing.assert_allclose(got_n, normal, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_random_rays_meet_the_solid_where_its_signed_distance_says(seed) -> None:
    """A hit lies on the surface with the solid's outward normal; before it (from outside) and
    along a missed ray, the solid's signed distance stays positive."""
    rng = np.random.default_rng(seed)
    shapes = [Cylinder.from_quat(rng.normal(size=3) * 0.2, _q(rng), radius=0.15, length=0.5),
              Sphere(rng.normal(size=3) * 0.2, 0.2),
              Capsule.from_quat(rng.normal(size=3) * 0.2, _q(rng), radius=0.1, length=0.4)]
    o = rng.normal(size=(3000, 3)) * 0.5
    s = np.linspace(0.0, 1.0, 200)
    for shape in shapes:
        # rays aimed near the shape, from anywhere (inside it too)
        d = shape.center + rng.normal(size=(3000, 3)) * 0.25 - o
        d /= np.linalg.norm(d, axis=1)[:, None]
        t, n = shape.ray_hit(o, d, 2.0)
        hit = np.isfinite(t)
        assert 100 < hit.sum() < 2900
        p = o[hit] + t[hit, None] * d[hit]
        np.testing.assert_allclose(shape.signed_distance(p), 0.0, atol=1e-9)
        np.testing.assert_allclose(n[hit], shape.local_normal(shape.to_local(p))
                                   @ shape.rotation.T, atol=1e-6)
        outside = shape.signed_distance(o) > 0.0
        for i in np.flatnonzero(outside)[:300]:
            reach = t[i] if hit[i] else 2.0
            pts = o[i] + (s[:, None] * reach) * d[i]
            assert np.all(shape.signed_distance(pts[:-1]) > -1e-9)
        inside = ~outside
        assert np.all(hit[inside])  # a ray from inside always leaves the solid
        np.testing.assert_array_less(-1e-9, np.einsum("ij,ij->i", n[inside & hit], d[inside & hit]))


def _q(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_cast_keeps_the_nearest_of_boxes_floor_and_primitives() -> None:
    scene = Scene((Box([1.0, 0.0, 0.5], [0.05, 0.5, 0.5]),), True,
                  (Sphere([0.5, 0.0, 0.5], 0.1), Cylinder([0.0, 0.0, 0.2], 0.05, 0.2)))
    o = np.array([[0.0, 0.0, 0.5]] * 4)
    d = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [S2, 0.0, -S2]])
    # the box-and-floor cast's answer for these rays: the box at 0.95, nothing, the floor at 0.5,
    # the floor at 0.5 √2
    t0 = np.array([0.95, np.inf, 0.5, 0.5 / S2])
    n0 = np.array([[-1.0, 0, 0], [0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    t, n, obst = cast_primitives(o, d, t0, n0, np.array([0, -2, -1, -1]), scene, 0.0, 1.0)
    np.testing.assert_allclose(t, [0.4, np.inf, 0.2, 0.5 / S2])  # the sphere, the post's cap
    assert obst.tolist() == [1, -2, 2, -1]
    np.testing.assert_allclose(n[:3], [[-1, 0, 0], [0, 0, 0], [0, 0, 1]])
    # moving: at t = 1 s the sphere has come 0.1 m closer
    moving = Scene(scene.boxes, True, (Sphere([0.5, 0.0, 0.5], 0.1, velocity=[-0.1, 0, 0]),))
    t, _, _ = cast_primitives(o[:1], d[:1], t0[:1], n0[:1], np.array([0]), moving, 1.0, 1.0)
    assert t[0] == pytest.approx(0.3)


def test_lidar_sees_a_sphere_around_its_sensor(panda_robot) -> None:
    """A ball around the last link's sensor: every ray of that sensor hits its inside at the
    radius (the sensor is inside it); the hits lie on the sphere."""
    lidar0 = LidarObservation(panda_robot, Scene((), False), LidarSettings(n_rays=64))
    q = np.zeros(7)
    R, o, _ = lidar0.links.frames(q)
    sensor = o[lidar0._sensor_link[0]]
    ball = Sphere(sensor, 0.3)
    lidar = LidarObservation(panda_robot, Scene((), False, (ball,)), LidarSettings(n_rays=64))
    cloud = lidar.cloud(q)
    first = lidar.ray_sensor == 0
    assert cloud.valid[first].all() and (cloud.obstacle[first] == 0).all()
    np.testing.assert_allclose(np.linalg.norm(cloud.points[first] - sensor, axis=1), 0.3,
                               atol=1e-12)
    np.testing.assert_allclose(ball.signed_distance(cloud.points[cloud.valid]), 0.0, atol=1e-12)


def test_lidar_of_a_box_scene_is_unchanged_by_the_primitive_pass(panda_robot) -> None:
    scene = test_scene(np.random.default_rng(0))
    lidar = LidarObservation(panda_robot, scene)
    q = panda_robot.sample_uniform(np.random.default_rng(1))
    R, o, _ = lidar.links.frames(q)
    from cbfinc.compiled import obs_kernels as _obs_kernels

    origins = o[lidar._sensor_link]
    th, normals, obstacle, dirs = _obs_kernels.CAST(
        origins, R[lidar._sensor_link], lidar._starts, lidar._local_dirs, lidar._box_rot,
        lidar._box_c0, lidar._box_half, scene.floor, 1.0)
    points, _, _, _ = _obs_kernels.PAD(origins, lidar._starts, dirs, th, normals, obstacle, 1.0)
    np.testing.assert_array_equal(lidar.cloud(q).points, points)


# ------------------------------------------------------------------------------- full clouds
def _sample_surfaces_of_boxes(scene, n_points, rng):
    """The box sampler as it was before the primitives (the reference of the box-only case)."""
    h = np.asarray(scene.half_extents)
    area_axis = 4.0 * np.column_stack([h[:, 1] * h[:, 2], h[:, 0] * h[:, 2], h[:, 0] * h[:, 1]])
    area = np.repeat(area_axis, 2, axis=1).ravel()
    face = rng.choice(area.size, size=n_points, p=area / area.sum())
    box, f = np.divmod(face, 6)
    axis, side = np.divmod(f, 2)
    hk = h[box]
    local = rng.uniform(-1.0, 1.0, size=(n_points, 3)) * hk
    rows = np.arange(n_points)
    sign = 2.0 * side - 1.0
    local[rows, axis] = sign * hk[rows, axis]
    normals = np.zeros((n_points, 3))
    normals[rows, axis] = sign
    return local, normals, box


@pytest.mark.parametrize("seed", range(4))
def test_box_scene_samples_are_the_old_samples_bit_for_bit(seed) -> None:
    scene = test_scene(np.random.default_rng(seed))
    new = sample_surfaces(scene, 1024, np.random.default_rng(seed))
    local, normals, box = _sample_surfaces_of_boxes(scene, 1024, np.random.default_rng(seed))
    np.testing.assert_array_equal(new.local_points, local)
    np.testing.assert_array_equal(new.local_normals, normals)
    np.testing.assert_array_equal(new.box, box)


def test_full_cloud_of_primitives_is_on_their_surfaces_uniform_by_area(panda_robot) -> None:
    shapes = (Cylinder([0.5, 0.0, 0.3], 0.05, 0.4), Sphere([0.0, 0.5, 0.3], 0.1),
              Capsule.from_quat([0.0, -0.5, 0.3], [S2, S2, 0, 0], radius=0.05, length=0.2,
                                velocity=[0.0, 0.02, 0.0]))
    scene = Scene((Box([0.3, 0.3, 0.6], [0.1, 0.05, 0.02]),), True, shapes)
    n = 20_000
    obs = FullCloudObservation(panda_robot, scene, n_points=n, seed=3)
    cloud = obs.cloud(0.0)
    areas = np.array([o.surface_area for o in scene.obstacles])
    counts = np.bincount(cloud.obstacle, minlength=4)
    expected = n * areas / areas.sum()
    assert np.all(np.abs(counts - expected) < 4.0 * np.sqrt(expected))  # 4 sigma
    for k, o in enumerate(scene.obstacles):
        pts = cloud.points[cloud.obstacle == k]
        np.testing.assert_allclose(o.signed_distance(pts), 0.0, atol=1e-12)
        if k:  # the primitives' normals are their outward normals
            np.testing.assert_allclose(cloud.normals[cloud.obstacle == k],
                                       o.local_normal(o.to_local(pts)) @ o.rotation.T,
                                       atol=1e-9)
    later = obs.cloud(2.0)  # the moving capsule carries its points
    on = cloud.obstacle == 3
    np.testing.assert_allclose(later.points[on] - cloud.points[on] - [0.0, 0.04, 0.0], 0.0,
                               atol=1e-15)
    np.testing.assert_array_equal(later.points[~on], cloud.points[~on])
