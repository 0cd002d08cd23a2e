"""cbfinc.SafetyFilter: the public CBF-QP filter (methods/safety_filter.py).

It must be the filter the planner and ``bench controller`` run (same commands), refuse bad
input with one error of the project's types, and keep a moving-scene episode safe where the
bare LQR collides.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cbfinc
from cbfinc.control import LqrController
from cbfinc.errors import InvalidInputError
from cbfinc.experiments.controller_episode import EpisodeProtocol, run_episode, trial_controller
from cbfinc.experiments.controller_problems import ControllerProblemSettings, draw_problem
from cbfinc.geometry import CollisionWorld
from cbfinc.methods import get_profile, make_controller, make_observation
from cbfinc.methods.ocbf import OcbfSteerSettings
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene

ROOT = Path(__file__).resolve().parents[1]
Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
GOAL = np.array([1.2, 0.4, 0.0, -1.6, 0.0, 2.0, 0.8])


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def scene():
    return Scene([Box(center=[0.45, 0.45, 0.45], half_extents=[0.08, 0.08, 0.08],
                      velocity=[0.0, -0.05, 0.0]),
                  Box(center=[0.55, -0.25, 0.2], half_extents=[0.1, 0.1, 0.2])])


@pytest.fixture(scope="module")
def state_filter(panda):
    return cbfinc.SafetyFilter(panda, "state")


@pytest.fixture(scope="module")
def cloud_filter(panda):
    return cbfinc.SafetyFilter(panda, "pointcloud")


def test_state_filter_returns_a_safe_command_and_its_record(state_filter, scene):
    u_nom = np.full(7, 3.0)  # beyond the box: clipped even where the condition is slack
    u, rec = state_filter.filter(Q0, u_nom, scene, 0.5)
    assert u.shape == (7,) and u.dtype == np.float64
    assert np.all(np.abs(u) <= state_filter.robot.u_max + 1e-12)
    assert isinstance(rec, cbfinc.FilterRecord)
    assert rec.status in ("nominal", "corrected", "relaxed")
    assert rec.correction == pytest.approx(float(np.linalg.norm(u - u_nom)))
    box = state_filter.robot.u_max
    if rec.status == "nominal":  # the condition did not bind: the box alone changed u_nom
        np.testing.assert_array_equal(u, np.clip(u_nom, -box, box))
        assert not rec.active
    else:
        assert rec.active == bool(np.any(u != np.clip(u_nom, -box, box)))
    assert rec.slack >= 0.0 and np.isfinite(rec.h) and rec.time > 0.0
    # the barrier's value is the state network's on the world's clearance at t
    world = CollisionWorld(state_filter.robot, scene)
    c = world.clearance(Q0, 0.5)
    h, _ = state_filter.barrier.value_and_grad(Q0, c)
    assert rec.h == pytest.approx(h, abs=1e-12)


def test_state_filter_is_the_planners_filter(panda, state_filter, scene):
    """The same command as the sCBF steer's controller (LQR + CbfQpFilter) at many states."""
    world = CollisionWorld(panda, scene)
    planner = make_controller("scbf-rrt", panda)
    lqr = LqrController(panda.u_max)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = panda.sample_uniform(rng)
        t = float(rng.uniform(0.0, 3.0))
        step = planner.step(q, world.clearance(q, t), GOAL, t)
        u, rec = state_filter.filter(q, lqr.command(q, GOAL), world, t)
        np.testing.assert_array_equal(u, step.u)
        assert rec.h == step.h and rec.active == step.active


@pytest.mark.parametrize("kind", ["full", "lidar"])
def test_cloud_filter_is_the_planners_filter(panda, cloud_filter, scene, kind):
    """The same command as the oCBF steer's controller on its own observation model."""
    world = CollisionWorld(panda, scene)
    cfg = OcbfSteerSettings(observation=kind)
    planner = make_controller("ocbf-rrt", panda, settings=cfg)
    observe = make_observation("ocbf-rrt", world, settings=cfg).observe
    sensor = cloud_filter.sensor(world, kind)
    lqr = LqrController(panda.u_max)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = panda.sample_uniform(rng)
        step = planner.step(q, observe(q, 0.7), GOAL, 0.7)
        u, rec = cloud_filter.filter(q, lqr.command(q, GOAL), sensor.observe(q, 0.7), 0.7)
        np.testing.assert_array_equal(u, step.u)
        assert rec.h == step.h


