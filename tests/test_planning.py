"""RRT, the steer functions and trajectories, on small hand-built scenes and random test scenes.

Every successful path is audited with the independent dense re-check (0.005 rad steps, exact
coal collision test). Scenes:

* Panda, one tall box on the arc between two yaw angles (the straight line collides);
* Magician, one box between two yaw angles at the wrist's height;
* empty scenes (floor only), a goal in collision, a goal region no node can be safe in.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from cbfinc.control import ControlStep, LqrController, SimulationSettings
from cbfinc.errors import FileFormatError, InvalidInputError, PlanningError
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator, dense_recheck
from cbfinc.methods import get_profile
from cbfinc.planning import (
    ControllerSteer,
    Edge,
    PlanResult,
    RrtSettings,
    Steer,
    StraightLineSteer,
    Trajectory,
    default_range,
    plan_rrt,
    segment_duration,
)
from cbfinc.robots import magician, panda
from cbfinc.scene import Box, Scene, test_scene

METHODS = ("certified", "discrete")

PANDA_A = np.array([-1.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
PANDA_B = np.array([1.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
MAG_A = np.array([-1.2, 0.6, 0.6, 0.0])
MAG_B = np.array([1.2, 0.6, 0.6, 0.0])


@pytest.fixture(scope="module")
def panda_robot():
    return panda()


@pytest.fixture(scope="module")
def mag_robot():
    return magician()


@pytest.fixture(scope="module")
def panda_box(panda_robot):
    """Panda and a tall box in front of it, between yaw -1 and +1."""
    return CollisionWorld(panda_robot, Scene((Box([0.55, 0.0, 0.5], [0.06, 0.06, 0.3]),)))


@pytest.fixture(scope="module")
def mag_box(mag_robot):
    """Magician and a box at the wrist's height, between yaw -1.2 and +1.2."""
    return CollisionWorld(mag_robot, Scene((Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1]),)))


def validator(world, method="certified"):
    return MotionValidator(world, MotionCheckSettings(check=method))


def check_path(result: PlanResult, world, start, goal, settings: RrtSettings) -> None:
    """A successful result: a time-stamped path from start to the goal (``"exact"``) or into
    the safe goal region (``"region"``), within the velocity bounds."""
    assert result.success and result.stop_reason == "solved" and result.region_reached
    assert result.goal_criterion == settings.goal_criterion
    path = result.path
    assert isinstance(path, Trajectory)
    np.testing.assert_array_equal(path.states[0], start)
    end = path.states[-1]
    assert result.goal_distance == pytest.approx(np.linalg.norm(end - goal), abs=0)
    if settings.goal_criterion == "exact":
        np.testing.assert_array_equal(end, goal)
        assert result.goal_distance == 0.0 and result.exact_goal_reached
        if result.join_attempts:
            # the join starts at a node of the goal region that is safe at the goal margin
            before = path.states[-2]
            assert np.linalg.norm(before - goal) <= settings.goal_tolerance
            assert not world.in_collision(before, float(path.times[-2]),
                                          margin=settings.goal_margin)
    else:
        assert np.linalg.norm(end - goal) <= settings.goal_tolerance
        assert not world.in_collision(end, float(path.times[-1]), margin=settings.goal_margin)
        assert result.join_attempts == 0
    dt = np.diff(path.times)
    assert np.all(dt > 0)
    # every motion stays within the velocity bounds (straight edges and the join at them)
    speed = np.abs(np.diff(path.states, axis=0)) / dt[:, None]
    assert np.all(speed <= world.robot.u_max * (1 + 1e-9))
    assert np.all(world.robot.lower <= path.states) and np.all(path.states <= world.robot.upper)
    assert dense_recheck(world, path.states, path.times, step=0.005)
    assert result.planning_time == pytest.approx(result.wall_time - result.online_time)
    assert 1 <= result.explored_nodes <= settings.max_explored
    assert result.tree_size >= 2 and result.collision_checks > 0


