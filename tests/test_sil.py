"""The sIL baseline: BIT* demonstrations, the behaviour-cloned policy, its checkpoint, its
controller and the ``cbfinc il`` commands."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.imitation.checkpoint import load_policy, save_policy
from cbfinc.imitation.demos import (
    SOURCE_PATH,
    DemoDataset,
    DemoSettings,
    demo_problem,
    make_demos,
    path_samples,
    scale_into_box,
)
from cbfinc.imitation.network import PolicyNet
from cbfinc.imitation.policy import NumpyPolicy, PolicyController
from cbfinc.imitation.train import IlTrainSettings, train_policy
from cbfinc.infra.executor import ExecutorSettings
from cbfinc.methods import get_method, get_profile, make_controller, make_steer
from cbfinc.planning import ControllerSteer
from cbfinc.scene import Scene

DT = 1.0 / 30.0


def _net(robot, seed: int = 0) -> PolicyNet:
    torch.manual_seed(seed)
    return PolicyNet(robot.n_dof, (16, 16), q_lower=robot.lower, q_upper=robot.upper,
                     u_max=robot.u_max)


# ----------------------------------------------------------------------------- demonstrations
def test_path_actions_track_the_path_one_step_ahead_within_the_bounds():
    u_max = np.array([1.0, 2.0])
    path = np.array([[0.0, 0.0], [1.0, 0.5], [1.0, 2.5]])
    Q, U, ahead = path_samples(path, u_max, DT)
    assert np.array_equal(Q[0], path[0]) and np.array_equal(Q[-1], path[-1])
    assert np.all(np.abs(U) <= u_max + 1e-12)
    assert np.allclose(Q[:-1] + DT * U[:-1], Q[1:], atol=1e-12)  # each action reaches the next
    assert np.allclose(Q + DT * U, ahead[:-1].tolist() + [path[-1]], atol=1e-12)
    assert np.array_equal(U[-1], np.zeros(2))  # at the goal: stop
    # walked at the bounds: the slowest joint of each segment moves at its bound
    assert np.isclose(np.max(np.abs(U[1]) / u_max), 1.0)


def test_scale_into_box_keeps_the_direction():
    u_max = np.array([1.0, 2.0])
    u = scale_into_box(np.array([[3.0, 3.0], [0.5, -1.0]]), u_max)
    assert np.allclose(u[0], [1.0, 1.0]) and np.allclose(u[1], [0.5, -1.0])


def test_demo_problem_samples_follow_the_bitstar_path(magician_robot):
    settings = DemoSettings(n_problems=1, max_checks=3000)
    rec = next(r for i in range(20)
               if (r := demo_problem(magician_robot, i, settings))["status"] == "solved")
    a = rec["arrays"]
    path = a["source"] == SOURCE_PATH
    q, u = a["q"][path], a["u"][path]
    assert np.allclose(q[:-1] + DT * u[:-1], q[1:], atol=1e-9)
    assert np.all(np.abs(a["u"]) <= magician_robot.u_max * (1 + 1e-12))
    assert np.allclose(q[-1], a["q_goal"][0]) and np.all(a["q_goal"] == a["q_goal"][0])
    assert np.all(a["obs"] >= 0.0)  # every stored state is collision-free


def test_demos_are_reproducible_and_round_trip(tmp_path):
    settings = DemoSettings(n_problems=4, max_checks=3000, seed=3)
    one = ExecutorSettings(workers=1)
    a = make_demos("magician", settings, tmp_path / "a.npz", executor=one, progress=False,
                   command="test")
    b = DemoDataset.load(tmp_path / "a.npz")
    c = make_demos("magician", settings, tmp_path / "c.npz", executor=one, progress=False)
    for name in ("q", "q_goal", "obs", "obs_grad", "u", "scene_id", "source"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
        assert np.array_equal(getattr(a, name), getattr(c, name))
    assert b.meta["command"] == "test" and b.meta["n_problems"] == 4
    assert b.meta["n_samples"] == len(b) and b.meta["wall_time"] > 0


def test_a_damaged_demonstration_set_is_refused(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, q=np.zeros((2, 4)))
    with pytest.raises(FileFormatError, match="demonstration set"):
        DemoDataset.load(bad)


@pytest.mark.parametrize("kw, match", [
    ({"n_problems": 0}, "n_problems"),
    ({"perturbations": -1}, "perturbations"),
    ({"perturbation_std": -0.1}, "perturbation_std"),
    ({"seed": -1}, "seed"),
])
def test_bad_demo_settings_are_refused(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        DemoSettings(**kw)


@pytest.mark.parametrize("kw, match", [
    ({"max_epochs": 0}, "max_epochs"), ({"patience": 0}, "patience"),
    ({"lr": 2.0}, "lr"), ({"val_fraction": 1.0}, "val_fraction"),
])
def test_bad_train_settings_are_refused(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        IlTrainSettings(**kw)


# ----------------------------------------------------------------------------- network
def test_numpy_policy_equals_the_torch_network(panda_robot):
    net = _net(panda_robot)
    rng = np.random.default_rng(0)
    n, m = panda_robot.n_dof, 64
    Q, G = panda_robot.sample_uniform(rng, m), panda_robot.sample_uniform(rng, m)
    D, Dg = rng.uniform(-0.1, 1.0, m), rng.normal(0, 0.5, (m, n))
    with torch.no_grad():
        want = net(*(torch.as_tensor(x, dtype=torch.float32) for x in (Q, G, D, Dg))).numpy()
    numpy_policy = NumpyPolicy({k: v.numpy() for k, v in net.state_dict().items()})
    assert np.allclose(numpy_policy.command_batch(Q, G, D, Dg), want, atol=1e-5)
    assert np.allclose(numpy_policy.command(Q[0], G[0], D[0], Dg[0]), want[0], atol=1e-5)


def test_numpy_policy_refuses_a_foreign_state_dict():
    with pytest.raises(InvalidInputError, match="state_dict"):
        NumpyPolicy({"linears.0.weight": np.zeros((4, 8)), "linears.0.bias": np.zeros(4)})


def _toy_dataset(robot, n_scenes: int = 6, per_scene: int = 200) -> DemoDataset:
    """An expert that steers straight to the goal at the bounds: a function BC can fit."""
    rng = np.random.default_rng(1)
    m = n_scenes * per_scene
    q, goal = robot.sample_uniform(rng, m), robot.sample_uniform(rng, m)
    u = scale_into_box((goal - q) / DT, robot.u_max)
    return DemoDataset(
        q=q, q_goal=goal, obs=rng.uniform(0.0, 0.5, m), obs_grad=rng.normal(0, 0.3, q.shape),
        u=u, scene_id=np.repeat(np.arange(n_scenes, dtype=np.int32), per_scene),
        source=np.zeros(m, dtype=np.int8),
        meta={"robot": robot.name, "n_dof": robot.n_dof, "u_max": robot.u_max.tolist()})


def test_behaviour_cloning_loss_decreases_on_a_tiny_set(magician_robot, tmp_path):
    ds = _toy_dataset(magician_robot)
    settings = IlTrainSettings(max_epochs=40, patience=40, batch_size=64, lr=3e-3,
                               num_threads=1)
    result = train_policy(ds, magician_robot, settings, log_dir=tmp_path, progress=False)
    losses = [r["train_loss"] for r in result.history]
    assert losses[-1] < 0.5 * losses[0]
    assert result.history[result.best_epoch - 1]["val_loss"] < 0.5 * result.history[0]["val_loss"]
    assert (tmp_path / "history.csv").is_file() and (tmp_path / "learning_curves.png").is_file()


def test_training_stops_by_patience_and_refuses_another_robots_data(magician_robot,
                                                                    panda_robot):
    ds = _toy_dataset(magician_robot, per_scene=20)
    settings = IlTrainSettings(max_epochs=500, patience=2, min_delta=0.99, num_threads=1)
    result = train_policy(ds, magician_robot, settings, progress=False)
    assert result.stop_reason == "patience" and len(result.history) == 3
    with pytest.raises(InvalidInputError, match="made for robot 'magician', not 'panda'"):
        train_policy(ds, panda_robot, settings, progress=False)


# ----------------------------------------------------------------------------- checkpoint
def test_checkpoint_round_trip_and_refusals(magician_robot, panda_robot, tmp_path):
    net = _net(magician_robot)
    path = save_policy(tmp_path / "m.pt", net, robot_name="magician", settings_dict={"a": 1},
                       train_info={"val_loss": 0.1})
    loaded = load_policy(path, robot=magician_robot)
    for k, v in net.state_dict().items():
        assert torch.equal(loaded.torch_model.state_dict()[k], v)
    assert loaded.meta["train"] == {"val_loss": 0.1}
    with pytest.raises(InvalidInputError, match="trained for robot 'magician', not 'panda'"):
        load_policy(path, robot=panda_robot)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / "bad.pt").write_bytes(bytes(data))
    with pytest.raises(FileFormatError):
        load_policy(tmp_path / "bad.pt")


# ----------------------------------------------------------------------------- controller
def test_controller_obeys_the_bounds_and_returns_in_bounded_time(panda_robot):
    net = _net(panda_robot)
    with torch.no_grad():  # saturate the output layer: the tanh must still keep |u| <= u_max
        net.linears[-1].weight.mul_(1e4)
    policy = NumpyPolicy({k: v.numpy() for k, v in net.state_dict().items()})
    ctrl = PolicyController(policy, panda_robot.u_max)
    rng = np.random.default_rng(2)
    times = []
    for _ in range(200):
        q, goal = panda_robot.sample_uniform(rng), panda_robot.sample_uniform(rng)
        obs = SimpleNamespace(distance=float(rng.uniform(-0.2, 2.0)),  # a Clearance's fields
                              grad_q=rng.normal(0, 10.0, panda_robot.n_dof))
        t0 = time.perf_counter()
        step = ctrl.step(q, obs, goal)
        times.append(time.perf_counter() - t0)
        assert np.all(np.abs(step.u) <= panda_robot.u_max)
        assert np.isnan(step.h) and not step.active
    assert np.median(times) < 2e-3
    with pytest.raises(InvalidInputError, match="obs: must be a Clearance"):
        ctrl.step(q, None, goal)
    with pytest.raises(InvalidInputError, match="u_max"):
        PolicyController(policy, panda_robot.u_max * 2)


def test_registry_builds_the_sil_controller_and_steer(magician_robot):
    from cbfinc.geometry.world import CollisionWorld

    policy = NumpyPolicy({k: v.numpy() for k, v in _net(magician_robot).state_dict().items()})
    artefacts = {"sil_model": policy}
    method = get_method("sil-rrt")
    assert method.in_table1 and method.artefact_names == ("sil_model",)
    ctrl = make_controller("sil-rrt", magician_robot, artefacts=artefacts)
    assert isinstance(ctrl, PolicyController)
    steer = make_steer("sil-rrt", magician_robot, CollisionWorld(magician_robot, Scene(())),
                       artefacts=artefacts)
    assert isinstance(steer, ControllerSteer)


# ----------------------------------------------------------------------------- CLI
def test_cli_refuses_bad_input_with_one_line(tmp_path, capsys):
    assert main(["il", "demos", "--robot", "nope", "--problems", "1",
                 "--out", str(tmp_path / "d.npz")]) == 2
    assert main(["il", "demos", "--robot", "magician", "--problems", "0",
                 "--out", str(tmp_path / "d.npz")]) == 2
    assert main(["il", "train", "--robot", "magician", "--data", str(tmp_path / "none.npz"),
                 "--out", str(tmp_path / "m.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("cbfinc: error: ") for line in err)
    assert not (tmp_path / "d.npz").exists() and not (tmp_path / "m.pt").exists()


def test_cli_makes_demos_and_trains_a_policy(magician_robot, tmp_path, capsys):
    data, model = tmp_path / "d.npz", tmp_path / "m" / "magician_sil.pt"
    assert main(["il", "demos", "--robot", "magician", "--problems", "6", "--seed", "1",
                 "--workers", "1", "--out", str(data), "--quiet"]) == 0
    assert DemoDataset.load(data).meta["command"].startswith("cbfinc ")
    assert main(["il", "train", "--robot", "panda", "--data", str(data),
                 "--out", str(model)]) == 2  # another robot's data
    assert main(["il", "train", "--robot", "magician", "--data", str(data), "--out", str(model),
                 "--max-epochs", "3", "--threads", "1", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "wrote" in out and (tmp_path / "m" / "history.csv").is_file()
    load_policy(model, robot=magician_robot)


@pytest.mark.parametrize("robot_name", ["panda", "magician"])
def test_shipped_policies_load_and_match_their_torch_network(robot_name, request):
    robot = request.getfixturevalue(f"{robot_name}_robot")
    loaded = load_policy(get_profile(robot_name).model_path("sil_model"), robot=robot)
    assert loaded.meta["train"]["stop_reason"] == "patience"
    rng = np.random.default_rng(4)
    m, n = 32, robot.n_dof
    Q, G = robot.sample_uniform(rng, m), robot.sample_uniform(rng, m)
    D, Dg = rng.uniform(0.0, 0.5, m), rng.normal(0, 0.3, (m, n))
    with torch.no_grad():
        want = loaded.torch_model(*(torch.as_tensor(x, dtype=torch.float32)
                                    for x in (Q, G, D, Dg))).numpy()
    assert np.allclose(loaded.numpy_model.command_batch(Q, G, D, Dg), want, atol=1e-5)
