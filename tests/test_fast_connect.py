"""The compiled straight-line RRT-Connect (``rrtc-fast``): the same trees as the Python
RRT-Connect (planning/connect.py, straight-line steer, discrete validator) fed the kernel's
random stream; paths that pass the exact dense re-check; the method in the registries."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.compiled import fast_connect as fk
from cbfinc.geometry import CollisionWorld
from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator, dense_recheck
from cbfinc.methods import get_profile
from cbfinc.planning.connect import ConnectSettings, _ConnectSearch
from cbfinc.planning.fast_connect import FastConnectSettings, plan_rrt_connect_fast
from cbfinc.planning.steer import StraightLineSteer, default_range
from cbfinc.planning.tree import start_query
from cbfinc.robots import load_robot

pytestmark = pytest.mark.skipif(not fk.USE_NUMBA, reason="the compiled planner needs numba")


class _SplitMix:
    """The kernel's random stream with the Generator method connect.py calls."""

    def __init__(self, seed: int) -> None:
        self.state = [seed]

    def uniform(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        return np.array([lo + (hi - lo) * fk.splitmix_uniform_py(self.state)
                         for lo, hi in zip(lower, upper, strict=True)])


def test_splitmix_matches_reference():
    state_py, state = [12345], np.array([12345], dtype=np.uint64)
    for _ in range(100):
        assert fk.next_uniform(state) == fk.splitmix_uniform_py(state_py)


def _problems(name: str, k: int):
    robot = load_robot(name)
    if name == "mbm-panda":
        from cbfinc.experiments.mbm import read_mbm

        return robot, list(read_mbm())[::50][:k]
    return robot, get_profile(robot).problem_set("hard").problems[:k]


@pytest.mark.parametrize("name", ["panda", "magician", "mbm-panda"])
def test_same_trees_as_the_python_planner(name):
    """The Python RRT-Connect (the reference) grows node for node the same trees."""
    robot, problems = _problems(name, 2)
    for i, p in enumerate(problems):
        world = CollisionWorld(robot, p.scene)
        validator = MotionValidator(world, MotionCheckSettings(check="discrete"))
        settings = FastConnectSettings(max_explored=300)
        res = plan_rrt_connect_fast(robot, validator, p.start, p.goal, StraightLineSteer(),
                                    settings, np.random.default_rng(i))
        seed = int(np.random.default_rng(i).integers(0, 2**63))
        steer = StraightLineSteer(default_range(robot))
        ref_settings = ConnectSettings(max_explored=300)
        query, _ = start_query(robot, validator, p.start, p.goal, steer, ref_settings,
                               ConnectSettings, np.random.default_rng(0), 0.0)
        search = _ConnectSearch(robot, query, steer, ref_settings, _SplitMix(seed))
        reason = search.run()
        ref = search.result(reason)
        assert res.stop_reason == ref.stop_reason and res.success == ref.success
        assert res.explored_nodes == ref.explored_nodes
        assert res.tree_size == ref.tree_size
        np.testing.assert_allclose(res.tree.states, ref.tree.states, atol=1e-9)
        assert np.array_equal(res.tree.parent, ref.tree.parent)
        if res.success:
            np.testing.assert_allclose(res.path.states, ref.path.states, atol=1e-9)


@pytest.mark.parametrize("name,k", [("panda", 6), ("magician", 6), ("mbm-panda", 7)])
def test_paths_pass_the_dense_recheck(name, k):
    robot, problems = _problems(name, k)
    solved = 0
    for i, p in enumerate(problems):
        world = CollisionWorld(robot, p.scene)
        validator = MotionValidator(world, MotionCheckSettings(check="discrete"))
        res = plan_rrt_connect_fast(robot, validator, p.start, p.goal, StraightLineSteer(),
                                    FastConnectSettings(max_explored=20_000),
                                    np.random.default_rng(i))
        if res.success:
            solved += 1
            assert np.array_equal(res.path.states[0], p.start)
            assert np.array_equal(res.path.states[-1], p.goal)
            assert dense_recheck(world, res.path.states)
            assert res.collision_checks > 0
    assert solved >= k - 1


def test_deterministic_per_seed():
    robot, problems = _problems("panda", 1)
    world = CollisionWorld(robot, problems[0].scene)
    runs = [plan_rrt_connect_fast(robot, world, problems[0].start, problems[0].goal,
                                  StraightLineSteer(), None, np.random.default_rng(5))
            for _ in range(2)]
    assert runs[0].success
    assert np.array_equal(runs[0].path.states, runs[1].path.states)
    assert np.array_equal(runs[0].tree.states, runs[1].tree.states)


def test_the_method_plans_through_the_registry():
    from cbfinc.experiments.mbm_bench import MBM_METHODS
    from cbfinc.methods import METHODS, PLANNERS
    from cbfinc.methods.planner import plan

    assert "rrtc-fast" in METHODS and "rrtc-fast" in PLANNERS and "rrtc-fast" in MBM_METHODS
    robot, problems = _problems("magician", 1)
    p = problems[0]
    world = CollisionWorld(robot, p.scene)
    res = plan(robot, world, p.start, p.goal, method="rrtc-fast", seed=[0, 1],
               validator="discrete", goal_criterion="exact", max_explored=5000)
    assert res.success and dense_recheck(world, res.path.states)
