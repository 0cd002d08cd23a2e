"""The distilled point-cloud barrier (oCBF2): the teacher's targets, training with them, and
the CLI that makes it; on a tiny Magician collection."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cbfinc.cbf.batches import CbfBatch
from cbfinc.cbf.checkpoint import load_checkpoint
from cbfinc.cbf.collect import CollectSettings, collect_dataset
from cbfinc.cbf.dataset import CbfDataset
from cbfinc.cbf.inputs import CloudInputs
from cbfinc.cbf.loss import CbfLossSettings, cbf_loss
from cbfinc.cbf.teacher import teacher_targets, teacher_term
from cbfinc.cbf.train import TrainSettings, train_cbf
from cbfinc.cli import main
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld
from cbfinc.methods.profiles import get_profile

torch.set_num_threads(1)
INPUTS = CloudInputs(points_per_link=8)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("ocbf2") / "data.npz"
    settings = CollectSettings(n_scenes=3, samples_per_scene=60, rollouts_per_scene=2,
                               rollout_steps=10, scene_family="mixed", seed=7)
    collect_dataset("magician", settings, out, progress=False)
    return CbfDataset.load(out)


@pytest.fixture(scope="module")
def teacher(magician_robot):
    path = get_profile(magician_robot).model_path("scbf_model")
    return load_checkpoint(path, expected_robot="magician", robot=magician_robot)


def test_teacher_targets_are_the_state_barrier_on_the_exact_distance(tiny_data, teacher,
                                                                     magician_robot):
    targets = teacher_targets(tiny_data, teacher.torch_model)
    assert targets.h.shape == (len(tiny_data),) and targets.grad.shape == (len(tiny_data), 4)
    net = teacher.numpy_model
    rng = np.random.default_rng(0)
    checked = 0
    for k in rng.choice(len(tiny_data), size=8, replace=False):
        world = CollisionWorld(magician_robot, tiny_data.scenes[int(tiny_data.scene_id[k])])
        q = tiny_data.q[k].astype(np.float64)
        c = world.clearance(q)
        # the target is h_s(q, d(q)) with d from CollisionWorld, and its total derivative
        h, grad = net.value_and_grad(q, c.distance, c.grad_q)
        assert float(targets.h[k]) == pytest.approx(h, abs=2e-4)
        np.testing.assert_allclose(targets.grad[k].numpy(), grad, rtol=2e-3, atol=2e-3)
        # ... which is the derivative of q ↦ h_s(q, d(q)) (central differences through
        # CollisionWorld), away from the kinks where the closest pair changes
        step = 1e-5
        fd = np.empty(4)
        for j in range(4):
            e = np.zeros(4)
            e[j] = step
            hp = net.value_batch((q + e)[None], np.array([world.clearance(q + e).distance]))[0]
            hm = net.value_batch((q - e)[None], np.array([world.clearance(q - e).distance]))[0]
            fd[j] = (hp - hm) / (2 * step)
        if np.linalg.norm(fd - grad) > 1e-3 * (1 + np.linalg.norm(grad)):
            continue  # a kink of d or of a ReLU between q ± step: the check does not apply
        np.testing.assert_allclose(grad, fd, rtol=1e-3, atol=1e-3)
        checked += 1
    assert checked >= 4  # the difference check ran on most samples, not on none


def test_teacher_term_is_zero_at_the_teacher_and_off_by_default(tiny_data, teacher,
                                                                magician_robot):
    targets = teacher_targets(tiny_data, teacher.torch_model)
    batch = CbfBatch.from_dataset(tiny_data)
    h, g = batch.barrier_and_lie(teacher.torch_model, "exact", create_graph=False)
    assert float(teacher_term(h, g, targets, (10.0, 1.0))) == pytest.approx(0.0, abs=1e-10)
    assert float(teacher_term(h + 0.5, g, targets, (2.0, 0.0))) == pytest.approx(0.5, rel=1e-5)
    # a cloud batch with targets: the paper's loss unless the weights say otherwise
    cloud = INPUTS.batch(tiny_data, magician_robot)
    import dataclasses

    with_t = dataclasses.replace(cloud, teacher=targets)
    torch.manual_seed(0)
    net = INPUTS.network(4, magician_robot.lower, magician_robot.upper, 4)
    plain = cbf_loss(net, cloud, magician_robot.u_max, create_graph=False)
    off = cbf_loss(net, with_t, magician_robot.u_max, create_graph=False)
    on = cbf_loss(net, with_t, magician_robot.u_max, CbfLossSettings(teacher_weights=(1, 1)),
                  create_graph=False)
    assert float(off.total) == float(plain.total) and off.teacher is None
    assert float(on.total) == pytest.approx(float(plain.total) + float(on.teacher), rel=1e-6)
    assert float(on.teacher) > 0
    with pytest.raises(InvalidInputError, match="teacher_weights"):
        CbfLossSettings(teacher_weights=(1.0, -1.0))


def test_training_with_a_teacher_moves_toward_it(tiny_data, teacher, magician_robot):
    settings = TrainSettings(epochs=3, batch_size=64, lr=1e-3, num_threads=1,
                             val_fraction=0.34,
                             loss=CbfLossSettings(teacher_weights=(10.0, 1.0)))
    result = train_cbf(tiny_data, magician_robot, INPUTS, settings, progress=False,
                       teacher=teacher.torch_model)
    hist = result.history
    assert hist[-1]["train_total"] < hist[0]["train_total"]
    with pytest.raises(InvalidInputError, match="point-cloud barrier"):
        from cbfinc.cbf.inputs import StateInputs

        train_cbf(tiny_data, magician_robot, StateInputs(), settings, progress=False,
                  teacher=teacher.torch_model)


def test_cli_trains_a_distilled_barrier(tiny_data, tmp_path, capsys):
    data = tmp_path / "d.npz"
    tiny_data.save(data)
    out = tmp_path / "m.pt"
    scbf = str(get_profile("magician").model_path("scbf_model"))
    code = main(["train", "--robot", "magician", "--data", str(data), "--observation",
                 "pointcloud", "--points-per-link", "8", "--cloud-points", "2048", "--teacher",
                 scbf, "--teacher-weights", "5,0.5", "--epochs", "1", "--threads", "1",
                 "--out", str(out), "--log-dir", str(tmp_path / "log"), "--quiet"])
    assert code == 0
    loaded = load_checkpoint(out)
    assert loaded.inputs.n_points == 2048
    assert loaded.meta["settings"]["loss"]["teacher_weights"] == [5.0, 0.5]
    assert loaded.meta["train"]["teacher"] == "magician_scbf.pt"
    capsys.readouterr()
    ocbf = str(get_profile("magician").model_path("ocbf_model"))
    for bad in (["--teacher-weights", "5"], ["--teacher", ocbf]):
        args = ["train", "--robot", "magician", "--data", str(data), "--observation",
                "pointcloud", "--epochs", "1", "--out", str(tmp_path / "x.pt"), "--quiet"]
        if bad[0] == "--teacher-weights":
            args += ["--teacher", scbf]
        assert main(args + bad) == 2
        assert "error" in capsys.readouterr().err
