"""The observation-agnostic learning path with point clouds: dataset → batch → training →
checkpoint → NumPy barrier → oCBF-INC-RRT, on a tiny Magician collection."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cbfinc import plan
from cbfinc.cbf.checkpoint import load_checkpoint, meta_sha256, save_checkpoint
from cbfinc.cbf.collect import CollectSettings, collect_dataset
from cbfinc.cbf.dataset import CbfDataset
from cbfinc.cbf.inputs import CloudInputs, StateInputs, inputs_from_meta
from cbfinc.cbf.train import TrainSettings, train_cbf
from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.geometry.point_cloud import FullCloudObservation
from cbfinc.methods import OcbfSteerSettings, make_controller, make_observation
from cbfinc.methods.ocbf import load_ocbf_model
from cbfinc.planning.problem import shipped_problem_set

torch.set_num_threads(1)
INPUTS = CloudInputs(points_per_link=8)
TINY = TrainSettings(epochs=2, batch_size=64, lr=1e-3, num_threads=1, val_fraction=0.34)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("ocbf") / "data.npz"
    settings = CollectSettings(n_scenes=3, samples_per_scene=60, rollouts_per_scene=2,
                               rollout_steps=10)
    collect_dataset("magician", settings, out, progress=False)
    return CbfDataset.load(out)


@pytest.fixture(scope="module")
def tiny_model(tiny_data, magician_robot, tmp_path_factory):
    result = train_cbf(tiny_data, magician_robot, INPUTS, TINY, progress=False)
    path = tmp_path_factory.mktemp("ocbf_model") / "m.pt"
    save_checkpoint(path, result.model, robot_name="magician", n_dof=4,
                    settings_dict=TINY.to_dict(), train_info=result.summary(),
                    inputs=result.inputs)
    return path, result


def test_datasets_record_their_scenes_and_clouds_are_rebuilt_from_them(tiny_data,
                                                                       magician_robot):
    scenes = tiny_data.scenes
    assert sorted(scenes) == [0, 1, 2] and all(len(s) == 4 for s in scenes.values())
    feats, jac, floor = INPUTS.features(tiny_data, magician_robot)
    assert feats.shape == (len(tiny_data), 4, 9, 6) and jac.shape == (len(tiny_data), 4, 6, 4)
    assert floor and feats.dtype == np.float32
    # sample k's features are the full observation of its scene at its q
    k = len(tiny_data) - 1
    sid = int(tiny_data.scene_id[k])
    obs = FullCloudObservation(magician_robot, scenes[sid], n_points=INPUTS.n_points,
                               seed=INPUTS.scene_seed(sid), link_settings=INPUTS.link_settings())
    clouds = obs.observe(tiny_data.q[k].astype(float))
    np.testing.assert_allclose(feats[k], clouds.features, atol=1e-6)
    np.testing.assert_allclose(jac[k], clouds.jacobians, atol=1e-6)
    # a dataset without its scenes cannot rebuild clouds: one clear message
    meta = {k2: v for k2, v in tiny_data.meta.items() if k2 != "scenes"}
    bare = CbfDataset(q=tiny_data.q, obs=tiny_data.obs, obs_grad=tiny_data.obs_grad,
                      label=tiny_data.label, scene_id=tiny_data.scene_id,
                      source=tiny_data.source, meta=meta)
    with pytest.raises(InvalidInputError, match="must record its scenes"):
        INPUTS.features(bare, magician_robot)
    with pytest.raises(InvalidInputError, match="meta.scenes: must hold every scene_id"):
        CbfDataset(q=tiny_data.q, obs=tiny_data.obs, obs_grad=tiny_data.obs_grad,
                   label=tiny_data.label, scene_id=tiny_data.scene_id, source=tiny_data.source,
                   meta={**meta, "scenes": {"0": tiny_data.meta["scenes"]["0"]}})


def test_mixed_scene_family_draws_every_other_scene_like_the_test_scenes(tmp_path):
    settings = CollectSettings(n_scenes=2, samples_per_scene=20, rollouts_per_scene=0,
                               scene_family="mixed", seed=7)
    ds = collect_dataset("magician", settings, tmp_path / "m.npz", progress=False)
    scenes = ds.scenes
    assert len(scenes[0]) == 4 and len(scenes[1]) == 6
    assert len({tuple(b.half_extents) for b in scenes[0].boxes}) == 1  # the fixed-size boxes
    with pytest.raises(InvalidInputError, match="scene_family"):
        CollectSettings(scene_family="workcell")


def test_training_learns_and_the_checkpoint_round_trips(tiny_model, tiny_data, magician_robot):
    path, result = tiny_model
    hist = result.history
    assert len(hist) == 2 and hist[-1]["train_total"] < hist[0]["train_total"]
    loaded = load_checkpoint(path, robot=magician_robot)
    assert loaded.meta["kind"] == "pointcloud" and loaded.inputs == INPUTS
    assert inputs_from_meta(loaded.meta) == INPUTS
    # torch and NumPy agree on h and the exact dh/dq of a real observation
    batch = INPUTS.batch(tiny_data.subset(np.arange(5)), magician_robot)
    h_t, lie_t = batch.barrier_and_lie(loaded.torch_model, "exact", create_graph=False)
    world = CollisionWorld(magician_robot, tiny_data.scenes[0])
    obs = INPUTS.observation(magician_robot, world, seed=INPUTS.scene_seed(0))
    barrier = loaded.inputs.barrier(loaded.numpy_model, obs)
    for i in range(5):
        q = tiny_data.q[i].astype(float)
        h, grad = barrier.value_and_grad(q, obs.observe(q))
        assert h == pytest.approx(float(h_t[i]), rel=1e-4, abs=1e-5)
        np.testing.assert_allclose(grad, lie_t[i].numpy(), rtol=1e-3, atol=1e-5)
    with pytest.raises(InvalidInputError, match="'exact' to train a point-cloud barrier"):
        batch.barrier_and_lie(loaded.torch_model, "numeric", create_graph=False)


def test_checkpoint_kinds_are_checked(tiny_model, tmp_path, magician_robot):
    path, result = tiny_model
    payload = torch.load(path, weights_only=True)
    for edit, fragment in (
        ({"kind": "lidar"}, "'kind'"),
        ({"inputs": "none"}, "'inputs' missing or not a dict"),
        ({"inputs": {"n_points": 3}}, "weights do not fit|inputs"),
    ):
        meta = {**json.loads(payload["meta"]), **edit}
        meta["meta_sha256"] = meta_sha256(meta)
        bad = tmp_path / "bad.pt"
        torch.save({"state_dict": payload["state_dict"], "meta": json.dumps(meta)}, bad)
        with pytest.raises(FileFormatError, match=fragment):
            load_checkpoint(bad)
    # a point-cloud network saved as state inputs or as another size is refused at save time
    other = {**INPUTS.sizes, "head_hidden": (5,)}
    with pytest.raises(InvalidInputError, match="network its inputs describe"):
        save_checkpoint(tmp_path / "x.pt", result.model, robot_name="magician", n_dof=4,
                        settings_dict={}, train_info={}, inputs=StateInputs())
    with pytest.raises(InvalidInputError, match="network its inputs describe"):
        save_checkpoint(tmp_path / "y.pt", result.model, robot_name="magician", n_dof=4,
                        settings_dict={}, train_info={}, inputs=CloudInputs(sizes=other))
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "y.pt").exists()
    with pytest.raises(InvalidInputError, match="must be a point-cloud"):
        load_ocbf_model(magician_robot, "src/cbfinc/models/magician_scbf.pt")


@pytest.mark.parametrize("observation", ["full", "lidar"])
def test_ocbf_rrt_plans_and_every_solved_path_is_collision_free(tiny_model, magician_robot,
                                                                observation):
    path, _ = tiny_model
    artefacts = {"ocbf_model": load_ocbf_model(magician_robot, path)}
    settings = OcbfSteerSettings(observation=observation)
    ps = shipped_problem_set("magician", "easy")
    # (a 2-epoch model steers badly: how often it solves is the shipped model's test, in
    # test_shipped_plans.py; here every plan must be valid and the same seed the same plan)
    for i in range(2):
        p = ps[i]
        world = CollisionWorld(magician_robot, p.scene)
        runs = [plan(magician_robot, world, p.start, p.goal, method="ocbf-rrt", seed=i,
                     artefacts=artefacts, settings=settings, max_explored=60) for _ in range(2)]
        res = runs[0]
        assert res.explored_nodes >= 1 and res.tree_size == runs[1].tree_size
        assert res.success == runs[1].success
        if res.success:
            assert np.array_equal(res.path.states, runs[1].path.states)
            assert np.max(np.abs(res.path.states[-1] - p.goal)) <= 1e-9
            assert dense_recheck(world, res.path.states, res.path.times, step=0.005)
    # the controller and observation come from the registry by name, as for every method
    qp = make_controller("ocbf-rrt", magician_robot, artefacts=artefacts, settings=settings)
    obs = make_observation("ocbf-rrt-lidar" if observation == "lidar" else "ocbf-rrt", world)
    step = qp.step(p.start, obs.observe(p.start), p.goal)
    assert np.all(np.abs(step.u) <= magician_robot.u_max + 1e-12)


def test_cli_trains_and_plans_with_point_clouds(tiny_data, tmp_path, capsys):
    data = tmp_path / "d.npz"
    tiny_data.save(data)
    out = tmp_path / "m.pt"
    code = main(["train", "--robot", "magician", "--data", str(data), "--observation",
                 "pointcloud", "--points-per-link", "8", "--epochs", "1", "--threads", "1",
                 "--out", str(out), "--log-dir", str(tmp_path / "log"), "--quiet"])
    assert code == 0 and out.exists()
    assert load_checkpoint(out).inputs.points_per_link == 8
    capsys.readouterr()
    code = main(["plan", "--robot", "magician", "--problem", "easy:0", "--planner", "ocbf-rrt",
                 "--observation", "lidar", "--model", str(out), "--out-dir",
                 str(tmp_path / "plan")])
    assert code in (0, 1) and (tmp_path / "plan" / "summary.json").exists()
    assert json.loads((tmp_path / "plan" / "summary.json").read_text())["method"] == "ocbf-rrt"
    for bad in (["train", "--robot", "magician", "--data", str(data), "--points-per-link", "4"],
                ["plan", "--robot", "magician", "--problem", "easy:0", "--planner",
                 "scbf-rrt", "--observation", "full"]):
        assert main(bad) == 2
        assert "error" in capsys.readouterr().err
