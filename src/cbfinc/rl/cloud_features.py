"""The oRL networks in stable-baselines3: a features extractor running the oCBF/oIL PointNet
encoder on the clouds of :class:`~cbfinc.rl.cloud_env.CloudReachEnv`, and the export of the
trained actor to the ``cbfinc.orlactor`` state dict (:mod:`cbfinc.rl.cloud_actor`).

DDPG's actor is [state (3n), PointNet feature (D)] → mu (48-48-48, LeakyReLU 0.1, tanh): the
extractor's encoder plus mu are exactly a :class:`~cbfinc.cbf.pointnet.PointNetEncoder` with
head = mu, so the export renames mu's Linear layers ``head.i``. The critic has its own
extractor (sb3's default for DDPG: no shared features) and a 256-256 MLP on [features, a].
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from cbfinc.cbf.pointnet import PointNetEncoder

#: LeakyReLU slope of the PointNet and of the actor/critic MLPs (the oCBF's and oIL's).
NEGATIVE_SLOPE = 0.1


class HeadActivation(nn.LeakyReLU):
    """LeakyReLU(0.1), the activation of the PointNet, for sb3's ``activation_fn``."""

    def __init__(self) -> None:
        super().__init__(NEGATIVE_SLOPE)


class CloudFeaturesExtractor(BaseFeaturesExtractor):
    """[state (B, 3n), PointNet(clouds) (B, D)] of (B, 3n + L·M·6) observations.

    Args:
        observation_space: the environment's Box.
        n_dof, n_links, points: n, L and M (points per link, with the floor point).
        sizes: the PointNet widths (``point_hidden``, ``link_hidden``, ``combine_hidden``,
            ``head_hidden``; the head widths are unused here: mu is the head).
        q_lower, q_upper: (n,) joint limits [rad] (buffers of the exported state dict).
    """

    def __init__(self, observation_space: gym.spaces.Box, *, n_dof: int, n_links: int,
                 points: int, sizes: dict[str, Any], q_lower: Any, q_upper: Any) -> None:
        encoder = PointNetEncoder(n_dof, n_links, head_inputs=3 * n_dof, head_outputs=n_dof,
                                  negative_slope=NEGATIVE_SLOPE, q_lower=q_lower,
                                  q_upper=q_upper, **sizes)
        features = 3 * n_dof + encoder.sizes["combine_hidden"][-1]  # the feature width D
        super().__init__(observation_space, features)
        encoder.head = nn.ModuleList()  # DDPG's mu (or the critic's MLP) is the head
        self.encoder = encoder
        self._n, self._shape = n_dof, (n_links, points, 6)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        state = obs[:, :3 * self._n]
        local = obs[:, 3 * self._n:].reshape(obs.shape[0], *self._shape)
        return torch.cat((state, self.encoder.encode(local)), dim=1)


def cloud_policy_kwargs(env: Any, actor_hidden: tuple[int, ...],
                        critic_hidden: tuple[int, ...]) -> dict[str, Any]:
    """sb3 ``policy_kwargs`` of the oRL DDPG on ``env`` (a CloudReachEnv)."""
    L, M, _ = env.cloud_shape
    robot = env.robot
    return {
        "features_extractor_class": CloudFeaturesExtractor,
        "features_extractor_kwargs": {
            "n_dof": robot.n_dof, "n_links": L, "points": M, "sizes": dict(env.inputs.sizes),
            "q_lower": robot.lower, "q_upper": robot.upper},
        "activation_fn": HeadActivation,
        "net_arch": {"pi": list(actor_hidden), "qf": list(critic_hidden)},
    }


def cloud_actor_state_dict(model: Any) -> dict[str, np.ndarray]:
    """The ``cbfinc.orlactor`` state dict (float32 arrays) of a trained sb3 DDPG actor."""
    actor = model.actor
    out = {k: v.detach().cpu().numpy().copy()
           for k, v in actor.features_extractor.encoder.state_dict().items()}
    linears = [m for m in actor.mu if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        out[f"head.{i}.weight"] = layer.weight.detach().cpu().numpy().copy()
        out[f"head.{i}.bias"] = layer.bias.detach().cpu().numpy().copy()
    return out
