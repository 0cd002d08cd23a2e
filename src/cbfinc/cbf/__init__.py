"""The learned control barrier functions (sCBF-INF, oCBF-INF): data, networks, loss, training,
checkpoints.

Importing this package does not import torch. The dataset format, the label constants and the
NumPy evaluators (:class:`NumpyStateCbf`, :class:`NumpyPointCloudCbf`: the planner's path) work
without it; the names that need torch (networks, loss, training, checkpoints) are loaded on first
access, e.g. ``from cbfinc.cbf import train_state_cbf`` or
``from cbfinc.cbf.train import train_state_cbf``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from cbfinc.cbf.dataset import (
    BOUNDARY,
    LABEL_NAMES,
    SAFE,
    SOURCE_ROLLOUT,
    SOURCE_UNIFORM,
    UNSAFE,
    CbfDataset,
)
from cbfinc.cbf.numpy_mlp import NumpyStateCbf
from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf

# Names that need torch, and the module that defines each.
_LAZY = {
    "StateCbfNet": "networks",
    "PointCloudCbfNet": "pointnet",
    "CbfBatch": "loss",
    "CbfLossSettings": "loss",
    "LossTerms": "loss",
    "barrier_and_lie": "loss",
    "cbf_loss": "loss",
    "evaluate_cbf": "loss",
    "TrainResult": "train",
    "TrainSettings": "train",
    "train_state_cbf": "train",
    "LoadedCbf": "checkpoint",
    "load_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
}

__all__ = [
    "BOUNDARY",
    "LABEL_NAMES",
    "SAFE",
    "SOURCE_ROLLOUT",
    "SOURCE_UNIFORM",
    "UNSAFE",
    "CbfDataset",
    "NumpyStateCbf",
    "NumpyPointCloudCbf",
    "StateCbfNet",
    "PointCloudCbfNet",
    "CbfBatch",
    "CbfLossSettings",
    "LossTerms",
    "barrier_and_lie",
    "cbf_loss",
    "evaluate_cbf",
    "TrainResult",
    "TrainSettings",
    "train_state_cbf",
    "LoadedCbf",
    "load_checkpoint",
    "save_checkpoint",
]

if TYPE_CHECKING:
    from cbfinc.cbf.checkpoint import LoadedCbf, load_checkpoint, save_checkpoint
    from cbfinc.cbf.loss import (
        CbfBatch,
        CbfLossSettings,
        LossTerms,
        barrier_and_lie,
        cbf_loss,
        evaluate_cbf,
    )
    from cbfinc.cbf.networks import StateCbfNet
    from cbfinc.cbf.pointnet import PointCloudCbfNet
    from cbfinc.cbf.train import TrainResult, TrainSettings, train_state_cbf


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cbfinc.cbf' has no attribute '{name}'")
    try:
        value = getattr(importlib.import_module(f"cbfinc.cbf.{module}"), name)
    except ModuleNotFoundError as exc:
        if exc.name != "torch":
            raise
        raise ImportError(
            f"cbfinc.cbf.{name} needs torch, which is not installed: pip install 'cbfinc[learn]'"
        ) from exc
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
