"""Tests of the link frames: every link's view of a cloud and its exact derivative in q.

* Back-transform to the world cloud, the floor point, the link frames = pinocchio's joint frames.
* The transform, distance and pullback kernels (numba and NumPy) against plain formulas.
* The dense feature Jacobian and the pullback against central differences on both robots, with
  every slot and with the nearest slots; the floor point slides (differs from a fixed point).
* Selections ("nearest" by brute force, "uniform" seeded and never drawing padding), batches.
"""

from __future__ import annotations

import numpy as np
import pytest
from observation_helpers import fd_features, rot, scene_with_floor, skew_stack

from cbfinc.compiled import obs_kernels as kern
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import FullCloudObservation, LidarObservation, LidarSettings, LinkCloudSettings
from cbfinc.geometry.link_frames import covering_spheres
from cbfinc.robots import load_robot

TRANSFORMS = [kern.transform_numpy] + ([kern.transform_numba] if kern.USE_NUMBA else [])
PULLBACKS = [kern.pullback_numpy] + ([kern.pullback_numba] if kern.USE_NUMBA else [])
DISTANCES = [kern.link_distance_numpy] + ([kern.link_distance_numba] if kern.USE_NUMBA else [])


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in ("panda", "magician")}


@pytest.mark.parametrize("name", ["panda", "magician"])
def test_features_transform_back_to_the_world_cloud(robots, name):
    robot = robots[name]
    obs = FullCloudObservation(robot, scene_with_floor(), n_points=300, seed=2)
    q = robot.sample_uniform(np.random.default_rng(0))
    lc = obs.observe(q)
    assert lc.features.shape == (robot.n_dof, 301, 6) == obs.spec.shape
    R, o = lc.rotations, lc.origins
    p_back = np.einsum("lij,lmj->lmi", R, lc.features[:, :-1, :3]) + o[:, None]
    n_back = np.einsum("lij,lmj->lmi", R, lc.features[:, :-1, 3:])
    for li in range(robot.n_dof):
        np.testing.assert_allclose(p_back[li], lc.cloud.points, atol=1e-12)
        np.testing.assert_allclose(n_back[li], lc.cloud.normals, atol=1e-12)
    # the floor point: the foot of each link origin on z = 0, normal +z
    foot = np.einsum("lij,lj->li", R, lc.features[:, -1, :3]) + o
    np.testing.assert_allclose(foot, np.column_stack([o[:, :2], np.zeros(len(o))]), atol=1e-12)
    np.testing.assert_allclose(np.einsum("lij,lj->li", R, lc.features[:, -1, 3:]),
                               np.tile((0, 0, 1.0), (len(o), 1)), atol=1e-12)
    # the link frames are the joint frames of pinocchio
    H = robot.joint_poses(q)
    np.testing.assert_allclose(R, H[1:, :3, :3], atol=1e-12)
    np.testing.assert_allclose(o, H[1:, :3, 3], atol=1e-12)


@pytest.mark.parametrize("transform", TRANSFORMS)
def test_transform_kernels_agree_with_a_plain_formula(transform):
    rng = np.random.default_rng(4)
    P, N = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    R = np.stack([rot(rng.normal(size=3), rng.uniform(0, 3)) for _ in range(3)])
    o = rng.normal(size=(3, 3))
    idx = rng.integers(0, 50, size=(3, 20))
    for ind, floor in ((kern.EVERY, True), (idx, False)):
        F = transform(P, N, ind, R, o, floor)
        for li in range(3):
            rows = np.arange(50) if ind is kern.EVERY else idx[li]
            np.testing.assert_allclose(F[li, :len(rows), :3], (P[rows] - o[li]) @ R[li],
                                       atol=1e-13)
            np.testing.assert_allclose(F[li, :len(rows), 3:], N[rows] @ R[li], atol=1e-13)
        assert F.shape[1] == (51 if floor else 20)


@pytest.mark.parametrize("name", ["panda", "magician"])
@pytest.mark.parametrize("selection", ["all", "nearest"])
def test_feature_jacobian_matches_finite_differences(robots, name, selection):
    robot = robots[name]
    settings = LinkCloudSettings() if selection == "all" else \
        LinkCloudSettings(selection="nearest", points_per_link=40)
    obs = FullCloudObservation(robot, scene_with_floor(), n_points=200, seed=3,
                               link_settings=settings)
    rng = np.random.default_rng(1)
    for _ in range(2):
        q = robot.sample_uniform(rng)
        lc = obs.observe(q)
        FJ = lc.feature_jacobian()
        assert FJ.shape == (*lc.features.shape, robot.n_dof)
        np.testing.assert_allclose(FJ, fd_features(obs, q, lc), atol=2e-7)
        # the chain rule through the transforms equals the dense Jacobian contracted
        g = rng.normal(size=lc.features.shape)
        dense = np.einsum("lmf,lmfj->j", g, FJ)
        np.testing.assert_allclose(lc.pullback(g), dense, atol=1e-9)
        for pullback in PULLBACKS:
            np.testing.assert_allclose(pullback(lc.features, g, lc.jacobians, True), dense,
                                       atol=1e-9)
    # the floor point's derivative is not that of a point held fixed: it slides with the link
    # (the finite differences above recompute the foot, so they check the sliding formula)
    J = lc.jacobians
    held = skew_stack(lc.features[:, -1, :3]) @ J[:, 3:] - J[:, :3]
    assert np.max(np.abs(FJ[:, -1, :3] - held)) > 1e-2