def test_velocity_term_reads_the_clouds_velocities(panda, scene):
    """With the term on, a moving full cloud gives the drift; without velocities it is 0 at the
    first call (nothing to difference against)."""
    sf = cbfinc.SafetyFilter(panda, "pointcloud",
                             cbfinc.SafetyFilterSettings(velocity_term=True))
    obs = sf.sensor(scene, "full").observe(Q0, 0.2)
    assert obs.velocities is not None
    _, rec = sf.filter(Q0, np.zeros(7), obs, 0.2)
    assert rec.lie_f != 0.0
    sf.reset()
    still = cbfinc.CloudObservation(obs.points, obs.normals, obs.valid)
    _, rec = sf.filter(Q0, np.zeros(7), still, 0.2)
    assert rec.lie_f == 0.0


def _cloud(obs, **change):
    fields = {"points": obs.points, "normals": obs.normals, "valid": obs.valid,
              "velocities": obs.velocities, "frame": obs.frame}
    fields.update(change)
    return fields


@pytest.mark.parametrize("change, message", [
    ({"points": np.zeros((5, 2))}, r"observation\.points: must have shape \(N, 3\)"),
    ({"points": np.zeros((4, 3), dtype=np.int64)}, "floating-point"),
    ({"points": np.full((4, 3), np.nan)}, "observation.points: must be finite"),
    ({"normals": np.zeros((3, 3))}, r"observation\.normals: must have shape"),
    ({"valid": np.ones(4)}, "observation.valid: must be a"),
    ({"velocities": np.full((4, 3), np.inf)}, "observation.velocities: must be finite"),
    ({"frame": ""}, "observation.frame"),
])
def test_cloud_observation_refuses_bad_arrays(change, message):
    base = {"points": np.zeros((4, 3)), "normals": np.tile([0.0, 0.0, 1.0], (4, 1)),
            "valid": None, "velocities": None, "frame": "world"}
    base.update(change)
    with pytest.raises(InvalidInputError, match=message):
        cbfinc.CloudObservation(**base)


def test_a_cloud_in_another_frame_is_refused(cloud_filter, scene):
    obs = cloud_filter.sensor(scene, "lidar").observe(Q0, 0.0)
    local = cbfinc.CloudObservation(**_cloud(obs, frame="panda_link7"))
    with pytest.raises(InvalidInputError, match="frame: the cloud must be in the 'world' frame"):
        cloud_filter.filter(Q0, np.zeros(7), local, 0.0)


@pytest.mark.parametrize("args, message", [
    ((np.zeros(6), np.zeros(7)), "q: robot 'panda' needs 7 joint values"),
    ((np.full(7, np.nan), np.zeros(7)), "q: joint values must be finite"),
    ((Q0, np.zeros(8)), r"u_nominal: must have shape \(7,\)"),
    ((Q0, np.full(7, np.inf)), "u_nominal: must be finite"),
    ((Q0, np.zeros(7, dtype=complex)), "u_nominal: must be real numbers"),
    ((Q0, ["a"] * 7), "u_nominal: must be numbers"),
])
def test_bad_state_and_command_are_refused(state_filter, scene, args, message):
    with pytest.raises(InvalidInputError, match=message):
        state_filter.filter(*args, scene, 0.0)


def test_bad_time_and_observations_are_refused(panda, state_filter, cloud_filter, scene):
    with pytest.raises(InvalidInputError, match=r"t: must be finite \[s\]"):
        state_filter.filter(Q0, np.zeros(7), scene, float("nan"))
    cloud = cloud_filter.sensor(scene, "full").observe(Q0, 0.0)
    with pytest.raises(InvalidInputError, match="needs barrier='pointcloud'"):
        state_filter.filter(Q0, np.zeros(7), cloud, 0.0)
    with pytest.raises(InvalidInputError, match="the point-cloud barrier needs a "
                                                "CloudObservation"):
        cloud_filter.filter(Q0, np.zeros(7), scene, 0.0)
    # a geometry-layer PointCloud carries no frame: it must be wrapped
    with pytest.raises(InvalidInputError, match="got PointCloud"):
        cloud_filter.filter(Q0, np.zeros(7), cloud.point_cloud(), 0.0)
    magician = load_robot("magician")
    with pytest.raises(InvalidInputError, match="a CollisionWorld of robot 'magician'"):
        state_filter.filter(Q0, np.zeros(7), CollisionWorld(magician, scene), 0.0)