class CountingSteer:
    """Wraps a steer and counts extension calls (and how many kept no motion)."""

    def __init__(self, inner):
        self.inner, self.calls, self.failed = inner, 0, 0

    def extend(self, q_from, t_from, target, validator, rng, is_goal=False):
        self.calls += 1
        edge = self.inner.extend(q_from, t_from, target, validator, rng, is_goal)
        self.failed += not edge.moved
        return edge


# ------------------------------------------------------------------------------ solving
@pytest.mark.parametrize("method", METHODS)
def test_straight_line_rrt_solves_box_scenes(panda_box, mag_box, method):
    settings = RrtSettings()
    for world, a, b in ((panda_box, PANDA_A, PANDA_B), (mag_box, MAG_A, MAG_B)):
        v = validator(world, method)
        assert not v.segment_valid(a, b)  # the box is in the way
        for seed in range(3):
            res = plan_rrt(world.robot, v, a, b, StraightLineSteer(), settings,
                           np.random.default_rng(seed))
            check_path(res, world, a, b, settings)
            assert res.online_time == 0.0


@pytest.mark.parametrize("method", METHODS)
def test_lqr_rrt_solves_magician_box_scene(mag_box, method):
    settings = RrtSettings.for_robot("magician")
    assert settings.max_explored == get_profile("magician").max_explored == 200
    solved = 0
    for seed in range(5):
        res = plan_rrt(mag_box.robot, validator(mag_box, method), MAG_A, MAG_B,
                       ControllerSteer(), settings, np.random.default_rng(seed))
        if res.success:
            solved += 1
            check_path(res, mag_box, MAG_A, MAG_B, settings)
            assert res.online_time > 0.0
            # a roll-out path is at the simulation rate, then the join at the velocity bounds
            dt = np.diff(res.path.times)
            np.testing.assert_allclose(dt[:-1], 1 / 120, rtol=1e-9)
            assert res.join_attempts >= 1
            assert dt[-1] == pytest.approx(segment_duration(res.path.states[-2], MAG_B,
                                                            mag_box.robot.u_max), rel=1e-12)
        else:
            assert res.explored_nodes == settings.max_explored
    assert solved >= 3


@pytest.mark.parametrize("steer", [StraightLineSteer(), ControllerSteer()], ids=["line", "lqr"])
def test_empty_scene_panda(panda_robot, steer):
    world = CollisionWorld(panda_robot, Scene())
    goal = PANDA_A + np.array([1.2, 0.3, 0.0, 0.3, 0.0, -0.3, 0.0])
    settings = RrtSettings()
    res = plan_rrt(panda_robot, world, PANDA_A, goal, steer, settings, np.random.default_rng(0))
    check_path(res, world, PANDA_A, goal, settings)
    assert res.explored_nodes <= 20


def test_start_already_in_goal_region(mag_box):
    goal = MAG_A + 0.05
    region = plan_rrt(mag_box.robot, mag_box, MAG_A, goal, StraightLineSteer(),
                      RrtSettings(goal_criterion="region"), np.random.default_rng(0))
    assert region.success and region.explored_nodes == 0 and region.tree_size == 1
    assert len(region.path) == 1 and region.join_attempts == 0
    assert region.goal_distance == pytest.approx(0.1) and not region.exact_goal_reached
    # the default finishes with the join from the start itself
    exact = plan_rrt(mag_box.robot, mag_box, MAG_A, goal, StraightLineSteer(), None,
                     np.random.default_rng(0))
    assert exact.success and exact.explored_nodes == 0 and exact.tree_size == 2
    assert exact.join_attempts == 1 and exact.exact_goal_reached
    np.testing.assert_array_equal(exact.path.states, [MAG_A, goal])
    assert exact.path.duration == pytest.approx(0.05 / mag_box.robot.u_max.min())


