"""The oRL actor (DDPG on the point-cloud observation): its checkpoint (``cbfinc.orlactor``
version 1), its NumPy forward pass and its controller.

The network is the oCBF/oIL per-link PointNet encoder (:class:`~cbfinc.cbf.pointnet.
PointNetEncoder`, the :data:`~cbfinc.cbf.pointnet_sizes.DEFAULT_CLOUD_SIZES` widths) whose head is
DDPG's actor MLP (48-48-48, LeakyReLU 0.1, tanh output) on
``[(q − c)/r, (q_goal − c)/r, tanh((q_goal − q)/0.5), feature]`` (3n + D inputs; the first
3n are :meth:`~cbfinc.rl.observation.StateEncoding.encode_goal`): a ∈ [-1, 1]ⁿ, and the command
is u = a ⊙ u_max with no joint driven past its goal within a control step
(:func:`~cbfinc.rl.action.goal_limited_command`), as in training. oIL's
:class:`~cbfinc.imitation.network.CloudPolicyNet` has no goal-offset input and scales by u_max
inside the network, so the actor has a format of its own; the NumPy pass reuses the NumPy
PointNet encoder (:class:`~cbfinc.cbf.numpy_pointnet.NumpyPointNetEncoder`).

A checkpoint is ``{"state_dict": {...}, "meta": "<JSON>"}`` of tensors and plain types only
(``torch.load(weights_only=True)``): the state dict has the PointNet keys ``point.i``,
``link.i``, ``combine.i``, ``head.i`` (weight, bias), ``empty_feature``, ``negative_slope``,
``q_lower``, ``q_upper``; ``meta`` = ``{"format": "cbfinc.orlactor", "version": 1,
"robot", "n_dof", "n_links", "q_lower", "q_upper", "delta_scale", "inputs": CloudInputs,
"tensors_sha256", "settings", "train", "meta_sha256"}`` (docs/formats.md). No torch here.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc.cbf.inputs import CloudInputs
from cbfinc.cbf.numpy_mlp import state_dict_limits
from cbfinc.cbf.numpy_pointnet import NumpyPointNetEncoder, parse_state_dict
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.rl.action import goal_limited_command
from cbfinc.rl.actor import ActorController, read_actor_file, write_actor_file
from cbfinc.rl.observation import DELTA_SCALE, StateEncoding

FORMAT = "cbfinc.orlactor"
VERSION = 1


class NumpyCloudActor(NumpyPointNetEncoder):
    """The oRL actor's forward pass in NumPy (module docstring), from its state dict.

    Args:
        state_dict: the PointNet arrays (torch CPU tensors convert too).
        dtype: ``"float32"`` (default, the planner's) or ``"float64"``.
    """

    def __init__(self, state_dict: Mapping[str, Any], *, dtype: str = "float32") -> None:
        stacks, other = parse_state_dict(state_dict)
        D = self._build_encoder(stacks, other, dtype)
        n = self._head_joints(stacks["head"], D, 3)
        lower, upper = state_dict_limits(other, n)
        self._n = n
        # the reach is not observed (no ∂d/∂q): ones only satisfy the constructor
        self.encoding = StateEncoding(lower, upper, np.ones(n))
        self._head = self._head_stack(stacks["head"], 0, n, lower, upper)

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1]: (n,) for one (3n + L·M·6,) observation of
        :class:`~cbfinc.rl.cloud_env.CloudReachEnv`, (B, n) for (B, ·)."""
        x = np.asarray(obs)
        one = x.ndim == 1
        x = x.reshape(1, -1) if one else x
        n, L = self._n, self._L
        if x.ndim != 2 or (x.shape[1] - 3 * n) % (6 * L) or x.shape[1] <= 3 * n:
            raise InvalidInputError(f"obs: must be (3n + L·M·6,) = ({3 * n} + {L}·M·6,) "
                                    f"observations, got shape {np.shape(obs)}")
        local = x[:, 3 * n:].reshape(x.shape[0], L, -1, 6)
        return self._run(x[:, :3 * n], local)[0 if one else slice(None)]

    def _run(self, state: np.ndarray, local: np.ndarray) -> np.ndarray:
        _, _, pre, empty = self._points(local, None)
        feature = self._features(self._pooled(pre, empty), None)
        x = np.concatenate((state.astype(self._dtype), feature), axis=1)
        a = self._mlp(x, self._head, self._slope, None, last_linear=True)
        return np.tanh(a.astype(np.float64))

    def action(self, q: np.ndarray, q_goal: np.ndarray, local: np.ndarray) -> np.ndarray:
        """(n,) action in [-1, 1] at (n,) q toward (n,) q_goal [rad] with (L, M, 6) link-frame
        points."""
        loc, _ = self._check_local(local, None, None)
        return self._run(self.encoding.encode_goal(q, q_goal)[None], loc[None])[0]


# ---------------------------------------------------------------------------- checkpoint
def save_cloud_actor(path: str | os.PathLike[str], state_dict: Mapping[str, Any], *, robot,
                     inputs: CloudInputs, settings_dict: Mapping[str, Any],
                     train_info: Mapping[str, Any]) -> Path:
    """Write an oRL actor checkpoint atomically (checked by building the NumPy actor first);
    return the path."""
    return write_actor_file(
        path, state_dict, robot, NumpyCloudActor,
        lambda actor: {"n_links": actor.n_links, "q_lower": robot.lower.tolist(),
                       "q_upper": robot.upper.tolist(), "delta_scale": DELTA_SCALE,
                       "inputs": inputs.to_meta()},
        fmt=FORMAT, version=VERSION, what="oRL actor checkpoint", settings_dict=settings_dict,
        train_info=train_info)


@dataclass(frozen=True)
class LoadedCloudActor:
    """An oRL checkpoint ready for use.

    Attributes:
        meta: its metadata (module docstring).
        actor: the NumPy actor (float32).
        inputs: how its clouds are built (the observation the planner must give it).
    """

    meta: dict[str, Any]
    actor: NumpyCloudActor
    inputs: CloudInputs


def load_cloud_actor(path: str | os.PathLike[str], robot) -> LoadedCloudActor:
    """Read an oRL checkpoint for ``robot`` and verify its checksums.

    Raises:
        FileFormatError: not a readable ``cbfinc.orlactor`` version 1 file, damaged, or
            pickling anything but tensors and plain types.
        InvalidInputError: trained for another robot, joint count or joint limits.
    """
    what = "oRL actor checkpoint"
    meta, state = read_actor_file(path, robot, fmt=FORMAT, version=VERSION, what=what,
                                  limits=("q_lower", "q_upper"))
    if meta.get("delta_scale") != DELTA_SCALE:
        raise FileFormatError(f"{what} {path}: delta_scale: must be {DELTA_SCALE}, got "
                              f"{meta.get('delta_scale')!r}")
    try:
        inputs = CloudInputs.from_meta(meta)
        actor = NumpyCloudActor({k: v.numpy() for k, v in state.items()})
    except InvalidInputError as exc:
        raise FileFormatError(f"{what} {path}: {exc}") from None
    if actor.n_dof != robot.n_dof or actor.n_links != robot.model.njoints - 1:
        raise FileFormatError(f"{what} {path}: the network must have {robot.n_dof} joints and "
                              f"{robot.model.njoints - 1} links, got {actor.n_dof} and "
                              f"{actor.n_links}")
    return LoadedCloudActor(meta=meta, actor=actor, inputs=inputs)


# ---------------------------------------------------------------------------- controller
class CloudActorController(ActorController):
    """oRL: the actor's goal-limited command on a
    :class:`~cbfinc.geometry.link_frames.LinkClouds` observation (the full cloud or the
    LiDARs'), |u_i| <= u_max_i; no barrier, no filter.

    Args:
        actor: the NumPy actor.
        u_max: (n,) joint velocity bounds [rad/s].
        control_dt: the control period the command is held for [s] (None: 1/30 s).
    """

    actor_type = NumpyCloudActor

    def _command(self, q: np.ndarray, obs: Any, q_goal: np.ndarray
                 ) -> tuple[float, np.ndarray | None, np.ndarray]:
        features = getattr(obs, "features", None)
        if not isinstance(features, np.ndarray) or features.ndim != 3:
            raise InvalidInputError(f"obs: must be a LinkClouds (link-frame point clouds), got "
                                    f"{type(obs).__name__}")
        a = self.actor.action(q, q_goal, features)
        return float("nan"), None, goal_limited_command(a, q, q_goal, self.u_max,
                                                        self.control_dt)
