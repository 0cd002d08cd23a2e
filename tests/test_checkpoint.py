"""Checkpoint format v2 (tensor checksum, joint limits, no pickled code) and settings ranges."""

from __future__ import annotations

import collections
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from cbfinc.cbf.checkpoint import (
    VERSION,
    load_checkpoint,
    save_checkpoint,
    tensors_sha256,
)
from cbfinc.cbf.collect import CollectSettings
from cbfinc.cbf.networks import StateCbfNet
from cbfinc.cbf.train import TrainSettings
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.methods import get_profile
from cbfinc.robots import load_robot

# SHA-256 (tensors_sha256) of the tensors of the shipped v1 checkpoints, computed from the v1
# files before they were re-saved as v2: equal digests mean bitwise-equal weights.
V1_TENSOR_DIGESTS = {
    "panda": "5f2c23deec26bda7cc399d03fed1eb1d05dd44ac94969873933bee47dd15cf9e",
    "magician": "e009bc088b31c1fbe728d8c22940ae6432d22bab27aae2808d1da69347fb5dd4",
}


def _save(path: Path, model: StateCbfNet, robot: str = "magician") -> Path:
    return save_checkpoint(path, model, robot_name=robot, n_dof=model.n_dof,
                           settings_dict={"a": 1}, train_info={"best_epoch": 3})


def _model(seed: int = 0, n_dof: int = 4, lower=None, upper=None) -> StateCbfNet:
    torch.manual_seed(seed)
    return StateCbfNet(n_dof, (16, 16), q_lower=lower, q_upper=upper)


def _state(loaded) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in loaded.torch_model.state_dict().items()}


# ------------------------------------------------------------------------------ checksum
def test_v2_stores_and_verifies_the_tensor_checksum(tmp_path):
    model = _model()
    path = _save(tmp_path / "m.pt", model)
    loaded = load_checkpoint(path)
    assert loaded.meta["version"] == VERSION == 2
    assert loaded.meta["tensors_sha256"] == tensors_sha256(model.state_dict())
    # a tampered weight with the old checksum is refused
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["linears.0.weight"][0, 0] += 1e-6
    torch.save(payload, tmp_path / "tampered.pt")
    with pytest.raises(FileFormatError, match="checksum") as err:
        load_checkpoint(tmp_path / "tampered.pt")
    assert "\n" not in str(err.value)
    # a v2 file without the checksum is refused, and so is a v1 file
    meta = json.loads(payload["meta"])
    for change, fragment in [({"tensors_sha256": None}, "tensors_sha256"),
                             ({"version": 1}, "version")]:
        bad = tmp_path / "bad.pt"
        torch.save({"state_dict": model.state_dict(), "meta": json.dumps({**meta, **change})},
                   bad)
        with pytest.raises(FileFormatError, match=fragment):
            load_checkpoint(bad)


def test_checksum_covers_names_dtypes_shapes_and_bytes():
    base = {"a": torch.zeros(2, 3), "b": torch.ones(4)}
    digest = tensors_sha256(base)
    assert tensors_sha256(dict(reversed(list(base.items())))) == digest  # order of the dict
    for other in ({"c": torch.zeros(2, 3), "b": torch.ones(4)},
                  {"a": torch.zeros(3, 2), "b": torch.ones(4)},
                  {"a": torch.zeros(2, 3, dtype=torch.float64), "b": torch.ones(4)},
                  {"a": torch.zeros(2, 3), "b": torch.tensor([1.0, 1.0, 1.0, 1.0 + 2**-20])}):
        assert tensors_sha256(other) != digest