def test_models_of_another_robot_and_bad_barriers_are_refused(panda):
    panda_model = get_profile(panda).model_path("scbf_model")
    with pytest.raises(InvalidInputError, match="trained for robot 'panda', not 'magician'"):
        cbfinc.SafetyFilter("magician", panda_model)
    with pytest.raises(InvalidInputError, match="barrier: must be one of state, pointcloud"):
        cbfinc.SafetyFilter("panda", "ocbf")
    with pytest.raises(InvalidInputError, match="robot: must be a robot name or a Robot"):
        cbfinc.SafetyFilter(3, "state")
    with pytest.raises(InvalidInputError, match="settings: must be a SafetyFilterSettings"):
        cbfinc.SafetyFilter("panda", "state", {"alpha": 1.0})
    with pytest.raises(InvalidInputError, match="alpha: must be > 0"):
        cbfinc.SafetyFilterSettings(alpha=0.0)
    with pytest.raises(InvalidInputError, match="settings.u_max: robot 'panda' needs 7"):
        cbfinc.SafetyFilter("panda", "state", cbfinc.SafetyFilterSettings(u_max=(1.0,) * 4))


def test_user_checkpoint_path_loads_its_kind(panda):
    path = get_profile(panda).model_path("ocbf_model")
    sf = cbfinc.SafetyFilter("panda", str(path))
    assert sf.kind == "pointcloud"


def test_bench_controller_rolls_out_the_safety_filter(panda, scene):
    world = CollisionWorld(panda, scene)
    for method in ("scbf-rrt", "ocbf-rrt"):
        controller, _ = trial_controller(method, panda, world)
        assert isinstance(controller.filter, cbfinc.SafetyFilter)
    controller, observation = trial_controller("rrt", panda, world)
    assert isinstance(controller, LqrController) and observation is None


def test_moving_episode_stays_safe_where_the_lqr_collides():
    """A moving-box problem of a tuning set (base seed 1, not the shipped test set's 0): the
    bare LQR runs into a box; the same LQR through the filter reaches the goal collision-free."""
    robot = load_robot("magician")
    problem = draw_problem(robot, ControllerProblemSettings("magician", base_seed=1), 2)
    world = CollisionWorld(robot, problem.scene_at("moving"))
    protocol = EpisodeProtocol(start_noise=0.0, horizon=300)
    lqr = LqrController(robot.u_max)
    bare = run_episode(world, lqr, None, problem.start, problem.goal, protocol)
    assert bare.collided and bare.min_clearance < -0.05
    sf = cbfinc.SafetyFilter(robot, "state")
    safe = run_episode(world, sf.controller(lqr), sf.sensor(world), problem.start,
                       problem.goal, protocol)
    assert not safe.collided and safe.success and safe.min_clearance > 0.0


def test_the_example_runs():
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep
               + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "safety_filter.py")],
                         capture_output=True, text=True, env=env, timeout=600, check=True)
    m = re.search(r"closest approach (-?[\d.]+) cm, (\d+) of 150 commands corrected",
                  out.stdout)
    assert m, out.stdout
    assert float(m.group(1)) > 0.0 and int(m.group(2)) > 0
    # the README quotes the printed closest approach
    readme = re.search(r"prints `closest approach (-?[\d.]+) cm`", (ROOT / "README.md").read_text())
    assert readme and readme.group(1) == m.group(1), (readme, m.group(1))