def test_moving_box_times_and_recheck(mag_robot):
    # a box drifting through the swept arc: nodes carry the time at which they were reached
    box = Box([0.45, -0.3, 0.5], [0.06, 0.06, 0.1], velocity=[0.0, 0.1, 0.0])
    world = CollisionWorld(mag_robot, Scene((box,)))
    settings = RrtSettings.for_robot(mag_robot)
    res = plan_rrt(mag_robot, world, MAG_A, MAG_B, ControllerSteer(), settings,
                   np.random.default_rng(1), t_start=0.5)
    assert res.success
    assert res.path.times[0] == 0.5
    check_path(res, world, MAG_A, MAG_B, settings)


# ------------------------------------------------------------------------------ determinism
@pytest.mark.parametrize("steer_factory", [StraightLineSteer, ControllerSteer],
                         ids=["line", "lqr"])
def test_same_seed_same_path(mag_box, steer_factory):
    runs = [
        plan_rrt(mag_box.robot, validator(mag_box), MAG_A, MAG_B, steer_factory(),
                 RrtSettings(max_explored=200), np.random.default_rng(seed))
        for seed in (7, 7, 8)
    ]
    a, b, c = runs
    assert a.success == b.success
    assert a.explored_nodes == b.explored_nodes and a.tree_size == b.tree_size
    assert a.collision_checks == b.collision_checks
    if a.success:
        assert a.path.equals(b.path)
    # another seed explores differently
    assert (a.explored_nodes, a.tree_size, a.collision_checks) != (
        c.explored_nodes, c.tree_size, c.collision_checks)


# ------------------------------------------------------------------------------ input errors
def test_endpoint_errors(panda_robot, panda_box):
    steer, rng = StraightLineSteer(), np.random.default_rng(0)

    def plan(start, goal, world=panda_box):
        return plan_rrt(panda_robot, world, start, goal, steer, None, rng)

    in_box = PANDA_B.copy()
    in_box[0] = 0.0  # the straight-ahead pose goes through the box
    with pytest.raises(PlanningError, match=r"^goal: must not be in collision, got distance "
                                            r"-\d\.\d+ m between link panda_\w+ and box 0$"):
        plan(PANDA_A, in_box)
    with pytest.raises(PlanningError, match=r"start: must not be in collision, got .*box 0"):
        plan(in_box, PANDA_A)
    empty = CollisionWorld(panda_robot, Scene())
    floor_hit = np.array([0.0, 1.7, 0.0, -0.1, 0.0, 1.8, 0.0])
    with pytest.raises(PlanningError, match=r"start: must not be in collision, got .*the floor"):
        plan(floor_hit, PANDA_A, empty)
    self_hit = np.array([0.0, 0.0, 0.0, -3.0, 0.0, 0.5, 0.0])
    with pytest.raises(PlanningError, match=r"goal: must not be in collision, got self-collision "
                                            r"between links panda_link1 and panda_hand, "
                                            r"distance -0\.\d+ m$"):
        plan(PANDA_A, self_hit, empty)
    outside = PANDA_A.copy()
    outside[1] = 2.0
    with pytest.raises(PlanningError,
                       match=r"^start: must be within the joint limits, got q\[1\] "
                             r"\(panda_joint2\) = 2\.0000 outside \[-1\.7628, 1\.7628\]$"):
        plan(outside, PANDA_B)
    with pytest.raises(PlanningError, match=r"goal: must be within the joint limits"):
        plan(PANDA_A, outside)
    with pytest.raises(InvalidInputError, match=r"start: robot 'panda' needs 7 joint values"):
        plan(PANDA_A[:6], PANDA_B)
    with pytest.raises(InvalidInputError, match=r"goal: joint values must be finite"):
        plan(PANDA_A, np.full(7, np.nan))
    # a start closer than the validator's motion margin cannot leave: rejected too
    near = CollisionWorld(panda_robot, Scene((Box([0.55, -0.5, 0.5], [0.06, 0.06, 0.3]),)))
    d = near.distance(PANDA_A)
    assert 0 < d < 0.5
    with pytest.raises(PlanningError, match=r"below the margin 0\.5 m"):
        plan_rrt(panda_robot, MotionValidator(near, MotionCheckSettings(margin=0.5)),
                 PANDA_A, PANDA_B, steer, None, rng)