def test_single_bit_flips_are_refused_or_harmless(tmp_path):
    # the shipped size (three layers of 48): before v2, 25 of these 30 flips loaded as other
    # weights; now every one is refused or lands in zip padding
    torch.manual_seed(3)
    path = _save(tmp_path / "m.pt", StateCbfNet(4))
    reference = _state(load_checkpoint(path))
    raw = path.read_bytes()
    rng = np.random.default_rng(2024)
    outcomes = {"refused": 0, "identical": 0}
    for k, bit in enumerate(rng.choice(len(raw) * 8, size=30, replace=False)):
        flipped = bytearray(raw)
        flipped[bit // 8] ^= 1 << (bit % 8)
        target = tmp_path / f"flip{k}.pt"
        target.write_bytes(bytes(flipped))
        try:
            loaded = load_checkpoint(target)
        except (FileFormatError, InvalidInputError) as exc:
            assert "\n" not in str(exc)
            outcomes["refused"] += 1
            continue
        state = _state(loaded)
        assert state.keys() == reference.keys(), f"bit {bit}"
        for name, value in reference.items():
            assert state[name].tobytes() == value.tobytes(), f"bit {bit} changed {name}"
        outcomes["identical"] += 1
    assert outcomes["refused"] >= 20, outcomes  # most bits are weights: all must be caught


@pytest.mark.parametrize("robot", ["panda", "magician"])
def test_shipped_models_are_v2_with_the_v1_weights(robot):
    loaded = load_checkpoint(get_profile(robot).model_path("scbf_model"),
                             robot=load_robot(robot))
    assert loaded.meta["version"] == 2
    assert loaded.meta["tensors_sha256"] == V1_TENSOR_DIGESTS[robot]
    assert tensors_sha256(loaded.torch_model.state_dict()) == V1_TENSOR_DIGESTS[robot]


# ------------------------------------------------------------------------------ robot checks
def test_joint_limits_must_match_the_robot(tmp_path):
    robot = load_robot("magician")
    good = _save(tmp_path / "good.pt", _model(lower=robot.lower, upper=robot.upper))
    assert load_checkpoint(good, robot=robot).meta["robot"] == "magician"
    lower = robot.lower.copy()
    lower[1] -= 0.2
    bad = _save(tmp_path / "bad.pt", _model(lower=lower, upper=robot.upper))
    load_checkpoint(bad, expected_robot="magician")  # the name alone cannot tell
    with pytest.raises(InvalidInputError, match=r"q_lower\[1\]") as err:
        load_checkpoint(bad, robot=robot)
    assert "\n" not in str(err.value)
    with pytest.raises(InvalidInputError, match="n_dof: must be 4"):
        load_checkpoint(_save(tmp_path / "p.pt", _model(n_dof=7), robot="magician"),
                        robot=robot)
    with pytest.raises(InvalidInputError, match="'panda'"):
        load_checkpoint(good, robot=load_robot("panda"))
    with pytest.raises(InvalidInputError, match="robot"):
        load_checkpoint(good, robot="magician")  # a name is not a Robot


# ------------------------------------------------------------------------------ no pickled code
class _Shell:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class _SneakyDict(collections.OrderedDict):
    pass


@pytest.mark.parametrize("payload_kind", ["os.system", "OrderedDict subclass"])
def test_pickled_objects_are_refused_and_never_run(payload_kind, tmp_path):
    marker = tmp_path / "ran"
    if payload_kind == "os.system":
        payload = {"state_dict": {}, "meta": _Shell(marker)}
    else:
        payload = {"state_dict": _SneakyDict(a=torch.zeros(1)), "meta": "{}"}
    path = tmp_path / "evil.pt"
    torch.save(payload, path)
    with pytest.raises(FileFormatError, match="refused") as err:
        load_checkpoint(path)
    message = str(err.value)
    assert "\n" not in message
    assert "weights_only" not in message and "can still be loaded" not in message
    assert not marker.exists()


# ------------------------------------------------------------------------------ settings
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seed": -1}, "seed: must be an integer in [0, 2**63 - 1], got -1"),
        ({"seed": 2**64}, "seed: must be an integer in [0, 2**63 - 1]"),
        ({"seed": True}, "seed: must be an integer"),
        ({"fd_step": 1e300}, "fd_step: must be in (0, 0.1] rad or None, got 1e+300"),
        ({"fd_step": 0.0}, "fd_step: must be in (0, 0.1] rad or None"),
        ({"action_noise": 1e300}, "action_noise: must be in [0, 1] (a fraction of u_max)"),
        ({"action_noise": -0.1}, "action_noise: must be in [0, 1]"),
        ({"action_noise": "x"}, "action_noise: must be a real number"),
        ({"n_scenes": True}, "n_scenes: must be an integer"),
        ({"safe_clearance": 0.0}, "safe_clearance: must be > 0"),
    ],
)
def test_collect_settings_ranges(kwargs, message):
    with pytest.raises(InvalidInputError) as err:
        CollectSettings(**kwargs)
    assert str(err.value).startswith(message), str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seed": -1}, "seed: must be an integer in [0, 2**63 - 1], got -1"),
        ({"seed": 2**64}, "seed: must be an integer in [0, 2**63 - 1]"),
        ({"lr": 1e300}, "lr: must be in [1e-08, 1], got 1e+300"),
        ({"lr": 1e-300}, "lr: must be in [1e-08, 1], got 1e-300"),
        ({"lr": float("nan")}, "lr: must be finite"),
        ({"epochs": 0}, "epochs: must be >= 1, got 0"),
    ],
)
def test_train_settings_ranges(kwargs, message):
    with pytest.raises(InvalidInputError) as err:
        TrainSettings(**kwargs)
    assert str(err.value).startswith(message), str(err.value)


def test_default_settings_are_in_range():
    CollectSettings()
    CollectSettings(seed=2**63 - 1, fd_step=1e-4, action_noise=1.0)
    TrainSettings(seed=2**63 - 1, lr=1.0)
    TrainSettings(lr=1e-8)
