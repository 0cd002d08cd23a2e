"""Training batches: the samples of a dataset as tensors, one class per observation kind.

Every batch has ``q`` (B, n), ``label`` (B,), ``len()``, ``take(index)`` and
``barrier_and_lie(net, lie_mode, create_graph=...)`` → h (B,), dh/dq (B, n): the loss
(:mod:`cbfinc.cbf.loss`) needs nothing else, so it is the same for every observation.

* :class:`CbfBatch` (sCBF-INF): d and ∂d/∂q per sample; dh/dq = ∂h/∂q + ∂h/∂d · ∂d/∂q
  (``"exact"``) or the paper's one-sided difference from ``obs_perturbed`` (``"numeric"``).
* :class:`CloudBatch` (oCBF-INF): every link's cloud in its frame and the LOCAL joint Jacobians;
  dh/dq = ∂h/∂q + pullback(∂h/∂features) (:func:`cbfinc.cbf.pointnet.pullback`), exact only:
  the numeric difference would need the clouds at n perturbed configurations per sample, and it
  is offered where it is cheap, in the planner's barrier.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from cbfinc.cbf.dataset import CbfDataset
from cbfinc.errors import InvalidInputError

LIE_MODES = ("exact", "numeric")


class TrainingBatch(Protocol):
    """What the loss consumes (module docstring)."""

    @property
    def q(self) -> torch.Tensor: ...  # read-only: the batches are frozen dataclasses

    @property
    def label(self) -> torch.Tensor: ...

    def __len__(self) -> int: ...

    def take(self, index: torch.Tensor) -> TrainingBatch: ...

    def barrier_and_lie(self, net: Any, lie_mode: str, *, create_graph: bool
                        ) -> tuple[torch.Tensor, torch.Tensor]: ...


def _value_and_gradients(net: Any, q: torch.Tensor, x: torch.Tensor, create_graph: bool
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """h = net(q, x) (B,) and its gradients ∂h/∂q (B, n) and ∂h/∂x (x's shape) by autograd,
    through which the loss back-propagates where ``create_graph`` (else all three detached)."""
    with torch.enable_grad():
        q = q.detach().requires_grad_(True)
        x = x.detach().requires_grad_(True)
        h = net(q, x)
        dh_dq, dh_dx = torch.autograd.grad(h.sum(), (q, x), create_graph=create_graph)
    if not create_graph:
        h, dh_dq, dh_dx = h.detach(), dh_dq.detach(), dh_dx.detach()
    return h, dh_dq, dh_dx


@dataclass(frozen=True)
class CbfBatch:
    """Tensors of a set of samples, as the loss consumes them.

    Attributes:
        q: (B, n) configurations [rad].
        d: (B, 1) signed distances [m].
        d_grad: (B, n) ∂d/∂q [m/rad].
        label: (B,) int64 labels (SAFE, UNSAFE, BOUNDARY).
        d_perturbed: (B, n) d(q + δ e_i) [m], or None.
        fd_step: δ [rad], or None.
    """

    q: torch.Tensor
    d: torch.Tensor
    d_grad: torch.Tensor
    label: torch.Tensor
    d_perturbed: torch.Tensor | None = None
    fd_step: float | None = None

    @classmethod
    def from_dataset(cls, data: CbfDataset, dtype: torch.dtype = torch.float32) -> CbfBatch:
        """All samples of ``data`` as tensors of ``dtype`` (labels as int64)."""

        def tensor(a: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(np.asarray(a), dtype=dtype)

        return cls(
            q=tensor(data.q),
            d=tensor(data.obs),
            d_grad=tensor(data.obs_grad),
            label=torch.as_tensor(data.label.astype(np.int64)),
            d_perturbed=None if data.obs_perturbed is None else tensor(data.obs_perturbed),
            fd_step=data.fd_step,
        )

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def barrier_and_lie(self, net: Any, lie_mode: str, *, create_graph: bool
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """h (B,) and dh/dq (B, n) of ``net(q, d)``: exact chain rule or the paper's difference."""
        if lie_mode == "exact":
            h, dh_dq, dh_dd = _value_and_gradients(net, self.q, self.d, create_graph)
            return h, dh_dq + dh_dd * self.d_grad
        if self.d_perturbed is None or self.fd_step is None:
            raise InvalidInputError(
                "lie_mode: 'numeric' needs the dataset array 'obs_perturbed' and meta 'fd_step'"
            )
        b, n = self.q.shape
        step = self.fd_step
        h = net(self.q, self.d)
        q_pert = self.q.unsqueeze(1) + step * torch.eye(n, dtype=self.q.dtype)  # (B, n, n)
        h_pert = net(q_pert.reshape(b * n, n), self.d_perturbed.reshape(b * n, 1)).reshape(b, n)
        dh_dq = (h_pert - h.unsqueeze(1)) / step
        if not create_graph:
            h, dh_dq = h.detach(), dh_dq.detach()
        return h, dh_dq

    def take(self, index: torch.Tensor) -> CbfBatch:
        """The samples at ``index`` ((k,) int64 tensor)."""
        return CbfBatch(
            q=self.q[index],
            d=self.d[index],
            d_grad=self.d_grad[index],
            label=self.label[index],
            d_perturbed=None if self.d_perturbed is None else self.d_perturbed[index],
            fd_step=self.fd_step,
        )


@dataclass(frozen=True)
class CloudBatch:
    """Point-cloud samples as tensors (float32; rebuilt from scene and q by ``CloudInputs``).

    Attributes:
        q: (B, n) configurations [rad].
        features: (B, L, M, 6) every link's points (p' [m], n') in its frame.
        jacobians: (B, L, 6, n) LOCAL joint Jacobians [v; ω] of the link frames.
        label: (B,) int64 labels.
        floor_slot: whether the last point of every link is the floor point.
        teacher: a state barrier's targets at the same samples (training only:
            :mod:`cbfinc.cbf.teacher`), or None.
    """

    q: torch.Tensor
    features: torch.Tensor
    jacobians: torch.Tensor
    label: torch.Tensor
    floor_slot: bool
    teacher: Any = None

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def take(self, index: torch.Tensor) -> CloudBatch:
        """The samples at ``index`` ((k,) int64 tensor)."""
        return CloudBatch(q=self.q[index], features=self.features[index],
                          jacobians=self.jacobians[index], label=self.label[index],
                          floor_slot=self.floor_slot,
                          teacher=None if self.teacher is None else self.teacher.take(index))

    def barrier_and_lie(self, net: Any, lie_mode: str, *, create_graph: bool
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """h (B,) and the exact dh/dq (B, n) of ``net(q, features)``."""
        from cbfinc.cbf.pointnet import pullback

        if lie_mode != "exact":
            raise InvalidInputError(
                f"lie_mode: must be 'exact' to train a point-cloud barrier, got {lie_mode!r} "
                "(the numeric difference is offered by the planner's barrier)"
            )
        h, dh_dq, dh_df = _value_and_gradients(net, self.q, self.features, create_graph)
        return h, dh_dq + pullback(self.features, dh_df, self.jacobians, self.floor_slot)