def test_argument_errors(mag_robot, mag_box, panda_robot):
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidInputError, match="rng"):
        plan_rrt(mag_robot, mag_box, MAG_A, MAG_B, StraightLineSteer(), None, 0)
    with pytest.raises(InvalidInputError, match="world_or_validator"):
        plan_rrt(mag_robot, "scene", MAG_A, MAG_B, StraightLineSteer(), None, rng)
    with pytest.raises(InvalidInputError, match="steer"):
        plan_rrt(mag_robot, mag_box, MAG_A, MAG_B, object(), None, rng)
    with pytest.raises(InvalidInputError, match="not the world's robot"):
        plan_rrt(panda_robot, mag_box, PANDA_A, PANDA_B, StraightLineSteer(), None, rng)
    for kwargs, field in [
        ({"goal_bias": 1.5}, "goal_bias"),
        ({"max_explored": 0}, "max_explored"),
        ({"max_explored": 2.5}, "max_explored"),
        ({"goal_tolerance": 0.0}, "goal_tolerance"),
        ({"goal_margin": -0.1}, "goal_margin"),
        ({"time_limit": 0.0}, "time_limit"),
        ({"segment_nodes": 1}, "segment_nodes"),
        ({"goal_criterion": "near"}, "goal_criterion: must be one of exact, region"),
        ({"goal_bias": True}, "goal_bias"),
    ]:
        with pytest.raises(InvalidInputError, match=field):
            RrtSettings(**kwargs)
    for kwargs, field in [
        ({"segment_steps": 0}, "segment_steps"),
        ({"segments_goal": 1.5}, "segments_goal"),
        ({"stuck_tol": -1.0}, "stuck_tol"),
        ({"goal_tolerance": float("nan")}, "goal_tolerance"),
        ({"observe": 3}, "observe"),
        ({"sim": 1 / 120}, "sim"),
    ]:
        with pytest.raises(InvalidInputError, match=field):
            ControllerSteer(**kwargs)
    with pytest.raises(InvalidInputError, match="controller"):
        ControllerSteer(object())
    with pytest.raises(InvalidInputError, match="range"):
        StraightLineSteer(range=-1.0)
    with pytest.raises(InvalidInputError, match="target"):
        StraightLineSteer().extend(MAG_A, 0.0, MAG_B[:3], validator(mag_box), rng)


# ------------------------------------------------------------------------------ counting
def test_explored_counts_failed_attempts_and_limit(mag_box):
    # a short range makes many attempts fail against the box
    steer = CountingSteer(StraightLineSteer(range=0.3))
    settings = RrtSettings(max_explored=60, goal_margin=0.5)  # no node is ever safe at 0.5 m
    res = plan_rrt(mag_box.robot, mag_box, MAG_A, MAG_B, steer, settings,
                   np.random.default_rng(3))
    assert not res.success and res.path is None and res.stop_reason == "max_explored"
    assert res.explored_nodes == steer.calls == settings.max_explored
    assert steer.failed > 0
    # every successful straight-line attempt adds exactly one node
    assert res.tree_size == 1 + steer.calls - steer.failed
    assert res.goal_distance > 0


def test_node_limit_respected_by_rollout(panda_box):
    steer = CountingSteer(ControllerSteer())
    settings = RrtSettings(max_explored=5, goal_margin=0.5)  # the goal cannot be reached
    res = plan_rrt(panda_box.robot, panda_box, PANDA_A, PANDA_B, steer, settings,
                   np.random.default_rng(0))
    assert not res.success and res.explored_nodes == steer.calls == 5
    # several segment nodes per roll-out
    assert res.tree_size > 1 + steer.calls - steer.failed


