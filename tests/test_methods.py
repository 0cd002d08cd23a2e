"""The method registry, the robot profiles and ``cbfinc.plan``'s argument checks."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import cbfinc
from cbfinc.cli import main
from cbfinc.control import CbfQpFilter, LqrController
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.methods import (
    ARENA_METHODS,
    METHODS,
    PLANNERS,
    PROFILES,
    STEERS,
    TABLE1_METHODS,
    CbfSteerSettings,
    ExpertSettings,
    Method,
    SteerRecipe,
    get_method,
    get_planner,
    get_profile,
    load_artefacts,
    make_controller,
    make_observation,
    make_steer,
)
from cbfinc.methods.planners import PlanQuery, TreePlanner
from cbfinc.planning import RrtSettings
from cbfinc.scene import Box, Scene


def test_names_labels_and_table1_come_from_the_records():
    assert list(METHODS) == ["rrt", "rrt-line", "scbf-rrt", "scbf-rrt-robust", "ocbf-rrt",
                             "ocbf-rrt-lidar",
                             "hcbf-rrt", "sil-rrt", "srl-rrt", "sopt-rrt", "oil-rrt",
                             "oil-rrt-lidar", "orl-rrt", "orl-rrt-lidar", "rrtc", "rrtc-line",
                             "scbf-rrtc", "ocbf-rrtc", "bitstar", "ompl-rrtc", "rrtc-fast"]
    assert TABLE1_METHODS == ("rrt", "rrt-line", "scbf-rrt", "scbf-rrt-robust", "ocbf-rrt",
                              "ocbf-rrt-lidar",
                              "hcbf-rrt", "sil-rrt", "srl-rrt", "sopt-rrt", "oil-rrt",
                              "oil-rrt-lidar", "orl-rrt", "orl-rrt-lidar")
    assert [get_method(n).label for n in METHODS] == [
        "RRT", "RRT (line)", "sCBF-INC-RRT", "sCBF-INC-RRT (robust)", "oCBF-INC-RRT",
        "oCBF-INC-RRT (LiDAR)",
        "hCBF-steer", "sIL-steer", "sRL", "sOpt", "oIL-steer",
        "oIL-steer (LiDAR)", "oRL-steer", "oRL-steer (LiDAR)", "RRT-Connect",
        "RRT-Connect (line)", "sCBF-INC-RRT-Connect", "oCBF-INC-RRT-Connect", "BIT*",
        "OMPL RRTConnect", "RRT-Connect (line, compiled)"]
    assert get_method("scbf-rrt").artefact_names == ("scbf_model",)
    assert get_method("scbf-rrt-robust").artefact_names == ("scbf_model",)
    assert get_method("sil-rrt").artefact_names == ("sil_model",)
    assert get_method("ocbf-rrt-lidar").artefact_names == ("ocbf_model",)
    assert get_method("sopt-rrt").artefact_names == ("srl_model",)
    assert get_method("oil-rrt").artefact_names == ("oil_model",)
    assert get_method("orl-rrt-lidar").artefact_names == ("orl_model",)
    assert all(not get_method(n).artefacts for n in ("rrt", "rrt-line", "hcbf-rrt", "bitstar",
                                                    "rrtc", "rrtc-line"))
    assert get_method("scbf-rrtc").artefact_names == ("scbf_model",)
    assert get_method("ocbf-rrtc").artefact_names == ("ocbf_model",)
    assert [n for n in METHODS if not METHODS[n].supports("magician")] == ["hcbf-rrt"]


def test_unknown_method_lists_the_valid_ones():
    with pytest.raises(InvalidInputError,
                       match="method: must be one of rrt, rrt-line, scbf-rrt, scbf-rrt-robust, "
                             "ocbf-rrt, "
                             "ocbf-rrt-lidar, hcbf-rrt, sil-rrt, srl-rrt, sopt-rrt, oil-rrt, "
                             "oil-rrt-lidar, orl-rrt, orl-rrt-lidar, rrtc, rrtc-line, "
                             "scbf-rrtc, ocbf-rrtc, bitstar, ompl-rrtc, rrtc-fast, got 'x'"):
        get_method("x")


_LINE = SteerRecipe(name="l", build_steer=lambda *a: None)


@pytest.mark.parametrize("kw, match", [
    ({"planner": "bitstar", "steer": _LINE}, "planner 'bitstar' takes no steer"),
    ({"planner": "rrt"}, "planner 'rrt' needs steer"),
    ({"planner": "bitstar", "in_table1": True}, "in_table1: must be False"),
    ({"planner": "prm", "steer": _LINE}, "planner: must be one of rrt, rrt-connect, rrtc-fast, "
                                         "bitstar, ompl-rrtc, got 'prm'"),
])
def test_inconsistent_records_are_refused(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        Method(name="m", label="M", summary="s", **kw)


def test_a_method_is_a_planner_a_steer_and_settings_defaults(magician_robot):
    # the robust preset, the paper's and the RRT-Connect method share one steer recipe
    scbf = get_method("scbf-rrt").steer
    assert get_method("scbf-rrt-robust").steer is scbf is get_method("scbf-rrtc").steer
    assert STEERS["scbf"] is scbf and STEERS["ocbf"] is get_method("ocbf-rrt-lidar").steer
    assert get_method("scbf-rrt-robust").settings_for("magician", None).line_first
    assert get_method("ocbf-rrt-lidar").settings_for("panda", None).observation == "lidar"
    given = CbfSteerSettings(goal_retire_after=3)
    assert get_method("scbf-rrt-robust").settings_for("panda", given) is given
    # every method's planner is a registry entry; experts have typed settings of their own
    assert {m.planner for m in METHODS.values()} == set(PLANNERS)
    assert get_method("bitstar").settings_type is ExpertSettings
    assert [n for n, m in METHODS.items() if m.kind == "expert"] == ["bitstar", "ompl-rrtc"]
    assert ARENA_METHODS == ("rrt", "rrt-line", "scbf-rrt", "scbf-rrt-robust", "ocbf-rrt",
                             "rrtc", "rrtc-line", "scbf-rrtc", "ocbf-rrtc", "bitstar",
                             "ompl-rrtc")
    with pytest.raises(InvalidInputError, match="planner: must be one of"):
        get_planner("prm")


def test_an_experts_settings_reach_it(magician_robot):
    p = get_profile("magician").problem_set("hard")[0]
    res = cbfinc.plan(magician_robot, p.scene, p.start, p.goal, method="bitstar",
                      settings=ExpertSettings(max_checks=5))
    assert not res.success and res.stop_reason == "check_budget"
    with pytest.raises(InvalidInputError, match="max_checks"):
        ExpertSettings(max_checks=0)
    with pytest.raises(InvalidInputError, match="settings: must be None or a ExpertSettings"):
        cbfinc.plan(magician_robot, p.scene, p.start, p.goal, method="bitstar",
                    settings=CbfSteerSettings())


def test_a_tree_planner_entry_is_a_module_name(magician_robot):
    """A planner entry needs nothing but its module's PLANNER: one built here plans exactly as
    the registry's ``rrt`` entry does through ``cbfinc.plan``."""
    p = get_profile("magician").problem_set("easy")[2]
    world = CollisionWorld(magician_robot, p.scene)
    query = PlanQuery(method=get_method("rrt-line"), robot=magician_robot, world=world,
                      start=p.start, goal=p.goal, seed=5, max_explored=None, time_limit=None,
                      validator="certified", goal_criterion="exact",
                      build_steer=lambda: make_steer("rrt-line", magician_robot, world),
                      settings=None)
    mine = TreePlanner("my-rrt", "cbfinc.planning.rrt").solve(query)
    ref = cbfinc.plan(magician_robot, world, p.start, p.goal, method="rrt-line", seed=5)
    assert mine.success == ref.success and mine.explored_nodes == ref.explored_nodes
    np.testing.assert_array_equal(mine.tree.states, ref.tree.states)


