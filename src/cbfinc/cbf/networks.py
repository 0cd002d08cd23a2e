"""The state-based CBF network of the paper (sCBF-INF): an MLP on [q, d]."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from cbfinc.errors import InvalidInputError

DEFAULT_HIDDEN = (48, 48, 48)


def _limits(value: Sequence[float] | np.ndarray | None, default: float, name: str, n: int):
    if value is None:
        return np.full(n, default, dtype=np.float64)
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n,):
        raise InvalidInputError(f"{name}: must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name}: must be finite joint limits [rad], got {arr.tolist()}")
    return arr


def joint_limits(q_lower: Sequence[float] | np.ndarray | None,
                 q_upper: Sequence[float] | np.ndarray | None, n: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The (n,) joint limits [rad] a network normalises q with (default ±1: no normalisation);
    finite, upper above lower joint by joint."""
    lower = _limits(q_lower, -1.0, "q_lower", n)
    upper = _limits(q_upper, 1.0, "q_upper", n)
    if not np.all(upper > lower):
        raise InvalidInputError(
            f"q_upper: must exceed q_lower joint by joint, got {upper.tolist()} vs "
            f"{lower.tolist()}"
        )
    return lower, upper


class StateCbfNet(nn.Module):
    """h(q, d): (n+1) → hidden… → 1 ReLU MLP; h < 0 is safe, h > 0 unsafe.

    Input normalisation: q is mapped to ``(q − centre) / half_range`` with the centre and half
    range of the joint limits, so every joint enters in [-1, 1] whatever its range (a Panda's
    j4 spans [-3.07, -0.07] rad, j2 ±1.76 rad). Without it the first layer's default
    initialisation would see off-centre, differently scaled inputs, putting most ReLU kinks
    outside the data and slowing training; folding the affine map into the first layer keeps
    inference cost unchanged (see :class:`~cbfinc.cbf.numpy_mlp.NumpyStateCbf`). The distance d
    [m] is already of order one over the workspace and enters unscaled. The limits are stored
    as buffers, so they travel with the state dict.

    Args:
        n_dof: number of joints n.
        hidden: widths of the hidden layers (the paper: three of 48).
        q_lower, q_upper: (n,) joint limits [rad]; default ±1 (no normalisation).

    Linear layers are ``linears.0`` … ``linears.L`` in the state dict, with ReLU between them.
    """

    # buffers (register_buffer): declared for the type checker, which sees Tensor | Module
    q_lower: torch.Tensor
    q_upper: torch.Tensor

    def __init__(
        self,
        n_dof: int,
        hidden: Sequence[int] = DEFAULT_HIDDEN,
        *,
        q_lower: Sequence[float] | np.ndarray | None = None,
        q_upper: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(n_dof, int) or isinstance(n_dof, bool) or n_dof < 1:
            raise InvalidInputError(f"n_dof: must be an integer >= 1, got {n_dof!r}")
        hidden = tuple(hidden)
        if not hidden or not all(
            isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in hidden
        ):
            raise InvalidInputError(f"hidden: must be layer widths >= 1, got {hidden!r}")
        lower, upper = joint_limits(q_lower, q_upper, n_dof)
        self.n_dof = n_dof
        self.hidden = hidden
        self.register_buffer("q_lower", torch.as_tensor(lower, dtype=torch.float32))
        self.register_buffer("q_upper", torch.as_tensor(upper, dtype=torch.float32))
        widths = (n_dof + 1, *hidden, 1)
        self.linears = nn.ModuleList(
            nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:], strict=True)
        )

    def forward(self, q: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        """h for a batch.

        Args:
            q: (B, n) configurations [rad].
            d: (B, 1) or (B,) signed distances [m].
        Returns:
            (B,) barrier values h.
        """
        if q.ndim != 2 or q.shape[1] != self.n_dof:
            raise InvalidInputError(f"q: must have shape (B, {self.n_dof}), got {tuple(q.shape)}")
        if d.ndim == 1:
            d = d.unsqueeze(1)
        if d.shape != (q.shape[0], 1):
            raise InvalidInputError(f"d: must have shape ({q.shape[0]}, 1), got {tuple(d.shape)}")
        centre = 0.5 * (self.q_upper + self.q_lower)
        half_range = 0.5 * (self.q_upper - self.q_lower)
        x = torch.cat(((q - centre) / half_range, d), dim=1)
        for layer in self.linears[:-1]:
            x = torch.relu(layer(x))
        return self.linears[-1](x).squeeze(1)