def test_nearest_selection_takes_the_points_closest_to_each_link(robots):
    robot = robots["panda"]
    K_pts = 50
    obs = FullCloudObservation(robot, scene_with_floor(), n_points=400, seed=1,
                               link_settings=LinkCloudSettings(selection="nearest",
                                                               points_per_link=K_pts))
    q = robot.sample_uniform(np.random.default_rng(3))
    lc = obs.observe(q)
    assert lc.indices.shape == (7, K_pts) and lc.features.shape == (7, K_pts + 1, 6)
    H = robot.joint_poses(q)
    P = lc.cloud.points
    for li, j in enumerate(range(1, 8)):
        d = np.full(len(P), np.inf)
        for b in robot.bodies:
            if b.joint == j:
                for c_j, r in zip(*covering_spheres(b.points), strict=True):
                    c = H[j, :3, :3] @ c_j + H[j, :3, 3]
                    d = np.minimum(d, np.linalg.norm(P - c, axis=1) - r)
        chosen = np.zeros(len(P), dtype=bool)
        chosen[lc.indices[li]] = True
        assert chosen.sum() == K_pts
        assert d[chosen].max() <= d[~chosen].min() + 1e-12


def test_covering_spheres_cover_every_body(robots):
    """Every hull vertex, and random points of the hull, lie in some covering sphere; long
    bodies get several smaller spheres than their one bounding sphere."""
    rng = np.random.default_rng(4)
    for robot in robots.values():
        for b in robot.bodies:
            centres, radii = covering_spheres(b.points)
            w = rng.dirichlet(np.ones(len(b.points)), size=200)
            inside = np.vstack([b.points, w @ b.points])  # convex combinations: in the hull
            gap = np.linalg.norm(inside[:, None] - centres[None], axis=2) - radii
            assert np.all(gap.min(axis=1) <= 1e-9), b.name
            assert radii.max() <= b.sphere_radius + 1e-9
    upper_arm = next(b for b in robots["magician"].bodies if b.joint == 2)
    assert len(covering_spheres(upper_arm.points)[1]) >= 4


@pytest.mark.parametrize("distance", DISTANCES)
def test_link_distance_kernels_take_the_nearest_sphere(distance):
    rng = np.random.default_rng(8)
    P = rng.normal(size=(30, 3))
    cand = np.array([0, 5, 7, 29], dtype=np.int64)
    R = np.stack([rot(rng.normal(size=3), 1.0), np.eye(3)])
    o = rng.normal(size=(2, 3))
    sc, sr = rng.normal(size=(3, 3)), np.array([0.1, 0.2, 0.05])
    d = distance(P, cand, R, o, sc, sr, np.array([0, 2, 3], dtype=np.int64))
    for li, spheres in enumerate(([0, 1], [2])):
        ref = np.min([np.linalg.norm(P[cand] - (R[li] @ sc[s] + o[li]), axis=1) - sr[s]
                      for s in spheres], axis=0)
        np.testing.assert_allclose(d[li], ref, atol=1e-13)


def test_uniform_selection_draws_only_real_hits_and_is_seeded(robots):
    robot = robots["panda"]
    settings = LinkCloudSettings(selection="uniform", points_per_link=64)
    q = np.array([0.0, 0.3, 0.0, -1.5, 0.0, 1.8, 0.7])
    runs = [LidarObservation(robot, scene_with_floor(), link_settings=settings, seed=s)
            .observe(q) for s in (4, 4, 5)]
    assert np.all(runs[0].cloud.valid[runs[0].indices])
    assert np.array_equal(runs[0].indices, runs[1].indices)
    assert not np.array_equal(runs[0].indices, runs[2].indices)


def test_batches_equal_single_observations(robots):
    robot = robots["panda"]
    obs = FullCloudObservation(robot, scene_with_floor(), n_points=128, seed=0)
    Q = robot.sample_uniform(np.random.default_rng(5), size=4)
    batch = obs.observe_batch(Q)
    assert batch.features.shape == (4, 7, 129, 6) and batch.jacobians.shape == (4, 7, 6, 7)
    for b, q in enumerate(Q):
        single = obs.observe(q)
        np.testing.assert_array_equal(batch.features[b], single.features)
        np.testing.assert_array_equal(batch.jacobians[b], single.jacobians)
    with pytest.raises(InvalidInputError, match=r"Q: must be a finite \(B, 7\) array"):
        obs.observe_batch(np.zeros((2, 6)))
    lid = LidarObservation(robot, scene_with_floor(), LidarSettings(n_rays=64))
    with pytest.raises(InvalidInputError, match=r"Q: must be a \(B, 7\) array"):
        lid.observe_batch(np.zeros(7))
    for lc, q in zip(lid.observe_batch(Q[:2]), Q[:2], strict=True):
        np.testing.assert_array_equal(lc.features, lid.observe(q).features)
