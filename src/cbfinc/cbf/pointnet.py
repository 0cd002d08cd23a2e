"""The observation-based CBF network of the paper (oCBF-INF): a PointNet per robot link.

Input, per configuration: q (n,) [rad] and, for each of the L links, K points of the scene in
that link's frame, ``local[ℓ, k] = (p', n')`` with p' = Rᵀ(p − o) [m] and n' = Rᵀn (unit), where
(R, o) is the link's world pose. An optional boolean mask (L, K) marks real points (True) and
padding (False), for observations of fixed size such as a LiDAR's.

Architecture (every Linear but the last is followed by LeakyReLU with ``negative_slope``)::

    per point   [p', n', onehot(ℓ)] (6 + L) → point_hidden …  → C      (weights shared by links)
    per link    masked max over the K points → (C,);  empty link → learned ``empty_feature``
                → link_hidden … → F                                    (weights shared by links)
    combine     concatenate the L link features (L·F,) → combine_hidden … → feature (D,)
    head        [(q − centre)/half_range, feature] (n + D) → head_hidden … → 1 = h

Concatenation (not a sum or max) keeps which link sees what: the head must tell a point near the
hand from one near the base. The one-hot index is part of the first layer's input, as in the
paper; its columns act as a per-link bias, so the network never materialises the (L, K, 6 + L)
tensor. Max-pooling is over pre-activations and the activation is monotone, so pooling before or
after it is the same function (the NumPy copy uses this).

h < 0 is safe, h > 0 unsafe. The planner evaluates the same weights in NumPy
(:mod:`cbfinc.cbf.numpy_pointnet`); this module is the training-side model. Everything before the
head is :class:`PointNetEncoder`, which the oIL policy
(:class:`~cbfinc.imitation.network.CloudPolicyNet`) shares with a head of its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np
import torch
from torch import nn

from cbfinc import _checks
from cbfinc.cbf.networks import joint_limits
from cbfinc.cbf.pointnet_sizes import DEFAULT_CLOUD_SIZES
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_frames import POINT_FEATURES as POINT_DIM

#: Defaults: :data:`cbfinc.cbf.pointnet_sizes.DEFAULT_CLOUD_SIZES` (why these, there).
DEFAULT_POINT_HIDDEN = DEFAULT_CLOUD_SIZES["point_hidden"]
DEFAULT_LINK_HIDDEN = DEFAULT_CLOUD_SIZES["link_hidden"]
DEFAULT_COMBINE_HIDDEN = DEFAULT_CLOUD_SIZES["combine_hidden"]
DEFAULT_HEAD_HIDDEN = DEFAULT_CLOUD_SIZES["head_hidden"]
#: The authors' sizes (FACTS.md, "Networks and training"), for comparison.
AUTHORS_SIZES = {
    "point_hidden": (64, 128, 512),
    "link_hidden": (256, 64),
    "combine_hidden": (256, 32),
    "head_hidden": (48, 48, 48),
}


def _widths(value: Sequence[int], name: str) -> tuple[int, ...]:
    widths = tuple(value)
    if not widths or not all(_checks.is_integer(w) and w >= 1 for w in widths):
        raise InvalidInputError(f"{name}: must be one or more layer widths >= 1, got {widths!r}")
    return tuple(int(w) for w in widths)


def _mlp(widths: Sequence[int]) -> nn.ModuleList:
    return nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:], strict=True))


class PointNetEncoder(nn.Module):
    """The per-link PointNet with a head on [inputs, feature] (module docstring).

    The shared half of :class:`PointCloudCbfNet` (head: [normalised q, feature] → h) and of the
    oIL policy (:class:`~cbfinc.imitation.network.CloudPolicyNet`: [normalised q, normalised
    q_goal, feature] → u). The state dict keys are ``point.i``, ``link.i``, ``combine.i``,
    ``head.i``, ``empty_feature`` and the buffers ``q_lower``, ``q_upper``, ``negative_slope``.

    Args:
        n_dof: number of joints n.
        n_links: number of link frames L.
        head_inputs: inputs of the head besides the feature D.
        head_outputs: outputs of the head.
        point_hidden, link_hidden, combine_hidden, head_hidden, negative_slope, q_lower,
            q_upper, seed: as in :class:`PointCloudCbfNet`.
    """

    # buffers (register_buffer): declared for the type checker, which sees Tensor | Module
    q_lower: torch.Tensor
    q_upper: torch.Tensor
    negative_slope: torch.Tensor

    def __init__(
        self,
        n_dof: int,
        n_links: int,
        *,
        head_inputs: int,
        head_outputs: int,
        point_hidden: Sequence[int] = DEFAULT_POINT_HIDDEN,
        link_hidden: Sequence[int] = DEFAULT_LINK_HIDDEN,
        combine_hidden: Sequence[int] = DEFAULT_COMBINE_HIDDEN,
        head_hidden: Sequence[int] = DEFAULT_HEAD_HIDDEN,
        negative_slope: float = 0.1,
        q_lower: Sequence[float] | np.ndarray | None = None,
        q_upper: Sequence[float] | np.ndarray | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__()
        n_dof = _checks.count(n_dof, "n_dof")
        n_links = _checks.count(n_links, "n_links")
        sizes = {
            "point_hidden": _widths(point_hidden, "point_hidden"),
            "link_hidden": _widths(link_hidden, "link_hidden"),
            "combine_hidden": _widths(combine_hidden, "combine_hidden"),
            "head_hidden": _widths(head_hidden, "head_hidden"),
        }
        slope = _checks.in_range(negative_slope, "negative_slope", 0.0, 1.0, low_open=True)
        lower, upper = joint_limits(q_lower, q_upper, n_dof)
        if seed is not None:
            seed = _checks.seed(seed)
        self.n_dof = n_dof
        self.n_links = n_links
        self.sizes = sizes
        self.register_buffer("q_lower", torch.as_tensor(lower, dtype=torch.float32))
        self.register_buffer("q_upper", torch.as_tensor(upper, dtype=torch.float32))
        self.register_buffer("negative_slope", torch.tensor(slope, dtype=torch.float32))
        with torch.random.fork_rng(devices=[], enabled=seed is not None):
            if seed is not None:
                torch.manual_seed(seed)
            ph, lh = sizes["point_hidden"], sizes["link_hidden"]
            ch, hh = sizes["combine_hidden"], sizes["head_hidden"]
            self.point = _mlp((POINT_DIM + n_links, *ph))
            self.link = _mlp((ph[-1], *lh))
            self.combine = _mlp((n_links * lh[-1], *ch))
            self.head = _mlp((head_inputs + ch[-1], *hh, head_outputs))
        self.empty_feature = nn.Parameter(torch.zeros(ph[-1]))

    def _act(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.leaky_relu(x, float(self.negative_slope))

    def _check(self, q: torch.Tensor, local: torch.Tensor,
               mask: torch.Tensor | None) -> None:
        n, L = self.n_dof, self.n_links
        if q.ndim != 2 or q.shape[1] != n:
            raise InvalidInputError(f"q: must have shape (B, {n}), got {tuple(q.shape)}")
        B = q.shape[0]
        if local.ndim != 4 or local.shape[:2] != (B, L) or local.shape[3] != POINT_DIM \
                or local.shape[2] < 1:
            raise InvalidInputError(
                f"local: must have shape ({B}, {L}, K, {POINT_DIM}) with K >= 1, got "
                f"{tuple(local.shape)}"
            )
        if mask is not None and (mask.dtype != torch.bool or mask.shape != local.shape[:3]):
            raise InvalidInputError(
                f"mask: must be a bool tensor of shape {tuple(local.shape[:3])}, got "
                f"{mask.dtype} {tuple(mask.shape)}"
            )

    def normalise_q(self, q: torch.Tensor) -> torch.Tensor:
        """(B, n) configurations [rad] mapped to [-1, 1] by the joint limits."""
        centre = 0.5 * (self.q_upper + self.q_lower)
        half_range = 0.5 * (self.q_upper - self.q_lower)
        return (q - centre.to(q.dtype)) / half_range.to(q.dtype)

    def encode(self, local: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """(B, D) scene features of (B, L, K, 6) link-frame points (``mask`` as in
        :meth:`PointCloudCbfNet.forward`); the caller checks the shapes."""
        first = cast(nn.Linear, self.point[0])  # a ModuleList item types as Module
        w_geo = first.weight[:, :POINT_DIM]
        # The one-hot columns of the first layer plus its bias: one bias row per link (L, H1).
        link_bias = first.weight[:, POINT_DIM:].T + first.bias
        z = local @ w_geo.T + link_bias[None, :, None, :]
        for layer in self.point[1:]:
            z = layer(self._act(z))
        # z: (B, L, K, C) pre-activations of the last per-point layer
        if mask is not None:
            z = z.masked_fill(~mask[..., None], float("-inf"))
        pooled = self._act(z.max(dim=2).values)  # max routes gradient to one point per channel
        if mask is not None:
            empty = ~mask.any(dim=2)  # (B, L)
            pooled = torch.where(empty[..., None], self.empty_feature.to(pooled.dtype), pooled)
        x = pooled
        for layer in self.link:
            x = self._act(layer(x))
        x = x.flatten(1)  # concatenation over links, link-major
        for layer in self.combine:
            x = self._act(layer(x))
        return x

    def run_head(self, x: torch.Tensor) -> torch.Tensor:
        """The head's output (B, head_outputs), linear, on its (B, head_inputs + D) input."""
        for layer in self.head[:-1]:
            x = self._act(layer(x))
        return self.head[-1](x)


