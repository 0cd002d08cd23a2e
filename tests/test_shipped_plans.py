"""Every plan solved on shipped problems ends exactly at the requested goal and passes an
independent dense re-check (0.005 rad steps, exact collision test), for every planner."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from cbfinc import plan
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.methods import METHODS, get_method, load_artefacts
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.robots import load_robot

#: Methods whose shipped models do not (yet) reach goals: the sRL actor trained within the
#: 30-minute budget learned no goal-reaching (docs/models.md, "sRL"), and the oRL actor
#: reaches 33 % (Magician) / 3 % (Panda) of its evaluation goals (docs/models.md, "oRL"), so
#: their steers solve (almost) none of these problems; what they do solve must still pass every
#: check below.
WEAK_STEERS = frozenset({"srl-rrt", "sopt-rrt", "orl-rrt", "orl-rrt-lidar"})


@functools.cache
def _artefacts(robot_name: str, method: str):
    return load_artefacts(get_method(method), load_robot(robot_name))


@pytest.mark.parametrize(("robot_name", "method"), [
    (r, m) for m in METHODS for r in ("panda", "magician") if METHODS[m].supports(r)])
def test_solved_plans_end_at_the_goal_and_are_collision_free(robot_name, method) -> None:
    robot = load_robot(robot_name)
    artefacts = _artefacts(robot_name, method)
    solved = 0
    for difficulty in ("easy", "hard"):
        ps = shipped_problem_set(robot_name, difficulty)
        # a spread-out sample of the set (fixed, so the test is repeatable)
        for i in np.linspace(0, len(ps) - 1, 3).astype(int):
            p = ps[int(i)]
            world = CollisionWorld(robot, p.scene)
            res = plan(robot, world, p.start, p.goal, method=method, seed=int(i),
                       artefacts=artefacts)
            if not res.success:
                continue
            assert res.goal_criterion == "exact" and res.stop_reason == "solved"
            states = res.path.states
            assert np.max(np.abs(states[-1] - p.goal)) <= 1e-9, p.problem_id
            assert res.goal_distance <= 1e-9 and res.exact_goal_reached
            assert np.array_equal(states[0], p.start)
            # success means a valid path for every planner: an OMPL expert's (edges checked
            # at 0.03 rad) has passed its own dense re-check too
            assert res.dense_valid is not False, p.problem_id
            assert dense_recheck(world, states, res.path.times, step=0.005), p.problem_id
            solved += 1
    assert solved >= (0 if method in WEAK_STEERS else 2)
