"""Post-processing (cbfinc.planning.postprocess): shortcuts stay valid, the toppra trajectory
meets the velocity and acceleration bounds and passes the dense re-check, the fallback."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator, dense_recheck
from cbfinc.methods.planner import plan
from cbfinc.planning import Trajectory
from cbfinc.planning.postprocess import (
    PostprocessSettings,
    limits_ok,
    postprocess,
    shortcut,
)
from cbfinc.planning.timing import limit_ratio, rest_to_rest_samples
from cbfinc.robots import Robot
from cbfinc.scene import Box, Scene, test_scene

MAG_A = np.array([-1.2, 0.6, 0.6, 0.0])
MAG_B = np.array([1.2, 0.6, 0.6, 0.0])
DT = 1.0 / 30.0


@pytest.fixture(scope="module")
def mag_box(magician_robot):
    return CollisionWorld(magician_robot, Scene((Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1]),)))


@pytest.fixture(scope="module")
def mag_paths(mag_box, magician_robot):
    """Raw paths of three planners around the box (LQR roll-outs and straight lines)."""
    return {m: plan(magician_robot, mag_box, MAG_A, MAG_B, method=m, seed=0).path
            for m in ("rrt", "rrtc", "rrtc-line")}


def _distance_to_polyline(p: np.ndarray, w: np.ndarray) -> float:
    """Distance of point p (n,) to the polyline (K, n) [rad]."""
    best = np.inf
    for s0, s1 in zip(w[:-1], w[1:], strict=True):
        d = s1 - s0
        u = np.clip(np.dot(p - s0, d) / np.dot(d, d), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (s0 + u * d))))
    return best


def _polyline_valid(world, states) -> bool:
    return dense_recheck(world, states)


def test_robot_data_has_acceleration_bounds(panda_robot, magician_robot) -> None:
    # the Franka datasheet's joint acceleration limits [rad/s²]; the Magician's chosen value
    np.testing.assert_array_equal(panda_robot.a_max, [15, 7.5, 10, 12.5, 15, 20, 20])
    np.testing.assert_array_equal(magician_robot.a_max, [10.0] * 4)


@pytest.mark.parametrize("method", ["certified", "discrete"])
def test_shortcut_never_returns_an_invalid_path(mag_box, mag_paths, method) -> None:
    validator = MotionValidator(mag_box, MotionCheckSettings(check=method))
    for name, path in mag_paths.items():
        for seed in range(4):
            w, accepted = shortcut(validator, path.states, np.random.default_rng(seed),
                                   attempts=60)
            np.testing.assert_array_equal(w[0], path.states[0])
            np.testing.assert_array_equal(w[-1], path.states[-1])
            assert len(w) <= len(path.states) and accepted >= 1, name
            assert Trajectory(np.arange(len(w)), w).length <= path.length + 1e-9
            assert _polyline_valid(mag_box, w), (name, seed)


@pytest.mark.slow
def test_shortcut_in_random_test_scenes(panda_robot) -> None:
    # a random 8-box test scene and a planner path through it; the shortcuts of several seeds
    solved = 0
    for scene_seed in (1, 2):
        scene = test_scene(np.random.default_rng(scene_seed))
        world = CollisionWorld(panda_robot, scene)
        rng = np.random.default_rng(10 + scene_seed)
        ends = []
        while len(ends) < 2:
            q = rng.uniform(panda_robot.lower, panda_robot.upper)
            if not world.in_collision(q, margin=0.02):
                ends.append(q)
        res = plan(panda_robot, world, ends[0], ends[1], method="rrtc-line", seed=0,
                   max_explored=3000)
        if not res.success:
            continue
        solved += 1
        validator = MotionValidator(world)
        for seed in range(3):
            w, _ = shortcut(validator, res.path.states, np.random.default_rng(seed), 80)
            assert _polyline_valid(world, w)
    assert solved >= 1


def test_postprocess_meets_the_bounds_and_the_dense_recheck(mag_box, mag_paths,
                                                            magician_robot) -> None:
    for name, path in mag_paths.items():
        out = postprocess(magician_robot, MotionValidator(mag_box), path,
                          rng=np.random.default_rng(0))
        traj = out.trajectory
        np.testing.assert_array_equal(traj.states[0], path.states[0])
        np.testing.assert_array_equal(traj.states[-1], path.states[-1])  # the exact goal
        np.testing.assert_allclose(np.diff(traj.times), DT, rtol=1e-9)  # the control rate
        assert traj.times[0] == path.times[0]
        assert limits_ok(traj, magician_robot), name
        assert limit_ratio(traj.states, DT, magician_robot.u_max,
                            magician_robot.a_max) <= 1 + 1e-6
        assert np.all(traj.states >= magician_robot.lower)
        assert np.all(traj.states <= magician_robot.upper)
        assert dense_recheck(mag_box, traj.states, traj.times), name
        assert out.length <= out.raw_length + 1e-9
        s = out.summary()
        assert s["duration_s"] == pytest.approx(traj.duration)
        assert s["raw_duration_s"] == pytest.approx(path.duration)
        assert s["timing"] in ("spline", "rest-to-rest")
    # the roll-out paths are slow (exponential approach): much faster afterwards
    rrt = postprocess(magician_robot, MotionValidator(mag_box), mag_paths["rrt"])
    assert rrt.duration < 0.7 * rrt.raw_duration


def test_postprocess_is_deterministic(mag_box, mag_paths, magician_robot) -> None:
    a, b = (postprocess(magician_robot, MotionValidator(mag_box), mag_paths["rrtc"],
                        rng=np.random.default_rng(5)) for _ in range(2))
    assert a.trajectory.equals(b.trajectory)


def test_rest_to_rest_follows_the_polyline(magician_robot) -> None:
    w = np.array([MAG_A, [0.0, 1.2, 0.3, 0.5], [0.3, 1.0, 0.2, 0.5], MAG_B])
    v, a = magician_robot.u_max, magician_robot.a_max
    q = rest_to_rest_samples(w, v, a, DT)
    assert limit_ratio(q, DT, v, a) <= 1 + 1e-9
    # every corner is a sample, and every sample lies on its segment
    for corner in w:
        assert np.min(np.linalg.norm(q - corner, axis=1)) < 1e-12
    assert max(_distance_to_polyline(p, w) for p in q) < 1e-9
    # trapezoid time: the rest-to-rest motion of one segment is the textbook one
    one = rest_to_rest_samples(np.array([MAG_A, MAG_B]), v, a, DT)
    T = 2.4 / 3.15 + 3.15 / 10.0  # 2.4 rad at 3.15 rad/s, accelerating at 10 rad/s²
    assert (len(one) - 1) * DT == pytest.approx(np.ceil(T / DT - 1e-9) * DT)


def test_postprocess_refuses_bad_input(mag_box, mag_paths, magician_robot) -> None:
    path = mag_paths["rrtc"]
    v = MotionValidator(mag_box)
    with pytest.raises(InvalidInputError, match="settings"):
        postprocess(magician_robot, v, path, settings=object())
    with pytest.raises(InvalidInputError, match="validator"):
        postprocess(magician_robot, mag_box, path)
    with pytest.raises(InvalidInputError, match="joints"):
        postprocess(magician_robot, v, Trajectory([0.0, 1.0], np.zeros((2, 7))))
    with pytest.raises(InvalidInputError, match="rng"):
        postprocess(magician_robot, v, path, rng=3)
    moving = CollisionWorld(magician_robot, Scene(
        (Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1], velocity=[0.0, 0.05, 0.0]),)))
    with pytest.raises(InvalidInputError, match="static scene"):
        postprocess(magician_robot, MotionValidator(moving), path)
    for bad in ({"shortcut_attempts": -1}, {"control_dt": 0.0}, {"velocity_scale": 1.5},
                {"acceleration_scale": 0.0}, {"max_refinements": -1}, {"greedy": "yes"}):
        with pytest.raises(InvalidInputError):
            PostprocessSettings(**bad)
    # a robot without acceleration bounds: a clear message
    bare = Robot.from_urdf_string(magician_robot.urdf_xml, name="bare",
                                  u_max=magician_robot.u_max)
    assert bare.a_max is None
    with pytest.raises(InvalidInputError, match="acceleration bounds"):
        postprocess(bare, MotionValidator(CollisionWorld(bare, mag_box.scene)),
                    Trajectory([0.0, 1.0], np.stack([MAG_A, MAG_A + 0.1])))


def test_fallback_follows_a_path_that_grazes_the_contact_tolerance(magician_robot) -> None:
    # magician-hard-000077 with rrt (seed 0): no spline through the shortcut validates, and the
    # rest-to-rest samples' chords start inside validated segments at < 1 mm clearance, which
    # the certified check of a chord refuses; the fallback is audited by the exact re-check
    from cbfinc.planning.problem import shipped_problem

    p = shipped_problem("magician", "hard", 77)
    world = CollisionWorld(magician_robot, p.scene)
    res = plan(magician_robot, world, p.start, p.goal, method="rrt", seed=0)
    assert res.success
    out = postprocess(magician_robot, MotionValidator(world), res.path)
    traj = out.trajectory
    assert out.timing == "rest-to-rest" and out.duration < out.raw_duration
    assert dense_recheck(world, traj.states, traj.times) and limits_ok(traj, magician_robot)
    np.testing.assert_array_equal(traj.states[-1], p.goal)


def test_a_free_straight_line_is_the_shortcut_and_needs_no_spline(magician_robot) -> None:
    # a detour through a free space: the straight line start -> end is the whole shortcut
    # (one check, no random tries), timed by its exact rest-to-rest trapezoid without toppra
    world = CollisionWorld(magician_robot, Scene((Box([0.45, 0.0, 1.1], [0.05, 0.05, 0.05]),)))
    validator = MotionValidator(world, MotionCheckSettings())
    detour = np.array([MAG_A, [0.0, 0.3, 0.3, 0.0], MAG_B])
    assert validator.path_valid(detour) == 2 and validator.segment_valid(MAG_A, MAG_B)
    rng = np.random.default_rng(5)
    w, accepted = shortcut(validator, detour, rng)
    np.testing.assert_array_equal(w, [MAG_A, MAG_B])
    assert accepted == 1
    assert rng.bit_generator.state == np.random.default_rng(5).bit_generator.state
    out = postprocess(magician_robot, validator, Trajectory(np.arange(3.0), detour))
    assert out.timing == "rest-to-rest" and out.waypoints == 2 and out.refinements == 0
    assert limits_ok(out.trajectory, magician_robot)
    np.testing.assert_array_equal(out.trajectory.states[[0, -1]], [MAG_A, MAG_B])
    # the samples lie on the segment: the fastest rest-to-rest motion along it, rounded up to
    # whole control steps (no faster trajectory meets the bounds)
    fastest = rest_to_rest_samples(np.array([MAG_A, MAG_B]), magician_robot.u_max,
                                    np.asarray(magician_robot.a_max), DT)
    np.testing.assert_allclose(out.trajectory.states, fastest, rtol=0, atol=1e-12)


def test_a_blocked_straight_line_leaves_the_random_shortcuts_as_they_were(mag_box,
                                                                          mag_paths) -> None:
    # the first check fails: the random tries draw the same numbers as without it
    validator = MotionValidator(mag_box, MotionCheckSettings())
    path = mag_paths["rrt"].states
    assert not validator.segment_valid(path[0], path[-1])
    a = shortcut(validator, path, np.random.default_rng(1))
    b = shortcut(validator, path, np.random.default_rng(1))
    np.testing.assert_array_equal(a[0], b[0])
    assert len(a[0]) > 2
