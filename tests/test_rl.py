"""The RL baselines: the reaching environment's contract, the actor checkpoint and its NumPy
forward pass, the sRL and sOpt controllers, DDPG training, and the registry's two methods."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from cbfinc.errors import FileFormatError, InvalidInputError  # noqa: E402
from cbfinc.geometry import CollisionWorld  # noqa: E402
from cbfinc.methods import get_profile, make_controller, make_steer  # noqa: E402
from cbfinc.rl.action import goal_limited_command  # noqa: E402
from cbfinc.rl.actor import (  # noqa: E402
    ActorController,
    NumpyActor,
    SoptController,
    load_actor,
    save_actor,
)
from cbfinc.rl.env import ReachEnv, ReachEnvSettings  # noqa: E402
from cbfinc.rl.observation import StateEncoding  # noqa: E402
from cbfinc.rl.settings import SoptSettings  # noqa: E402
from cbfinc.rl.train import RlTrainSettings, actor_state_dict, train_ddpg  # noqa: E402


def _ddpg(env: ReachEnv, hidden=(16, 16)):
    from stable_baselines3 import DDPG

    return DDPG("MlpPolicy", env, learning_starts=10, seed=0, verbose=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": list(hidden), "qf": [16]}})


def _constant_actor(robot, level: float) -> NumpyActor:
    """An actor whose action is ``level`` on every joint, whatever it observes."""
    n, m = robot.n_dof, 4 * robot.n_dof + 1
    return NumpyActor({"linears.0.weight": np.zeros((4, m)), "linears.0.bias": np.zeros(4),
                       "linears.1.weight": np.zeros((n, 4)),
                       "linears.1.bias": np.full(n, math.atanh(level))},
                      StateEncoding.of_robot(robot))


class _Obs:
    def __init__(self, d: float, grad: np.ndarray) -> None:
        self.distance, self.grad_q = d, grad


def test_env_passes_the_gymnasium_checker(robot):
    env = ReachEnv(robot)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (4 * robot.n_dof + 1,)
    assert env.action_space.shape == (robot.n_dof,)


def test_env_is_seeded_and_rewards_progress_and_ends_on_collision(magician_robot):
    a, b = ReachEnv(magician_robot), ReachEnv(magician_robot)
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    assert np.array_equal(oa, ob) and np.array_equal(a.q_goal, b.q_goal)
    rng = np.random.default_rng(0)
    ends = {"collided": 0, "is_success": 0, "truncated": 0}
    for _ in range(400):
        act = rng.uniform(-1, 1, magician_robot.n_dof)
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
        _, reward, term, trunc, info = ra
        assert np.all(np.abs(ra[0]) <= 1.0)
        if info["collided"]:
            assert term and reward <= -ReachEnvSettings().collision_penalty + 1.0
            assert a.world.in_collision(a.q)
        if term or trunc:
            ends["collided" if info["collided"] else "is_success" if info["is_success"]
                 else "truncated"] += 1
            a.reset(seed=None)
            b.reset(seed=None)
    assert ends["collided"] > 0 and ends["truncated"] > 0
    # heading straight for the goal earns about the full progress reward per step
    env = ReachEnv(magician_robot)
    env.reset(seed=1)
    e = env.q_goal - env.q
    _, reward, *_ = env.step(np.clip(e / np.max(np.abs(e)), -1, 1))
    assert 0.0 < reward <= 1.0


def test_env_refuses_bad_input(magician_robot):
    with pytest.raises(InvalidInputError, match="robot: must be a Robot"):
        ReachEnv("magician")
    with pytest.raises(InvalidInputError, match="near_goal_prob"):
        ReachEnvSettings(near_goal_prob=2.0)
    env = ReachEnv(magician_robot)
    with pytest.raises(InvalidInputError, match="call reset"):
        env.step(np.zeros(4))
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match="action: must be 4 finite numbers"):
        env.step(np.array([np.nan, 0, 0, 0]))


def test_numpy_actor_equals_the_torch_actor(panda_robot):
    env = ReachEnv(panda_robot)
    model = _ddpg(env, hidden=(32, 24, 16))
    actor = NumpyActor(actor_state_dict(model), env.encoding)
    assert actor.hidden == (32, 24, 16)
    obs = np.stack([env.reset(seed=i)[0] for i in range(20)])
    with torch.no_grad():
        ref = model.actor(torch.as_tensor(obs)).numpy()
    assert np.allclose(actor.forward(obs.astype(np.float64)), ref, atol=1e-6)
    # the controller's own encoding of the same state gives the same command
    c = env.world.clearance(env.q)
    u = ActorController(actor, panda_robot.u_max).step(env.q, c, env.q_goal).u
    with torch.no_grad():
        ref_a = model.actor(torch.as_tensor(obs[-1:])).numpy()[0]
    ref_u = goal_limited_command(ref_a, env.q, env.q_goal, panda_robot.u_max, 1 / 30)
    assert np.allclose(u, ref_u, atol=1e-5)


def test_goal_limited_command_never_passes_the_goal(panda_robot):
    u_max, dt = panda_robot.u_max, 1 / 30
    rng = np.random.default_rng(3)
    for _ in range(100):
        q = panda_robot.sample_uniform(rng)
        goal = q + rng.normal(0, 0.1, 7)
        a = rng.uniform(-1.5, 1.5, 7)
        u = goal_limited_command(a, q, goal, u_max, dt)
        assert np.all(np.abs(u) <= u_max + 1e-12)
        assert np.all(np.abs(u) * dt <= np.abs(goal - q) + 1e-12)
        far = np.abs(goal - q) >= u_max * dt
        assert np.allclose(u[far], np.clip(a, -1, 1)[far] * u_max[far])
    # full speed toward the goal lands on it: the joint with the largest offset sets the time
    q = np.zeros(7)
    goal = np.array([0.3, -0.1, 0.0, 0.05, -0.2, 0.1, 0.0])
    for _ in range(10):
        q = q + dt * goal_limited_command(np.sign(goal - q), q, goal, u_max, dt)
    assert np.allclose(q, goal, atol=1e-12)


def test_checkpoint_round_trip_and_refusals(tmp_path, magician_robot, panda_robot):
    env = ReachEnv(magician_robot)
    weights = actor_state_dict(_ddpg(env))
    path = save_actor(tmp_path / "a.pt", weights, robot=magician_robot,
                      settings_dict={"s": 1}, train_info={"t": 2})
    loaded = load_actor(path, magician_robot)
    assert loaded.meta["format"] == "cbfinc.rlactor" and loaded.meta["train"] == {"t": 2}
    x = np.random.default_rng(0).uniform(-1, 1, (5, 17))
    assert np.allclose(loaded.actor.forward(x),
                       NumpyActor(weights, env.encoding).forward(x), atol=1e-12)
    with pytest.raises(InvalidInputError, match="trained for robot 'magician'"):
        load_actor(path, panda_robot)
    data = torch.load(path, weights_only=True)
    data["state_dict"]["linears.0.bias"][0] += 1.0
    torch.save(data, tmp_path / "edited.pt")
    with pytest.raises(FileFormatError, match="do not match their checksum"):
        load_actor(tmp_path / "edited.pt", magician_robot)
    meta = json.loads(data["meta"])
    meta["robot"] = "panda"
    torch.save({"state_dict": data["state_dict"], "meta": json.dumps(meta)}, tmp_path / "m.pt")
    with pytest.raises(FileFormatError, match="metadata does not match"):
        load_actor(tmp_path / "m.pt", magician_robot)
    with pytest.raises(FileFormatError):
        load_actor(tmp_path / "missing.pt", magician_robot)
    torch.save({"state_dict": {}, "meta": 1}, tmp_path / "bad.pt")
    with pytest.raises(FileFormatError, match="must hold 'state_dict' and a JSON 'meta'"):
        load_actor(tmp_path / "bad.pt", magician_robot)
    with pytest.raises(InvalidInputError, match="last layer must have 4 outputs"):
        NumpyActor({"linears.0.weight": np.zeros((3, 17)), "linears.0.bias": np.zeros(3),
                    "linears.1.weight": np.zeros((2, 3)), "linears.1.bias": np.zeros(2)},
                   env.encoding)


@pytest.mark.parametrize("method", ["srl-rrt", "sopt-rrt"])
def test_shipped_controllers_obey_the_bounds_in_bounded_time(robot, method):
    controller = make_controller(method, robot)
    rng = np.random.default_rng(1)
    world = CollisionWorld(robot, get_profile(robot.name).problem_set("hard")[0].scene)
    times = []
    for _ in range(50):
        q, goal = robot.sample_uniform(rng), robot.sample_uniform(rng)
        c = world.clearance(q)
        t0 = time.perf_counter()
        cs = controller.step(q, c, goal)
        times.append(time.perf_counter() - t0)
        assert np.all(np.abs(cs.u) <= robot.u_max) and np.all(np.isfinite(cs.u))
    assert float(np.median(times)) < 2e-3


def test_sopt_enforces_the_cbf_condition_where_the_actor_breaks_it(panda_robot):
    actor = _constant_actor(panda_robot, 0.9)
    u_max = panda_robot.u_max
    q, goal = np.zeros(7) - 0.5, np.zeros(7)
    u_rl = 0.9 * u_max
    grad = -0.4 * u_rl / np.linalg.norm(u_rl)  # the actor's command drives d down fast
    obs = _Obs(0.02, grad)
    settings = SoptSettings(alpha=1.0)
    raw = ActorController(actor, u_max).step(q, obs, goal)
    assert np.allclose(raw.u, u_rl)
    assert grad @ raw.u < -settings.alpha * obs.distance  # the CBF condition fails
    cs = SoptController(actor, u_max, settings).step(q, obs, goal)
    assert cs.slack == 0.0 and cs.active and cs.h == pytest.approx(-0.02)
    assert grad @ cs.u >= -settings.alpha * obs.distance - 1e-9  # ḋ >= -α d
    assert np.all(np.abs(cs.u) <= u_max)
    # with a margin, h = margin − d: the projection keeps ḋ >= -α (d − margin)
    cs_m = SoptController(actor, u_max, SoptSettings(margin=0.01)).step(q, obs, goal)
    assert grad @ cs_m.u >= -(obs.distance - 0.01) - 1e-9 and cs_m.h == pytest.approx(-0.01)
    # far from obstacles (α d > the approach speed) the projection leaves the actor alone
    far = SoptController(actor, u_max, settings).step(q, _Obs(5.0, grad), goal)
    assert np.array_equal(far.u, u_rl) and not far.active


def test_controllers_refuse_bad_input(magician_robot):
    actor = _constant_actor(magician_robot, 0.5)
    for c in (ActorController(actor, magician_robot.u_max),
              SoptController(actor, magician_robot.u_max)):
        with pytest.raises(InvalidInputError, match="obs: must be a Clearance"):
            c.step(np.zeros(4), None, np.zeros(4))
        with pytest.raises(InvalidInputError, match="q: must have"):
            c.step(np.zeros(3), _Obs(0.1, np.zeros(4)), np.zeros(4))
        with pytest.raises(InvalidInputError, match="must be finite"):
            c.step(np.zeros(4), _Obs(math.nan, np.zeros(4)), np.zeros(4))
    with pytest.raises(InvalidInputError, match="actor: must be a NumpyActor"):
        ActorController(object(), magician_robot.u_max)
    with pytest.raises(InvalidInputError, match="alpha"):
        SoptSettings(alpha=0.0)
    with pytest.raises(InvalidInputError, match="margin: must be >= 0"):
        SoptSettings(margin=-0.1)
    with pytest.raises(InvalidInputError, match="settings: must be a SoptSettings"):
        SoptController(actor, magician_robot.u_max, settings=RlTrainSettings())


def test_registry_builds_both_methods(magician_robot):
    assert isinstance(make_controller("srl-rrt", magician_robot), ActorController)
    sopt = make_controller("sopt-rrt", magician_robot, settings=SoptSettings(alpha=2.0))
    assert isinstance(sopt, SoptController) and sopt.settings.alpha == 2.0
    world = CollisionWorld(magician_robot, get_profile("magician").problem_set("easy")[0].scene)
    steer = make_steer("sopt-rrt", magician_robot, world)
    assert isinstance(steer.controller, SoptController) and steer.observe is not None
    with pytest.raises(InvalidInputError, match="settings: must be None for method srl-rrt"):
        make_controller("srl-rrt", magician_robot, settings=SoptSettings())


def test_ddpg_training_writes_the_best_actor_and_its_curve(tmp_path, magician_robot):
    settings = RlTrainSettings(timesteps=400, eval_every=200, eval_episodes=3,
                               learning_starts=100, batch_size=32, actor_hidden=(16, 16),
                               critic_hidden=(16,), buffer_size=1000)
    res = train_ddpg(magician_robot, settings, tmp_path / "a.pt", tmp_path / "log")
    assert res.timesteps == 400 and res.stopped_by == "timesteps" and len(res.curve) == 2
    loaded = load_actor(res.checkpoint, magician_robot)
    assert loaded.meta["train"]["stopped_by"] == "timesteps"
    assert loaded.meta["settings"]["actor_hidden"] == [16, 16]
    lines = (tmp_path / "log" / "curve.csv").read_text().splitlines()
    assert lines[0].startswith("timesteps,wall_s") and len(lines) == 3
    assert (tmp_path / "log" / "curve.png").stat().st_size > 0
    with pytest.raises(InvalidInputError, match="timesteps"):
        RlTrainSettings(timesteps=0)