def test_profiles_hold_the_robot_numbers():
    assert {n: p.max_explored for n, p in PROFILES.items()} == {"magician": 200, "panda": 500}
    assert get_profile("panda").effort_thresholds == (600, 6000)
    assert get_profile("magician").model_path("scbf_model").name == "magician_scbf.pt"
    assert RrtSettings.for_robot("panda").max_explored == 500
    assert RrtSettings.for_robot("ur5").max_explored == RrtSettings.max_explored
    with pytest.raises(InvalidInputError,
                       match="robot: must be one of magician, mbm-panda, panda or a robot folder"):
        get_profile("ur5")
    with pytest.raises(InvalidInputError, match="artefact: must be one of scbf_model"):
        get_profile("panda").model_path("pointnet")
    assert len(get_profile("magician").problem_set("easy")) > 0


def test_controllers_and_steers_are_built_by_name(magician_robot):
    qp = make_controller("scbf-rrt", magician_robot)
    assert isinstance(qp, CbfQpFilter) and qp.settings.alpha == 1.0  # the tuned α, not 0.1
    assert isinstance(make_controller("rrt", magician_robot), LqrController)
    with pytest.raises(InvalidInputError, match="must be one with a controller"):
        make_controller("rrt-line", magician_robot)
    with pytest.raises(InvalidInputError, match="must be an RRT method"):
        make_controller("bitstar", magician_robot)
    with pytest.raises(InvalidInputError, match="settings: must be None for method rrt"):
        make_steer("rrt", magician_robot, None, settings=CbfSteerSettings())
    with pytest.raises(InvalidInputError, match="artefacts: method rrt uses none"):
        load_artefacts(get_method("rrt"), magician_robot, {"scbf_model": "m.pt"})


