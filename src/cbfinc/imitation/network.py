"""The torch form of the sIL policy (:class:`PolicyNet`), trained by :mod:`cbfinc.imitation.train`;
:class:`~cbfinc.imitation.policy.NumpyPolicy` evaluates the same weights without torch."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from cbfinc._checks import bounds, count
from cbfinc.cbf.networks import DEFAULT_HIDDEN, joint_limits
from cbfinc.errors import InvalidInputError


class PolicyNet(nn.Module):
    """u(q, q_goal, d, ∂d/∂q) = u_max ⊙ tanh(MLP(x)), x the normalised observation
    (see :mod:`cbfinc.imitation.policy`): (3n + 1) → hidden… → n, ReLU between.

    Args:
        n_dof: joints n.
        hidden: hidden widths (default: the sCBF-INF's three of 48).
        q_lower, q_upper: (n,) joint limits [rad] (default ±1: no normalisation).
        u_max: (n,) velocity bounds [rad/s] (default 1).

    Linear layers are ``linears.0`` … ``linears.L``; ``q_lower``, ``q_upper``, ``u_max`` are
    buffers.
    """

    def __init__(self, n_dof: int, hidden: Sequence[int] = DEFAULT_HIDDEN, *,
                 q_lower: Any = None, q_upper: Any = None, u_max: Any = None) -> None:
        super().__init__()
        count(n_dof, "n_dof")
        hidden = tuple(hidden)
        if not hidden or not all(isinstance(w, int) and not isinstance(w, bool) and w >= 1
                                 for w in hidden):
            raise InvalidInputError(f"hidden: must be layer widths >= 1, got {hidden!r}")
        lower, upper = joint_limits(q_lower, q_upper, n_dof)
        bound = np.ones(n_dof) if u_max is None else bounds(u_max, "u_max", n_dof)
        self.n_dof, self.hidden = n_dof, hidden
        self.register_buffer("q_lower", torch.as_tensor(lower, dtype=torch.float32))
        self.register_buffer("q_upper", torch.as_tensor(upper, dtype=torch.float32))
        self.register_buffer("u_max", torch.as_tensor(bound, dtype=torch.float32))
        widths = (3 * n_dof + 1, *hidden, n_dof)
        self.linears = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:],
                                                                     strict=True))

    def normalised(self, q: torch.Tensor, q_goal: torch.Tensor, d: torch.Tensor,
                   d_grad: torch.Tensor) -> torch.Tensor:
        """u / u_max for a batch: (B, n) q, q_goal [rad], (B,) d [m], (B, n) ∂d/∂q [m/rad]."""
        n = self.n_dof
        if q.ndim != 2 or q.shape[1] != n or q_goal.shape != q.shape \
                or d_grad.shape != q.shape or d.shape != (q.shape[0],):
            raise InvalidInputError(f"q, q_goal, d_grad: must have shape (B, {n}) and d (B,), "
                                    f"got {tuple(q.shape)}, {tuple(q_goal.shape)}, "
                                    f"{tuple(d_grad.shape)}, {tuple(d.shape)}")
        centre = 0.5 * (self.q_upper + self.q_lower)
        half = 0.5 * (self.q_upper - self.q_lower)
        x = torch.cat(((q - centre) / half, (q_goal - centre) / half, d[:, None], d_grad), 1)
        for layer in self.linears[:-1]:
            x = torch.relu(layer(x))
        return torch.tanh(self.linears[-1](x))

    def forward(self, q: torch.Tensor, q_goal: torch.Tensor, d: torch.Tensor,
                d_grad: torch.Tensor) -> torch.Tensor:
        """(B, n) commands u [rad/s] (see :meth:`normalised` for the shapes)."""
        return self.u_max * self.normalised(q, q_goal, d, d_grad)
