"""Training data for the state-based CBF (sCBF-INF): one ``.npz`` file per dataset.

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
boundary is the rest. :meth:`CbfDataset.load` checks that the labels agree with ``obs`` where the
distance alone decides them (self-collision cannot be checked from the file).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import in_range, is_integer, is_real_number
from cbfinc._checks import seed as check_seed
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.scene import Scene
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

_REQUIRED_ARRAYS = ("q", "obs", "obs_grad", "label", "scene_id", "source")
_OPTIONAL_ARRAYS = ("obs_perturbed",)
_DTYPES: dict[str, type[np.generic]] = {
    "q": np.float32,
    "obs": np.float32,
    "obs_grad": np.float32,
    "label": np.int8,
    "scene_id": np.int32,
    "source": np.int8,
    "obs_perturbed": np.float32,
}
_REQUIRED_META = ("robot", "n_dof", "safe_clearance", "fd_step", "seed")


@dataclass(frozen=True, eq=False)
class CbfDataset:
    """A labelled set of (q, d, ∂d/∂q) samples for training and validating a state CBF.

    The constructor converts the arrays to the file dtypes (so data collection may pass float64 or
    plain ints) and validates shapes, values and metadata, raising :class:`InvalidInputError` that
    names the offending field. ``meta`` may omit ``format`` and ``version``; they are added.

    Attributes:
        q: (N, n) float32 configurations [rad].
        obs: (N, 1) float32 signed distance d [m].
        obs_grad: (N, n) float32 ∂d/∂q [m/rad].
        label: (N,) int8 in {SAFE, UNSAFE, BOUNDARY}.
        scene_id: (N,) int32 scene of each sample.
        source: (N,) int8 in {SOURCE_UNIFORM, SOURCE_ROLLOUT}.
        meta: JSON-serialisable metadata (see the module docstring).
        obs_perturbed: optional (N, n) float32 d(q + δ e_i) [m] with δ = ``meta["fd_step"]``.
    """

    q: np.ndarray
    obs: np.ndarray
    obs_grad: np.ndarray
    label: np.ndarray
    scene_id: np.ndarray
    source: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    obs_perturbed: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in (*_REQUIRED_ARRAYS, *_OPTIONAL_ARRAYS):
            value = getattr(self, name)
            if value is None:
                continue
            object.__setattr__(self, name, _as_dtype(name, value))
        object.__setattr__(self, "meta", _validated_meta(self.meta))
        _validate(self)

    # ------------------------------------------------------------------ properties
    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.q.shape[0])

    @property
    def n_dof(self) -> int:
        """Number of joints n."""
        return int(self.q.shape[1])

    @property
    def scenes(self) -> dict[int, Scene] | None:
        """The scene of every ``scene_id`` (``meta["scenes"]``), or None when not recorded."""
        raw = self.meta.get("scenes")
        if raw is None:
            return None
        return {int(k): scene_from_dict(v) for k, v in raw.items()}

    @property
    def fd_step(self) -> float | None:
        """Finite-difference step δ [rad] of ``obs_perturbed``, or None when it is absent."""
        return self.meta["fd_step"]

    def __len__(self) -> int:
        return self.n_samples

    # ------------------------------------------------------------------ queries
    def class_counts(self) -> dict[str, int]:
        """Samples per label: ``{"safe": ..., "unsafe": ..., "boundary": ...}``."""
        counts = np.bincount(self.label.astype(np.intp), minlength=3)
        return {LABEL_NAMES[k]: int(counts[k]) for k in (SAFE, UNSAFE, BOUNDARY)}

    def subset(self, index: np.ndarray | Sequence[int]) -> CbfDataset:
        """The samples at ``index`` (integer indices or a boolean mask of length N), same meta."""
        index = np.asarray(index)
        if index.dtype == bool:
            if index.shape != (self.n_samples,):
                raise InvalidInputError(
                    f"index: boolean mask must have shape ({self.n_samples},), got {index.shape}"
                )
        elif not np.issubdtype(index.dtype, np.integer) or index.ndim != 1:
            raise InvalidInputError(
                f"index: must be a 1-D integer array or a boolean mask, got dtype {index.dtype} "
                f"and shape {index.shape}"
            )
        pert = None if self.obs_perturbed is None else self.obs_perturbed[index]
        return CbfDataset(
            q=self.q[index],
            obs=self.obs[index],
            obs_grad=self.obs_grad[index],
            label=self.label[index],
            scene_id=self.scene_id[index],
            source=self.source[index],
            meta=dict(self.meta),
            obs_perturbed=pert,
        )

    def with_unsafe_clearance(self, clearance: float) -> CbfDataset:
        """A copy in which every sample closer than ``clearance`` [m] to the scene is UNSAFE.

        The paper labels only penetration (d < 0) unsafe. A barrier trained that way may cross
        zero so close to contact that one control step jumps over its rising edge (the
        point-cloud barrier sees the surfaces only at the cloud's spacing); labelling the first
        ``clearance`` metres of the boundary band unsafe moves its zero set outwards. SAFE samples
        keep their label when ``clearance`` ≤ ``meta["safe_clearance"]`` (enforced); 0 returns
        ``self``. The choice is recorded in ``meta["unsafe_clearance"]``.
        """
        clearance = in_range(clearance, "unsafe_clearance", 0.0, self.meta["safe_clearance"])
        if clearance == 0.0:
            return self
        label = self.label.copy()
        label[self.obs[:, 0] < clearance] = UNSAFE
        return CbfDataset(q=self.q, obs=self.obs, obs_grad=self.obs_grad, label=label,
                          scene_id=self.scene_id, source=self.source,
                          meta={**self.meta, "unsafe_clearance": clearance},
                          obs_perturbed=self.obs_perturbed)

    def split(self, val_fraction: float, rng: np.random.Generator) -> tuple[CbfDataset, CbfDataset]:
        """Split by scene into (train, val) so that validation scenes are unseen in training.

        ``round(val_fraction · n_scenes)`` scenes, drawn with ``rng``, go to validation, clamped
        so that each side gets at least one scene. The sample fraction therefore only
        approximates ``val_fraction`` when scenes differ in size.

        Args:
            val_fraction: fraction of the scenes held out, in (0, 1).
            rng: the random generator that picks the validation scenes.
        Raises:
            InvalidInputError: ``val_fraction`` out of range or fewer than two scenes.
        """
        if not (isinstance(val_fraction, int | float) and 0.0 < val_fraction < 1.0):
            raise InvalidInputError(f"val_fraction: must be in (0, 1), got {val_fraction!r}")
        scenes = np.unique(self.scene_id)
        if scenes.size < 2:
            raise InvalidInputError(
                "scene_id: a split by scene needs at least 2 distinct scenes, "
                f"the dataset has {scenes.size}"
            )
        n_val = min(max(round(val_fraction * scenes.size), 1), scenes.size - 1)
        val_scenes = rng.permutation(scenes)[:n_val]
        is_val = np.isin(self.scene_id, val_scenes)
        return self.subset(~is_val), self.subset(is_val)

    # ------------------------------------------------------------------ combine
    @staticmethod
    def concatenate(datasets: Sequence[CbfDataset]) -> CbfDataset:
        """Stack datasets of the same robot, clearance and finite-difference step.

        The result keeps the first dataset's metadata; when the seeds differ it adds
        ``"seeds"`` (every part's seed, in order). ``scene_id`` values are kept as they are.

        Raises:
            InvalidInputError: an empty list, or parts that disagree on ``robot``, ``n_dof``,
                ``safe_clearance``, ``fd_step`` or on having ``obs_perturbed``.
        """
        parts = list(datasets)
        if not parts:
            raise InvalidInputError("datasets: need at least one dataset to concatenate")
        first = parts[0]
        for i, part in enumerate(parts[1:], start=1):
            if not isinstance(part, CbfDataset):
                raise InvalidInputError(
                    f"datasets[{i}]: must be a CbfDataset, got {type(part).__name__}"
                )
            for key in ("robot", "n_dof", "safe_clearance", "fd_step"):
                if part.meta[key] != first.meta[key]:
                    raise InvalidInputError(
                        f"datasets[{i}]: meta '{key}' is {part.meta[key]!r}, "
                        f"the first dataset has {first.meta[key]!r}"
                    )
            if (part.obs_perturbed is None) != (first.obs_perturbed is None):
                raise InvalidInputError(
                    f"datasets[{i}]: 'obs_perturbed' must be present in all parts or in none"
                )
        meta = dict(first.meta)
        has_scenes = ["scenes" in p.meta for p in parts]
        if any(has_scenes):
            if not all(has_scenes):
                raise InvalidInputError(
                    "datasets: meta 'scenes' must be present in all parts or in none"
                )
            merged: dict[str, Any] = {}
            for i, part in enumerate(parts):
                for key, scene in part.meta["scenes"].items():
                    if merged.setdefault(key, scene) != scene:
                        raise InvalidInputError(
                            f"datasets[{i}]: scene_id {key} is another scene than in an earlier "
                            "part; renumber the scenes before concatenating"
                        )
            meta["scenes"] = merged
        seeds = [p.meta["seed"] for p in parts]
        if len(set(seeds)) > 1:
            meta["seeds"] = seeds
        pert = (
            None
            if first.obs_perturbed is None
            else np.concatenate([p.obs_perturbed for p in parts])
        )
        return CbfDataset(
            q=np.concatenate([p.q for p in parts]),
            obs=np.concatenate([p.obs for p in parts]),
            obs_grad=np.concatenate([p.obs_grad for p in parts]),
            label=np.concatenate([p.label for p in parts]),
            scene_id=np.concatenate([p.scene_id for p in parts]),
            source=np.concatenate([p.source for p in parts]),
            meta=meta,
            obs_perturbed=pert,
        )

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the dataset to ``path`` (exactly that name) atomically; return the path.

        The file is written to a temporary file in the same directory and renamed over
        ``path``, so a reader never sees a partial file and a failed write leaves none; a
        target that is not a regular file is refused (:func:`cbfinc.files.atomic_output`).
        """
        path = Path(path)
        arrays: dict[str, np.ndarray] = {name: getattr(self, name) for name in _REQUIRED_ARRAYS}
        if self.obs_perturbed is not None:
            arrays["obs_perturbed"] = self.obs_perturbed
        arrays["meta"] = np.array(json.dumps(self.meta, sort_keys=True))
        with files.atomic_output(path, name="dataset") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy stubs: allow_pickle
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> CbfDataset:
        """Read and validate a dataset file.

        Raises:
            FileFormatError: the file is missing, not a regular file, over the size limits or
                unreadable, an array is missing, unexpected, of the wrong dtype or shape, holds
                non-finite values or invalid labels, or the metadata is not a
                ``cbfinc.cbfdata`` version 1 object. The message names the file and the array.
        """
        path = Path(path)
        raw = files.read_npz(path, "dataset file")
        names = set(raw)
        if "meta" not in raw:
            raise FileFormatError(f"dataset file {path}: missing array 'meta'")
        missing = [n for n in _REQUIRED_ARRAYS if n not in names]
        if missing:
            raise FileFormatError(f"dataset file {path}: missing array '{missing[0]}'")
        unexpected = sorted(names - {*_REQUIRED_ARRAYS, *_OPTIONAL_ARRAYS, "meta"})
        if unexpected:
            raise FileFormatError(f"dataset file {path}: unexpected array '{unexpected[0]}'")
        meta = _parse_meta(raw["meta"], path)
        for name in names - {"meta"}:
            # The file must carry the documented dtypes exactly: a silent cast could hide a
            # writer that stored, say, float64 distances or int64 labels by mistake.
            if raw[name].dtype != _DTYPES[name]:
                raise FileFormatError(
                    f"dataset file {path}: array '{name}' has dtype {raw[name].dtype}, "
                    f"expected {np.dtype(_DTYPES[name])}"
                )
        try:
            return cls(
                q=raw["q"],
                obs=raw["obs"],
                obs_grad=raw["obs_grad"],
                label=raw["label"],
                scene_id=raw["scene_id"],
                source=raw["source"],
                meta=meta,
                obs_perturbed=raw.get("obs_perturbed"),
            )
        except InvalidInputError as exc:
            raise FileFormatError(f"dataset file {path}: {exc}") from exc


# ---------------------------------------------------------------------- helpers
def _as_dtype(name: str, value: Any) -> np.ndarray:
    """``value`` as an array of the file dtype for ``name``, refusing lossy integer casts."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: not convertible to an array ({exc})") from exc
    target = np.dtype(_DTYPES[name])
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


def _parse_meta(raw: np.ndarray, path: Path) -> dict[str, Any]:
    if raw.ndim != 0 or raw.dtype.kind != "U":
        raise FileFormatError(f"dataset file {path}: array 'meta' must be a 0-d unicode string")
    return files.parse_json_meta(str(raw[()]), where=f"dataset file {path}: array 'meta'",
                                 fmt=FORMAT, version=VERSION)


def _is_finite_real(x: Any) -> bool:
    return is_real_number(x) and math.isfinite(x)


def _validated_meta(meta: Mapping[str, Any]) -> dict[str, Any]:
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


def _validate(ds: CbfDataset) -> None:
    """Check shapes, values and their agreement with the metadata (InvalidInputError)."""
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
