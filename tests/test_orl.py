"""The oRL baseline: point-cloud reaching environment, PointNet DDPG, actor checkpoint,
NumPy actor and controller."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from cbfinc.cbf.inputs import CloudInputs  # noqa: E402
from cbfinc.cli.app import main  # noqa: E402
from cbfinc.errors import FileFormatError, InvalidInputError  # noqa: E402
from cbfinc.geometry import CollisionWorld  # noqa: E402
from cbfinc.methods import get_profile, make_controller, make_steer  # noqa: E402
from cbfinc.rl.cloud_actor import (  # noqa: E402
    CloudActorController,
    NumpyCloudActor,
    load_cloud_actor,
    save_cloud_actor,
)
from cbfinc.rl.cloud_env import CloudReachEnv, split_observation  # noqa: E402
from cbfinc.rl.cloud_features import cloud_actor_state_dict, cloud_policy_kwargs  # noqa: E402
from cbfinc.rl.train import RlTrainSettings, train_ddpg  # noqa: E402

TINY = CloudInputs(sizes={"point_hidden": (8, 8), "link_hidden": (8,),
                          "combine_hidden": (8,), "head_hidden": (8,)})


def _ddpg(env: CloudReachEnv):
    from stable_baselines3 import DDPG

    return DDPG("MlpPolicy", env, learning_starts=10, seed=0, verbose=0, device="cpu",
                buffer_size=200, batch_size=8,
                policy_kwargs=cloud_policy_kwargs(env, (8, 8), (8,)))


@pytest.fixture(scope="module")
def saved(tmp_path_factory, magician_robot):
    """(env, sb3 model, exported weights, checkpoint path) of a tiny Magician oRL DDPG."""
    env = CloudReachEnv(magician_robot, inputs=TINY)
    model = _ddpg(env)
    model.learn(30)
    weights = cloud_actor_state_dict(model)
    path = save_cloud_actor(tmp_path_factory.mktemp("orl") / "magician.pt", weights,
                            robot=magician_robot, inputs=TINY, settings_dict={"s": 1},
                            train_info={"t": 2})
    return env, model, weights, path


def test_cloud_env_passes_the_gymnasium_checker(robot):
    env = CloudReachEnv(robot, inputs=TINY)
    check_env(env, skip_render_check=True)
    n, (L, M, six) = robot.n_dof, env.cloud_shape
    assert (L, M, six) == (robot.model.njoints - 1, 17, 6)
    assert env.observation_space.shape == (3 * n + L * M * 6,)
    obs, _ = env.reset(seed=3)
    state, clouds = split_observation(obs[None], n, env.cloud_shape)
    assert np.allclose(state[0], env.encoding.encode(env.q, env.q_goal, 0.0,
                                                     np.zeros(n))[:3 * n], atol=1e-6)
    expected = env._cloud.observe(env.q).features
    assert np.allclose(clouds[0], expected, atol=1e-6)
    again, _ = env.reset(seed=3)
    assert np.array_equal(obs, again)
    _, _, _, _, info = env.step(np.zeros(n))
    assert set(info) == {"is_success", "collided"}


def test_numpy_actor_equals_the_torch_actor(saved):
    env, model, weights, _ = saved
    rng = np.random.default_rng(0)
    obs = []
    for i in range(6):
        o, _ = env.reset(seed=i)
        obs.append(o)
        obs.append(env.step(rng.uniform(-1, 1, 4))[0])
    obs = np.stack(obs)
    with torch.no_grad():
        a_torch = model.actor(torch.as_tensor(obs)).numpy()
    for dtype in ("float64", "float32"):
        actor = NumpyCloudActor(weights, dtype=dtype)
        assert np.allclose(actor.forward(obs), a_torch, atol=1e-5)
        assert np.allclose(actor.forward(obs[0]), a_torch[0], atol=1e-5)
    actor = NumpyCloudActor(weights, dtype="float64")
    local = env._cloud.observe(env.q).features
    last = env._observe()
    assert np.allclose(actor.action(env.q, env.q_goal, local), actor.forward(last), atol=1e-6)
    with pytest.raises(InvalidInputError, match="obs: must be"):
        actor.forward(obs[:, :-1])


def test_checkpoint_round_trip_and_refusals(tmp_path, saved, magician_robot, panda_robot):
    _, _, weights, path = saved
    loaded = load_cloud_actor(path, magician_robot)
    assert loaded.meta["format"] == "cbfinc.orlactor" and loaded.meta["train"] == {"t": 2}
    assert loaded.inputs == TINY and loaded.actor.n_links == 4
    with pytest.raises(InvalidInputError, match="trained for robot 'magician'"):
        load_cloud_actor(path, panda_robot)
    data = torch.load(path, weights_only=True)
    data["state_dict"]["head.0.bias"][0] += 1.0
    torch.save(data, tmp_path / "edited.pt")
    with pytest.raises(FileFormatError, match="do not match their checksum"):
        load_cloud_actor(tmp_path / "edited.pt", magician_robot)
    meta = json.loads(data["meta"])
    meta["robot"] = "panda"
    torch.save({"state_dict": data["state_dict"], "meta": json.dumps(meta)}, tmp_path / "m.pt")
    with pytest.raises(FileFormatError, match="metadata does not match"):
        load_cloud_actor(tmp_path / "m.pt", magician_robot)
    torch.save({"state_dict": {}, "meta": 1}, tmp_path / "bad.pt")
    with pytest.raises(FileFormatError, match="must hold 'state_dict' and a JSON 'meta'"):
        load_cloud_actor(tmp_path / "bad.pt", magician_robot)
    with pytest.raises(InvalidInputError, match="3n"):
        NumpyCloudActor({**weights, "head.0.weight": np.zeros((8, 9))})


def _check_controller(controller, robot, kind):
    rng = np.random.default_rng(1)
    world = CollisionWorld(robot, get_profile(robot.name).problem_set("hard")[0].scene)
    obs_model = CloudInputs().observation(robot, world, kind=kind)
    worst = 0.0
    for _ in range(10):
        q, goal = rng.uniform(robot.lower, robot.upper, (2, robot.n_dof))
        obs = obs_model.observe(q)
        t0 = time.perf_counter()
        step = controller.step(q, obs, goal)
        worst = max(worst, time.perf_counter() - t0)
        assert np.all(np.abs(step.u) <= robot.u_max + 1e-12) and np.all(np.isfinite(step.u))
        near = q + 0.01 * (goal - q)
        u = controller.step(q, obs, near).u
        assert np.all(np.abs(u) * controller.control_dt <= np.abs(near - q) + 1e-12)
    assert worst < 0.1


@pytest.mark.parametrize("kind", ["full", "lidar"])
def test_controller_obeys_the_bounds_in_bounded_time(saved, magician_robot, kind):
    path = saved[3]
    controller = CloudActorController(load_cloud_actor(path, magician_robot).actor,
                                      magician_robot.u_max)
    _check_controller(controller, magician_robot, kind)
    with pytest.raises(InvalidInputError, match="obs: must be a LinkClouds"):
        controller.step(np.zeros(4), object(), np.zeros(4))
    with pytest.raises(InvalidInputError, match="actor: must be a NumpyCloudActor"):
        CloudActorController(object(), magician_robot.u_max)


@pytest.mark.parametrize("method", ["orl-rrt", "orl-rrt-lidar"])
def test_registry_builds_the_steer_and_the_controller(saved, magician_robot, method):
    path = saved[3]
    artefacts = {"orl_model": load_cloud_actor(path, magician_robot)}
    controller = make_controller(method, magician_robot, artefacts=artefacts)
    assert isinstance(controller, CloudActorController)
    world = CollisionWorld(magician_robot, get_profile("magician").problem_set("easy")[0].scene)
    steer = make_steer(method, magician_robot, world, artefacts=artefacts)
    assert isinstance(steer.controller, CloudActorController) and steer.observe is not None
    obs = steer.observe(np.zeros(4))
    assert obs.features.shape[0] == 4


@pytest.mark.parametrize("method", ["orl-rrt", "orl-rrt-lidar"])
def test_shipped_controllers_obey_the_bounds_in_bounded_time(robot, method):
    controller = make_controller(method, robot)
    _check_controller(controller, robot, "lidar" if method.endswith("lidar") else "full")


def test_pointcloud_training_writes_the_actor_and_its_curve(tmp_path, magician_robot):
    settings = RlTrainSettings(timesteps=80, eval_every=40, eval_episodes=1,
                               learning_starts=20, batch_size=8, actor_hidden=(8,),
                               critic_hidden=(8,), buffer_size=500, observation="pointcloud")
    res = train_ddpg(magician_robot, settings, tmp_path / "a.pt", tmp_path / "log")
    assert res.timesteps == 80 and len(res.curve) == 2
    loaded = load_cloud_actor(res.checkpoint, magician_robot)
    assert loaded.meta["settings"]["observation"] == "pointcloud"
    assert loaded.meta["train"]["buffer_size"] == 500
    assert (tmp_path / "log" / "curve.png").stat().st_size > 0
    with pytest.raises(InvalidInputError, match="observation"):
        RlTrainSettings(observation="cloud")


def test_train_rl_cli_pointcloud(tmp_path, capsys):
    out = tmp_path / "m.pt"
    assert main(["train-rl", "--robot", "magician", "--observation", "pointcloud", "--out",
                 str(out), "--log-dir", str(tmp_path / "log"), "--timesteps", "120",
                 "--eval-every", "60", "--eval-episodes", "1", "--quiet"]) == 0
    from cbfinc.robots import load_robot

    loaded = load_cloud_actor(out, load_robot("magician"))
    assert loaded.meta["settings"]["batch_size"] == 64
    assert loaded.meta["settings"]["actor_hidden"] == [48, 48, 48]
    assert (tmp_path / "log" / "curve.csv").read_text().count("\n") == 3
