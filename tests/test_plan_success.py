"""``PlanResult.success`` means a valid path for every planner (issue 22): an OMPL expert's path
that fails the dense re-check is no success, whoever calls the planner."""

from __future__ import annotations

import numpy as np
import pytest

import cbfinc
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.planning.result import PlanResult

#: A shipped family problem on which OMPL's RRTConnect (edges checked every 0.03 rad) returns,
#: with seed 0, a path that the 0.005 rad dense re-check finds in collision.
CAGE_INDEX = 11


def test_an_ompl_path_that_fails_the_dense_recheck_is_no_success(magician_robot):
    p = shipped_problem_set("magician", "cage")[CAGE_INDEX]
    res = cbfinc.plan(magician_robot, p.scene, p.start, p.goal, method="ompl-rrtc", seed=0)
    assert res.path is not None and res.dense_valid is False  # the case still reproduces
    # an independent re-check agrees with the verdict
    world = CollisionWorld(magician_robot, p.scene)
    assert not dense_recheck(world, res.path.states, res.path.times, step=0.005)
    assert not res.success and not res.exact_goal_reached
    assert res.summary()["success"] is False


def _result(**kw) -> PlanResult:
    base = dict(success=True, path=None, explored_nodes=None, tree_size=1, planning_time=0.0,
                online_time=0.0, wall_time=0.0, collision_checks=0, stop_reason="solved",
                goal_distance=0.0, goal_criterion="exact", region_reached=True,
                join_attempts=0)
    return PlanResult(**(base | kw))


def test_a_result_cannot_claim_success_for_a_path_that_failed_its_recheck():
    with pytest.raises(InvalidInputError, match="success: must be False when dense_valid"):
        _result(dense_valid=False)
    assert _result(dense_valid=True).success and _result(dense_valid=None).success
    assert not _result(success=False, dense_valid=False).success


def test_rrt_paths_are_successes_without_a_recheck(magician_robot):
    p = shipped_problem_set("magician", "cage")[CAGE_INDEX]
    res = cbfinc.plan(magician_robot, p.scene, p.start, p.goal, method="rrt-line", seed=0)
    assert res.success and res.dense_valid is None
    assert dense_recheck(CollisionWorld(magician_robot, p.scene), res.path.states,
                         res.path.times, step=0.005)
    np.testing.assert_array_equal(res.path.states[-1], p.goal)
