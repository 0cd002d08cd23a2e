"""The oIL baseline: the point-cloud behaviour-cloned policy (PointNet encoder of the oCBF),
its NumPy twin, checkpoint and controller, its training, ``il train --observation pointcloud``
and the ``oil-rrt`` method."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from cbfinc import plan
from cbfinc.cbf.inputs import CloudInputs
from cbfinc.cli import main
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.geometry.point_cloud import FullCloudObservation
from cbfinc.imitation.checkpoint import load_policy, save_policy
from cbfinc.imitation.cloud_policy import CloudPolicyController, NumpyCloudPolicy
from cbfinc.imitation.demos import DemoDataset, demo_scene, scale_into_box
from cbfinc.imitation.network import CloudPolicyNet
from cbfinc.imitation.train import IlTrainSettings, cloud_inputs, train_policy
from cbfinc.methods import (
    METHODS,
    TABLE1_METHODS,
    get_method,
    get_profile,
    load_artefacts,
    make_controller,
    make_steer,
)
from cbfinc.planning import ControllerSteer
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.scene import Scene

DT = 1.0 / 30.0
SMALL = {"point_hidden": (8, 16), "link_hidden": (16,), "combine_hidden": (16,),
         "head_hidden": (16, 16)}


def _net(robot, seed: int = 0, sizes=SMALL) -> CloudPolicyNet:
    return CloudPolicyNet(robot.n_dof, robot.model.njoints - 1, sizes, q_lower=robot.lower,
                          q_upper=robot.upper, u_max=robot.u_max, seed=seed)


def _numpy(net: CloudPolicyNet, dtype: str = "float64") -> NumpyCloudPolicy:
    return NumpyCloudPolicy({k: v.numpy() for k, v in net.state_dict().items()}, dtype=dtype)


def _clouds(robot, rng, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m configurations, goals and their full observations in one training scene."""
    obs = FullCloudObservation(robot, demo_scene(0, 0), n_points=256, seed=0,
                               link_settings=CloudInputs().link_settings())
    Q, G = robot.sample_uniform(rng, m), robot.sample_uniform(rng, m)
    return Q, G, obs.observe_batch(Q).features


# ----------------------------------------------------------------------------- network
@pytest.mark.parametrize("robot_name", ["panda", "magician"])
def test_numpy_policy_equals_the_torch_network(robot_name, request):
    robot = request.getfixturevalue(f"{robot_name}_robot")
    net = _net(robot)
    Q, G, local = _clouds(robot, np.random.default_rng(0), 16)
    with torch.no_grad():
        want = net.double()(*(torch.as_tensor(x) for x in (Q, G, local))).numpy()
    assert np.allclose(_numpy(net).command_batch(Q, G, local), want, atol=1e-12)
    assert np.allclose(_numpy(net, "float32").command_batch(Q, G, local), want, atol=1e-5)
    assert np.allclose(_numpy(net).command(Q[0], G[0], local[0]), want[0], atol=1e-12)


def test_the_encoder_is_the_ocbfs(panda_robot):
    net = _net(panda_robot, sizes=CloudInputs().sizes)
    assert net.sizes == {k: tuple(v) for k, v in CloudInputs().sizes.items()}
    assert net.head[0].in_features == 2 * panda_robot.n_dof + net.sizes["combine_hidden"][-1]
    assert net.head[-1].out_features == panda_robot.n_dof


def test_bad_input_is_refused(magician_robot):
    net = _net(magician_robot)
    policy = _numpy(net)
    Q, G, local = _clouds(magician_robot, np.random.default_rng(1), 2)
    with pytest.raises(InvalidInputError, match="local"):
        policy.command_batch(Q, G, local[:, :2])
    with pytest.raises(InvalidInputError, match="Q_goal"):
        policy.command_batch(Q, G[:1], local)
    with pytest.raises(InvalidInputError, match="Q"):
        policy.command_batch(Q[:, :2], G, local)
    with pytest.raises(InvalidInputError, match="q_goal"):
        net(*(torch.as_tensor(x, dtype=torch.float32) for x in (Q, G[:1], local)))
    with pytest.raises(InvalidInputError, match="state_dict"):
        NumpyCloudPolicy({k: v for k, v in net.state_dict().items() if k != "u_max"})
    with pytest.raises(InvalidInputError, match="NumpyCloudPolicy"):
        CloudPolicyController(object(), magician_robot.u_max)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="u_max"):
        CloudPolicyController(policy, magician_robot.u_max * 2)
    with pytest.raises(InvalidInputError, match="obs: must be a LinkClouds"):
        CloudPolicyController(policy, magician_robot.u_max).step(Q[0], None, G[0])


def test_controller_obeys_the_bounds(panda_robot):
    net = _net(panda_robot)
    with torch.no_grad():  # saturate the output layer: the tanh must still keep |u| <= u_max
        net.head[-1].weight.mul_(1e4)
    ctrl = CloudPolicyController(_numpy(net, "float32"), panda_robot.u_max)
    world = CollisionWorld(panda_robot, demo_scene(0, 0))
    obs = cloud_inputs(IlTrainSettings()).observation(panda_robot, world)
    rng = np.random.default_rng(2)
    for _ in range(50):
        q, goal = panda_robot.sample_uniform(rng), panda_robot.sample_uniform(rng)
        step = ctrl.step(q, obs.observe(q), goal)
        assert np.all(np.abs(step.u) <= panda_robot.u_max)
        assert np.isnan(step.h) and not step.active


