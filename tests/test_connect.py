"""RRT-Connect (plan_rrt_connect) with the straight-line, LQR and learned steers; its registry
methods (rrtc, rrtc-line, scbf-rrtc) through cbfinc.plan and `cbfinc plan`.

Every solved path ends exactly at the goal and passes the independent dense re-check.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.errors import InvalidInputError, PlanningError
from cbfinc.geometry import CollisionWorld, MotionValidator, dense_recheck
from cbfinc.methods import METHODS, TABLE1_METHODS, get_method
from cbfinc.methods.planner import plan
from cbfinc.planning import (
    ConnectSettings,
    ControllerSteer,
    StraightLineSteer,
    plan_rrt_connect,
)
from cbfinc.scene import Box, Scene, save_scene

MAG_A = np.array([-1.2, 0.6, 0.6, 0.0])
MAG_B = np.array([1.2, 0.6, 0.6, 0.0])
PANDA_A = np.array([-1.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
PANDA_B = np.array([1.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])


@pytest.fixture(scope="module")
def mag_box(magician_robot):
    """Magician and one box between yaw -1.2 and +1.2 at the wrist's height."""
    return CollisionWorld(magician_robot, Scene((Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1]),)))


@pytest.fixture(scope="module")
def panda_box(panda_robot):
    """Panda and a tall box in front of it, between yaw -1 and +1."""
    return CollisionWorld(panda_robot, Scene((Box([0.55, 0.0, 0.5], [0.06, 0.06, 0.3]),)))


def _check_solution(world, res, start, goal):
    assert res.success and res.stop_reason == "solved"
    assert res.goal_criterion == "exact" and res.goal_distance == 0.0
    np.testing.assert_array_equal(res.path.states[0], start)
    np.testing.assert_array_equal(res.path.states[-1], goal)  # exactly the goal
    assert np.all(np.diff(res.path.times) >= 0)
    assert dense_recheck(world, res.path.states, res.path.times)
    # the straight line is blocked: the trees had to go around
    assert not dense_recheck(world, np.stack([start, goal]))
    assert res.tree_size == len(res.tree.states) and np.sum(res.tree.parent < 0) == 2


@pytest.mark.parametrize("steer", [StraightLineSteer(), ControllerSteer()],
                         ids=["line", "lqr"])
def test_connect_solves_a_blocked_magician_scene(mag_box, magician_robot, steer) -> None:
    res = plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B, steer, None,
                           np.random.default_rng(0))
    _check_solution(mag_box, res, MAG_A, MAG_B)
    assert res.explored_nodes <= ConnectSettings().max_explored


def test_connect_lqr_solves_a_blocked_panda_scene(panda_box, panda_robot) -> None:
    res = plan_rrt_connect(panda_robot, MotionValidator(panda_box), PANDA_A, PANDA_B,
                           ControllerSteer(), ConnectSettings(max_explored=2000),
                           np.random.default_rng(1))
    _check_solution(panda_box, res, PANDA_A, PANDA_B)


def test_connect_is_deterministic_per_seed(mag_box, magician_robot) -> None:
    def run(seed):
        return plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B, ControllerSteer(), None,
                                np.random.default_rng(seed))

    a, b, c = run(3), run(3), run(4)
    assert a.path.equals(b.path) and a.explored_nodes == b.explored_nodes
    np.testing.assert_array_equal(a.tree.states, b.tree.states)
    assert not (a.path.equals(c.path) and a.explored_nodes == c.explored_nodes)


def test_connect_limits_and_straight_join(mag_box, magician_robot) -> None:
    # one exploration is not enough around the box
    res = plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B, ControllerSteer(),
                           ConnectSettings(max_explored=1), np.random.default_rng(0))
    assert not res.success and res.stop_reason == "max_explored" and res.path is None
    assert res.explored_nodes == 1 and res.goal_distance > 0
    # start and goal within the tolerance and free between: the direct join, no exploration
    near = MAG_A + np.array([0.1, 0.0, 0.0, 0.0])
    res = plan_rrt_connect(magician_robot, mag_box, MAG_A, near, ControllerSteer(), None,
                           np.random.default_rng(0))
    assert res.success and res.explored_nodes == 0 and len(res.path) == 2
    res = plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B, ControllerSteer(),
                           ConnectSettings(time_limit=1e-9, max_explored=10**6),
                           np.random.default_rng(0))
    assert res.stop_reason == "time_limit"


