"""Training data for the state-based CBF (sCBF-INF): :class:`CbfDataset`, one ``.npz`` file each.

The file format ``cbfinc.cbfdata`` version 1 (its arrays, dtypes, labels, metadata and the
checks of all of them) is documented and checked in :mod:`cbfinc.cbf.dataset_format`; its
constants are importable from here too. Files are written atomically with :func:`numpy.savez`
and read with :func:`cbfinc.files.read_npz` (no pickle).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc._checks import in_range
from cbfinc.cbf.dataset_format import (
    BOUNDARY,
    DTYPES,
    FORMAT,
    LABEL_NAMES,
    MAX_FD_STEP,
    OPTIONAL_ARRAYS,
    REQUIRED_ARRAYS,
    SAFE,
    SOURCE_ROLLOUT,
    SOURCE_UNIFORM,
    UNSAFE,
    VERSION,
    as_file_dtype,
    parse_meta,
    validate,
    validated_meta,
)
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.scene import Scene
from cbfinc.scene.io import scene_from_dict

# the format's constants stay importable from here, where the callers always found them
__all__ = [
    "BOUNDARY", "FORMAT", "LABEL_NAMES", "MAX_FD_STEP", "SAFE", "SOURCE_ROLLOUT",
    "SOURCE_UNIFORM", "UNSAFE", "VERSION", "CbfDataset",
]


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
        for name in (*REQUIRED_ARRAYS, *OPTIONAL_ARRAYS):
            value = getattr(self, name)
            if value is None:
                continue
            object.__setattr__(self, name, as_file_dtype(name, value))
        object.__setattr__(self, "meta", validated_meta(self.meta))
        validate(self)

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
        arrays: dict[str, np.ndarray] = {name: getattr(self, name) for name in REQUIRED_ARRAYS}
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
        missing = [n for n in REQUIRED_ARRAYS if n not in names]
        if missing:
            raise FileFormatError(f"dataset file {path}: missing array '{missing[0]}'")
        unexpected = sorted(names - {*REQUIRED_ARRAYS, *OPTIONAL_ARRAYS, "meta"})
        if unexpected:
            raise FileFormatError(f"dataset file {path}: unexpected array '{unexpected[0]}'")
        meta = parse_meta(raw["meta"], path)
        for name in names - {"meta"}:
            # The file must carry the documented dtypes exactly: a silent cast could hide a
            # writer that stored, say, float64 distances or int64 labels by mistake.
            if raw[name].dtype != DTYPES[name]:
                raise FileFormatError(
                    f"dataset file {path}: array '{name}' has dtype {raw[name].dtype}, "
                    f"expected {np.dtype(DTYPES[name])}"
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
