"""The ``cbfinc.cbfdata`` format of :class:`~cbfinc.cbf.dataset.CbfDataset`: arrays, labels, checks.

File format ``cbfinc.cbfdata`` version 1, written atomically with :func:`numpy.savez` and read
with :func:`cbfinc.files.read_npz` (no pickle, so a file can never execute code; array headers
are checked before any allocation). It holds exactly these arrays:

===================  ===========  ===========================================================
name                 dtype/shape  meaning
===================  ===========  ===========================================================
``q``                float32 N×n  configurations [rad]
``obs``              float32 N×1  minimum signed distance d of the robot to the scene [m]
``obs_grad``         float32 N×n  exact observation gradient ∂d/∂q [m/rad]
``label``            int8 N       ``SAFE`` (0), ``UNSAFE`` (1) or ``BOUNDARY`` (2)
``scene_id``         int32 N      index of the training scene the sample was drawn in, within
                                  its collection run (``cbfinc collect``: 0..n_scenes-1 for
                                  ``training_scene(default_rng([seed, i]))``); equal ids are
                                  the same scene only within one run
``source``           int8 N       ``SOURCE_UNIFORM`` (0) or ``SOURCE_ROLLOUT`` (1, LQR roll-out)
``obs_perturbed``    float32 N×n  optional: d(q + δ e_i) for each joint i [m], δ = ``fd_step``
``meta``             0-d unicode  JSON object, see below
===================  ===========  ===========================================================

``meta`` holds ``{"format": "cbfinc.cbfdata", "version": 1, "robot": str, "n_dof": int,
"safe_clearance": float [m], "fd_step": float in (0, 0.1] [rad] | null, "seed": int in
[0, 2**63 - 1], ...}``; further keys are free-form JSON (collection settings, git revision...)
except ``"scenes"``: when present (``cbfinc collect`` writes it) it maps every ``scene_id`` (as a
decimal string) to its scene as a ``cbfinc.scene`` v1 object (docs/formats.md), so that
observations other than d (the point clouds of oCBF-INF) can be rebuilt from (scene, q) at
training time instead of being stored per sample: the dataset stays small.

Labels follow the paper's partition of the state-observation space: unsafe means penetration
(d < 0) or self-collision; safe means no self-collision and d ≥ ``safe_clearance`` (r_thres);
boundary is the rest. :meth:`~cbfinc.cbf.dataset.CbfDataset.load` checks that the labels agree
with ``obs`` where the distance alone decides them (self-collision cannot be checked from the
file).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import in_range, is_integer, is_real_number
from cbfinc._checks import seed as check_seed
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.scene.io import scene_from_dict

SAFE = 0
UNSAFE = 1
BOUNDARY = 2
LABEL_NAMES = {SAFE: "safe", UNSAFE: "unsafe", BOUNDARY: "boundary"}

SOURCE_UNIFORM = 0
SOURCE_ROLLOUT = 1

FORMAT = "cbfinc.cbfdata"
VERSION = 1
#: Largest finite-difference step ``fd_step`` [rad]: over more than 0.1 rad a difference
#: quotient of the distance is no longer a derivative.
MAX_FD_STEP = 0.1

# Tolerance [m] when checking labels against distances: distances are computed in float64 and
# stored in float32, and the collision query that labels a sample may disagree with the
# distance query by round-off right at contact.
_LABEL_TOLERANCE = 1e-5

REQUIRED_ARRAYS = ("q", "obs", "obs_grad", "label", "scene_id", "source")
OPTIONAL_ARRAYS = ("obs_perturbed",)
DTYPES: dict[str, type[np.generic]] = {
    "q": np.float32,
    "obs": np.float32,
    "obs_grad": np.float32,
    "label": np.int8,
    "scene_id": np.int32,
    "source": np.int8,
    "obs_perturbed": np.float32,
}
_REQUIRED_META = ("robot", "n_dof", "safe_clearance", "fd_step", "seed")


def as_file_dtype(name: str, value: Any) -> np.ndarray:
    """``value`` as an array of the file dtype for ``name``, refusing lossy integer casts."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: not convertible to an array ({exc})") from exc
    target = np.dtype(DTYPES[name])
    if arr.dtype == target:
        return arr
    if target.kind == "f":
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise InvalidInputError(f"{name}: must be real numbers, got dtype {arr.dtype}")
        return arr.astype(target)
    if not np.issubdtype(arr.dtype, np.integer):
        raise InvalidInputError(f"{name}: must be integers, got dtype {arr.dtype}")
    info = np.iinfo(target)
    if arr.size and (arr.min() < info.min or arr.max() > info.max):
        raise InvalidInputError(f"{name}: values out of the {target} range")
    return arr.astype(target)