def test_connect_refuses_bad_input(mag_box, magician_robot, panda_robot) -> None:
    rng = np.random.default_rng(0)
    steer = ControllerSteer()
    moving = CollisionWorld(magician_robot, Scene(
        (Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1], velocity=[0.0, 0.05, 0.0]),)))
    with pytest.raises(InvalidInputError, match="static scenes only"):
        plan_rrt_connect(magician_robot, moving, MAG_A, MAG_B, steer, None, rng)
    with pytest.raises(InvalidInputError, match="static scenes only"):
        plan("magician", moving, MAG_A, MAG_B, method="rrtc")
    with pytest.raises(InvalidInputError, match="settings"):
        plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B, steer, object(), rng)
    with pytest.raises(InvalidInputError, match="rng"):
        plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B, steer, None, 0)
    with pytest.raises(InvalidInputError, match="steer"):
        plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B, object(), None, rng)
    with pytest.raises(InvalidInputError, match="robot"):
        plan_rrt_connect(panda_robot, mag_box, PANDA_A, PANDA_B, steer, None, rng)
    with pytest.raises(InvalidInputError):
        plan_rrt_connect(magician_robot, mag_box, MAG_A[:3], MAG_B, steer, None, rng)
    with pytest.raises(PlanningError):  # outside the joint limits
        plan_rrt_connect(magician_robot, mag_box, MAG_A, MAG_B + 10.0, steer, None, rng)
    for bad in ({"max_explored": 0}, {"goal_tolerance": -1.0}, {"connect_steps": 0},
                {"time_limit": 0.0}, {"segment_nodes": 1}):
        with pytest.raises(InvalidInputError):
            ConnectSettings(**bad)
    with pytest.raises(InvalidInputError, match="goal_criterion"):
        plan("magician", mag_box, MAG_A, MAG_B, method="rrtc", goal_criterion="region")


def test_registry_has_the_connect_methods(mag_box) -> None:
    for name, base in (("rrtc", "rrt"), ("rrtc-line", "rrt-line"),
                       ("scbf-rrtc", "scbf-rrt")):
        m = get_method(name)
        assert m.planner == "rrt-connect" and get_method(base).planner == "rrt"
        assert m.kind == "rrt-steer" and name not in TABLE1_METHODS
        assert m.steer is get_method(base).steer and m.in_arena
    assert {"rrtc", "rrtc-line", "scbf-rrtc"} <= set(METHODS)
    # the learned steer, through the library entry point
    res = plan("magician", mag_box, MAG_A, MAG_B, method="scbf-rrtc", seed=0)
    assert res.success and dense_recheck(mag_box, res.path.states, res.path.times)
    np.testing.assert_array_equal(res.path.states[-1], MAG_B)
    assert res.path_h is not None and len(res.path_h) == len(res.path)


def test_cli_plan_with_a_connect_planner(tmp_path, capsys, mag_box) -> None:
    scene = tmp_path / "scene.json"
    save_scene(mag_box.scene, scene)
    out = tmp_path / "plan"
    argv = ["plan", "--robot", "magician", "--scene", str(scene),
            "--start", ",".join(map(repr, MAG_A.tolist())),
            "--goal", ",".join(map(repr, MAG_B.tolist())), "--planner", "rrtc",
            "--out-dir", str(out), "--no-figures", "--no-replay"]
    assert main(argv) == 0, capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["method"] == "rrtc"
    post = summary["postprocess"]  # on by default
    assert post["duration_s"] < post["raw_duration_s"]
    assert "executable" in capsys.readouterr().out
    assert main([*argv, "--no-postprocess"]) == 0
    assert "postprocess" not in json.loads((out / "summary.json").read_text())
    # a moving scene: refused with one line, exit 2
    moving = tmp_path / "moving.json"
    save_scene(Scene((Box([0.45, 0.0, 0.5], [0.06, 0.06, 0.1], velocity=[0.0, 0.05, 0.0]),)),
               moving)
    capsys.readouterr()
    argv[argv.index(str(scene))] = str(moving)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "static scenes only" in err[0]


def test_cli_keeps_the_raw_path_when_postprocessing_fails(tmp_path, capsys, mag_box,
                                                          monkeypatch) -> None:
    import cbfinc.planning.postprocess as pp

    def fail(*args, **kwargs):
        raise PlanningError("post-processing: test failure")

    monkeypatch.setattr(pp, "postprocess", fail)
    scene = tmp_path / "scene.json"
    save_scene(mag_box.scene, scene)
    out = tmp_path / "plan"
    assert main(["plan", "--robot", "magician", "--scene", str(scene),
                 "--start", ",".join(map(repr, MAG_A.tolist())),
                 "--goal", ",".join(map(repr, MAG_B.tolist())), "--planner", "rrtc-line",
                 "--out-dir", str(out), "--no-figures", "--no-replay"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "test failure" in summary["postprocess"]["skipped"] and summary["success"]
