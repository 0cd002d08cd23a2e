"""The torch forms of the behaviour-cloned policies, trained by :mod:`cbfinc.imitation.train`:
:class:`PolicyNet` (sIL, state observation; NumPy twin
:class:`~cbfinc.imitation.policy.NumpyPolicy`) and :class:`CloudPolicyNet` (oIL, point-cloud
observation; NumPy twin :class:`~cbfinc.imitation.cloud_policy.NumpyCloudPolicy`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from cbfinc._checks import bounds, count
from cbfinc.cbf.networks import DEFAULT_HIDDEN, joint_limits
from cbfinc.cbf.pointnet import PointNetEncoder
from cbfinc.cbf.pointnet_sizes import DEFAULT_CLOUD_SIZES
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

    # buffers (register_buffer): declared for the type checker, which sees Tensor | Module
    q_lower: torch.Tensor
    q_upper: torch.Tensor
    u_max: torch.Tensor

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


class CloudPolicyNet(PointNetEncoder):
    """u(q, q_goal, local) = u_max ⊙ tanh(head([(q − c)/r, (q_goal − c)/r, PointNet(local)])):
    the oIL policy, the oCBF-INF's per-link PointNet encoder
    (:class:`~cbfinc.cbf.pointnet.PointNetEncoder`, same widths by default) with a head of n
    outputs on both normalised configurations and the scene feature.

    Args:
        n_dof: joints n.
        n_links: link frames L.
        sizes: the PointNet's widths (``point_hidden``, ``link_hidden``, ``combine_hidden``,
            ``head_hidden``; default :data:`~cbfinc.cbf.pointnet_sizes.DEFAULT_CLOUD_SIZES`).
        q_lower, q_upper: (n,) joint limits [rad] (default ±1: no normalisation).
        u_max: (n,) velocity bounds [rad/s] (default 1), a buffer.
        seed: seeds the initialisation in a forked RNG (None: the global torch RNG).
    """

    u_max: torch.Tensor  # a buffer (register_buffer), declared for the type checker

    def __init__(self, n_dof: int, n_links: int, sizes: Mapping[str, Sequence[int]] | None = None,
                 *, q_lower: Any = None, q_upper: Any = None, u_max: Any = None,
                 seed: int | None = None) -> None:
        n_dof = count(n_dof, "n_dof")
        widths: dict[str, Any] = dict(sizes if sizes is not None else DEFAULT_CLOUD_SIZES)
        super().__init__(n_dof, n_links, head_inputs=2 * n_dof, head_outputs=n_dof,
                         q_lower=q_lower, q_upper=q_upper, seed=seed, **widths)
        bound = np.ones(n_dof) if u_max is None else bounds(u_max, "u_max", n_dof)
        self.register_buffer("u_max", torch.as_tensor(bound, dtype=torch.float32))

    def normalised(self, q: torch.Tensor, q_goal: torch.Tensor, local: torch.Tensor,
                   mask: torch.Tensor | None = None) -> torch.Tensor:
        """u / u_max for a batch: (B, n) q, q_goal [rad], (B, L, K, 6) link-frame points
        (p' [m], n'), optional (B, L, K) bool mask of real points."""
        self._check(q, local, mask)
        if q_goal.shape != q.shape:
            raise InvalidInputError(f"q_goal: must have shape {tuple(q.shape)}, got "
                                    f"{tuple(q_goal.shape)}")
        x = torch.cat((self.normalise_q(q), self.normalise_q(q_goal), self.encode(local, mask)),
                      dim=1)
        return torch.tanh(self.run_head(x))

    def forward(self, q: torch.Tensor, q_goal: torch.Tensor, local: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n) commands u [rad/s] (see :meth:`normalised` for the shapes)."""
        return self.u_max * self.normalised(q, q_goal, local, mask)
