"""Finishing a plan at the exact goal: the validated join, a blocked join, the region criterion.

Scenes: the Magician with one box between two yaw angles (as in test_planning.py). A validator
that refuses the first joins stands in for a goal region whose first nodes cannot see the goal.
"""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld, MotionValidator, dense_recheck
from cbfinc.planning import (
    STOP_REASONS,
    ControllerSteer,
    PlanResult,
    RrtSettings,
    StraightLineSteer,
    plan_rrt,
    segment_duration,
    timed_polyline,
)
from cbfinc.robots import magician
from cbfinc.scene import Box, Scene

MAG_A = np.array([-1.2, 0.6, 0.6, 0.0])
MAG_B = np.array([1.2, 0.6, 0.6, 0.0])


@pytest.fixture(scope="module")
def mag_box():
    return CollisionWorld(magician(), Scene((Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1]),)))


class BlockingJoins(MotionValidator):
    """Refuses the first ``n_blocked`` segments that end exactly at ``goal`` (the joins)."""

    def __init__(self, world, goal, n_blocked):
        super().__init__(world)
        self.goal, self.n_blocked, self.refused = goal, n_blocked, 0

    def segment_valid(self, q0, q1, t0=0.0, t1=None):
        if np.array_equal(q1, self.goal) and self.refused < self.n_blocked:
            self.refused += 1
            return False
        return super().segment_valid(q0, q1, t0, t1)


def _plan(world, validator, settings, seed=0, steer=None):
    return plan_rrt(world.robot, validator, MAG_A, MAG_B, steer or ControllerSteer(), settings,
                    np.random.default_rng(seed))


def test_blocked_join_keeps_searching_until_a_later_node_joins(mag_box):
    settings = RrtSettings.for_robot("magician")
    free = _plan(mag_box, MotionValidator(mag_box), settings)
    assert free.success and free.join_attempts == 1
    blocked = BlockingJoins(mag_box, MAG_B, n_blocked=2)
    res = _plan(mag_box, blocked, settings)
    assert blocked.refused == 2
    assert res.success and res.stop_reason == "solved" and res.join_attempts == 3
    np.testing.assert_array_equal(res.path.states[-1], MAG_B)
    assert res.goal_distance == 0.0 and res.exact_goal_reached
    # the search went on past the node the unblocked run finished from
    assert res.explored_nodes >= free.explored_nodes and res.tree_size > free.tree_size
    assert dense_recheck(mag_box, res.path.states, res.path.times, step=0.005)
    # deterministic: the same seed gives the same search
    again = _plan(mag_box, BlockingJoins(mag_box, MAG_B, n_blocked=2), settings)
    assert again.path.equals(res.path) and again.collision_checks == res.collision_checks


def test_every_join_blocked_is_a_failure_that_says_so(mag_box):
    settings = RrtSettings.for_robot("magician")
    res = _plan(mag_box, BlockingJoins(mag_box, MAG_B, n_blocked=10**9), settings)
    assert not res.success and res.path is None and res.stop_reason == "max_explored"
    assert res.region_reached and res.join_attempts >= 1
    assert 0 < res.goal_distance <= settings.goal_tolerance  # a node was in the region
    assert not res.exact_goal_reached
    summary = res.summary()
    assert summary["region_reached"] is True and summary["success"] is False
    assert summary["join_attempts"] == res.join_attempts


@pytest.mark.parametrize("steer", [StraightLineSteer(), ControllerSteer()], ids=["line", "lqr"])
def test_region_criterion_is_the_exact_plan_before_its_join(mag_box, steer):
    # the join happens only after the region test, so where the first join succeeds the exact
    # plan is the region plan plus the goal state (the same random stream up to there)
    compared = 0
    for seed in range(4):
        region = _plan(mag_box, MotionValidator(mag_box),
                       RrtSettings.for_robot("magician", goal_criterion="region"), seed, steer)
        exact = _plan(mag_box, MotionValidator(mag_box), RrtSettings.for_robot("magician"),
                      seed, steer)
        assert region.goal_criterion == "region" and region.join_attempts == 0
        assert region.success == exact.region_reached
        if not (region.success and exact.success and exact.join_attempts <= 1):
            continue
        compared += 1
        if exact.join_attempts == 0:
            # the region's first node was the goal itself (a straight edge that reached it)
            assert region.exact_goal_reached and exact.path.equals(region.path)
            continue
        assert region.goal_distance > 0 and not region.exact_goal_reached
        np.testing.assert_array_equal(exact.path.states[:-1], region.path.states)
        np.testing.assert_array_equal(exact.path.times[:-1], region.path.times)
        assert exact.explored_nodes == region.explored_nodes
        assert exact.tree_size == region.tree_size + 1
        q = region.path.states[-1]
        assert exact.path.times[-1] - exact.path.times[-2] == pytest.approx(
            segment_duration(q, MAG_B, mag_box.robot.u_max))
    assert compared >= 2


def test_timing_helpers_and_result_checks():
    u_max = np.array([1.0, 2.0])
    assert segment_duration([0.0, 0.0], [0.5, -3.0], u_max) == 1.5
    traj = timed_polyline(np.array([[0.0, 0.0], [0.5, -3.0], [0.5, -1.0]]), u_max, t0=2.0)
    np.testing.assert_allclose(traj.times, [2.0, 3.5, 4.5])
    assert "solved" in STOP_REASONS and "check_budget" in STOP_REASONS
    fields = dict(success=False, path=None, explored_nodes=1, tree_size=1, planning_time=0.0,
                  online_time=0.0, wall_time=0.0, collision_checks=0, goal_distance=1.0,
                  goal_criterion="exact", region_reached=False, join_attempts=0)
    with pytest.raises(InvalidInputError, match="stop_reason: must be one of"):
        PlanResult(stop_reason="solution", **fields)
    with pytest.raises(InvalidInputError, match="goal_criterion"):
        PlanResult(stop_reason="solved", **{**fields, "goal_criterion": "near"})


def test_plan_argument_errors(mag_box):
    from cbfinc import plan

    robot = mag_box.robot
    with pytest.raises(InvalidInputError, match="method: must be one of"):
        plan(robot, mag_box, MAG_A, MAG_B, method="rrt-connect")
    with pytest.raises(InvalidInputError, match="max_explored: must be None for bitstar"):
        plan(robot, mag_box, MAG_A, MAG_B, method="bitstar", max_explored=10)
    moving = CollisionWorld(robot, Scene((Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1],
                                              velocity=[0.0, 0.1, 0.0]),)))
    with pytest.raises(InvalidInputError, match="static scene only"):
        plan(robot, moving, MAG_A, MAG_B, method="bitstar")
    with pytest.raises(InvalidInputError, match="goal_criterion"):
        plan(robot, mag_box, MAG_A, MAG_B, method="rrt", goal_criterion="near")
    res = plan(robot, mag_box, MAG_A, MAG_B, method="rrt-line", goal_criterion="region",
               time_limit=30.0)
    assert res.success and res.goal_criterion == "region" and res.join_attempts == 0
