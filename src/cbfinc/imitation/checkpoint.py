"""Checkpoints of a trained sIL or oIL policy: ``cbfinc.ilpolicy`` version 1.

The same container as the CBF checkpoints (:mod:`cbfinc.cbf.checkpoint`): a torch file of
tensors and plain types only, read with ``torch.load(weights_only=True)``::

    {"state_dict": {name: tensor, ...},   # PolicyNet.state_dict()
     "meta": "<JSON>"}

``meta`` = ``{"format": "cbfinc.ilpolicy", "version": 1, "kind": "state" | "pointcloud",
"robot": str, "n_dof": int, "hidden": [int, ...], "q_lower": [rad, ...], "q_upper": [rad, ...],
"u_max": [rad/s, ...], "tensors_sha256": str, "settings": {...}, "train": {...},
"meta_sha256": str}``; the two digests are :func:`~cbfinc.cbf.checkpoint.tensors_sha256` and
:func:`~cbfinc.cbf.checkpoint.meta_sha256`, so a damaged or edited file is refused. Kind
``"state"`` is the sIL :class:`PolicyNet` (``hidden``: its MLP widths); kind ``"pointcloud"``
is the oIL :class:`CloudPolicyNet` (``hidden``: its head's widths) and adds ``"n_links": int``
and ``"inputs"``: the :class:`~cbfinc.cbf.inputs.CloudInputs` of its observation (cloud size,
per-link selection, K, cloud seed, PointNet widths), as the oCBF checkpoints do.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.cbf.checkpoint import (
    LIMIT_TOLERANCE,
    meta_sha256,
    read_checkpoint_file,
    tensors_sha256,
    write_checkpoint_file,
)
from cbfinc.cbf.inputs import CloudInputs
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.imitation.cloud_policy import NumpyCloudPolicy
from cbfinc.imitation.network import CloudPolicyNet, PolicyNet
from cbfinc.imitation.policy import NumpyPolicy

FORMAT = "cbfinc.ilpolicy"
VERSION = 1
#: The checkpoint kinds: sIL's state observation, oIL's point clouds.
KINDS = ("state", "pointcloud")
_META_TYPES: tuple[tuple[str, type], ...] = (
    ("robot", str), ("n_dof", int), ("hidden", list), ("q_lower", list), ("q_upper", list),
    ("u_max", list), ("tensors_sha256", str), ("meta_sha256", str),
)


@dataclass(frozen=True)
class LoadedPolicy:
    """A policy checkpoint ready for use.

    Attributes:
        meta: the metadata (module docstring).
        torch_model: the :class:`PolicyNet` or :class:`CloudPolicyNet` in eval mode.
        numpy_model: the same weights as a :class:`NumpyPolicy` or :class:`NumpyCloudPolicy`
            (float32; the planner's path).
        inputs: the point-cloud observation's settings (None for kind ``"state"``).
    """

    meta: dict[str, Any]
    torch_model: PolicyNet | CloudPolicyNet
    numpy_model: NumpyPolicy | NumpyCloudPolicy
    inputs: CloudInputs | None = None


def save_policy(path: str | os.PathLike[str], model: PolicyNet | CloudPolicyNet, *,
                robot_name: str, settings_dict: Mapping[str, Any],
                train_info: Mapping[str, Any], inputs: CloudInputs | None = None) -> Path:
    """Write ``model`` and its metadata to ``path`` atomically; return the path.

    Args:
        inputs: the observation settings of a :class:`CloudPolicyNet` (required for one, and
            its widths must be the model's; None for a :class:`PolicyNet`).
    Raises:
        InvalidInputError: not a policy network, ``inputs`` missing or not the model's, an
            empty robot name, or metadata that is not plain JSON.
    """
    cloud = isinstance(model, CloudPolicyNet)
    if not cloud and not isinstance(model, PolicyNet):
        raise InvalidInputError(f"model: must be a PolicyNet or CloudPolicyNet, got "
                                f"{type(model).__name__}")
    if cloud != (inputs is not None) or (
            inputs is not None and inputs.sizes != getattr(model, "sizes", None)):
        raise InvalidInputError("inputs: must be given for a CloudPolicyNet (with its widths) "
                                "and only for one")
    if not isinstance(robot_name, str) or not robot_name:
        raise InvalidInputError(f"robot_name: must be a non-empty string, got {robot_name!r}")
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    hidden = model.sizes["head_hidden"] if isinstance(model, CloudPolicyNet) else model.hidden
    meta: dict[str, Any] = {
        "format": FORMAT, "version": VERSION, "kind": KINDS[cloud], "robot": robot_name,
        "n_dof": model.n_dof, "hidden": list(hidden),
        "q_lower": model.q_lower.tolist(), "q_upper": model.q_upper.tolist(),
        "u_max": model.u_max.tolist(), "tensors_sha256": tensors_sha256(state),
        "settings": dict(settings_dict), "train": dict(train_info),
    }
    if isinstance(model, CloudPolicyNet) and inputs is not None:
        meta.update(n_links=model.n_links, inputs=inputs.to_meta())
    return write_checkpoint_file(path, state, meta, "checkpoint")


def load_policy(path: str | os.PathLike[str], *, robot: Any = None,
                kind: str | None = None) -> LoadedPolicy:
    """Read a checkpoint written by :func:`save_policy`, verifying both checksums.

    Args:
        path: the checkpoint file.
        robot: if given, the :class:`~cbfinc.robots.robot.Robot` it will drive: its name,
            joint count, joint limits and velocity bounds must be the checkpoint's.
        kind: if given, the kind it must be (one of :data:`KINDS`).
    Raises:
        FileFormatError: unreadable, not a ``cbfinc.ilpolicy`` v1 file, pickled objects, or
            weights or metadata that do not match their checksums or the described network.
        InvalidInputError: it was trained for another robot, or is of another kind.
    """
    path = Path(path)
    meta, state = read_checkpoint_file(path, parse_meta=_parse_meta)
    if kind is not None and meta["kind"] != kind:
        raise InvalidInputError(f"checkpoint {path}: must be a {kind!r} policy, got kind "
                                f"{meta['kind']!r}")
    inputs = None
    try:
        model: PolicyNet | CloudPolicyNet
        if meta["kind"] == "pointcloud":
            inputs = CloudInputs.from_meta(meta)
            if list(inputs.sizes["head_hidden"]) != meta["hidden"]:
                raise InvalidInputError("inputs: head_hidden must be meta 'hidden'")
            model = CloudPolicyNet(meta["n_dof"], meta["n_links"], inputs.sizes,
                                   q_lower=meta["q_lower"], q_upper=meta["q_upper"],
                                   u_max=meta["u_max"])
        else:
            model = PolicyNet(meta["n_dof"], meta["hidden"], q_lower=meta["q_lower"],
                              q_upper=meta["q_upper"], u_max=meta["u_max"])
        model.load_state_dict(state, strict=True)
    except (InvalidInputError, RuntimeError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"checkpoint {path}: weights do not fit the described network "
                              f"({first})") from None
    for key in ("q_lower", "q_upper", "u_max"):
        if not np.array_equal(getattr(model, key).numpy(), np.asarray(meta[key], np.float32)):
            raise FileFormatError(f"checkpoint {path}: meta '{key}' disagrees with the weights")
    if robot is not None:
        _check_robot(meta, robot, path)
    model.eval()
    arrays = {k: v.numpy() for k, v in model.state_dict().items()}
    numpy_model = (NumpyPolicy(arrays) if inputs is None
                   else NumpyCloudPolicy(arrays, dtype="float32"))
    return LoadedPolicy(meta=meta, torch_model=model, numpy_model=numpy_model, inputs=inputs)


def _check_robot(meta: dict[str, Any], robot: Any, path: Path) -> None:
    """Refuse a policy trained for another robot, joint count, limits or velocity bounds."""
    if meta["robot"] != robot.name:
        raise InvalidInputError(f"checkpoint {path} was trained for robot '{meta['robot']}', "
                                f"not '{robot.name}'")
    if meta["n_dof"] != robot.n_dof:
        raise InvalidInputError(f"checkpoint {path}: n_dof: must be {robot.n_dof}, got "
                                f"{meta['n_dof']}")
    for key, want, rtol in (("q_lower", robot.lower, 0.0), ("q_upper", robot.upper, 0.0),
                            ("u_max", robot.u_max, 1e-6)):
        stored = np.asarray(meta[key], dtype=np.float64)
        if not np.allclose(stored, want, rtol=rtol, atol=LIMIT_TOLERANCE):
            raise InvalidInputError(f"checkpoint {path}: {key}: must be robot '{robot.name}''s "
                                    f"{np.asarray(want).tolist()}, got {stored.tolist()}")


def _parse_meta(raw: object, path: Path) -> dict[str, Any]:
    meta = files.checkpoint_meta(raw, path, fmt=FORMAT, version=VERSION)
    where = f"checkpoint {path}: 'meta'"
    if meta.get("kind") not in KINDS:
        raise FileFormatError(f"{where}: 'kind' must be one of {', '.join(KINDS)}, got "
                              f"{meta.get('kind')!r}")
    types = _META_TYPES + ((("n_links", int), ("inputs", dict)) if meta["kind"] == "pointcloud"
                           else ())
    for key, kind in types:
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise FileFormatError(f"{where}: '{key}' missing or not a {kind.__name__}")
    for key in ("tensors_sha256", "meta_sha256"):
        if not re.fullmatch(r"[0-9a-f]{64}", meta[key]):
            raise FileFormatError(f"{where}: '{key}' must be 64 lowercase hex digits")
    if meta_sha256(meta) != meta["meta_sha256"]:
        raise FileFormatError(f"checkpoint {path}: the metadata does not match its checksum (a "
                              "damaged or edited file)")
    return meta