def test_segment_nodes_setting(mag_box):
    kw = dict(max_explored=10, goal_margin=0.5)
    many = plan_rrt(mag_box.robot, mag_box, MAG_A, MAG_B, ControllerSteer(),
                    RrtSettings(**kw), np.random.default_rng(0))
    few = plan_rrt(mag_box.robot, mag_box, MAG_A, MAG_B, ControllerSteer(),
                   RrtSettings(segment_nodes=False, **kw), np.random.default_rng(0))
    assert few.tree_size <= 1 + 10 < many.tree_size


def test_time_limit(panda_box):
    res = plan_rrt(panda_box.robot, panda_box, PANDA_A, PANDA_B, ControllerSteer(),
                   RrtSettings(time_limit=0.05, goal_margin=0.5), np.random.default_rng(0))
    assert res.stop_reason == "time_limit" and not res.success
    assert res.explored_nodes < 500


# ------------------------------------------------------------------------------ steers
def free_rollout(robot, q0, target, n_steps):
    """The LQR roll-out with no obstacles: (n_steps + 1, n) states (the reference)."""
    sim = SimulationSettings()
    lqr = LqrController(robot.u_max, sim.control_dt)
    q = np.array(q0, dtype=float)
    out = [q.copy()]
    for k in range(n_steps):
        if k % sim.substeps == 0:
            u = lqr.command(q, target)
        q = q + sim.sim_dt * u
        out.append(q.copy())
    return np.array(out)


@pytest.mark.parametrize("method", METHODS)
def test_rollout_stops_at_first_collision(mag_box, method):
    v = validator(mag_box, method)
    steer = ControllerSteer()
    edge = steer.extend(MAG_A, 0.0, MAG_B, v, np.random.default_rng(0), is_goal=True)
    assert isinstance(steer, Steer)
    assert edge.collided and not edge.reached and not edge.stuck and edge.moved
    T = len(edge.states)
    assert edge.steps == T - 1 < 6 * 30
    assert edge.controls.shape == (T - 1, 4) and edge.times.shape == (T,)
    np.testing.assert_allclose(edge.times, np.arange(T) / 120, rtol=0, atol=1e-12)
    # the kept states are the obstacle-free roll-out's, and the last one is valid...
    ref = free_rollout(mag_box.robot, MAG_A, MAG_B, T)
    np.testing.assert_allclose(edge.states, ref[:T], atol=1e-12)
    last = edge.states[-1]
    assert v.state_valid(last) and not mag_box.in_collision(last)
    # ...while the next simulation step's motion is rejected by the same validator
    assert not v.segment_valid(last, ref[T], edge.times[-1], T / 120)
    if method == "discrete":
        assert mag_box.in_collision(ref[T])
    assert dense_recheck(mag_box, edge.states, edge.times)
    # breaks at the segment ends, then the last safe state
    assert edge.breaks == tuple(range(30, T - 1, 30)) + (T - 1,)
    # the controls are the held LQR commands (zero-order hold, 4 sim steps each)
    np.testing.assert_allclose(edge.controls[:4], np.repeat(edge.controls[:1], 4, axis=0))


def test_rollout_coarse_and_fine_checks_agree(mag_box, panda_box):
    for world, a, b in ((mag_box, MAG_A, MAG_B), (panda_box, PANDA_A, PANDA_B)):
        edges = []
        for coarse in (True, False):
            v = validator(world)
            edges.append((ControllerSteer(coarse_check=coarse).extend(
                a, 0.0, b, v, np.random.default_rng(0), is_goal=True), v.checks))
        (e1, c1), (e2, c2) = edges
        np.testing.assert_array_equal(e1.states, e2.states)
        assert e1.collided and e2.collided
        assert c1 < c2  # the coarse check saves state checks


