"""Every success the planners report on shipped problems passes an independent dense re-check."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.experiments.methods import make_steer, make_validator
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.planning import RrtSettings, plan_rrt
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.robots import load_robot


@pytest.mark.parametrize("robot_name", ["panda", "magician"])
@pytest.mark.parametrize("method", ["rrt", "rrt-line"])
def test_successes_on_shipped_problems_are_collision_free(robot_name, method) -> None:
    robot = load_robot(robot_name)
    solved = 0
    for difficulty in ("easy", "hard"):
        ps = shipped_problem_set(robot_name, difficulty)
        # a spread-out sample of the set (fixed, so the test is repeatable)
        for i in np.linspace(0, len(ps) - 1, 3).astype(int):
            p = ps[int(i)]
            world = CollisionWorld(robot, p.scene)
            res = plan_rrt(robot, make_validator(world, "certified"), p.start, p.goal,
                           make_steer(method, robot, world), RrtSettings.for_robot(robot),
                           np.random.default_rng(int(i)))
            if res.success:
                solved += 1
                assert dense_recheck(world, res.path.states, res.path.times, step=0.005), (
                    p.problem_id)
                assert np.linalg.norm(res.path.states[-1] - p.goal) <= 0.2
                assert np.array_equal(res.path.states[0], p.start)
    assert solved >= 2
