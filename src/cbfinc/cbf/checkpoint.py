"""Checkpoints of a trained CBF (state or point cloud): ``cbfinc.cbfmodel`` version 2.

A checkpoint is a torch file holding only tensors and plain Python types, so it loads with
``torch.load(weights_only=True)`` (no arbitrary code runs on load)::

    {"state_dict": {name: tensor, ...},   # StateCbfNet.state_dict()
     "meta": "<JSON>"}                     # see below

``meta`` = ``{"format": "cbfinc.cbfmodel", "version": 2, "kind": "state" | "pointcloud",
"robot": str, "n_dof": int, "q_lower": [rad, ...], "q_upper": [rad, ...], "tensors_sha256": str,
"settings": {...}, "train": {...}, "meta_sha256": str}`` plus what the kind's inputs class
(:mod:`cbfinc.cbf.inputs`) records: ``"hidden": [int, ...]`` for ``"state"`` (as before kinds
were added: the shipped sCBF files read unchanged), ``"n_links": int`` and ``"inputs": {...}``
(:meth:`CloudInputs.to_meta`: cloud size, per-link selection, K, cloud seed, network sizes) for
``"pointcloud"``. ``settings`` and ``train`` are the caller's JSON (training settings,
validation rates, dataset facts).
``tensors_sha256`` is :func:`tensors_sha256` of the state dict: torch's zip container has no
checksum that its reader verifies, so without it most single-bit flips in a file would load as
silently different weights. ``meta_sha256`` (:func:`meta_sha256`) covers the rest of the
metadata the same way, so an edited or damaged record of the settings is refused too.
Version 1 (no checksum) is no longer read; docs/formats.md describes both.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import re
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from cbfinc import files
from cbfinc.cbf.inputs import (
    INPUT_KINDS,
    MAX_WIDTH,
    BarrierInputs,
    CloudInputs,
    StateInputs,
    inputs_from_meta,
)
from cbfinc.errors import FileFormatError, InvalidInputError

FORMAT = "cbfinc.cbfmodel"
VERSION = 2
#: Largest checkpoint read [bytes] (the shipped models are 25 kB).
MAX_CHECKPOINT_BYTES = 64 * 2**20
#: Largest difference [rad] between a checkpoint's joint limits (stored in float32) and the
#: robot's; float32 rounding of a limit below 2^5 rad is under 1e-6.
LIMIT_TOLERANCE = 1e-6
#: Most joints a checkpoint may declare (the networks are sized by it before any weight loads).
MAX_DOF = 64
#: Most hidden layers of a checkpoint's network.
MAX_LAYERS = 16


def meta_sha256(meta: Mapping[str, Any]) -> str:
    """The SHA-256 digest (64 hex digits) of the metadata without its ``meta_sha256`` field.

    The hash is fed the canonical JSON text: keys sorted, separators ``(",", ":")``, NaN as
    ``NaN`` (a training summary may hold one); JSON round-trips Python floats exactly, so the
    digest of a decoded copy equals the digest written.
    """
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    text = json.dumps(body, sort_keys=True, allow_nan=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def tensors_sha256(state: Mapping[str, torch.Tensor]) -> str:
    """The SHA-256 digest (64 hex digits) of a state dict's tensors, independent of dict order.

    For each tensor, in increasing order of name (Python string order), the hash is fed the
    UTF-8 line ``json.dumps([name, dtype, shape]) + "\\n"`` (e.g.
    ``["linears.0.weight", "float32", [48, 8]]``, dtype as NumPy names it), then the values as
    raw little-endian bytes in C order.
    """
    digest = hashlib.sha256()
    for name in sorted(state):
        arr = state[name].detach().cpu().contiguous().numpy()
        arr = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
        digest.update((json.dumps([name, arr.dtype.name, list(arr.shape)]) + "\n").encode())
        digest.update(arr.tobytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class LoadedCbf:
    """A checkpoint ready for use.

    Attributes:
        meta: the checkpoint metadata (module docstring).
        inputs: its observation kind and sizes (builds its barrier and observation model).
        torch_model: the network in eval mode (for batched or differentiable use).
        numpy_model: the same weights in NumPy (for the planner's inner loop).
    """

    meta: dict[str, Any]
    inputs: StateInputs | CloudInputs
    torch_model: torch.nn.Module
    numpy_model: Any


def save_checkpoint(
    path: str | os.PathLike[str],
    model: torch.nn.Module,
    *,
    robot_name: str,
    n_dof: int,
    settings_dict: Mapping[str, Any],
    train_info: Mapping[str, Any],
    inputs: BarrierInputs | None = None,
) -> Path:
    """Write ``model`` and its metadata to ``path`` atomically; return the path.

    Args:
        path: the output file (conventionally ``*.pt``); parent folders are created; an existing
            target that is not a regular file is refused.
        model: the trained network.
        robot_name: the robot it was trained for.
        n_dof: joints; must match the model (a cheap guard against saving the wrong model).
        settings_dict: JSON-serialisable training settings (e.g. ``TrainSettings.to_dict()``).
        train_info: JSON-serialisable facts of the run (e.g. ``TrainResult.summary()``).
        inputs: what the model consumes (``TrainResult.inputs``); None: the state inputs of a
            ``StateCbfNet`` of ``model.hidden``.
    Raises:
        InvalidInputError: a model that does not fit ``inputs``, ``n_dof`` mismatch, empty
            robot name, or metadata that is not plain JSON.
    """
    if not isinstance(model, torch.nn.Module) or not _is_count(getattr(model, "n_dof", None)):
        raise InvalidInputError(f"model: must be a cbfinc CBF network, got {type(model).__name__}")
    if not isinstance(robot_name, str) or not robot_name:
        raise InvalidInputError(f"robot_name: must be a non-empty string, got {robot_name!r}")
    if n_dof != model.n_dof:
        raise InvalidInputError(f"n_dof: is {n_dof!r}, but the model has {model.n_dof} joints")
    if inputs is None:
        inputs = StateInputs(tuple(getattr(model, "hidden", ())) or (0,))
    # the network the inputs describe must be this one: the checkpoint is read back through them
    fresh = inputs.network(n_dof, -np.ones(n_dof), np.ones(n_dof), getattr(model, "n_links", 0))
    if type(model) is not type(fresh) or not _same_shapes(model, fresh):
        raise InvalidInputError(
            f"model: must be the {inputs.kind} network its inputs describe, got a "
            f"{type(model).__name__} of other sizes"
        )
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "kind": inputs.kind,
        "robot": robot_name,
        "n_dof": model.n_dof,
        **_kind_meta(inputs, model),
        "q_lower": cast(torch.Tensor, model.q_lower).tolist(),  # a buffer: a Tensor
        "q_upper": cast(torch.Tensor, model.q_upper).tolist(),
        "tensors_sha256": tensors_sha256(state),
        "settings": dict(settings_dict),
        "train": dict(train_info),
    }
    return write_checkpoint_file(path, state, meta, "checkpoint")


def write_checkpoint_file(path: str | os.PathLike[str], state: Mapping[str, torch.Tensor],
                          meta: dict[str, Any], name: str) -> Path:
    """Write ``{"state_dict": state, "meta": JSON}`` atomically, sealing ``meta`` with its
    ``meta_sha256`` (the caller puts ``tensors_sha256`` in it): the one writer of every cbfinc
    torch file (CBF, policy and actor checkpoints), so all load with ``weights_only=True``.

    Raises:
        InvalidInputError: ``meta`` (its settings or training facts) is not plain JSON.
    """
    try:
        meta["meta_sha256"] = meta_sha256(meta)
        meta_json = json.dumps(meta, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"settings_dict/train_info: not plain JSON ({exc})") from exc
    with files.atomic_output(path, name=name) as fh:
        torch.save({"state_dict": dict(state), "meta": meta_json}, fh)
    return Path(path)


def _is_count(n: Any) -> bool:
    return isinstance(n, int) and not isinstance(n, bool) and n >= 1


def _same_shapes(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(sa[k].shape == sb[k].shape for k in sa)


def _kind_meta(inputs: BarrierInputs, model: torch.nn.Module) -> dict[str, Any]:
    """The kind-specific metadata keys (module docstring)."""
    if inputs.kind == StateInputs.kind:
        return inputs.to_meta()  # {"hidden": [...]} at the top level, as v2 always had
    return {"n_links": int(cast(int, model.n_links)), "inputs": inputs.to_meta()}


def load_checkpoint(path: str | os.PathLike[str], expected_robot: str | None = None, *,
                    robot: Any = None) -> LoadedCbf:
    """Read a checkpoint written by :func:`save_checkpoint` and verify its tensor checksum.

    Args:
        path: the checkpoint file (a regular file of at most :data:`MAX_CHECKPOINT_BYTES`).
        expected_robot: if given, the name of the robot the caller will use it with.
        robot: if given, the :class:`~cbfinc.robots.robot.Robot` the caller will use it with:
            its name, joint count and joint limits (within :data:`LIMIT_TOLERANCE`) must be
            the checkpoint's. Prefer it to ``expected_robot`` where a robot is at hand.
    Raises:
        FileFormatError: the file is missing, not a regular file, too large, not a torch file,
            holds anything but tensors and plain types, is not a ``cbfinc.cbfmodel`` version 2
            state checkpoint, or its tensors do not match their checksum.
        InvalidInputError: it was trained for another robot, joint count or joint limits.
    """
    path = Path(path)
    if robot is not None:
        from cbfinc.robots.robot import Robot

        if not isinstance(robot, Robot):
            raise InvalidInputError(f"robot: must be a Robot, got {type(robot).__name__}")
        if expected_robot is not None and expected_robot != robot.name:
            raise InvalidInputError(
                f"expected_robot: must match robot.name {robot.name!r}, got {expected_robot!r}"
            )
        expected_robot = robot.name
    meta, state = read_checkpoint_file(path, parse_meta=_parse_meta)
    if expected_robot is not None and meta["robot"] != expected_robot:
        raise InvalidInputError(
            f"checkpoint {path} was trained for robot '{meta['robot']}', not '{expected_robot}'"
        )
    try:
        inputs = inputs_from_meta(meta)
        model = inputs.network(meta["n_dof"], meta["q_lower"], meta["q_upper"],
                               meta.get("n_links", 0))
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
    if robot is not None:
        _check_robot(meta, robot, path)
    model.eval()
    numpy_model = inputs.numpy_model({k: v.numpy() for k, v in model.state_dict().items()})
    return LoadedCbf(meta=meta, inputs=inputs, torch_model=model, numpy_model=numpy_model)


def read_checkpoint_file(path: str | os.PathLike[str], *,
                         parse_meta: Callable[[object, Path], dict[str, Any]],
                         what: str = "checkpoint", max_bytes: int = MAX_CHECKPOINT_BYTES
                         ) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The checked (meta, state dict) of a cbfinc torch file: the one reader of every kind
    (CBF, policy and actor checkpoints), so that each refuses what the others refuse.

    Checks, in order: a regular file of at most ``max_bytes``; a torch file of tensors and plain
    types only (nothing is run); exactly ``{"state_dict", "meta"}``; ``parse_meta(raw, path)``
    (the kind's format, version, field types and ``meta_sha256``); names mapped to tensors that
    match ``tensors_sha256``; then the same ranges for every kind, since a file whose checksums
    were recomputed passes both digests: ``robot`` a non-empty name, ``n_dof`` in [1,
    :data:`MAX_DOF`], ``q_lower`` < ``q_upper`` finite lists of ``n_dof`` numbers [rad], every
    tensor float32 and finite; ``hidden`` (where the kind has it) 1 to :data:`MAX_LAYERS`
    widths of at most :data:`~cbfinc.cbf.inputs.MAX_WIDTH`.

    Raises:
        FileFormatError: the first check that fails, on one line naming the file.
    """
    path = Path(path)
    payload = _torch_load(files.read_bytes(path, what, max_bytes=max_bytes), path)
    if not isinstance(payload, dict) or set(payload) != {"state_dict", "meta"}:
        raise FileFormatError(
            f"{what} {path} is not a cbfinc checkpoint (expected keys 'state_dict', 'meta')"
        )
    meta = parse_meta(payload["meta"], path)
    state = payload["state_dict"]
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise FileFormatError(f"{what} {path}: 'state_dict' must map names to tensors")
    try:
        digest = tensors_sha256(state)
    except (TypeError, RuntimeError) as exc:  # a dtype NumPy cannot view: not one we write
        raise FileFormatError(f"{what} {path}: unsupported tensor ({exc})") from None
    if digest != meta.get("tensors_sha256"):
        raise FileFormatError(
            f"{what} {path}: the tensors do not match their checksum (a damaged or edited "
            f"file): tensors_sha256 is {str(meta.get('tensors_sha256'))[:12]}..., the tensors "
            f"hash to {digest[:12]}..."
        )
    _check_ranges(meta, state, f"{what} {path}")
    return meta, state


def _check_ranges(meta: dict[str, Any], state: Mapping[str, torch.Tensor], where: str) -> None:
    """The ranges :func:`read_checkpoint_file` checks for every kind (its docstring)."""
    robot, n = meta.get("robot"), meta.get("n_dof")
    if not isinstance(robot, str) or not robot:
        raise FileFormatError(f"{where}: meta 'robot': must be a robot name, got {robot!r}")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_DOF:
        raise FileFormatError(f"{where}: meta 'n_dof': must be an integer in [1, {MAX_DOF}], "
                              f"got {n!r}")
    limits = []
    for key in ("q_lower", "q_upper"):
        v = meta.get(key)
        if (not isinstance(v, list) or len(v) != n
                or not all(files.finite_number(x) for x in v)):
            raise FileFormatError(f"{where}: meta '{key}': must be {n} finite numbers [rad], "
                                  f"got {str(v)[:80]}")
        limits.append(np.asarray(v, dtype=np.float64))
    if not np.all(limits[0] < limits[1]):
        raise FileFormatError(f"{where}: meta 'q_upper': must exceed q_lower joint by joint")
    hidden = meta.get("hidden", [1])  # sizes the network before its weights are loaded
    if (not isinstance(hidden, list) or not 1 <= len(hidden) <= MAX_LAYERS
            or not all(type(w) is int and 1 <= w <= MAX_WIDTH for w in hidden)):
        raise FileFormatError(f"{where}: meta 'hidden': must be 1 to {MAX_LAYERS} layer widths "
                              f"in [1, {MAX_WIDTH}], got {str(hidden)[:80]}")
    for name, t in state.items():
        if t.dtype != torch.float32:
            raise FileFormatError(f"{where}: tensor {name!r}: must be float32, got "
                                  f"{str(t.dtype).removeprefix('torch.')}")
        if not bool(torch.isfinite(t).all()):
            raise FileFormatError(f"{where}: tensor {name!r}: must be finite")


def _torch_load(data: bytes, path: Path) -> Any:
    """``torch.load`` of ``data`` with ``weights_only=True``; every failure is one clean line.

    torch's own message for a file that pickles objects advises loading it with
    ``weights_only=False``, i.e. running the file's code; that advice is never passed on. Its
    warnings (e.g. on a raw pickle's protocol) are silenced: the error is the one line.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _torch_load_loud(data, path)


def _torch_load_loud(data: bytes, path: Path) -> Any:
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        if found:
            raise FileFormatError(
                f"checkpoint {path}: refused: it pickles a reference to {found.group(1)}; a "
                "cbfinc checkpoint holds only tensors and plain types, and nothing in this file "
                "was run"
            ) from None
        reason = re.search(r"WeightsUnpickler error:\s*([^\n]+)", str(exc))
        detail = reason.group(1).strip()[:200] if reason else ""
        if not detail or re.search(r"weights.only", detail, re.IGNORECASE):
            detail = "unreadable pickle"
        raise FileFormatError(
            f"checkpoint {path} is not a readable cbfinc torch file (damaged: {detail})"
        ) from None
    except Exception as exc:  # torch raises many types for foreign or damaged files
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        if re.search(r"weights.only", first_line, re.IGNORECASE):
            first_line = ""
        detail = f"{type(exc).__name__}: {first_line[:200]}" if first_line else type(exc).__name__
        raise FileFormatError(
            f"checkpoint {path} is not a readable cbfinc torch file ({detail})"
        ) from None


def _check_robot(meta: dict[str, Any], robot: Any, path: Path) -> None:
    """Refuse a checkpoint whose joint count or joint limits are not ``robot``'s."""
    if meta["n_dof"] != robot.n_dof:
        raise InvalidInputError(
            f"checkpoint {path}: n_dof: must be {robot.n_dof} (the joints of robot "
            f"'{robot.name}'), got {meta['n_dof']}"
        )
    for key, limits in (("q_lower", robot.lower), ("q_upper", robot.upper)):
        stored = np.asarray(meta[key], dtype=np.float64)
        off = np.flatnonzero(np.abs(stored - limits) > LIMIT_TOLERANCE)
        if off.size:
            i = int(off[0])
            raise InvalidInputError(
                f"checkpoint {path}: {key}[{i}]: must be the joint limit of robot "
                f"'{robot.name}', {limits[i]:.9g} rad (within {LIMIT_TOLERANCE:g}), got "
                f"{stored[i]:.9g}; the model was trained for other joint limits"
            )


def _parse_meta(raw: object, path: Path) -> dict[str, Any]:
    meta = files.checkpoint_meta(raw, path, fmt=FORMAT, version=VERSION)
    if not isinstance(meta.get("kind"), str) or meta["kind"] not in INPUT_KINDS:
        raise FileFormatError(
            f"checkpoint {path}: meta 'kind' is {meta.get('kind')!r}, must be one of "
            f"{', '.join(map(repr, INPUT_KINDS))}"
        )
    kind_keys = ((("hidden", list),) if meta["kind"] == StateInputs.kind
                 else (("n_links", int), ("inputs", dict)))
    for key, kind in (
        ("robot", str),
        ("n_dof", int),
        *kind_keys,
        ("q_lower", list),
        ("q_upper", list),
        ("tensors_sha256", str),
        ("meta_sha256", str),
    ):
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise FileFormatError(
                f"checkpoint {path}: meta '{key}' missing or not a {kind.__name__}"
            )
    for key in ("tensors_sha256", "meta_sha256"):
        if not re.fullmatch(r"[0-9a-f]{64}", meta[key]):
            raise FileFormatError(
                f"checkpoint {path}: meta '{key}': must be 64 lowercase hex digits, "
                f"got {meta[key][:80]!r}"
            )
    if meta_sha256(meta) != meta["meta_sha256"]:
        raise FileFormatError(
            f"checkpoint {path}: the metadata does not match its checksum (a damaged or edited "
            "file)"
        )
    return meta