def test_rollout_goal_vs_random_length(panda_robot):
    world = CollisionWorld(panda_robot, Scene())
    far = PANDA_A + np.array([2.5, 0, 0, 0, 0, 0, 0])
    rng = np.random.default_rng(0)
    steer = ControllerSteer()
    g = steer.extend(PANDA_A, 0.0, far, validator(world), rng, is_goal=True)
    r = steer.extend(PANDA_A, 0.0, far, validator(world), rng, is_goal=False)
    assert g.steps == 6 * 30 and r.steps == 4 * 30
    assert g.breaks == (30, 60, 90, 120, 150, 180) and r.breaks == (30, 60, 90, 120)
    assert not (g.collided or g.stuck or g.reached)
    # LQR with Q = R = I: distance shrinks by ~e^{-0.98 t}
    assert np.linalg.norm(g.end - far) < np.linalg.norm(r.end - far) < 2.5
    assert g.end_time == pytest.approx(1.5) and r.end_time == pytest.approx(1.0)


def test_rollout_reached(panda_robot):
    world = CollisionWorld(panda_robot, Scene())
    target = PANDA_A + 0.05  # 0.13 rad away: LQR (~e^{-0.98 t}) gets within 0.05 in 1.5 s
    edge = ControllerSteer(goal_tolerance=0.05).extend(
        PANDA_A, 2.0, target, validator(world), np.random.default_rng(0), is_goal=True)
    assert edge.reached and not edge.stuck and not edge.collided
    assert np.linalg.norm(edge.end - target) <= 0.05
    assert np.linalg.norm(edge.states[-2] - target) > 0.05  # stopped at the first such step
    assert edge.times[0] == 2.0
    # the start already within tolerance: no motion, reached
    stay = ControllerSteer().extend(target, 0.0, target + 0.01, validator(world),
                                    np.random.default_rng(0))
    assert stay.reached and not stay.moved and stay.breaks == ()


class StopController:
    """Moves for a few control steps, then commands zero; records observations."""

    def __init__(self, n, moving_steps=3):
        self.n, self.moving_steps, self.calls, self.seen = n, moving_steps, 0, []

    def step(self, q, obs, q_goal, t=0.0):
        self.calls += 1
        self.seen.append((obs, t))
        u = np.full(self.n, 0.5) if self.calls <= self.moving_steps else np.zeros(self.n)
        time.sleep(1e-4)
        return ControlStep(u, u, float("nan"), 0.0, False, {})


def test_stuck_ends_the_rollout(mag_robot):
    world = CollisionWorld(mag_robot, Scene())
    ctrl = StopController(4, moving_steps=3)
    observed = []

    def observe(q, t):
        observed.append(t)
        return ("obs", round(t, 6))

    steer = ControllerSteer(ctrl, observe=observe, stuck_window=9, stuck_tol=1e-3)
    edge = steer.extend(MAG_A, 0.0, MAG_B, validator(world), np.random.default_rng(0),
                        is_goal=True)
    assert edge.stuck and not edge.reached and not edge.collided
    # moving for 3 control steps (12 sim steps), then still: stuck once the 9-step window
    # holds no motion, i.e. at sim step 12 + 9
    assert edge.steps == 12 + 9
    assert edge.breaks == (21,)
    # the observation hook ran once per control step, with the state's time
    assert len(observed) == ctrl.calls == 6
    np.testing.assert_allclose(observed, np.arange(6) * 4 / 120, atol=1e-12)
    assert [o for o, _ in ctrl.seen] == [("obs", round(t, 6)) for t in observed]
    # a controller without timings is timed around its call (it sleeps 0.1 ms)
    assert edge.online_time >= 6e-4


def test_lqr_converging_slowly_is_stuck(panda_robot):
    # with no tolerance, LQR creeps toward the target until it moves < 1e-3 rad per 9 steps
    world = CollisionWorld(panda_robot, Scene())
    edge = ControllerSteer(goal_tolerance=0.0).extend(
        PANDA_A, 0.0, PANDA_A + 0.01, validator(world), np.random.default_rng(0))
    assert edge.stuck and edge.steps < 4 * 30
    disp = np.linalg.norm(edge.states[-1] - edge.states[-10])
    assert disp < 1e-3
    assert np.linalg.norm(edge.states[-2] - edge.states[-11]) >= 1e-3


