"""The obstacle (velocity) term of the CBF condition, L_f h = ∂h/∂o · ȯ, for moving boxes.

Checked against a finite difference of h along the obstacles' motion (the arm held still),
and the LiDAR's tracked estimate (control/cloud_velocity.py) against the exact term.
"""

from __future__ import annotations

import numpy as np
import pytest

import cbfinc
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld
from cbfinc.scene import Box, Scene

Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
GOAL = np.array([1.2, 0.4, 0.0, -1.6, 0.0, 2.0, 0.8])
S = cbfinc.SafetyFilterSettings


@pytest.fixture(scope="module")
def panda(panda_robot):
    return panda_robot


@pytest.fixture(scope="module")
def scene():
    """Two boxes, both moving (the closest one to Q0 toward the arm's path)."""
    first = Box(center=[0.45, 0.45, 0.45], half_extents=[0.08, 0.08, 0.08],
                velocity=[0.0, -0.05, 0.0])
    second = Box(center=[0.55, -0.25, 0.2], half_extents=[0.1, 0.1, 0.2], velocity=[0.03, 0, 0])
    return Scene([first, second])


def test_cloud_velocity_term_is_the_time_derivative_of_h(panda, scene):
    """The exact term of the full cloud's point velocities equals the central difference of
    h(q, cloud(t)) in t at fixed q (the boxes translate the cloud's points)."""
    with_term = cbfinc.SafetyFilter(panda, "pointcloud", S(velocity_term=True))
    plain = cbfinc.SafetyFilter(panda, "pointcloud")
    sensor = plain.sensor(CollisionWorld(panda, scene), "full")
    rng = np.random.default_rng(5)
    t, dt = 1.0, 1e-3
    agreed = 0
    for _ in range(6):
        q = Q0 + rng.uniform(-0.4, 0.4, 7)
        _, rec = with_term.filter(q, np.zeros(7), sensor.observe(q, t), t)
        h1 = plain.filter(q, np.zeros(7), sensor.observe(q, t + dt), t + dt)[1].h
        h0 = plain.filter(q, np.zeros(7), sensor.observe(q, t - dt), t - dt)[1].h
        fd = (h1 - h0) / (2 * dt)
        agreed += abs(rec.lie_f - fd) <= 0.02 * abs(fd) + 1e-3
        assert rec.lie_f != 0.0
    assert agreed >= 5  # a link's nearest points may switch inside ±dt: at most one


def _lidar_lie_f(panda, scene, frames=20):
    """(exact, difference, tracked) L_f h along a path of the arm through the moving scene,
    one LiDAR frame per control step (30 Hz)."""
    filters = {k: cbfinc.SafetyFilter(panda, "pointcloud",
                                      S(velocity_term=True, velocity_estimate=k))
               for k in ("difference", "tracked")}
    exact = cbfinc.SafetyFilter(panda, "pointcloud", S(velocity_term=True))
    sensor = exact.sensor(CollisionWorld(panda, scene), "lidar")
    speeds = np.vstack([scene.velocities, np.zeros((1, 3))])  # the floor's row last
    out = []
    for k in range(frames):
        t, q = k / 30, Q0 + (GOAL - Q0) * (k / 40)
        cloud = sensor.model.cloud(q, t)
        obs = cbfinc.CloudObservation.from_point_cloud(cloud)
        # the truth the LiDAR does not give: each hit's box velocity (0 for floor and padding)
        true_v = np.where((cloud.valid & (cloud.obstacle >= 0))[:, None],
                          speeds[cloud.obstacle], 0.0)
        truth = cbfinc.CloudObservation(obs.points, obs.normals, obs.valid, true_v)
        row = [exact.filter(q, np.zeros(7), truth, t)[1].lie_f]
        row += [filters[k].filter(q, np.zeros(7), obs, t)[1].lie_f
                for k in ("difference", "tracked")]
        out.append(row)
    return np.array(out)


def test_tracked_lidar_estimate_follows_the_exact_term(panda, scene):
    """The tracked estimate: within 10 % of the exact term (the truth) after the first frames;
    the difference of consecutive h is an order of magnitude off on the same frames (the hit
    set changes as the sensors move)."""
    lie = _lidar_lie_f(panda, scene)
    exact, diff, tracked = lie[2:, 0], lie[2:, 1], lie[2:, 2]
    assert np.abs(exact).max() > 0.01  # the boxes were seen moving
    assert np.all(np.abs(tracked - exact) <= 0.1 * np.abs(exact) + 2e-4)
    assert np.median(np.abs(diff - exact)) > 5 * np.median(np.abs(tracked - exact))


def test_velocity_estimate_is_checked(panda):
    with pytest.raises(InvalidInputError, match="velocity_estimate: must be one of"):
        S(velocity_estimate="kalman")
    with pytest.raises(InvalidInputError, match="velocity_estimate: the state barrier uses"):
        cbfinc.SafetyFilter(panda, "state", S(velocity_term=True, velocity_estimate="tracked"))


