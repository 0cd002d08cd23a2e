"""Offline training of a learned CBF (sCBF-INF or oCBF-INF) on a
:class:`~cbfinc.cbf.dataset.CbfDataset`: one loop for every observation kind
(:mod:`cbfinc.cbf.inputs`)."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm import tqdm

from cbfinc._checks import count, in_range, is_integer, real
from cbfinc._checks import seed as check_seed
from cbfinc.cbf.dataset import CbfDataset
from cbfinc.cbf.epochs import train_epoch
from cbfinc.cbf.inputs import BarrierInputs, StateInputs
from cbfinc.cbf.loss import (
    SATISFACTION_KEYS,
    CbfLossSettings,
    cbf_loss,
    check_u_max,
    evaluate_cbf,
)
from cbfinc.cbf.networks import DEFAULT_HIDDEN
from cbfinc.errors import InvalidInputError
from cbfinc.files import atomic_output, write_csv_rows

if TYPE_CHECKING:
    from cbfinc.robots.robot import Robot

TERMS = ("total", "safe", "unsafe", "descent")
#: Range of the Adam learning rate: below 1e-8 nothing moves in float32, above 1 Adam's steps
#: are larger than the inputs' normalised range.
LR_RANGE = (1e-8, 1.0)
LR_SCHEDULES = ("constant", "cosine")


@dataclass(frozen=True)
class TrainSettings:
    """Settings of :func:`train_cbf` and :func:`train_state_cbf` (defaults: the authors'
    state-model setup).

    Attributes:
        epochs: passes over the training split.
        batch_size: samples per Adam step.
        lr: Adam learning rate, in [1e-8, 1] (:data:`LR_RANGE`).
        val_fraction: fraction of the scenes held out for validation, in (0, 1).
        seed: seeds the weight initialisation, the split and the shuffling; in
            [0, 2**63 - 1].
        loss: the loss settings (margins, weights, ``u_max_scale``, Lie-derivative mode).
        hidden: hidden layer widths of the state MLP (:func:`train_state_cbf`; a point-cloud
            network takes its sizes from its :class:`~cbfinc.cbf.inputs.CloudInputs`).
        num_threads: torch CPU threads during training (restored afterwards). Results are
            reproducible for a fixed thread count.
        lr_schedule: ``"constant"`` (default, as the shipped sCBF models were trained) or
            ``"cosine"`` (cosine decay from ``lr`` to ``lr / 50`` over the epochs: the point-cloud
            barrier's validation rates swing from epoch to epoch at a constant rate).
        unsafe_clearance: samples closer than this to the scene [m] are relabelled UNSAFE before
            training (:meth:`~cbfinc.cbf.dataset.CbfDataset.with_unsafe_clearance`); 0 (default)
            keeps the paper's labels. The validation rates are then measured against the same
            relabelled samples.
    """

    epochs: int = 100
    batch_size: int = 256
    lr: float = 5e-4
    val_fraction: float = 0.1
    seed: int = 0
    loss: CbfLossSettings = field(default_factory=CbfLossSettings)
    hidden: tuple[int, ...] = DEFAULT_HIDDEN
    num_threads: int = 2
    lr_schedule: str = "constant"
    unsafe_clearance: float = 0.0

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "num_threads"):
            count(getattr(self, name), name)
        in_range(self.lr, "lr", *LR_RANGE)
        val = real(self.val_fraction, "val_fraction")
        if not 0.0 < val < 1.0:
            raise InvalidInputError(f"val_fraction: must be in (0, 1), got {val!r}")
        check_seed(self.seed)
        in_range(self.unsafe_clearance, "unsafe_clearance", 0.0, 1.0, suffix=" m")
        if self.lr_schedule not in LR_SCHEDULES:
            raise InvalidInputError(f"lr_schedule: must be one of {', '.join(LR_SCHEDULES)}, "
                                    f"got {self.lr_schedule!r}")
        if not isinstance(self.loss, CbfLossSettings):
            raise InvalidInputError(
                f"loss: must be a CbfLossSettings, got {type(self.loss).__name__}"
            )
        hidden = tuple(self.hidden) if isinstance(self.hidden, Sequence) else ()
        if not hidden or not all(is_integer(w) and w >= 1 for w in hidden):
            raise InvalidInputError(
                f"hidden: must be positive layer widths, got {self.hidden!r}"
            )
        object.__setattr__(self, "hidden", hidden)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (for checkpoints and logs)."""
        out = dataclasses.asdict(self)
        out["hidden"] = list(self.hidden)
        out["loss"]["weights"] = list(self.loss.weights)
        out["loss"]["teacher_weights"] = list(self.loss.teacher_weights)
        return out


@dataclass(frozen=True)
class TrainResult:
    """The outcome of a training run.

    Attributes:
        model: the network with the best validation weights (lowest total validation loss).
        inputs: the observation kind and sizes it was built from (for the checkpoint).
        history: one dict per epoch: ``epoch`` (1-based); ``train_<term>`` (mean over the
            epoch's mini-batches, weighted by batch size) and ``val_<term>`` (full validation
            split, after the epoch) for term in total/safe/unsafe/descent; ``val_sat_<key>``
            for the six rates of :func:`~cbfinc.cbf.loss.evaluate_cbf`; ``seconds``
            (wall time of the epoch, validation included).
        wall_time: total wall time [s].
        best_epoch: the epoch whose weights ``model`` holds.
        n_train, n_val: samples in the training and validation splits.
    """

    model: torch.nn.Module
    inputs: BarrierInputs
    history: list[dict[str, float]]
    wall_time: float
    best_epoch: int
    n_train: int
    n_val: int

    def summary(self) -> dict[str, Any]:
        """Plain-JSON facts of the run (the ``train_info`` of a checkpoint)."""
        best = self.history[self.best_epoch - 1]
        return {
            "best_epoch": self.best_epoch,
            "epochs_run": len(self.history),
            "wall_time": self.wall_time,
            "n_train": self.n_train,
            "n_val": self.n_val,
            "best": {k: v for k, v in best.items() if k != "seconds"},
        }


def train_state_cbf(
    dataset: CbfDataset,
    robot_name: str,
    q_lower: Sequence[float] | np.ndarray,
    q_upper: Sequence[float] | np.ndarray,
    u_max: Sequence[float] | np.ndarray,
    settings: TrainSettings | None = None,
    log_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train an sCBF-INF network (an MLP of ``settings.hidden``) with Adam on paper Eq. 2.

    :func:`train_cbf` with :class:`~cbfinc.cbf.inputs.StateInputs`, for callers that hold the
    joint limits and bounds rather than a :class:`~cbfinc.robots.robot.Robot`.

    Args:
        dataset: labelled samples of robot ``robot_name``.
        robot_name: must equal ``dataset.meta["robot"]`` (guards against mixing robots).
        q_lower, q_upper: (n,) joint limits [rad], for the network's input normalisation.
        u_max: (n,) velocity bounds [rad/s]; the loss scales them by ``loss.u_max_scale``.
        settings: training settings (defaults: :class:`TrainSettings`).
        log_dir: if given, ``history.csv`` (rewritten after every epoch) and
            ``learning_curves.png`` (at the end) are written there.
        progress: show a tqdm bar over epochs.
    Returns:
        The best-on-validation model and the per-epoch history.
    Raises:
        InvalidInputError: a robot-name mismatch, bad limits or bounds, or a ``numeric`` loss
            on a dataset without ``obs_perturbed``.
    """
    settings = TrainSettings() if settings is None else settings
    _check_dataset(dataset, robot_name)
    n = dataset.n_dof
    u_max = check_u_max(u_max, n)
    if settings.loss.lie_mode == "numeric" and dataset.obs_perturbed is None:
        raise InvalidInputError("loss.lie_mode: 'numeric' needs the dataset array 'obs_perturbed'")
    inputs = StateInputs(settings.hidden)
    return _fit(dataset, inputs, lambda data: inputs.batch(data),
                lambda: inputs.network(n, q_lower, q_upper), u_max, settings, log_dir,
                progress, "train sCBF")


def train_cbf(
    dataset: CbfDataset,
    robot: Robot,
    inputs: BarrierInputs,
    settings: TrainSettings | None = None,
    log_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    teacher: torch.nn.Module | None = None,
) -> TrainResult:
    """Train the barrier network of ``inputs`` (any observation kind) on paper Eq. 2.

    The dataset is split by scene (:meth:`CbfDataset.split`), so the validation numbers are on
    unseen scenes; the observation of every sample is built by ``inputs`` (for point clouds:
    rebuilt from its scene and q, once, before the first epoch). The same seed, data, settings
    and thread count give identical weights on CPU.

    Args:
        dataset: labelled samples of ``robot``.
        robot: the robot (name, joint limits for the input normalisation, velocity bounds).
        inputs: the observation kind and network sizes (:mod:`cbfinc.cbf.inputs`);
            ``settings.hidden`` is used only by :func:`train_state_cbf`.
        settings, log_dir, progress: as :func:`train_state_cbf`.
        teacher: a state barrier network to distil from (point clouds only;
            :mod:`cbfinc.cbf.teacher`): its h and dh/dq at every sample are extra targets,
            weighted by ``settings.loss.teacher_weights``.
    """
    settings = TrainSettings() if settings is None else settings
    _check_dataset(dataset, robot.name)
    if teacher is not None and inputs.kind == StateInputs.kind:
        raise InvalidInputError("teacher: distils into a point-cloud barrier, got state inputs")
    if dataset.n_dof != robot.n_dof:
        raise InvalidInputError(f"dataset: must have the robot's {robot.n_dof} joints, got "
                                f"{dataset.n_dof}")
    n_links = robot.model.njoints - 1

    def to_batch(data: CbfDataset) -> Any:
        batch = inputs.batch(data, robot, progress=progress)
        if teacher is None:
            return batch
        from cbfinc.cbf.teacher import teacher_targets

        return dataclasses.replace(batch, teacher=teacher_targets(data, teacher))

    return _fit(dataset, inputs, to_batch,
                lambda: inputs.network(robot.n_dof, robot.lower, robot.upper, n_links),
                check_u_max(robot.u_max, robot.n_dof), settings, log_dir, progress,
                f"train {inputs.kind} CBF")


def _check_dataset(dataset: Any, robot_name: str) -> None:
    if not isinstance(dataset, CbfDataset):
        raise InvalidInputError(f"dataset: must be a CbfDataset, got {type(dataset).__name__}")
    if dataset.meta["robot"] != robot_name:
        raise InvalidInputError(
            f"robot_name: the dataset was collected for robot '{dataset.meta['robot']}', "
            f"not '{robot_name}'"
        )


def _fit(dataset: CbfDataset, inputs: BarrierInputs, to_batch: Callable[[CbfDataset], Any],
         make_model: Callable[[], torch.nn.Module], u_max: np.ndarray,
         settings: TrainSettings, log_dir: str | os.PathLike[str] | None, progress: bool,
         desc: str) -> TrainResult:
    """The training loop shared by every observation kind."""
    log_path = None if log_dir is None else Path(log_dir)
    if log_path is not None:
        log_path.mkdir(parents=True, exist_ok=True)

    rng = np.random.default_rng(settings.seed)
    dataset = dataset.with_unsafe_clearance(settings.unsafe_clearance)
    train_data, val_data = dataset.split(settings.val_fraction, rng)
    train_batch = to_batch(train_data)
    val_batch = to_batch(val_data)

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(settings.num_threads)
    try:
        # Seed only the initialisation, without disturbing the caller's global torch RNG;
        # the shuffling below draws from the numpy generator.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(settings.seed)
            model = make_model()
        optimizer = torch.optim.Adam(model.parameters(), lr=settings.lr)
        schedule = (torch.optim.lr_scheduler.CosineAnnealingLR(
            optimizer, T_max=settings.epochs, eta_min=settings.lr / 50)
            if settings.lr_schedule == "cosine" else None)
        history: list[dict[str, float]] = []
        best_loss = math.inf
        best_state: dict[str, torch.Tensor] = {}
        best_epoch = 0
        start = time.perf_counter()
        bar = tqdm(range(1, settings.epochs + 1), desc=desc, unit="epoch", disable=not progress)
        for epoch in bar:
            t0 = time.perf_counter()
            sums = _train_epoch(model, optimizer, train_batch, rng, u_max, settings)
            if schedule is not None:
                schedule.step()
            model.eval()
            val_terms, rates = evaluate_cbf(model, val_batch, u_max, settings.loss)
            row = _history_row(epoch, sums, len(train_batch), val_terms, rates, t0)
            history.append(row)
            if row["val_total"] < best_loss:
                best_loss = row["val_total"]
                best_epoch = epoch
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            bar.set_postfix(
                val=f"{row['val_total']:.4f}",
                sat=f"{min(rates['safe'], rates['unsafe'], rates['descent']):.3f}",
            )
            if log_path is not None:
                write_csv_rows(log_path / "history.csv", history, name="training history")
        wall_time = time.perf_counter() - start
    finally:
        torch.set_num_threads(previous_threads)
    if best_state:
        model.load_state_dict(best_state)
    model.eval()
    if log_path is not None:
        _plot_learning_curves(log_path / "learning_curves.png", history)
    return TrainResult(
        model=model,
        inputs=inputs,
        history=history,
        wall_time=wall_time,
        best_epoch=best_epoch or len(history),
        n_train=len(train_batch),
        n_val=len(val_batch),
    )


def _train_epoch(model: torch.nn.Module, optimizer: torch.optim.Optimizer, train_batch: Any,
                 rng: np.random.Generator, u_max: np.ndarray, settings: TrainSettings
                 ) -> dict[str, float]:
    """One pass over ``train_batch`` in an order drawn from ``rng``, one Adam step per
    mini-batch: the sums over the samples of every loss term (see :data:`TERMS`)."""
    sums = dict.fromkeys(TERMS, 0.0)

    def loss_of(index: torch.Tensor) -> torch.Tensor:
        terms = cbf_loss(model, train_batch.take(index), u_max, settings.loss)
        for term in TERMS:
            sums[term] += getattr(terms, term).item() * len(index)
        return terms.total

    train_epoch(model, optimizer, len(train_batch), settings.batch_size, rng, loss_of)
    return sums


def _history_row(epoch: int, sums: dict[str, float], n_train: int, val_terms: Any,
                 rates: dict[str, float], t0: float) -> dict[str, float]:
    """The history record of one epoch: mean training terms, validation terms and
    satisfaction rates, and the epoch's wall time [s] since ``t0`` (``perf_counter``)."""
    row: dict[str, float] = {"epoch": epoch}
    row.update({f"train_{t}": sums[t] / n_train for t in TERMS})
    row.update({f"val_{t}": float(getattr(val_terms, t)) for t in TERMS})
    row.update({f"val_sat_{k}": rates[k] for k in SATISFACTION_KEYS})
    row["seconds"] = time.perf_counter() - t0
    return row


def _plot_learning_curves(path: Path, history: list[dict[str, float]]) -> None:
    # matplotlib only when a log is asked for; Figure without pyplot renders with Agg and
    # leaves the caller's pyplot backend alone.
    from matplotlib.figure import Figure

    epochs = [row["epoch"] for row in history]
    fig = Figure(figsize=(11, 4), layout="constrained")
    ax_loss, ax_rate = fig.subplots(1, 2)
    for term, colour in zip(TERMS, ("k", "tab:green", "tab:red", "tab:blue"), strict=True):
        ax_loss.plot(
            epochs, [r[f"train_{term}"] for r in history], "--", color=colour, label=f"train {term}"
        )
        ax_loss.plot(epochs, [r[f"val_{term}"] for r in history], color=colour, label=f"val {term}")
    ax_loss.set_yscale("symlog", linthresh=1e-3)
    ax_loss.set_xlabel("epoch")
    ax_loss.set_ylabel("loss (weighted terms)")
    ax_loss.legend(fontsize="small", ncol=2)
    for key, colour in zip(
        ("safe", "unsafe", "descent"), ("tab:green", "tab:red", "tab:blue"), strict=True
    ):
        ax_rate.plot(epochs, [r[f"val_sat_{key}"] for r in history], color=colour, label=key)
        ax_rate.plot(
            epochs,
            [r[f"val_sat_{key}_margin"] for r in history],
            ":",
            color=colour,
            label=f"{key} (margin)",
        )
    ax_rate.set_xlabel("epoch")
    ax_rate.set_ylabel("validation satisfaction rate")
    ax_rate.set_ylim(0, 1.02)
    ax_rate.legend(fontsize="small")
    with atomic_output(path, name="learning curves") as fh:
        fig.savefig(fh, format="png", dpi=110)
