"""Tests of the point-cloud observations: LiDAR ray casting, surface samples, LiDAR, specs.

* Ray casting (both kernels): analytic cases on axis-aligned and rotated boxes (entry, inside,
  grazing a face and an edge, miss, range), the floor, the nearest of several obstacles, and the
  numba kernel against the NumPy one on random rays; padding rules and zero hits.
* Surface samples: every point on its box's surface with an outward normal, area weighting
  (chi-square on face counts), determinism, moving boxes carrying their points.
* LiDAR: sensor mounting and ray frames, hits on the obstacles, moving boxes, zero hits, the
  derivative with the hits held fixed; settings and the declared specs.

The link frames (transform, derivative, selections, batches) are in tests/test_link_frames.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from observation_helpers import fd_features, rot, scene_with_floor

from cbfinc.compiled import obs_kernels as kern
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import (
    FLOOR,
    CollisionWorld,
    FullCloudObservation,
    LidarObservation,
    LidarSettings,
    LinkCloudSettings,
    Observation,
    SignedDistanceObservation,
    sample_surfaces,
)
from cbfinc.geometry.point_cloud import fibonacci_sphere
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene

CASTS = [kern.cast_numpy] + ([kern.cast_numba] if kern.USE_NUMBA else [])
PADS = [kern.pad_numpy] + ([kern.pad_numba] if kern.USE_NUMBA else [])


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in ("panda", "magician")}


def _cast(kernel, origins, dirs, boxes, floor=False, max_range=1.0):
    """Each ray its own group; boxes: list of Box."""
    origins = np.atleast_2d(np.asarray(origins, dtype=float))
    dirs = np.atleast_2d(np.asarray(dirs, dtype=float))
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    box_rot = np.array([b.rotation for b in boxes]).reshape(-1, 3, 3)
    cen = np.array([b.center for b in boxes]).reshape(-1, 3)
    half = np.array([b.half_extents for b in boxes]).reshape(-1, 3)
    starts = np.arange(len(origins) + 1, dtype=np.int64)
    eye = np.tile(np.eye(3), (len(origins), 1, 1))
    t, n, ob, d = kernel(origins, eye, starts, np.ascontiguousarray(dirs), box_rot, cen, half,
                         floor, max_range)
    np.testing.assert_allclose(d, dirs, atol=1e-15)
    return t, n, ob


# dyadic sizes: face planes are exact in floating point (grazing tests)
AXIS_BOX = Box(center=(0.0, 0.0, 0.5), half_extents=(0.125, 0.25, 0.25))
TILTED = Box(center=(0.3, -0.2, 0.6), half_extents=(0.1, 0.15, 0.05),
             rotation=rot((1.0, 2.0, 0.5), 0.7))


# ----------------------------------------------------------------------------- ray casting
@pytest.mark.parametrize("kernel", CASTS)
def test_ray_enters_axis_aligned_box_through_the_near_face(kernel):
    t, n, ob = _cast(kernel, [(-0.5, 0.05, 0.6), (0.0, 0.0, 1.5)], [(1, 0, 0), (0, 0, -1)],
                     [AXIS_BOX])
    np.testing.assert_allclose(t, [0.375, 0.75], atol=1e-15)
    np.testing.assert_allclose(n, [(-1, 0, 0), (0, 0, 1)], atol=1e-15)
    assert ob.tolist() == [0, 0]


@pytest.mark.parametrize("kernel", CASTS)
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_ray_hits_rotated_box_face_with_its_outward_normal(kernel, axis):
    R, c, h = TILTED.rotation, TILTED.center, TILTED.half_extents
    # from 0.4 m out along −axis, offset inside the face, towards +axis
    other = [a for a in range(3) if a != axis]
    offset = 0.5 * h[other[0]] * R[:, other[0]] - 0.3 * h[other[1]] * R[:, other[1]]
    origin = c - 0.4 * R[:, axis] + offset
    t, n, ob = _cast(kernel, [origin], [R[:, axis]], [TILTED])
    np.testing.assert_allclose(t, [0.4 - h[axis]], atol=1e-12)
    np.testing.assert_allclose(n[0], -R[:, axis], atol=1e-12)
    hit = origin + t[0] * R[:, axis]
    assert abs(TILTED.signed_distance(hit[None])[0]) < 1e-12


@pytest.mark.parametrize("kernel", CASTS)
def test_ray_starting_inside_reports_the_exit_face(kernel):
    R, c, h = TILTED.rotation, TILTED.center, TILTED.half_extents
    t, n, ob = _cast(kernel, [c, c], [R[:, 1], -R[:, 2]], [TILTED])
    np.testing.assert_allclose(t, [h[1], h[2]], atol=1e-12)
    np.testing.assert_allclose(n, [R[:, 1], -R[:, 2]], atol=1e-12)
    assert ob.tolist() == [0, 0]


@pytest.mark.parametrize("kernel", CASTS)
def test_grazing_rays_touch_a_face_and_an_edge_and_miss_just_outside(kernel):
    origins = [(-0.5, 0.25, 0.5),          # in the plane y = +h_y: runs along that face
               (-0.5, 0.25, 0.75),         # through the edge y = +h_y, z = top
               (-0.5, 0.25 + 1e-9, 0.5)]   # 1 nm outside the face plane
    t, n, ob = _cast(kernel, origins, [(1, 0, 0)] * 3, [AXIS_BOX])
    np.testing.assert_allclose(t[:2], [0.375, 0.375], atol=1e-15)
    np.testing.assert_allclose(n[:2], [(-1, 0, 0), (-1, 0, 0)], atol=1e-15)
    assert ob.tolist() == [0, 0, kern.NO_OBSTACLE]
    assert t[2] == math.inf and not n[2].any()


@pytest.mark.parametrize("kernel", CASTS)
def test_miss_and_range(kernel):
    far = Box(center=(1.3, 0.0, 0.5), half_extents=(0.1, 0.1, 0.1))
    origins = [(-0.5, 0.0, 0.5), (0.0, 0.0, 0.5), (0.0, 0.0, 0.5)]
    dirs = [(-1, 0, 0), (1, 0, 0), (1, 0, 0)]
    # ray 0 points away from the box; 1 and 2 reach the far box at 1.2 m (range 1 m / 1.2 m)
    t, _, ob = _cast(kernel, origins[:2], dirs[:2], [far])
    assert ob.tolist() == [kern.NO_OBSTACLE, kern.NO_OBSTACLE] and np.all(np.isinf(t))
    t, _, ob = _cast(kernel, origins[2:], dirs[2:], [far], max_range=1.2 + 1e-12)
    np.testing.assert_allclose(t, [1.2], atol=1e-12)
    assert ob.tolist() == [0]


@pytest.mark.parametrize("kernel", CASTS)
def test_floor_hits_and_misses(kernel):
    origins = [(0, 0, 0.5), (0, 0, 0.5), (0, 0, 0.5), (0, 0, -0.1), (0, 0, 1.5), (0, 0, 0.5)]
    dirs = [(0, 0, -1), (1, 0, -1), (0, 0, 1), (0, 0, 1), (0, 0, -1), (1, 0, 0)]
    t, n, ob = _cast(kernel, origins, dirs, [], floor=True)
    np.testing.assert_allclose(t[:2], [0.5, 0.5 * math.sqrt(2)], atol=1e-15)
    np.testing.assert_allclose(t[3], 0.1, atol=1e-15)   # from below: where it comes up
    none = kern.NO_OBSTACLE
    assert ob.tolist() == [FLOOR, FLOOR, none, FLOOR, none, none]
    np.testing.assert_allclose(n[[0, 1, 3]], [(0, 0, 1)] * 3)
    # without the floor flag nothing is hit
    _, _, ob = _cast(kernel, origins, dirs, [], floor=False)
    assert set(ob.tolist()) == {kern.NO_OBSTACLE}


@pytest.mark.parametrize("kernel", CASTS)
def test_nearest_obstacle_wins(kernel):
    low = Box(center=(0, 0, 0.2), half_extents=(0.1, 0.1, 0.05))
    high = Box(center=(0, 0, 0.6), half_extents=(0.1, 0.1, 0.05))
    t, n, ob = _cast(kernel, [(0, 0, 0.9), (0.5, 0, 0.9)], [(0, 0, -1), (0, 0, -1)],
                     [low, high], floor=True)
    np.testing.assert_allclose(t, [0.25, 0.9], atol=1e-15)
    assert ob.tolist() == [1, FLOOR]
    np.testing.assert_allclose(n, [(0, 0, 1), (0, 0, 1)])


@pytest.mark.skipif(not kern.USE_NUMBA, reason="numba is not installed")
def test_numba_cast_agrees_with_numpy_on_random_rays():
    rng = np.random.default_rng(3)
    boxes = [Box(center=rng.uniform(-0.6, 0.6, 3) + (0, 0, 0.6),
                 half_extents=rng.uniform(0.03, 0.2, 3),
                 rotation=rot(rng.normal(size=3), rng.uniform(0, np.pi))) for _ in range(8)]
    box_rot = np.array([b.rotation for b in boxes])
    cen = np.array([b.center for b in boxes])
    half = np.array([b.half_extents for b in boxes])
    origins = rng.uniform(-0.5, 0.5, (3, 3)) + (0, 0, 0.5)
    origins[0] = boxes[2].center  # one sensor inside a box
    rotations = np.stack([rot(rng.normal(size=3), rng.uniform(0, 3)) for _ in range(3)])
    starts = np.array([0, 400, 700, 1000], dtype=np.int64)
    local = fibonacci_sphere(1000)
    a = kern.cast_numpy(origins, rotations, starts, local, box_rot, cen, half, True, 0.8)
    b = kern.cast_numba(origins, rotations, starts, local, box_rot, cen, half, True, 0.8)
    hit = np.isfinite(a[0])
    assert 100 < hit.sum() < 1000 and len(set(a[2][hit].tolist())) >= 5
    assert np.array_equal(a[2], b[2]) and np.array_equal(hit, np.isfinite(b[0]))
    np.testing.assert_allclose(a[0][hit], b[0][hit], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-12)
    np.testing.assert_allclose(a[3], b[3], atol=1e-15)
    np.testing.assert_allclose(b[3][400:700], local[400:700] @ rotations[1].T, atol=1e-15)


@pytest.mark.parametrize("pad", PADS)
def test_padding_copies_hits_cyclically_and_zero_hits_give_range_sentinels(pad):
    origins = np.array([(0.0, 0.0, 1.0), (1.0, 0.0, 1.0)])
    starts = np.array([0, 3, 5], dtype=np.int64)
    dirs = fibonacci_sphere(5)
    normals = np.tile((0.0, 0.0, 1.0), (5, 1))
    t = np.array([np.inf, 0.5, np.inf, 0.25, np.inf])
    obst = np.array([kern.NO_OBSTACLE, 3, kern.NO_OBSTACLE, FLOOR, kern.NO_OBSTACLE])
    normals[[0, 2, 4]] = 0.0
    P, N, valid, ob = pad(origins, starts, dirs, t, normals, obst, 1.0)
    assert valid.tolist() == [False, True, False, True, False]
    hit1, hit3 = origins[0] + 0.5 * dirs[1], origins[1] + 0.25 * dirs[3]
    # misses 0, 2, 4 copy hits 1, 3, 1 (in ray order, cyclically)
    np.testing.assert_allclose(P, [hit1, hit1, hit3, hit3, hit1], atol=1e-15)
    assert ob.tolist() == [3, 3, FLOOR, FLOOR, 3]
    np.testing.assert_allclose(N, np.tile((0, 0, 1.0), (5, 1)))
    P, N, valid, ob = pad(origins, starts, dirs, np.full(5, np.inf), normals * 0, obst * 0 - 2,
                          1.0)
    assert not valid.any() and set(ob.tolist()) == {kern.NO_OBSTACLE}
    ray_origin = origins[[0, 0, 0, 1, 1]]
    np.testing.assert_allclose(P, ray_origin + dirs, atol=1e-15)
    np.testing.assert_allclose(N, -dirs)


# ----------------------------------------------------------------------------- surface samples
def test_samples_lie_on_their_box_surface_with_outward_normals():
    scene = Scene((AXIS_BOX, TILTED))
    obs = FullCloudObservation(load_robot("magician"), scene, n_points=2000, seed=5)
    cloud = obs.cloud()
    for k, box in enumerate(scene.boxes):
        mine = cloud.obstacle == k
        assert mine.sum() > 100
        p, n = cloud.points[mine], cloud.normals[mine]
        assert np.max(np.abs(box.signed_distance(p))) < 1e-9
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
        # outward: a step along n leaves the box by that step, a step against it goes in
        np.testing.assert_allclose(box.signed_distance(p + 1e-3 * n), 1e-3, atol=1e-9)
        assert np.all(box.signed_distance(p - 1e-3 * n) < 0)


def test_sampling_is_by_area_chi_square():
    long_box = Box(center=(0, 0, 0.5), half_extents=(0.5, 0.05, 0.02))
    small = Box(center=(0.5, 0, 0.5), half_extents=(0.05, 0.05, 0.05))
    scene = Scene((long_box, small))
    n = 20000
    s = sample_surfaces(scene, n, np.random.default_rng(11))
    # the face of each point: its axis (|local| = h) and side
    h = np.asarray(scene.half_extents)[s.box]
    axis = np.argmax(np.abs(s.local_points) / h, axis=1)
    side = (s.local_normals[np.arange(n), axis] > 0).astype(int)
    face = 6 * s.box + 2 * axis + side
    counts = np.bincount(face, minlength=12)
    hh = np.asarray(scene.half_extents)
    area = np.repeat(4 * np.column_stack([hh[:, 1] * hh[:, 2], hh[:, 0] * hh[:, 2],
                                          hh[:, 0] * hh[:, 1]]), 2, axis=1).ravel()
    expected = n * area / area.sum()
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert chi2 < 31.26  # 99.9 % quantile of chi-square with 11 degrees of freedom
    # a face-uniform sampler (the authors') would put n/12 on every face: far off
    chi2_uniform = float(np.sum((n / 12 - expected) ** 2 / expected))
    assert chi2_uniform > 1000


def test_same_seed_same_cloud_other_seed_other_cloud():
    scene = Scene((AXIS_BOX, TILTED))
    robot = load_robot("magician")
    a = FullCloudObservation(robot, scene, n_points=64, seed=1).cloud()
    b = FullCloudObservation(robot, scene, n_points=64, seed=1).cloud()
    c = FullCloudObservation(robot, scene, n_points=64, seed=2).cloud()
    assert np.array_equal(a.points, b.points) and np.array_equal(a.normals, b.normals)
    assert not np.allclose(a.points, c.points)


def test_moving_boxes_carry_their_points():
    moving = Box(center=(0.3, 0.1, 0.4), half_extents=(0.1, 0.05, 0.08),
                 rotation=rot((0, 0, 1), 0.5), velocity=(0.03, -0.02, 0.01))
    scene = Scene((AXIS_BOX, moving))
    obs = FullCloudObservation(load_robot("magician"), scene, n_points=500, seed=0)
    c0, c5 = obs.cloud(0.0), obs.cloud(5.0)
    with pytest.raises(ValueError):
        c0.points[0, 0] = 1.0  # the static template is read-only
    on_moving = c0.obstacle == 1
    np.testing.assert_allclose(c5.points[~on_moving], c0.points[~on_moving])
    np.testing.assert_allclose(c5.points[on_moving] - c0.points[on_moving],
                               np.tile(5.0 * np.asarray(moving.velocity), (on_moving.sum(), 1)),
                               atol=1e-12)
    assert np.max(np.abs(moving.at(5.0).signed_distance(c5.points[on_moving]))) < 1e-9
    np.testing.assert_array_equal(c5.normals, c0.normals)
    # the box pose at t applied to the stored local samples
    s = obs.samples
    R = moving.rotation
    local = s.local_points[s.box == 1]
    np.testing.assert_allclose(c5.points[on_moving], local @ R.T + moving.at(5.0).center,
                               atol=1e-12)


def test_empty_scene_gives_an_empty_flagged_cloud(robots):
    obs = FullCloudObservation(robots["panda"], Scene((), floor=True), n_points=32)
    lc = obs.observe(np.zeros(7))
    assert lc.cloud.is_empty and lc.features.shape == (7, 33, 6)
    np.testing.assert_allclose(np.linalg.norm(lc.cloud.points, axis=1), 2.0)
    with pytest.raises(InvalidInputError, match="scene: must hold at least one box"):
        sample_surfaces(Scene(()), 10, np.random.default_rng(0))


# ----------------------------------------------------------------------------- LiDAR
@pytest.mark.parametrize(("name", "joints"), [("panda", (7, 4)), ("magician", (4, 3))])
def test_sensors_sit_on_the_last_and_middle_links_with_rays_fixed_in_their_frames(
        robots, name, joints):
    robot = robots[name]
    obs = LidarObservation(robot, scene_with_floor())
    assert obs.sensor_joints == joints and obs.rays_per_sensor == (512, 512)
    rng = np.random.default_rng(7)
    for _ in range(2):
        q = robot.sample_uniform(rng)
        R, o, _ = obs.links.frames(q)
        origins, dirs = obs.rays(R, o)
        H = robot.joint_poses(q)
        np.testing.assert_allclose(origins, H[list(joints), :3, 3], atol=1e-12)
        for s, j in enumerate(joints):
            local = dirs[obs.ray_sensor == s] @ H[j, :3, :3]
            np.testing.assert_allclose(local, obs.local_directions[s], atol=1e-12)


@pytest.mark.parametrize("name", ["panda", "magician"])
def test_lidar_hits_lie_on_the_obstacles_within_range(robots, name):
    robot = robots[name]
    scene = scene_with_floor()
    obs = LidarObservation(robot, scene, LidarSettings(max_range=1.0))
    q = robot.sample_uniform(np.random.default_rng(2))
    lc = obs.observe(q)
    c = lc.cloud
    assert c.n_valid > 50 and len(c) == 1024
    origins, _ = obs.rays(lc.rotations, lc.origins)
    dist = np.linalg.norm(c.points - origins[obs.ray_sensor], axis=1)
    assert np.all(dist[c.valid] <= 1.0 + 1e-12)
    for k, box in enumerate(scene.boxes):
        on = c.valid & (c.obstacle == k)
        assert np.max(np.abs(box.signed_distance(c.points[on])), initial=0.0) < 1e-9
        inside_step = box.signed_distance(c.points[on] - 1e-4 * c.normals[on])
        assert np.all(inside_step < 0)
    fl = c.valid & (c.obstacle == FLOOR)
    assert fl.any() and np.max(np.abs(c.points[fl, 2])) < 1e-12
    assert set(np.unique(c.obstacle[c.valid]).tolist()) <= {FLOOR, 0, 1}


def test_lidar_sees_moving_boxes_where_they_are(robots):
    robot = robots["panda"]
    box = Box(center=(0.3, 0.0, 0.9), half_extents=(0.1, 0.1, 0.1), velocity=(0.0, 0.0, -0.05))
    scene = Scene((box,), floor=False)
    obs = LidarObservation(robot, scene)
    q = np.zeros(7)
    for t in (0.0, 4.0):
        c = obs.observe(q, t).cloud
        np.testing.assert_array_equal(c.points, obs.cloud(q, t).points)
        on = c.valid & (c.obstacle == 0)
        assert on.any()
        assert np.max(np.abs(box.at(t).signed_distance(c.points[on]))) < 1e-9


@pytest.mark.parametrize("selection", ["all", "uniform", "nearest"])
def test_zero_hits_give_range_sentinels_and_a_finite_observation(robots, selection):
    robot = robots["panda"]
    settings = LinkCloudSettings() if selection == "all" else \
        LinkCloudSettings(selection=selection, points_per_link=16)
    obs = LidarObservation(robot, Scene((), floor=False), link_settings=settings)
    lc = obs.observe(np.zeros(7))
    c = lc.cloud
    assert c.is_empty and c.n_valid == 0 and set(c.obstacle.tolist()) == {kern.NO_OBSTACLE}
    origins, dirs = obs.rays(lc.rotations, lc.origins)
    np.testing.assert_allclose(c.points, origins[obs.ray_sensor] + dirs, atol=1e-12)
    np.testing.assert_allclose(c.normals, -dirs)
    assert lc.features.shape == obs.spec.shape and np.all(np.isfinite(lc.features))
    assert np.all(np.isfinite(lc.pullback(np.ones(lc.features.shape))))


@pytest.mark.parametrize("name", ["panda", "magician"])
def test_lidar_derivative_holds_the_hits_fixed_in_the_world(robots, name):
    robot = robots[name]
    obs = LidarObservation(robot, scene_with_floor(), LidarSettings(n_rays=128),
                           link_settings=LinkCloudSettings(selection="nearest",
                                                           points_per_link=32))
    q = robot.sample_uniform(np.random.default_rng(9))
    lc = obs.observe(q)
    assert lc.cloud.n_valid > 0
    np.testing.assert_allclose(lc.feature_jacobian(), fd_features(obs, q, lc), atol=2e-7)


def test_settings_are_validated():
    with pytest.raises(InvalidInputError, match="selection: must be one of all, uniform"):
        LinkCloudSettings(selection="random")
    with pytest.raises(InvalidInputError, match="points_per_link: must be None"):
        LinkCloudSettings(points_per_link=5)
    with pytest.raises(InvalidInputError, match="points_per_link: must be an integer"):
        LinkCloudSettings(selection="nearest")
    with pytest.raises(InvalidInputError, match="n_rays: must be >= 1"):
        LidarSettings(n_rays=0)
    with pytest.raises(InvalidInputError, match="max_range: must be > 0"):
        LidarSettings(max_range=-1.0)
    with pytest.raises(InvalidInputError, match=r"sensor_joints: must be joint indices in \[1,"):
        LidarObservation(load_robot("magician"), Scene(()), LidarSettings(sensor_joints=(5,)))


def test_specs_declare_the_observation_and_one_hot(robots):
    robot = robots["magician"]
    scene = scene_with_floor()
    sd = SignedDistanceObservation(CollisionWorld(robot, scene))
    assert sd.spec.kind == "signed_distance" and sd.spec.shape == ()
    full = FullCloudObservation(robot, scene, n_points=100)
    lidar = LidarObservation(robot, Scene(scene.boxes, floor=False), LidarSettings(n_rays=99))
    assert full.spec.shape == (4, 101, 6) and lidar.spec.shape == (4, 99, 6)
    q = np.zeros(4)
    for obs in (sd, full, lidar):
        assert isinstance(obs, Observation)
    for obs in (full, lidar):
        lc = obs.observe(q)
        assert obs.spec.kind == "link_clouds" and lc.features.shape == obs.spec.shape
        x = lc.with_one_hot()
        assert x.shape == (*obs.spec.shape[:2], 6 + 4)
        np.testing.assert_array_equal(x[:, :, :6], lc.features)
        np.testing.assert_array_equal(x[2, :, 6:], np.tile([0, 0, 1, 0], (x.shape[1], 1)))
    assert lidar.rays_per_sensor == (50, 49)