def test_straight_line_steer(mag_box, mag_robot):
    v = validator(mag_box)
    rng = np.random.default_rng(0)
    steer = StraightLineSteer(range=0.5)
    target = MAG_A + np.array([-1.0, 0.0, 0.0, 0.0])  # away from the box
    edge = steer.extend(MAG_A, 1.0, target, v, rng)
    assert edge.moved and not edge.reached and not edge.collided and edge.steps == 0
    assert np.linalg.norm(edge.end - MAG_A) == pytest.approx(0.5)
    # the fastest duration the velocity bounds allow
    assert edge.end_time - 1.0 == pytest.approx(0.5 / 3.15)
    np.testing.assert_allclose(edge.controls[0] * (edge.end_time - 1.0), edge.end - MAG_A)
    near = steer.extend(MAG_A, 0.0, MAG_A + 0.1, v, rng)
    assert near.reached and np.array_equal(near.end, MAG_A + 0.1)
    # through the box: OMPL keeps nothing
    blocked = StraightLineSteer(range=10.0).extend(MAG_A, 0.0, MAG_B, v, rng)
    assert blocked.collided and not blocked.moved
    np.testing.assert_array_equal(blocked.states, MAG_A[None])
    assert blocked.controls.shape == (0, 4) and blocked.breaks == ()
    assert default_range(mag_robot) == pytest.approx(
        0.2 * np.linalg.norm(mag_robot.upper - mag_robot.lower))


def test_edge_validation():
    with pytest.raises(InvalidInputError, match="Edge.times"):
        Edge(np.zeros((3, 2)), np.zeros((2, 2)), np.zeros(2), False, False)
    with pytest.raises(InvalidInputError, match="Edge.controls"):
        Edge(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3), False, False)
    with pytest.raises(InvalidInputError, match="Edge.breaks"):
        Edge(np.zeros((3, 2)), np.zeros((2, 2)), np.zeros(3), False, False, breaks=(1,))
    e = Edge(np.zeros((3, 2)), np.zeros((2, 2)), np.zeros(3), False, False)
    assert e.breaks == (2,) and not e.states.flags.writeable


# ------------------------------------------------------------------------------ trajectory
def test_trajectory_files_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    traj = Trajectory(np.cumsum(rng.uniform(0.01, 0.1, 12)), rng.normal(size=(12, 7)))
    traj.to_csv(tmp_path / "p.csv")
    header = (tmp_path / "p.csv").read_text().splitlines()[0]
    assert header == "t,q1,q2,q3,q4,q5,q6,q7"
    assert Trajectory.from_csv(tmp_path / "p.csv").equals(traj)
    traj.to_json(tmp_path / "p.json")
    data = json.loads((tmp_path / "p.json").read_text())
    assert data["format"] == "cbfinc.trajectory" and data["version"] == 1
    assert Trajectory.from_json(tmp_path / "p.json").equals(traj)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv", "p.json"]  # no temp files

    (tmp_path / "bad.csv").write_text("time,a\n0,1\n")
    with pytest.raises(FileFormatError, match="header"):
        Trajectory.from_csv(tmp_path / "bad.csv")
    (tmp_path / "bad2.csv").write_text("t,q1\n0,1\n1,x\n")
    with pytest.raises(FileFormatError, match="line 3"):
        Trajectory.from_csv(tmp_path / "bad2.csv")
    (tmp_path / "bad3.csv").write_text("t,q1\n1,1\n0,1\n")
    with pytest.raises(FileFormatError, match="non-decreasing"):
        Trajectory.from_csv(tmp_path / "bad3.csv")
    (tmp_path / "bad.json").write_text(json.dumps({**data, "version": 2}))
    with pytest.raises(FileFormatError, match="version"):
        Trajectory.from_json(tmp_path / "bad.json")
    with pytest.raises(FileFormatError, match="no such file"):
        Trajectory.from_json(tmp_path / "missing.json")


