"""Privileged supervision of a point-cloud barrier: distillation from a state barrier.

When the training data is made the exact geometry is known: every sample records the signed
distance d(q) of the robot to its scene and ∂d/∂q (:class:`~cbfinc.cbf.dataset.CbfDataset`,
from :class:`~cbfinc.geometry.world.CollisionWorld`). A trained state barrier (sCBF-INF) turns
them into a barrier value h_T = h_s(q, d(q)) and its total derivative
dh_T/dq = ∂h_s/∂q + ∂h_s/∂d · ∂d/∂q. The point-cloud barrier (which sees the scene only through
its cloud, at run time as at training time) is then trained on the paper's three-term loss plus

    β_v · mean (h − h_T)²  +  β_g · mean |dh/dq − dh_T/dq|² / (1 + |dh_T/dq|²),

the gradient term relative to the teacher's gradient so that the steep samples near the
obstacles do not dominate it. The teacher is used only while training: the checkpoint holds
the point-cloud network alone, read and run like any oCBF-INF model.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cbfinc.cbf.batches import CbfBatch
from cbfinc.cbf.dataset import CbfDataset
from cbfinc.errors import InvalidInputError


@dataclass(frozen=True)
class TeacherTargets:
    """A teacher's value and gradient at a set of samples.

    Attributes:
        h: (B,) the teacher's barrier value h_T.
        grad: (B, n) its total derivative dh_T/dq [1/rad].
    """

    h: torch.Tensor
    grad: torch.Tensor

    def take(self, index: torch.Tensor) -> TeacherTargets:
        """The targets at ``index`` ((k,) int64 tensor)."""
        return TeacherTargets(h=self.h[index], grad=self.grad[index])


def teacher_targets(data: CbfDataset, teacher: torch.nn.Module, *, chunk_size: int = 8192
                    ) -> TeacherTargets:
    """The state barrier ``teacher``'s h and exact dh/dq at every sample of ``data``.

    Args:
        data: samples with their exact signed distance ``obs`` (N, 1) [m] and ``obs_grad``
            (N, n) [m/rad].
        teacher: a state network ``teacher(q (B, n), d (B, 1)) -> (B,)`` (an sCBF-INF
            checkpoint's ``torch_model``).
    Returns:
        float32 targets, detached.
    """
    if data.obs.shape[1] != 1:
        raise InvalidInputError(f"data: must hold the signed distance (obs of width 1), got "
                                f"width {data.obs.shape[1]}")
    batch = CbfBatch.from_dataset(data)
    hs, gs = [], []
    for start in range(0, len(batch), chunk_size):
        index = torch.arange(start, min(start + chunk_size, len(batch)))
        h, g = batch.take(index).barrier_and_lie(teacher, "exact", create_graph=False)
        hs.append(h)
        gs.append(g)
    h = torch.cat(hs) if hs else torch.zeros(0)
    grad = torch.cat(gs) if gs else torch.zeros((0, data.n_dof))
    if not (torch.isfinite(h).all() and torch.isfinite(grad).all()):
        raise InvalidInputError("teacher: gave non-finite values on the data")
    return TeacherTargets(h=h.float(), grad=grad.float())


def teacher_term(h: torch.Tensor, dh_dq: torch.Tensor, targets: TeacherTargets,
                 weights: tuple[float, float]) -> torch.Tensor:
    """β_v · mean (h − h_T)² + β_g · mean |dh/dq − dh_T/dq|² / (1 + |dh_T/dq|²) (module
    docstring); h (B,), dh/dq (B, n) of the student."""
    beta_v, beta_g = weights
    value = ((h - targets.h) ** 2).mean()
    rel = ((dh_dq - targets.grad) ** 2).sum(dim=1) / (1.0 + (targets.grad ** 2).sum(dim=1))
    return beta_v * value + beta_g * rel.mean()