def test_observation_models_are_built_by_name(magician_robot):
    world = CollisionWorld(magician_robot, Scene((Box(np.array([0.3, 0.0, 0.1]),
                                                          np.array([0.05, 0.05, 0.1])),)))
    obs = make_observation("scbf-rrt", world)
    q = magician_robot.sample_uniform(np.random.default_rng(0))
    assert obs.spec.kind == "signed_distance"
    assert obs.observe(q).distance == pytest.approx(world.clearance(q).distance)
    with pytest.raises(InvalidInputError, match="must be one that observes the scene"):
        make_observation("rrt-line", world)


def test_plan_refuses_what_a_method_would_ignore(magician_robot):
    p = get_profile("magician").problem_set("easy")[0]
    with pytest.raises(InvalidInputError, match="model_path: must be None for method rrt"):
        cbfinc.plan(magician_robot, p.scene, p.start, p.goal, model_path="m.pt")
    with pytest.raises(InvalidInputError, match="settings: must be None for method rrt-line"):
        cbfinc.plan(magician_robot, p.scene, p.start, p.goal, method="rrt-line",
                    settings=CbfSteerSettings())
    res = cbfinc.plan("magician", p.scene, p.start, p.goal, method="rrt-line", seed=[0, 1],
                      max_explored=50)
    assert res.explored_nodes <= 50


def test_cli_help_lists_the_registry(capsys):
    assert main(["plan", "--help"]) == 0
    # without any white space: argparse wraps lines at spaces and after hyphens ("RRT-Connect")
    text = "".join(capsys.readouterr().out.split())
    for m in METHODS.values():
        assert "".join(f"{m.name}: {m.summary}".split()) in text


def test_the_registry_imports_no_planning_code():
    # the CLI builds its help from the registry: it must stay cheap to import
    code = ("import sys, cbfinc.methods; "
            "print(sorted(m for m in sys.modules if m.startswith(('cbfinc.control', "
            "'cbfinc.planning', 'cbfinc.geometry', 'torch'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_hcbf_rrt_plans_a_shipped_panda_problem_and_refuses_other_robots():
    import numpy as np

    import cbfinc
    from cbfinc.geometry import CollisionWorld, dense_recheck
    from cbfinc.methods import get_method
    from cbfinc.planning.problem import shipped_problem_set
    from cbfinc.robots import load_robot

    panda = load_robot("panda")
    problem = shipped_problem_set("panda", "hard")[1]
    res = cbfinc.plan(panda, problem.scene, problem.start, problem.goal, method="hcbf-rrt")
    assert res.success and res.exact_goal_reached
    np.testing.assert_allclose(res.path.states[-1], problem.goal, atol=1e-9)
    world = CollisionWorld(panda, problem.scene)
    assert dense_recheck(world, res.path.states, res.path.times, step=0.005)
    # the stand-alone controller, given the scene as its observation, stays within |u| <= u_max
    controller = get_method("hcbf-rrt").build_controller(panda, {}, None)
    rng = np.random.default_rng(4)
    for q in panda.sample_uniform(rng, 20):
        u = controller.step(q, problem.scene, problem.goal).u
        assert np.all(np.abs(u) <= panda.u_max + 1e-12)
    with pytest.raises(InvalidInputError,
                       match="robot: method hcbf-rrt must be used with panda, got 'magician'"):
        cbfinc.plan(load_robot("magician"), problem.scene, np.zeros(4), np.zeros(4),
                    method="hcbf-rrt")