def test_demo_controller_writes_the_replay_of_the_filter(tmp_path, capsys):
    """``cbfinc demo --controller``: the bare LQR collides with a moving box, the filtered one
    does not; both replays and the summary are written."""
    import json

    from cbfinc import cli

    out = tmp_path / "demo"
    assert cli.main(["demo", "--controller", "--robot", "magician", "--out-dir",
                     str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["lqr_replay.html", "replay.html",
                                                     "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["lqr"]["collided"] and not summary["filtered"]["collided"]
    assert summary["filtered"]["active_fraction"] > 0.0
    page = (out / "replay.html").read_text()
    assert "through the safety filter" in page and '"vel":[0.03' in page.replace(" ", "")
    assert "safety filter" in capsys.readouterr().out


def test_state_velocity_term_is_the_time_derivative_of_h(panda, scene):
    """∂h/∂d·ḋ with ḋ = −n·v: equal to the change of h(q, d(q, t)) over a short time at fixed q
    (the closest pair does not switch over it)."""
    sf = cbfinc.SafetyFilter(panda, "state", cbfinc.SafetyFilterSettings(velocity_term=True))
    world = CollisionWorld(panda, scene)
    model = sf.barrier.model
    rng = np.random.default_rng(3)
    checked = 0
    for q in panda.sample_uniform(rng, 40):
        c0, c1 = world.clearance(q, 1.0), world.clearance(q, 1.0 + 1e-5)
        if c0.obstacle != 0 or c1.obstacle != 0 or c0.distance < 0:
            continue  # the moving box must be the closest obstacle at both times
        _, rec = sf.filter(q, np.zeros(7), scene, 1.0)
        h0 = model.value_and_grad(q, c0.distance, c0.grad_q)[0]
        h1 = model.value_and_grad(q, c1.distance, c1.grad_q)[0]
        assert rec.lie_f == pytest.approx((h1 - h0) / 1e-5, rel=1e-3, abs=1e-6)
        checked += 1
    assert checked >= 3


def test_distance_condition_holds_over_the_control_period(panda, scene):
    """With distance_margin the command meets ∂d/∂q·u + ḋ >= −γ_d (d − m)/Δt (no slack)."""
    cfg = cbfinc.SafetyFilterSettings(velocity_term=True, distance_margin=0.02,
                                      distance_gamma=0.5)
    sf = cbfinc.SafetyFilter(panda, "state", cfg)
    world = CollisionWorld(panda, scene)
    lqr = LqrController(panda.u_max)
    rng = np.random.default_rng(4)
    bound = 0
    for q in panda.sample_uniform(rng, 60):
        c = world.clearance(q, 0.5)
        if c.distance < 0 or c.is_self:
            continue
        u, rec = sf.filter(q, lqr.command(q, GOAL), scene, 0.5)
        d_dot = 0.0 if c.obstacle < 0 else -float(c.normal @ scene.boxes[c.obstacle].velocity)
        lhs = float(c.grad_q @ u) + d_dot
        rhs = -cfg.distance_gamma * (c.distance - 0.02) / cfg.control_dt
        if rec.slack == 0.0:
            assert lhs >= rhs - 1e-9
        bound += lhs <= rhs + 1e-9
    assert bound >= 1  # the condition bound somewhere: it was tested, not idle
    with pytest.raises(InvalidInputError, match="distance_margin: the exact distance "
                                                "condition needs the state barrier"):
        cbfinc.SafetyFilter(panda, "pointcloud", cfg)
    with pytest.raises(InvalidInputError, match="distance_gamma: must be in"):
        cbfinc.SafetyFilterSettings(distance_gamma=0.0)


def test_safe_variant_keeps_the_moving_tuning_episode_safe():
    """``scbf-safe`` (exact distance condition + look-ahead) on the tuning episode of the
    moving-scene test above: safe, and its look-ahead settings are checked."""
    from cbfinc.experiments.controller_variants import get_variant

    robot = load_robot("magician")
    problem = draw_problem(robot, ControllerProblemSettings("magician", base_seed=1), 2)
    world = CollisionWorld(robot, problem.scene_at("moving"))
    variant = get_variant("scbf-safe")
    controller, observation = trial_controller(variant.method, robot, world,
                                               filter_tweak=variant.filter_tweak)
    assert controller.filter.settings.lookahead
    ep = run_episode(world, controller, observation, problem.start, problem.goal,
                     EpisodeProtocol(start_noise=0.0, horizon=300))
    assert not ep.collided and ep.min_clearance > 0.0
    with pytest.raises(InvalidInputError, match="lookahead: needs distance_margin"):
        cbfinc.SafetyFilterSettings(lookahead=True)
    with pytest.raises(InvalidInputError, match="filter_tweak: method rrt has no safety"):
        trial_controller("rrt", robot, world, filter_tweak=variant.filter_tweak)
