"""The CBF training loss (paper Eq. 2) and the satisfaction rates of the CBF conditions (Eq. 1).

Dynamics are q̇ = u with the box |u_i| ≤ u_max,i, so L_f h = 0 and L_g h = dh/dq, the total
derivative of h(q, d(q)). The infimum of L_g h · u over the box is reached at a vertex
(bang-bang, u_i = −u_max,i · sign(dh/dq_i)):

    inf_u L_g h · u = −Σ_i u_max,i |dh/dq_i|,

so the LP of the paper has this closed form. Training uses ``u_max_scale · u_max`` (the
authors' 0.5): a barrier that can be decreased with half the joint speed leaves the
controller room for its nominal task.

Two ways to get dh/dq (``CbfLossSettings.lie_mode``):

* ``"exact"`` (default): dh/dq = ∂h/∂q + ∂h/∂d · ∂d/∂q, with ∂h/∂q and ∂h/∂d by autograd
  through the network and ∂d/∂q the dataset's exact observation gradient ``obs_grad``.
* ``"numeric"`` (the paper's): [dh/dq]_i = (h(q + δ e_i, d(q + δ e_i)) − h(q, d)) / δ with the
  dataset's ``obs_perturbed`` and δ = ``fd_step``. It costs n extra forward passes per sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from cbfinc.cbf.batches import LIE_MODES, CbfBatch, TrainingBatch
from cbfinc.cbf.dataset import SAFE, UNSAFE, CbfDataset
from cbfinc.errors import InvalidInputError

__all__ = ["LIE_MODES", "CbfBatch", "CbfLossSettings", "LossTerms", "barrier_and_lie",
           "cbf_loss", "descent_value", "evaluate_cbf"]

# A barrier network: h = net(q (B, n), observation tensors) -> (B,).
BarrierNet = Callable[..., torch.Tensor]


def _is_real(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class CbfLossSettings:
    """Settings of the CBF loss (paper Eq. 2) and of the satisfaction rates.

    Attributes:
        margin: γ, classification margin on h (h ≤ −γ safe, h ≥ γ unsafe).
        eps: ε, descent margin (inf_u L_g h · u + α_h h ≤ −ε).
        alpha_h: α_h > 0, the class-K gain of the descent condition [1/s].
        weights: (α1, α2, α3) of the safe, unsafe and descent terms.
        u_max_scale: factor on the robot's velocity bounds for the descent condition.
        lie_mode: ``"exact"`` or ``"numeric"`` (see the module docstring).
        teacher_weights: (β_value, β_grad) of the distillation terms
            (:mod:`cbfinc.cbf.teacher`), used only on batches that carry a teacher's targets;
            (0, 0), the default, is the paper's loss.
    """

    margin: float = 0.1
    eps: float = 0.02
    alpha_h: float = 1.0
    weights: tuple[float, float, float] = (20.0, 20.0, 2.0)
    u_max_scale: float = 0.5
    lie_mode: str = "exact"
    teacher_weights: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("margin", "eps"):
            value = getattr(self, name)
            if not _is_real(value) or value < 0:
                raise InvalidInputError(f"{name}: must be a finite number >= 0, got {value!r}")
        for name in ("alpha_h", "u_max_scale"):
            value = getattr(self, name)
            if not _is_real(value) or value <= 0:
                raise InvalidInputError(f"{name}: must be a finite number > 0, got {value!r}")
        weights = tuple(self.weights) if isinstance(self.weights, Sequence) else ()
        if len(weights) != 3 or not all(_is_real(w) and w >= 0 for w in weights):
            raise InvalidInputError(
                f"weights: must be three finite numbers >= 0 (alpha1, alpha2, alpha3), "
                f"got {self.weights!r}"
            )
        object.__setattr__(self, "weights", tuple(float(w) for w in weights))
        teacher = (tuple(self.teacher_weights) if isinstance(self.teacher_weights, Sequence)
                   else ())
        if len(teacher) != 2 or not all(_is_real(w) and w >= 0 for w in teacher):
            raise InvalidInputError(
                f"teacher_weights: must be two finite numbers >= 0 (value, gradient), "
                f"got {self.teacher_weights!r}"
            )
        object.__setattr__(self, "teacher_weights", tuple(float(w) for w in teacher))
        if self.lie_mode not in LIE_MODES:
            raise InvalidInputError(
                f"lie_mode: must be one of {', '.join(LIE_MODES)}, got {self.lie_mode!r}"
            )


@dataclass(frozen=True)
class LossTerms:
    """The loss of a batch: ``total = safe + unsafe + descent``, each term already weighted.

    A batch that carries a teacher's targets, with ``teacher_weights`` not (0, 0), adds the
    distillation term: then ``total = safe + unsafe + descent + teacher``.

    Attributes (0-d tensors):
        total: the loss L of Eq. 2.
        safe: α1 / N_safe Σ_safe [γ + h]_+ (0 when the batch has no safe sample).
        unsafe: α2 / N_unsafe Σ_unsafe [γ − h]_+ (0 when it has no unsafe sample).
        descent: α3 / N Σ_all [ε + L_f h + inf_u L_g h · u + α_h h]_+.
        teacher: the distillation terms (:func:`cbfinc.cbf.teacher.teacher_term`).
    """

    total: torch.Tensor
    safe: torch.Tensor
    unsafe: torch.Tensor
    descent: torch.Tensor
    teacher: torch.Tensor | None = None


def check_u_max(u_max: Sequence[float] | np.ndarray | torch.Tensor, n_dof: int) -> np.ndarray:
    """``u_max`` as a validated (n,) float64 array of velocity bounds > 0 [rad/s]."""
    if isinstance(u_max, torch.Tensor):
        u_max = u_max.detach().cpu().numpy()
    try:
        arr = np.asarray(u_max, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"u_max: must be numbers, got {u_max!r}") from exc
    if arr.shape != (n_dof,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise InvalidInputError(
            f"u_max: must be ({n_dof},) finite velocity bounds > 0 [rad/s], got {arr.tolist()!r}"
        )
    return arr


def _u_box(u_max: Any, settings: CbfLossSettings, like: torch.Tensor) -> torch.Tensor:
    arr = check_u_max(u_max, like.shape[1])  # checks what it is
    return torch.as_tensor(settings.u_max_scale * arr, dtype=like.dtype)


def barrier_and_lie(
    net: BarrierNet, batch: TrainingBatch, lie_mode: str = "exact", *, create_graph: bool = True
) -> tuple[torch.Tensor, torch.Tensor]:
    """h and its total derivative dh/dq for a batch (the batch knows its observation).

    Args:
        net: the barrier network of the batch's observation kind.
        batch: the samples (:class:`~cbfinc.cbf.batches.CbfBatch`,
            :class:`~cbfinc.cbf.batches.CloudBatch`).
        lie_mode: ``"exact"`` or ``"numeric"`` (module docstring).
        create_graph: keep the graph of dh/dq so that a loss built on it can be
            back-propagated to the network weights (training); False for evaluation.
    Returns:
        h (B,) and dh/dq (B, n) [1/rad].
    """
    if lie_mode not in LIE_MODES:
        raise InvalidInputError(
            f"lie_mode: must be one of {', '.join(LIE_MODES)}, got {lie_mode!r}"
        )
    return batch.barrier_and_lie(net, lie_mode, create_graph=create_graph)


def descent_value(h: torch.Tensor, dh_dq: torch.Tensor, u_box: torch.Tensor, alpha_h: float):
    """L_f h + inf_u L_g h · u + α_h h = −Σ_i u_box,i |dh/dq_i| + α_h h, shape (B,).

    ``u_box`` (n,) is the half-width of the control box actually used [rad/s].
    """
    return alpha_h * h - (dh_dq.abs() * u_box).sum(dim=1)


def cbf_loss(
    net: BarrierNet,
    batch: CbfBatch,
    u_max: Sequence[float] | np.ndarray | torch.Tensor,
    settings: CbfLossSettings | None = None,
    *,
    create_graph: bool = True,
) -> LossTerms:
    """The loss of paper Eq. 2 on ``batch``.

    Args:
        net: the barrier network, ``net(q (B, n), d (B, 1)) -> (B,)``.
        batch: the samples.
        u_max: (n,) the robot's velocity bounds [rad/s]; the descent term uses
            ``settings.u_max_scale · u_max``.
        settings: margins, weights and Lie-derivative mode (defaults: the paper's).
        create_graph: False when only the value is needed (validation).
    Returns:
        The weighted terms and their sum.
    """
    settings = CbfLossSettings() if settings is None else settings
    if len(batch) == 0:
        raise InvalidInputError(
            "batch: must hold at least one sample (the loss of an empty batch is undefined), got 0"
        )
    u_box = _u_box(u_max, settings, batch.q)
    h, dh_dq = barrier_and_lie(net, batch, settings.lie_mode, create_graph=create_graph)
    return _terms(h, descent_value(h, dh_dq, u_box, settings.alpha_h), batch.label, settings,
                  _teacher(h, dh_dq, batch, settings))


def _teacher(h: torch.Tensor, dh_dq: torch.Tensor, batch: Any, settings: CbfLossSettings
             ) -> torch.Tensor | None:
    """The distillation term of a batch that carries a teacher's targets, else None."""
    targets = getattr(batch, "teacher", None)
    if targets is None or not any(settings.teacher_weights):
        return None
    from cbfinc.cbf.teacher import teacher_term

    return teacher_term(h, dh_dq, targets, settings.teacher_weights)


def _terms(
    h: torch.Tensor, descent: torch.Tensor, label: torch.Tensor, settings: CbfLossSettings,
    teacher: torch.Tensor | None = None,
) -> LossTerms:
    """The weighted loss terms from h (B,) and D = inf_u L_g h · u + α_h h (B,)."""
    a1, a2, a3 = settings.weights
    safe = label == SAFE
    unsafe = label == UNSAFE
    zero = h.new_zeros(())
    # An absent class contributes nothing instead of 0/0: small batches may miss a class.
    safe_term = a1 * torch.relu(settings.margin + h[safe]).mean() if safe.any() else zero
    unsafe_term = a2 * torch.relu(settings.margin - h[unsafe]).mean() if unsafe.any() else zero
    descent_term = a3 * torch.relu(settings.eps + descent).mean()
    total = safe_term + unsafe_term + descent_term
    return LossTerms(
        total=total if teacher is None else total + teacher,
        safe=safe_term,
        unsafe=unsafe_term,
        descent=descent_term,
        teacher=teacher,
    )


SATISFACTION_KEYS = (
    "safe",
    "unsafe",
    "descent",
    "safe_margin",
    "unsafe_margin",
    "descent_margin",
)


def evaluate_cbf(
    net: BarrierNet,
    data: CbfDataset | CbfBatch,
    u_max: Sequence[float] | np.ndarray | torch.Tensor,
    settings: CbfLossSettings | None = None,
    *,
    chunk_size: int = 8192,
) -> tuple[LossTerms, dict[str, float]]:
    """The loss (detached) and the satisfaction rates of ``data`` from one pass of the network.

    The loss equals ``cbf_loss(..., create_graph=False)``; validation needs both, and h and
    dh/dq are computed once for them. The rates are the empirical satisfaction of the CBF
    conditions (paper Eq. 1, Fig. 4 right):

    With D(q) = inf_u L_g h · u + α_h h = −Σ_i u_box,i |dh/dq_i| + α_h h (L_f h = 0) and
    u_box = ``settings.u_max_scale · u_max`` (the box the network was trained for):

    * ``safe``: fraction of SAFE samples with h ≤ 0;
    * ``unsafe``: fraction of UNSAFE samples with h > 0;
    * ``descent``: fraction of all samples with D ≤ 0;
    * ``safe_margin``: fraction of SAFE samples with h ≤ −γ;
    * ``unsafe_margin``: fraction of UNSAFE samples with h ≥ γ;
    * ``descent_margin``: fraction of all samples with D ≤ −ε.

    BOUNDARY samples enter only the descent rates. A rate over an empty class is NaN.
    dh/dq is computed with ``settings.lie_mode``.

    Args:
        net: the barrier network.
        data: the samples (a dataset or a batch of tensors).
        u_max: (n,) velocity bounds [rad/s] before scaling.
        settings: margins and mode (defaults: the paper's).
        chunk_size: samples per evaluation pass (bounds memory).
    Returns:
        (loss terms, the six rates in [0, 1] or NaN keyed as above).
    """
    settings = CbfLossSettings() if settings is None else settings
    batch = CbfBatch.from_dataset(data) if isinstance(data, CbfDataset) else data
    if len(batch) == 0:
        raise InvalidInputError("data: must hold at least one sample, got 0")
    if not (_is_real(chunk_size) and int(chunk_size) == chunk_size and chunk_size >= 1):
        raise InvalidInputError(f"chunk_size: must be an integer >= 1, got {chunk_size!r}")
    u_box = _u_box(u_max, settings, batch.q)
    hs, ds, gs = [], [], []
    for start in range(0, len(batch), int(chunk_size)):
        index = torch.arange(start, min(start + int(chunk_size), len(batch)))
        h, dh_dq = barrier_and_lie(net, batch.take(index), settings.lie_mode, create_graph=False)
        hs.append(h)
        gs.append(dh_dq)
        ds.append(descent_value(h, dh_dq, u_box, settings.alpha_h))
    h = torch.cat(hs)
    descent = torch.cat(ds)
    safe = batch.label == SAFE
    unsafe = batch.label == UNSAFE

    def rate(ok: torch.Tensor) -> float:
        return float(ok.double().mean()) if ok.numel() else math.nan

    rates = {
        "safe": rate(h[safe] <= 0),
        "unsafe": rate(h[unsafe] > 0),
        "descent": rate(descent <= 0),
        "safe_margin": rate(h[safe] <= -settings.margin),
        "unsafe_margin": rate(h[unsafe] >= settings.margin),
        "descent_margin": rate(descent <= -settings.eps),
    }
    return _terms(h, descent, batch.label, settings,
                  _teacher(h, torch.cat(gs), batch, settings)), rates