def test_without_the_term_the_state_filter_takes_the_scene_as_still(panda, scene):
    """velocity_term False: no drift, and the distance condition has ḋ = 0 (``scbf-safe-novel``),
    so the command differs from the one with the term where a box approaches."""
    base = dict(distance_margin=0.05, distance_gamma=0.5)
    still = cbfinc.SafetyFilter(panda, "state", S(**base))
    moving = cbfinc.SafetyFilter(panda, "state", S(velocity_term=True, **base))
    world = CollisionWorld(panda, scene)
    rng = np.random.default_rng(2)
    differed = 0
    for q in panda.sample_uniform(rng, 40):
        c = world.clearance(q, 0.5)
        if c.distance < 0 or c.is_self:
            continue
        u_nom = np.full(7, 0.5)
        u0, r0 = still.filter(q, u_nom, scene, 0.5)
        u1, r1 = moving.filter(q, u_nom, scene, 0.5)
        assert r0.lie_f == 0.0
        differed += not np.array_equal(u0, u1)
    assert differed >= 1


def test_state_term_reads_the_velocity_of_a_moving_primitive(panda):
    """Obstacles are numbered boxes first, then the round primitives: a moving sphere closest
    to the arm gives its own ḋ = −n·v (the term once read ``scene.boxes[k]``: out of range)."""
    from cbfinc.scene.primitives import Sphere

    sphere = Sphere(center=[0.45, 0.45, 0.45], radius=0.08, velocity=[0.0, -0.05, 0.0])
    scene = Scene([Box(center=[0.55, -0.6, 0.2], half_extents=[0.05, 0.05, 0.05])],
                  shapes=[sphere])
    sf = cbfinc.SafetyFilter(panda, "state", S(velocity_term=True))
    world = CollisionWorld(panda, scene)
    model = sf.barrier.model
    rng = np.random.default_rng(3)
    checked = 0
    for q in panda.sample_uniform(rng, 60):
        c0, c1 = world.clearance(q, 1.0), world.clearance(q, 1.0 + 1e-5)
        if c0.obstacle != 1 or c1.obstacle != 1 or c0.distance < 0:
            continue  # the sphere must be the closest obstacle at both times
        _, rec = sf.filter(q, np.zeros(7), scene, 1.0)
        h0 = model.value_and_grad(q, c0.distance, c0.grad_q)[0]
        h1 = model.value_and_grad(q, c1.distance, c1.grad_q)[0]
        assert rec.lie_f == pytest.approx((h1 - h0) / 1e-5, rel=1e-3, abs=1e-6)
        checked += 1
    assert checked >= 3


def test_lidar_exact_sensor_gives_the_hits_their_boxes_velocities(panda, scene):
    """The reference sensor of ``ocbf-lidar-exact``: the LiDAR's hits with their box's true
    velocity (floor hits and padding at rest), its filter's term then non-zero."""
    sf = cbfinc.SafetyFilter(panda, "pointcloud", S(velocity_term=True))
    world = CollisionWorld(panda, scene)
    obs = sf.sensor(world, "lidar-exact").observe(Q0, 0.3)
    cloud = sf.sensor(world, "lidar").model.cloud(Q0, 0.3)
    np.testing.assert_array_equal(obs.points, cloud.points)
    for k, box in enumerate(scene.boxes):
        on = cloud.valid & (cloud.obstacle == k)
        assert on.any()
        np.testing.assert_array_equal(obs.velocities[on], np.broadcast_to(box.velocity,
                                                                          (on.sum(), 3)))
    assert np.all(obs.velocities[~(cloud.valid & (cloud.obstacle >= 0))] == 0.0)
    assert sf.filter(Q0, np.zeros(7), obs, 0.3)[1].lie_f != 0.0


def test_velocity_preview_sees_the_box_where_it_will_be(panda, scene):
    """velocity_preview τ: the barrier's clearance is min(d(q, t), d(q, t + τ)); the filter's
    h rises where a box approaches the arm, and the world is left at time t."""
    world = CollisionWorld(panda, scene)
    now = cbfinc.SafetyFilter(panda, "state", S(velocity_term=True))
    ahead = cbfinc.SafetyFilter(panda, "state", S(velocity_term=True, velocity_preview=1.0))
    rng = np.random.default_rng(6)
    rose = 0
    for q in panda.sample_uniform(rng, 40):
        d0, d1 = world.distance(q, 0.5), world.distance(q, 1.5)
        h0 = now.filter(q, np.zeros(7), world, 0.5)[1].h
        h1 = ahead.filter(q, np.zeros(7), world, 0.5)[1].h
        assert world.distance(q, 0.5) == d0
        if d1 >= d0:
            assert h1 == h0  # the box does not come closer: the preview changes nothing
        else:
            rose += h1 > h0
    assert rose >= 3
    with pytest.raises(InvalidInputError, match="velocity_preview: needs velocity_term"):
        S(velocity_preview=1.0)
    with pytest.raises(InvalidInputError, match="velocity_preview: needs the state barrier"):
        cbfinc.SafetyFilter(panda, "pointcloud", S(velocity_term=True, velocity_preview=1.0))
