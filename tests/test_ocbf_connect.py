"""``ocbf-rrtc`` (oCBF-INC-RRT-Connect): the point-cloud steer in the bidirectional planner.

Its plans on shipped hard problems of both robots end exactly at the goal and pass the
independent dense re-check; the method is the ``ocbf-rrt`` steer with the RRT-Connect planner,
in the arena's defaults, and `cbfinc plan --planner ocbf-rrtc` runs it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import cbfinc
from cbfinc.cli import main
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.methods import ARENA_METHODS, TABLE1_METHODS, get_method
from cbfinc.methods.profiles import get_profile
from cbfinc.scene import save_scene


def test_ocbf_rrtc_is_the_ocbf_steer_in_the_connect_planner() -> None:
    m, base = get_method("ocbf-rrtc"), get_method("ocbf-rrt")
    assert m.planner == "rrt-connect" and base.planner == "rrt"
    assert m.steer is base.steer and m.artefact_names == ("ocbf_model",)
    assert "ocbf-rrtc" in ARENA_METHODS and "ocbf-rrtc" not in TABLE1_METHODS
    assert m.settings_for("panda", None).observation == "full"


@pytest.mark.parametrize("robot_name, problems", [("panda", (0, 1)), ("magician", (0, 1))])
def test_ocbf_rrtc_plans_pass_the_dense_recheck(request, robot_name, problems) -> None:
    robot = request.getfixturevalue(f"{robot_name}_robot")
    for i in problems:
        p = get_profile(robot_name).problem_set("hard")[i]
        world = CollisionWorld(robot, p.scene)
        res = cbfinc.plan(robot, world, p.start, p.goal, method="ocbf-rrtc", seed=0,
                          max_explored=300)
        assert res.success, (robot_name, i, res.stop_reason)
        np.testing.assert_array_equal(res.path.states[0], p.start)
        np.testing.assert_array_equal(res.path.states[-1], p.goal)  # exactly the goal
        assert dense_recheck(world, res.path.states, res.path.times)


def test_cli_plan_with_ocbf_rrtc(tmp_path, capsys, magician_robot) -> None:
    p = get_profile("magician").problem_set("hard")[0]
    scene = tmp_path / "scene.json"
    save_scene(p.scene, scene)
    out = tmp_path / "plan"
    argv = ["plan", "--robot", "magician", "--scene", str(scene),
            "--start", ",".join(map(repr, p.start.tolist())),
            "--goal", ",".join(map(repr, p.goal.tolist())), "--planner", "ocbf-rrtc",
            "--max-nodes", "300", "--out-dir", str(out), "--no-figures", "--no-replay",
            "--no-postprocess"]
    assert main(argv) == 0, capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] and summary["method"] == "ocbf-rrtc"
