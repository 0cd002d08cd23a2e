"""Behaviour cloning of the BIT* demonstrations: the training loop of the sIL and oIL policies.

``observation="state"`` (sIL) trains a :class:`PolicyNet` on [q, q_goal, d, ∂d/∂q];
``observation="pointcloud"`` (oIL) a :class:`CloudPolicyNet` on [q, q_goal, link clouds], the
clouds rebuilt from each sample's scene (:meth:`DemoDataset.scenes`) and q as the oCBF's training
does (:meth:`CloudInputs.cloud_features`: the full observation of N = 1024 surface points, K = 16
nearest points per link plus its floor point), once before the first epoch.

Loss: the mean squared error of the normalised command, ``mean((π(o)/u_max − u/u_max)²)`` over
the batch and the joints (every joint weighs the same whatever its bound). Adam, mini-batches,
the train/validation split by scene (a scene's samples are all on one side, so the validation
loss measures generalisation to unseen scenes, not to unseen states of a seen path).

Stopping rule: train until the validation loss has not improved by more than ``min_delta``
(relative) for ``patience`` epochs, or ``max_epochs``; the weights of the best validation epoch
are returned. ``history.csv`` (one row per epoch: train and validation loss, seconds) and
``learning_curves.png`` go to ``log_dir``.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from cbfinc._checks import choice, count, in_range
from cbfinc._checks import seed as check_seed
from cbfinc.cbf.epochs import train_epoch
from cbfinc.cbf.inputs import CloudInputs
from cbfinc.cbf.networks import DEFAULT_HIDDEN
from cbfinc.cbf.pointnet_sizes import DEFAULT_CLOUD_SIZES
from cbfinc.errors import InvalidInputError
from cbfinc.files import atomic_output, write_csv_rows
from cbfinc.imitation.demos import DemoDataset
from cbfinc.imitation.network import CloudPolicyNet, PolicyNet

if TYPE_CHECKING:
    from cbfinc.robots.robot import Robot

#: The reasons a training run ends.
STOP_REASONS = ("patience", "max_epochs")
#: The observations a policy can be cloned on.
OBSERVATIONS = ("state", "pointcloud")


@dataclass(frozen=True)
class IlTrainSettings:
    """Settings of :func:`train_policy`.

    Attributes:
        max_epochs: the most passes over the training split.
        patience: epochs without a validation improvement before stopping.
        min_delta: the relative validation improvement that counts, in [0, 1).
        batch_size: samples per Adam step.
        lr: Adam learning rate, in [1e-8, 1].
        val_fraction: fraction of the scenes held out, in (0, 1).
        hidden: hidden layer widths (the sCBF-INF's by default): of the MLP (state) or of the
            head after the PointNet (point cloud).
        seed: seeds the initialisation, the split and the shuffling.
        num_threads: torch CPU threads during training (one: see docs/architecture.md, "Behaviour
            cloning (sIL)").
        observation: ``"state"`` (sIL) or ``"pointcloud"`` (oIL; the PointNet's other widths
            are the oCBF's, :data:`~cbfinc.cbf.pointnet_sizes.DEFAULT_CLOUD_SIZES`).
    """

    max_epochs: int = 200
    patience: int = 15
    min_delta: float = 1e-3
    batch_size: int = 2048
    lr: float = 3e-3
    val_fraction: float = 0.1
    hidden: tuple[int, ...] = DEFAULT_HIDDEN
    seed: int = 0
    num_threads: int = 1
    observation: Literal["state", "pointcloud"] = "state"

    def __post_init__(self) -> None:
        choice(self.observation, "observation", OBSERVATIONS)
        for name in ("max_epochs", "patience", "batch_size", "num_threads"):
            count(getattr(self, name), name)
        in_range(self.min_delta, "min_delta", 0.0, 1.0)
        in_range(self.lr, "lr", 1e-8, 1.0)
        in_range(self.val_fraction, "val_fraction", 0.0, 1.0, low_open=True)
        if self.val_fraction >= 1.0:
            raise InvalidInputError(f"val_fraction: must be below 1, got {self.val_fraction}")
        check_seed(self.seed)


@dataclass(frozen=True)
class IlTrainResult:
    """The outcome of :func:`train_policy`.

    Attributes:
        model: the network at its best validation epoch, in eval mode.
        history: one dict per epoch (``epoch``, ``train_loss``, ``val_loss``, ``seconds``).
        best_epoch: the epoch whose weights ``model`` holds (1-based).
        stop_reason: one of :data:`STOP_REASONS`.
        wall_time: training time [s].
        n_train, n_val: samples in each split; ``n_val_scenes`` scenes held out.
        inputs: the point-cloud observation's settings (None for the state observation).
    """

    model: PolicyNet | CloudPolicyNet
    history: list[dict[str, float]]
    best_epoch: int
    stop_reason: str
    wall_time: float
    n_train: int
    n_val: int
    n_val_scenes: int
    inputs: CloudInputs | None = None

    def summary(self) -> dict[str, Any]:
        """Plain-JSON facts of the run (stored in the checkpoint)."""
        best = self.history[self.best_epoch - 1]
        return {"best_epoch": self.best_epoch, "epochs": len(self.history),
                "stop_reason": self.stop_reason, "wall_time": self.wall_time,
                "train_loss": best["train_loss"], "val_loss": best["val_loss"],
                "n_train": self.n_train, "n_val": self.n_val, "n_val_scenes": self.n_val_scenes}


def cloud_inputs(settings: IlTrainSettings) -> CloudInputs:
    """The oIL observation: the oCBF's defaults with the head widths ``settings.hidden``."""
    return CloudInputs(sizes={**DEFAULT_CLOUD_SIZES, "head_hidden": tuple(settings.hidden)})


def _observations(ds: DemoDataset, robot: Robot, inputs: CloudInputs | None,
                  progress: bool) -> list[np.ndarray]:
    """The network's inputs of every sample, then the target u: [q, q_goal, d, ∂d/∂q, u]
    (state) or [q, q_goal, link clouds (N, L, K + 1, 6), u] (point cloud)."""
    if inputs is None:
        return [getattr(ds, k) for k in ("q", "q_goal", "obs", "obs_grad", "u")]
    features, _, _ = inputs.cloud_features(ds.scenes(), ds.q, ds.scene_id, robot,
                                           progress=progress)
    return [ds.q, ds.q_goal, features, ds.u]


def _loss(model: PolicyNet | CloudPolicyNet, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """MSE of u / u_max; ``batch`` = (the network's inputs..., u)."""
    *obs, u = batch
    return torch.mean((model.normalised(*obs) - u / model.u_max) ** 2)


def _mean_loss(model: PolicyNet | CloudPolicyNet, data: tuple[torch.Tensor, ...],
               batch_size: int) -> float:
    """The loss over all of ``data``, evaluated ``batch_size`` samples at a time."""
    total = 0.0
    for start in range(0, len(data[0]), batch_size):
        part = tuple(t[start:start + batch_size] for t in data)
        total += _loss(model, part).item() * len(part[0])
    return total / len(data[0])


def train_policy(dataset: DemoDataset, robot: Robot, settings: IlTrainSettings | None = None,
                 *, log_dir: str | os.PathLike[str] | None = None,
                 progress: bool = True) -> IlTrainResult:
    """Fit a :class:`PolicyNet` or :class:`CloudPolicyNet` to ``dataset`` (module docstring).

    Raises:
        InvalidInputError: the dataset is another robot's, or has too few scenes to split.
    """
    settings = settings or IlTrainSettings()
    if dataset.meta.get("robot") != robot.name:
        raise InvalidInputError(f"dataset: was made for robot '{dataset.meta.get('robot')}', "
                                f"not '{robot.name}'")
    rng = np.random.default_rng(settings.seed)
    is_val, n_val = _validation_rows(dataset, settings.val_fraction, rng)
    inputs = cloud_inputs(settings) if settings.observation == "pointcloud" else None
    arrays = _observations(dataset, robot, inputs, progress)
    train, val = (tuple(torch.as_tensor(a[rows], dtype=torch.float32) for a in arrays)
                  for rows in (np.flatnonzero(~is_val), np.flatnonzero(is_val)))
    log_path = None if log_dir is None else Path(log_dir)
    if log_path is not None:
        log_path.mkdir(parents=True, exist_ok=True)

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(settings.num_threads)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(settings.seed)
            model = _new_policy(robot, settings, inputs, train)
        optimizer = torch.optim.Adam(model.parameters(), lr=settings.lr)
        history: list[dict[str, float]] = []
        best_loss, best_epoch, stale = math.inf, 0, 0
        best_state: dict[str, torch.Tensor] = {}
        stop_reason = "max_epochs"
        start = time.perf_counter()
        bar = tqdm(range(1, settings.max_epochs + 1), desc=f"il train {robot.name}",
                   unit="epoch", disable=not progress)
        for epoch in bar:
            t0 = time.perf_counter()
            total = _train_epoch(model, optimizer, train, rng, settings.batch_size)
            model.eval()
            with torch.no_grad():
                val_loss = _mean_loss(model, val, settings.batch_size)
            history.append({"epoch": epoch, "train_loss": total / len(train[0]),
                            "val_loss": val_loss, "seconds": time.perf_counter() - t0})
            if val_loss < best_loss * (1.0 - settings.min_delta):
                best_loss, best_epoch, stale = val_loss, epoch, 0
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            else:
                stale += 1
            bar.set_postfix(val=f"{val_loss:.4f}", best=best_epoch)
            if log_path is not None:
                write_csv_rows(log_path / "history.csv", history, name="training history")
            if stale >= settings.patience:
                stop_reason = "patience"
                break
        wall_time = time.perf_counter() - start
    finally:
        torch.set_num_threads(previous_threads)
    if best_state:  # else every validation loss was nan: keep the last weights
        model.load_state_dict(best_state)
    best_epoch = best_epoch or len(history)
    model.eval()
    if log_path is not None:
        _plot_learning_curves(log_path / "learning_curves.png", history, best_epoch)
    return IlTrainResult(model=model, history=history, best_epoch=best_epoch,
                         stop_reason=stop_reason, wall_time=wall_time, n_train=len(train[0]),
                         n_val=len(val[0]), n_val_scenes=n_val, inputs=inputs)


def _validation_rows(dataset: DemoDataset, val_fraction: float, rng: np.random.Generator
                     ) -> tuple[np.ndarray, int]:
    """The split by scene: the (N,) mask of the samples of the validation scenes, drawn with
    ``rng`` (``round(val_fraction · scenes)``, at least one), and how many scenes they are."""
    scenes = np.unique(dataset.scene_id)
    n_val = max(1, round(val_fraction * len(scenes)))
    if len(scenes) < 2 or n_val >= len(scenes):
        raise InvalidInputError(f"dataset: must hold at least 2 scenes to split by scene, got "
                                f"{len(scenes)}")
    val_scenes = rng.choice(scenes, n_val, replace=False)
    return np.isin(dataset.scene_id, val_scenes), n_val


def _new_policy(robot: Robot, settings: IlTrainSettings, inputs: CloudInputs | None,
                train: tuple[torch.Tensor, ...]) -> PolicyNet | CloudPolicyNet:
    """An untrained policy for ``robot`` (initialised from torch's global generator): the
    state policy, or the point-cloud one where ``inputs`` (the cloud's settings) is given."""
    if inputs is None:
        return PolicyNet(robot.n_dof, settings.hidden, q_lower=robot.lower,
                         q_upper=robot.upper, u_max=robot.u_max)
    return CloudPolicyNet(robot.n_dof, train[2].shape[1], inputs.sizes,
                          q_lower=robot.lower, q_upper=robot.upper, u_max=robot.u_max)


def _train_epoch(model: PolicyNet | CloudPolicyNet, optimizer: torch.optim.Optimizer,
                 train: tuple[torch.Tensor, ...], rng: np.random.Generator, batch_size: int
                 ) -> float:
    """One pass over the training tensors in an order drawn from ``rng``, one Adam step per
    mini-batch: the loss summed over the samples."""
    total = 0.0

    def loss_of(index: torch.Tensor) -> torch.Tensor:
        nonlocal total
        loss = _loss(model, tuple(t[index] for t in train))
        total += loss.item() * len(index)
        return loss

    train_epoch(model, optimizer, len(train[0]), batch_size, rng, loss_of)
    return total


def settings_dict(settings: IlTrainSettings) -> dict[str, Any]:
    """``settings`` as plain JSON (for the checkpoint)."""
    out = asdict(settings)
    out["hidden"] = list(settings.hidden)
    return out


def _plot_learning_curves(path: Path, history: list[dict[str, float]], best_epoch: int) -> None:
    from matplotlib.figure import Figure

    epochs = [row["epoch"] for row in history]
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    ax.plot(epochs, [r["train_loss"] for r in history], "--", color="k", label="train")
    ax.plot(epochs, [r["val_loss"] for r in history], color="tab:blue",
            label="validation (held-out scenes)")
    ax.axvline(best_epoch, color="tab:red", linestyle=":", label=f"best epoch {best_epoch}")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE of u / u_max")
    ax.legend(fontsize="small")
    with atomic_output(path, name="learning curves") as fh:
        fig.savefig(fh, format="png", dpi=110)