# ----------------------------------------------------------------------------- training
def _toy_dataset(robot, n_scenes: int = 4, per_scene: int = 60) -> DemoDataset:
    """Straight-to-the-goal actions in the scenes of a demonstration set of seed 0."""
    rng = np.random.default_rng(1)
    m = n_scenes * per_scene
    q, goal = robot.sample_uniform(rng, m), robot.sample_uniform(rng, m)
    return DemoDataset(
        q=q, q_goal=goal, obs=np.zeros(m), obs_grad=np.zeros(q.shape),
        u=scale_into_box((goal - q) / DT, robot.u_max),
        scene_id=np.repeat(np.arange(n_scenes, dtype=np.int32), per_scene),
        source=np.zeros(m, dtype=np.int8),
        meta={"robot": robot.name, "n_dof": robot.n_dof, "u_max": robot.u_max.tolist(),
              "settings": {"seed": 0}})


def test_demo_scenes_are_rebuilt_from_the_seed(magician_robot):
    ds = _toy_dataset(magician_robot)
    scenes = ds.scenes()
    assert sorted(scenes) == [0, 1, 2, 3]
    assert scenes[2] == demo_scene(0, 2) and scenes[2] != scenes[3]
    with pytest.raises(InvalidInputError, match="settings.seed"):
        DemoDataset(**{**ds.__dict__, "meta": {**ds.meta, "settings": {}}}).scenes()


def test_point_cloud_cloning_loss_decreases_on_a_tiny_set(magician_robot, tmp_path):
    settings = IlTrainSettings(max_epochs=25, patience=25, batch_size=32, lr=3e-3,
                               num_threads=1, observation="pointcloud", hidden=(32, 32),
                               val_fraction=0.25)
    result = train_policy(_toy_dataset(magician_robot), magician_robot, settings,
                          log_dir=tmp_path, progress=False)
    losses = [r["train_loss"] for r in result.history]
    assert isinstance(result.model, CloudPolicyNet) and result.inputs is not None
    assert losses[-1] < 0.5 * losses[0]
    assert (tmp_path / "history.csv").is_file() and (tmp_path / "learning_curves.png").is_file()
    # the checkpoint round trip keeps the weights and the observation settings
    path = save_policy(tmp_path / "m.pt", result.model, robot_name="magician",
                       settings_dict={}, train_info=result.summary(), inputs=result.inputs)
    loaded = load_policy(path, robot=magician_robot, kind="pointcloud")
    assert loaded.inputs == result.inputs and isinstance(loaded.numpy_model, NumpyCloudPolicy)
    for k, v in result.model.state_dict().items():
        assert torch.equal(loaded.torch_model.state_dict()[k], v)
    with pytest.raises(InvalidInputError, match="must be a 'state' policy"):
        load_policy(path, kind="state")
    with pytest.raises(InvalidInputError, match="inputs"):
        save_policy(tmp_path / "x.pt", result.model, robot_name="magician", settings_dict={},
                    train_info={})


def test_bad_observation_is_refused():
    with pytest.raises(InvalidInputError, match="observation"):
        IlTrainSettings(observation="lidar")  # type: ignore[arg-type]


def test_cli_trains_a_point_cloud_policy(magician_robot, tmp_path, capsys):
    data, model = tmp_path / "d.npz", tmp_path / "m" / "magician_oil.pt"
    assert main(["il", "demos", "--robot", "magician", "--problems", "6", "--seed", "1",
                 "--workers", "1", "--out", str(data), "--quiet"]) == 0
    assert main(["il", "train", "--robot", "magician", "--data", str(data), "--out", str(model),
                 "--observation", "pointcloud", "--max-epochs", "2", "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert load_policy(model, robot=magician_robot).meta["kind"] == "pointcloud"
    assert main(["il", "train", "--robot", "magician", "--data", str(data), "--out", str(model),
                 "--observation", "depth"]) == 2


# ----------------------------------------------------------------------------- method
def test_registry_lists_and_builds_oil(magician_robot):
    method = get_method("oil-rrt")
    assert "oil-rrt" in METHODS and "oil-rrt" in TABLE1_METHODS
    assert method.label == "oIL-steer" and method.artefact_names == ("oil_model",)
    assert Path(get_profile("panda").models["oil_model"]).name == "panda_oil.pt"
    net = _net(magician_robot)
    artefacts = {"oil_model": type("Loaded", (), {"numpy_model": _numpy(net, "float32"),
                                                  "inputs": CloudInputs()})()}
    assert isinstance(make_controller("oil-rrt", magician_robot, artefacts=artefacts),
                      CloudPolicyController)
    steer = make_steer("oil-rrt", magician_robot, CollisionWorld(magician_robot, Scene(())),
                       artefacts=artefacts)
    assert isinstance(steer, ControllerSteer)
    with pytest.raises(InvalidInputError, match="'state' policy|'pointcloud' policy"):
        load_artefacts(method, magician_robot,
                       {"oil_model": get_profile("magician").model_path("sil_model")})


@pytest.mark.parametrize("robot_name", ["panda", "magician"])
def test_shipped_policy_plans_a_shipped_problem(robot_name, request):
    robot = request.getfixturevalue(f"{robot_name}_robot")
    artefacts = load_artefacts(get_method("oil-rrt"), robot)
    loaded = artefacts["oil_model"]
    assert loaded.meta["kind"] == "pointcloud" and loaded.inputs == CloudInputs()
    p = shipped_problem_set(robot_name, "easy")[0]
    world = CollisionWorld(robot, p.scene)
    res = plan(robot, world, p.start, p.goal, method="oil-rrt", seed=0, artefacts=artefacts)
    assert res.success and res.stop_reason == "solved"
    assert np.max(np.abs(res.path.states[-1] - p.goal)) <= 1e-9
    assert dense_recheck(world, res.path.states, res.path.times, step=0.005)