class PointCloudCbfNet(PointNetEncoder):
    """h(q, local): the oCBF-INF PointNet barrier (module docstring for the architecture).

    Args:
        n_dof: number of joints n.
        n_links: number of link frames L (every revolute joint's link: 7 Panda, 4 Magician).
        point_hidden: widths of the shared per-point MLP; the last is the pooled channel count C.
        link_hidden: widths of the shared per-link MLP; the last is the link feature F.
        combine_hidden: widths of the MLP on the concatenated link features; the last is D.
        head_hidden: hidden widths of the head on [normalised q, feature].
        negative_slope: LeakyReLU slope (> 0 keeps every unit's gradient alive, which the
            descent term of the loss and the QP both need).
        q_lower, q_upper: (n,) joint limits [rad] for the q normalisation; default ±1.
        seed: if an int, the weights are initialised from ``torch.manual_seed(seed)`` inside a
            forked RNG (the global torch RNG is untouched); None uses the global RNG.

    State dict: ``point.i``, ``link.i``, ``combine.i``, ``head.i`` (``.weight`` (out, in),
    ``.bias`` (out,)), ``empty_feature`` (C,), and buffers ``q_lower``, ``q_upper`` (n,),
    ``negative_slope`` () — everything :class:`~cbfinc.cbf.numpy_pointnet.NumpyPointCloudCbf`
    needs. ``empty_feature`` starts at 0 and is learned only from data with empty links.
    """

    def __init__(
        self,
        n_dof: int,
        n_links: int,
        *,
        point_hidden: Sequence[int] = DEFAULT_POINT_HIDDEN,
        link_hidden: Sequence[int] = DEFAULT_LINK_HIDDEN,
        combine_hidden: Sequence[int] = DEFAULT_COMBINE_HIDDEN,
        head_hidden: Sequence[int] = DEFAULT_HEAD_HIDDEN,
        negative_slope: float = 0.1,
        q_lower: Sequence[float] | np.ndarray | None = None,
        q_upper: Sequence[float] | np.ndarray | None = None,
        seed: int | None = None,
    ) -> None:
        n_dof = _checks.count(n_dof, "n_dof")
        super().__init__(n_dof, n_links, head_inputs=n_dof, head_outputs=1,
                         point_hidden=point_hidden, link_hidden=link_hidden,
                         combine_hidden=combine_hidden, head_hidden=head_hidden,
                         negative_slope=negative_slope, q_lower=q_lower, q_upper=q_upper,
                         seed=seed)

    def forward(self, q: torch.Tensor, local: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """h for a batch.

        Args:
            q: (B, n) configurations [rad].
            local: (B, L, K, 6) points (p' [m], n') in each link's frame.
            mask: optional (B, L, K) bool, True for real points, False for padding. A link
                with no real point gets ``empty_feature`` as its pooled feature (finite, and no
                gradient flows to its points).
        Returns:
            (B,) barrier values h.
        """
        self._check(q, local, mask)
        x = torch.cat((self.normalise_q(q), self.encode(local, mask)), dim=1)
        return self.run_head(x).squeeze(1)

    def value_and_grads(
        self, q: torch.Tensor, local: torch.Tensor, mask: torch.Tensor | None = None, *,
        create_graph: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """h with its partial derivatives, by autograd.

        Args:
            q, local, mask: as in :meth:`forward`.
            create_graph: keep the graph of the gradients (training on a loss that contains
                them, e.g. the descent term through :func:`pullback`).
        Returns:
            (h (B,), ∂h/∂q (B, n) [1/rad] at fixed ``local``, ∂h/∂local (B, L, K, 6)).
            Masked points get zero gradient; at a tie in the max-pool the gradient goes to one
            of the tied points.
        """
        with torch.enable_grad():
            if not q.requires_grad:
                q = q.detach().requires_grad_(True)
            if not local.requires_grad:
                local = local.detach().requires_grad_(True)
            h = self.forward(q, local, mask)
            # Samples are independent, so the gradient of the sum is each sample's gradient.
            dq, dlocal = torch.autograd.grad(h.sum(), (q, local), create_graph=create_graph)
        return h, dq, dlocal


def pullback(features: torch.Tensor, grad: torch.Tensor, jacobians: torch.Tensor,
             floor_slot: bool) -> torch.Tensor:
    """(B, n) ∂h/∂q through the link-frame transforms, batched and differentiable.

    The torch twin of :meth:`cbfinc.geometry.link_frames.LinkClouds.pullback` (same formula: cloud
    points fixed in the world, the floor point, when ``floor_slot``, the last of every link,
    sliding with the link): with g = ∂h/∂features,

        dh/dq = −Σ_ℓ [a_ℓ; b_ℓ]ᵀ J_ℓ,   a_ℓ = Σ_k g_p,k  (floor: n'(n'·g_p)),
                                        b_ℓ = Σ_k (p'_k × g_p,k + n'_k × g_n,k).

    Args:
        features: (B, L, M, 6) points (p' [m], n') in link frames.
        grad: (B, L, M, 6) ∂h/∂features.
        jacobians: (B, L, 6, n) LOCAL joint Jacobians [v; ω] of the link frames.
        floor_slot: whether the last point of every link is the floor point.
    Returns:
        (B, n) [1/rad]; add the direct ∂h/∂q for the total derivative.
    """
    p, nrm = features[..., :3], features[..., 3:]
    gp, gn = grad[..., :3], grad[..., 3:]
    torque = (torch.linalg.cross(p, gp, dim=-1) + torch.linalg.cross(nrm, gn, dim=-1)).sum(dim=2)
    if floor_slot:
        nf, gf = nrm[:, :, -1], gp[:, :, -1]
        force = gp[:, :, :-1].sum(dim=2) + nf * (nf * gf).sum(dim=-1, keepdim=True)
    else:
        force = gp.sum(dim=2)
    wrench = torch.cat((force, torque), dim=-1)  # (B, L, 6)
    return -torch.einsum("bli,blij->bj", wrench, jacobians)
