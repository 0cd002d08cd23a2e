"""The behaviour-cloning policy of oIL: u = π(q, q_goal, link clouds), its NumPy twin and its
controller.

The network (:class:`~cbfinc.imitation.network.CloudPolicyNet`) is the oCBF-INF's per-link
PointNet encoder (:mod:`cbfinc.cbf.pointnet`: per-point MLP on [p', n', onehot(ℓ)], max-pool
over each link's K + 1 points, per-link MLP, concatenation over the L links, combine MLP → the
scene feature (D,)) followed by a head on ``[(q − c)/r, (q_goal − c)/r, feature]`` (2n + D
inputs, the sCBF-INF widths 48-48-48, LeakyReLU) with n outputs, and ``u = u_max ⊙ tanh(·)``:
every command is inside the velocity box by construction.

:class:`NumpyCloudPolicy` evaluates the same weights in NumPy, reusing the oCBF's NumPy encoder
(:class:`~cbfinc.cbf.numpy_pointnet.NumpyPointNetEncoder`); :class:`CloudPolicyController` is
the :class:`~cbfinc.control.Controller` a steer rolls out, on a
:class:`~cbfinc.geometry.link_frames.LinkClouds` observation (the full cloud or the LiDARs'). This
module does not import torch.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from cbfinc import _checks
from cbfinc.cbf.numpy_mlp import state_dict_limits
from cbfinc.cbf.numpy_pointnet import NumpyPointNetEncoder, parse_state_dict
from cbfinc.control.controller import ControlStep
from cbfinc.errors import InvalidInputError
from cbfinc.imitation.policy import BoundedPolicyController, check_u_max


class NumpyCloudPolicy(NumpyPointNetEncoder):
    """The oIL policy's forward pass in NumPy, from a :class:`CloudPolicyNet` state dict.

    Args:
        state_dict: ``CloudPolicyNet.state_dict()`` (the PointNet's ``point``/``link``/
            ``combine``/``head`` layers, ``empty_feature``, ``negative_slope``, ``q_lower``,
            ``q_upper`` (n,) [rad] and ``u_max`` (n,) [rad/s]); torch CPU tensors convert too.
        dtype: ``"float32"`` (default, the planner's) or ``"float64"`` (equal to the torch
            model in float64 to rounding); outputs are float64 either way.
    """

    def __init__(self, state_dict: Mapping[str, Any], *, dtype: str = "float32") -> None:
        stacks, other = parse_state_dict(state_dict, extra_keys=("u_max",))
        D = self._build_encoder(stacks, other, dtype)
        n = self._head_joints(stacks["head"], D, 2)
        lower, upper = state_dict_limits(other, n)
        self._n = n
        self._u_max = check_u_max(other.get("u_max"), n)
        self._head = self._head_stack(stacks["head"], 2, n, lower, upper)

    @property
    def u_max(self) -> np.ndarray:
        """(n,) velocity bounds [rad/s] the output is scaled by (read-only)."""
        return self._u_max

    def command_batch(self, Q: Any, Q_goal: Any, local: Any, mask: Any = None) -> np.ndarray:
        """u for a batch.

        Args:
            Q, Q_goal: (B, n) configurations and goals [rad].
            local: (B, L, K, 6) points (p' [m], n') in each link's frame.
            mask: optional (B, L, K) bool, True for real points.
        Returns:
            (B, n) float64 commands [rad/s], |u_i| <= u_max_i.
        """
        Q = _checks.array(Q, "Q", 2, self._n)
        Q_goal = _checks.array(Q_goal, "Q_goal", 2, self._n)
        if Q_goal.shape != Q.shape:
            raise InvalidInputError(f"Q_goal: must have shape {Q.shape}, got {Q_goal.shape}")
        loc, mask = self._check_local(local, mask, Q.shape[0])
        _, _, pre, empty = self._points(loc, mask)
        feature = self._features(self._pooled(pre, empty), None)
        x = np.concatenate((Q.astype(self._dtype), Q_goal.astype(self._dtype), feature), axis=1)
        a = self._mlp(x, self._head, self._slope, None, last_linear=True)
        return self._u_max * np.tanh(a.astype(np.float64))

    def command(self, q: Any, q_goal: Any, local: Any, mask: Any = None) -> np.ndarray:
        """u [rad/s] (n,) at (n,) q, (n,) q_goal [rad] with (L, K, 6) link-frame points."""
        loc = np.asarray(local)
        return self.command_batch(np.asarray(q)[None], np.asarray(q_goal)[None], loc[None],
                                  None if mask is None else np.asarray(mask)[None])[0]


class CloudPolicyController(BoundedPolicyController):
    """The oIL policy as a :class:`~cbfinc.control.Controller`: ``step(q, clouds, q_goal)``.

    The observation is a :class:`~cbfinc.geometry.link_frames.LinkClouds` (what
    :class:`~cbfinc.geometry.point_cloud.FullCloudObservation` and
    :class:`~cbfinc.geometry.lidar.LidarObservation` return). The command is the network's,
    clipped to the box once more (exact in floating point). No barrier (h = nan), no filter.

    Args:
        policy: the network.
        u_max: (n,) the robot's velocity bounds [rad/s]; must equal the policy's.
    """

    policy_type = NumpyCloudPolicy

    def step(self, q: np.ndarray, obs: Any, q_goal: np.ndarray, t: float = 0.0) -> ControlStep:
        """The policy's command at (n,) q toward (n,) q_goal [rad]; ``t`` is ignored.

        Raises:
            InvalidInputError: ``obs`` is not a LinkClouds (no (L, M, 6) ``features``).
        """
        start = time.perf_counter()
        features = getattr(obs, "features", None)
        if not isinstance(features, np.ndarray) or features.ndim != 3:
            raise InvalidInputError(f"obs: must be a LinkClouds (link-frame point clouds), got "
                                    f"{type(obs).__name__}")
        u = self.policy.command(q, q_goal, features)
        u = np.minimum(np.maximum(u, -self._u_max), self._u_max)
        elapsed = time.perf_counter() - start
        return ControlStep(u=u, u_nominal=u.copy(), h=float("nan"), slack=0.0, active=False,
                           timings={"barrier": 0.0, "nominal": elapsed, "qp": 0.0})
