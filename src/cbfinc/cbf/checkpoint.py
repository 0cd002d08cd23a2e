"""Checkpoints of a trained state CBF: ``cbfinc.cbfmodel`` version 1.

A checkpoint is a torch file holding only tensors and plain Python types, so it loads with
``torch.load(weights_only=True)`` (no arbitrary code runs on load)::

    {"state_dict": {name: tensor, ...},   # StateCbfNet.state_dict()
     "meta": "<JSON>"}                     # see below

``meta`` = ``{"format": "cbfinc.cbfmodel", "version": 1, "kind": "state", "robot": str,
"n_dof": int, "hidden": [int, ...], "q_lower": [rad, ...], "q_upper": [rad, ...],
"settings": {...}, "train": {...}}``; ``settings`` and ``train`` are the caller's JSON
(training settings, validation rates, dataset facts).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cbfinc._atomic import atomic_output
from cbfinc._checks import parse_json_meta
from cbfinc.cbf.networks import StateCbfNet
from cbfinc.cbf.numpy_mlp import NumpyStateCbf
from cbfinc.errors import FileFormatError, InvalidInputError

FORMAT = "cbfinc.cbfmodel"
VERSION = 1
KIND_STATE = "state"


@dataclass(frozen=True)
class LoadedCbf:
    """A checkpoint ready for use.

    Attributes:
        meta: the checkpoint metadata (module docstring).
        torch_model: the network in eval mode (for batched or differentiable use).
        numpy_model: the same weights in NumPy (for the planner's inner loop).
    """

    meta: dict[str, Any]
    torch_model: StateCbfNet
    numpy_model: NumpyStateCbf


def save_checkpoint(
    path: str | os.PathLike[str],
    model: StateCbfNet,
    *,
    robot_name: str,
    n_dof: int,
    settings_dict: Mapping[str, Any],
    train_info: Mapping[str, Any],
) -> Path:
    """Write ``model`` and its metadata to ``path`` atomically; return the path.

    Args:
        path: the output file (conventionally ``*.pt``); parent folders are created.
        model: the trained network.
        robot_name: the robot it was trained for.
        n_dof: joints; must match the model (a cheap guard against saving the wrong model).
        settings_dict: JSON-serialisable training settings (e.g. ``TrainSettings.to_dict()``).
        train_info: JSON-serialisable facts of the run (e.g. ``TrainResult.summary()``).
    Raises:
        InvalidInputError: wrong model type, ``n_dof`` mismatch, empty robot name, or
            metadata that is not plain JSON.
    """
    if not isinstance(model, StateCbfNet):
        raise InvalidInputError("model: expected a StateCbfNet")
    if not isinstance(robot_name, str) or not robot_name:
        raise InvalidInputError(f"robot_name: expected a non-empty string, got {robot_name!r}")
    if n_dof != model.n_dof:
        raise InvalidInputError(f"n_dof: is {n_dof!r}, but the model has {model.n_dof} joints")
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "kind": KIND_STATE,
        "robot": robot_name,
        "n_dof": model.n_dof,
        "hidden": list(model.hidden),
        "q_lower": model.q_lower.tolist(),
        "q_upper": model.q_upper.tolist(),
        "settings": dict(settings_dict),
        "train": dict(train_info),
    }
    try:
        meta_json = json.dumps(meta, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"settings_dict/train_info: not plain JSON ({exc})") from exc
    payload = {
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": meta_json,
    }
    path = Path(path)
    with atomic_output(path) as fh:
        torch.save(payload, fh)
    return path


def load_checkpoint(path: str | os.PathLike[str], expected_robot: str | None = None) -> LoadedCbf:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Args:
        path: the checkpoint file.
        expected_robot: if given, the robot the caller will use it with.
    Raises:
        FileFormatError: the file is missing, not a torch file, holds anything but tensors and
            plain types, or is not a ``cbfinc.cbfmodel`` version 1 state checkpoint.
        InvalidInputError: it was trained for a robot other than ``expected_robot``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"checkpoint {path} not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for foreign or damaged files
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise FileFormatError(
            f"checkpoint {path} is not a readable cbfinc torch file "
            f"({type(exc).__name__}: {first_line[:200]})"
        ) from exc
    if not isinstance(payload, dict) or set(payload) != {"state_dict", "meta"}:
        raise FileFormatError(
            f"checkpoint {path} is not a cbfinc checkpoint (expected keys 'state_dict', 'meta')"
        )
    meta = _parse_meta(payload["meta"], path)
    if expected_robot is not None and meta["robot"] != expected_robot:
        raise InvalidInputError(
            f"checkpoint {path} was trained for robot '{meta['robot']}', not '{expected_robot}'"
        )
    state = payload["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise FileFormatError(f"checkpoint {path}: 'state_dict' must map names to tensors")
    try:
        model = StateCbfNet(
            meta["n_dof"], meta["hidden"], q_lower=meta["q_lower"], q_upper=meta["q_upper"]
        )
        model.load_state_dict(state, strict=True)
    except (InvalidInputError, RuntimeError, TypeError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(
            f"checkpoint {path}: weights do not fit the described network ({message})"
        ) from exc
    # The limits are both in meta (readable without torch) and in the buffers (used); a
    # disagreement means a hand-edited or mixed-up file.
    for key in ("q_lower", "q_upper"):
        if not np.array_equal(getattr(model, key).numpy(), np.asarray(meta[key], np.float32)):
            raise FileFormatError(f"checkpoint {path}: meta '{key}' disagrees with the weights")
    model.eval()
    numpy_model = NumpyStateCbf({k: v.numpy() for k, v in model.state_dict().items()})
    return LoadedCbf(meta=meta, torch_model=model, numpy_model=numpy_model)


def _parse_meta(raw: object, path: Path) -> dict[str, Any]:
    if not isinstance(raw, str):
        raise FileFormatError(f"checkpoint {path}: 'meta' must be a JSON string")
    meta = parse_json_meta(
        raw, where=f"checkpoint {path}", label="'meta'", fmt=FORMAT, version=VERSION
    )
    if meta.get("kind") != KIND_STATE:
        raise FileFormatError(
            f"checkpoint {path}: meta 'kind' is {meta.get('kind')!r}, only {KIND_STATE!r} "
            "checkpoints are supported"
        )
    for key, kind in (
        ("robot", str),
        ("n_dof", int),
        ("hidden", list),
        ("q_lower", list),
        ("q_upper", list),
    ):
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise FileFormatError(
                f"checkpoint {path}: meta '{key}' missing or not a {kind.__name__}"
            )
    return meta