def parse_meta(raw: np.ndarray, path: Path) -> dict[str, Any]:
    """The ``meta`` array of the dataset file ``path`` decoded, its format and version checked."""
    if raw.ndim != 0 or raw.dtype.kind != "U":
        raise FileFormatError(f"dataset file {path}: array 'meta' must be a 0-d unicode string")
    return files.parse_json_meta(str(raw[()]), where=f"dataset file {path}: array 'meta'",
                                 fmt=FORMAT, version=VERSION)


def _is_finite_real(x: Any) -> bool:
    return is_real_number(x) and math.isfinite(x)


def validated_meta(meta: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``meta`` with ``format`` and ``version`` added, every required key checked and
    normalised (InvalidInputError naming the key)."""
    if not isinstance(meta, Mapping):
        raise InvalidInputError(f"meta: must be a dict, got {type(meta).__name__}")
    out = dict(meta)
    if out.setdefault("format", FORMAT) != FORMAT:
        raise InvalidInputError(f"meta.format: must be {FORMAT!r}, got {out['format']!r}")
    version = out.setdefault("version", VERSION)
    if type(version) is not int or version != VERSION:  # true and 1.0 are not versions
        raise InvalidInputError(f"meta.version: must be the integer {VERSION}, got {version!r}")
    for key in _REQUIRED_META:
        if key not in out:
            raise InvalidInputError(
                f"meta.{key}: missing (required: {', '.join(_REQUIRED_META)})"
            )
    if not isinstance(out["robot"], str) or not out["robot"]:
        raise InvalidInputError(f"meta.robot: must be a non-empty string, got {out['robot']!r}")
    if not is_integer(out["n_dof"]) or out["n_dof"] < 1:
        raise InvalidInputError(f"meta.n_dof: must be an integer >= 1, got {out['n_dof']!r}")
    if not _is_finite_real(out["safe_clearance"]) or out["safe_clearance"] < 0:
        raise InvalidInputError(
            f"meta.safe_clearance: must be a finite number >= 0 [m], "
            f"got {out['safe_clearance']!r}"
        )
    out["safe_clearance"] = float(out["safe_clearance"])
    if out["fd_step"] is not None:
        out["fd_step"] = in_range(out["fd_step"], "meta.fd_step", 0.0, MAX_FD_STEP,
                                  low_open=True, suffix=" rad or null")
    out["seed"] = check_seed(out["seed"], "meta.seed")
    if "scenes" in out:
        scenes = out["scenes"]
        if not isinstance(scenes, Mapping) or not all(
                isinstance(k, str) and k.isdigit() for k in scenes):
            raise InvalidInputError(
                "meta.scenes: must map scene ids (decimal strings) to scenes, got "
                f"{type(scenes).__name__}"
            )
        for key, scene in scenes.items():
            try:
                scene_from_dict(scene)
            except FileFormatError as exc:
                raise InvalidInputError(f"meta.scenes[{key}]: {exc}") from None
        out["scenes"] = dict(scenes)
    try:
        json.dumps(out, allow_nan=False)  # the file reader refuses NaN: never write one
    except (TypeError, ValueError, RecursionError) as exc:
        raise InvalidInputError(f"meta: must be strict JSON ({exc})") from None
    return out


def validate(ds: Any) -> None:
    """Check the shapes and values of the :class:`~cbfinc.cbf.dataset.CbfDataset` ``ds`` and
    their agreement with its metadata (InvalidInputError)."""
    q = ds.q
    if q.ndim != 2 or q.shape[1] < 1:
        raise InvalidInputError(f"q: must have shape (N, n), got {q.shape}")
    n_samples, n_dof = q.shape
    if n_samples < 1:
        raise InvalidInputError("q: the dataset holds no samples")
    if ds.meta["n_dof"] != n_dof:
        raise InvalidInputError(f"meta.n_dof: must equal the {n_dof} columns of q, got "
                                f"{ds.meta['n_dof']}")
    expected = {
        "obs": (n_samples, 1),
        "obs_grad": (n_samples, n_dof),
        "label": (n_samples,),
        "scene_id": (n_samples,),
        "source": (n_samples,),
        "obs_perturbed": (n_samples, n_dof),
    }
    for name, shape in expected.items():
        arr = getattr(ds, name)
        if arr is not None and arr.shape != shape:
            raise InvalidInputError(f"{name}: must have shape {shape}, got {arr.shape}")
    for name in ("q", "obs", "obs_grad", "obs_perturbed"):
        arr = getattr(ds, name)
        if arr is not None and not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"{name}: holds non-finite values (NaN or inf)")
    if not np.all(np.isin(ds.label, (SAFE, UNSAFE, BOUNDARY))):
        bad = ds.label[~np.isin(ds.label, (SAFE, UNSAFE, BOUNDARY))][0]
        raise InvalidInputError(
            f"label: value {int(bad)} is not one of SAFE=0, UNSAFE=1, BOUNDARY=2"
        )
    if not np.all(np.isin(ds.source, (SOURCE_UNIFORM, SOURCE_ROLLOUT))):
        bad = ds.source[~np.isin(ds.source, (SOURCE_UNIFORM, SOURCE_ROLLOUT))][0]
        raise InvalidInputError(
            f"source: value {int(bad)} is not one of SOURCE_UNIFORM=0, SOURCE_ROLLOUT=1"
        )
    if (ds.obs_perturbed is None) != (ds.meta["fd_step"] is None):
        raise InvalidInputError(
            "meta.fd_step: must be a number exactly when 'obs_perturbed' is present "
            f"(fd_step={ds.meta['fd_step']!r}, obs_perturbed "
            f"{'absent' if ds.obs_perturbed is None else 'present'})"
        )
    if "scenes" in ds.meta:
        known = np.array(sorted(int(k) for k in ds.meta["scenes"]), dtype=np.int64)
        missing = np.setdiff1d(np.unique(ds.scene_id), known)
        if missing.size:
            raise InvalidInputError(
                f"meta.scenes: must hold every scene_id of the samples, scene {int(missing[0])} "
                "is missing"
            )
    d = ds.obs[:, 0]
    clearance = ds.meta["safe_clearance"]
    wrong_safe = (ds.label == SAFE) & (d < clearance - _LABEL_TOLERANCE)
    if np.any(wrong_safe):
        i = int(np.flatnonzero(wrong_safe)[0])
        raise InvalidInputError(
            f"label: sample {i} is SAFE but its distance obs={d[i]:.6g} m is below "
            f"safe_clearance={clearance:g} m"
        )
    wrong_free = (ds.label != UNSAFE) & (d < -_LABEL_TOLERANCE)
    if np.any(wrong_free):
        i = int(np.flatnonzero(wrong_free)[0])
        raise InvalidInputError(
            f"label: sample {i} penetrates (obs={d[i]:.6g} m) but is not labelled UNSAFE"
        )