def test_trajectory_validation_and_resample():
    with pytest.raises(InvalidInputError, match="states"):
        Trajectory([0.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(InvalidInputError, match="finite"):
        Trajectory([0.0, np.inf], np.zeros((2, 2)))
    traj = Trajectory([0.0, 0.1, 0.25], [[0.0, 0.0], [1.0, -1.0], [1.0, 2.0]])
    assert traj.duration == 0.25 and traj.n_dof == 2
    assert traj.length == pytest.approx(np.sqrt(2) + 3)
    rs = traj.resample(1 / 30)
    np.testing.assert_allclose(rs.times, [0, 1 / 30, 2 / 30, 3 / 30, 4 / 30, 5 / 30, 6 / 30,
                                          7 / 30, 0.25])
    np.testing.assert_allclose(rs.states[1], [1 / 3, -1 / 3])
    np.testing.assert_allclose(rs.states[4], [1.0, -1.0 + 3 * (4 / 30 - 0.1) / 0.15])
    np.testing.assert_array_equal(rs.states[-1], traj.states[-1])
    np.testing.assert_array_equal(rs.states[0], traj.states[0])
    # a grid that hits the end exactly does not duplicate it
    assert len(Trajectory([0.0, 0.2], np.zeros((2, 1))).resample(0.05)) == 5
    with pytest.raises(InvalidInputError, match="dt"):
        traj.resample(0.0)
    one = Trajectory([1.0], [[0.5]])
    assert len(one.resample()) == 1 and one.at(3.0)[0] == 0.5


def test_rollout_path_resamples_to_control_rate(mag_box):
    res = plan_rrt(mag_box.robot, mag_box, MAG_A, MAG_B, ControllerSteer(),
                   RrtSettings.for_robot("magician"), np.random.default_rng(0))
    assert res.success
    rs = res.path.resample()
    assert rs.times[0] == res.path.times[0] and rs.times[-1] == res.path.times[-1]
    assert np.all(np.diff(rs.times) <= 1 / 30 + 1e-12)
    np.testing.assert_array_equal(rs.states[-1], res.path.states[-1])


# ------------------------------------------------------------------------------ random scenes
def _sample_free(robot, world, rng, clearance=0.05, tries=3000):
    for _ in range(tries):
        q = robot.sample_uniform(rng)
        if not world.in_collision(q, margin=clearance):
            return q
    return None


def _sample_goal_near(robot, world, q0, rng, clearance=0.05, tries=3000):
    """A free goal 0.7 to 2.0 rad from q0 (the problem sets keep pairs >= 0.7 rad apart)."""
    for _ in range(tries):
        d = rng.normal(size=robot.n_dof)
        q = q0 + d * rng.uniform(0.7, 2.0) / np.linalg.norm(d)
        if robot.within_limits(q) and not world.in_collision(q, margin=clearance):
            return q
    return None


def test_random_test_scenes_every_success_is_safe(panda_robot):
    rng = np.random.default_rng(2024)
    problems = 0
    successes = 0
    while problems < 5:
        world = CollisionWorld(panda_robot, test_scene(rng))
        start = _sample_free(panda_robot, world, rng)
        goal = None if start is None else _sample_goal_near(panda_robot, world, start, rng)
        if goal is None:
            continue  # a scene too crowded to sample in: draw another
        problems += 1
        for steer in (StraightLineSteer(), ControllerSteer()):
            settings = RrtSettings()
            res = plan_rrt(panda_robot, validator(world), start, goal, steer, settings,
                           np.random.default_rng(problems))
            if res.success:
                successes += 1
                check_path(res, world, start, goal, settings)
    assert successes >= 5
