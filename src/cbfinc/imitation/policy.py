"""The behaviour-cloning policy of sIL: u = π(q, q_goal, d, ∂d/∂q), its NumPy twin and its
controller.

The network is an MLP of the sCBF-INF family (:data:`~cbfinc.cbf.networks.DEFAULT_HIDDEN`,
three ReLU layers of 48) on the normalised state observation
``x = [(q − c)/r, (q_goal − c)/r, d, ∂d/∂q]`` (c, r: the joint limits' centre and half range, so
every joint enters in [-1, 1]; d [m] and ∂d/∂q [m/rad] are of order one and enter unscaled),
(3n + 1) inputs, n outputs, and ``u = u_max ⊙ tanh(W x + b)``: every command is inside the
velocity box by construction. The limits and u_max are buffers of the state dict.

:class:`PolicyNet` (torch) is what is trained; :class:`NumpyPolicy` evaluates the same weights in
NumPy (the planner's inner loop imports no torch); :class:`PolicyController` is the
:class:`~cbfinc.control.Controller` a :class:`~cbfinc.planning.ControllerSteer` rolls out.
This module does not import torch (the torch network is :mod:`cbfinc.imitation.network`).
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from cbfinc.cbf.numpy_mlp import (
    MlpShape,
    check_chain,
    state_dict_arrays,
    state_dict_limits,
)
from cbfinc.control.controller import ControlStep
from cbfinc.errors import InvalidInputError

_LINEAR_KEY = re.compile(r"^linears\.(\d+)\.(weight|bias)$")
_BUFFERS = ("q_lower", "q_upper", "u_max")


def check_u_max(u_max: np.ndarray | None, n: int) -> np.ndarray:
    """A read-only float64 copy of a state dict's ``u_max`` buffer: (n,) bounds > 0 [rad/s].

    Raises:
        InvalidInputError: missing, of another shape, or not positive.
    """
    if u_max is None or u_max.shape != (n,) or not np.all(u_max > 0):
        raise InvalidInputError(f"state_dict['u_max']: must be ({n},) bounds > 0")
    out = np.array(u_max, dtype=np.float64)
    out.flags.writeable = False
    return out


class NumpyPolicy(MlpShape):
    """The policy's forward pass in NumPy (float64), from a :class:`PolicyNet` state dict.

    Args:
        state_dict: ``linears.{i}.weight`` (out, in), ``linears.{i}.bias`` (out,),
            ``q_lower``, ``q_upper`` (n,) [rad] and ``u_max`` (n,) [rad/s]; torch CPU tensors
            convert too.
    """

    def __init__(self, state_dict: Mapping[str, Any]) -> None:
        arrays = state_dict_arrays(state_dict)
        layers: dict[int, dict[str, np.ndarray]] = {}
        for key, arr in arrays.items():
            match = _LINEAR_KEY.match(key)
            if match is not None:
                layers.setdefault(int(match.group(1)), {})[match.group(2)] = arr
            elif key not in _BUFFERS:
                raise InvalidInputError(f"state_dict: unexpected key '{key}' (must hold "
                                        "linears.N.weight/bias, q_lower, q_upper, u_max)")
        if (sorted(layers) != list(range(len(layers))) or len(layers) < 2
                or any(set(v) != {"weight", "bias"} for v in layers.values())):
            raise InvalidInputError("state_dict: must hold linears.0.weight/bias ... "
                                    f"linears.L.weight/bias, L >= 1, got {sorted(arrays)}")
        chain = [(layers[i]["weight"], layers[i]["bias"]) for i in range(len(layers))]
        first = chain[0][0]
        if first.ndim != 2 or (first.shape[1] - 1) % 3 or first.shape[1] < 4:
            raise InvalidInputError(f"state_dict['linears.0.weight']: must take 3n + 1 inputs, "
                                    f"got shape {first.shape}")
        n = (first.shape[1] - 1) // 3
        if check_chain(chain, 3 * n + 1, "linears") != n:
            raise InvalidInputError(f"state_dict: the last layer must have n = {n} outputs")
        lower, upper = state_dict_limits(arrays, n)
        u_max = check_u_max(arrays.get("u_max"), n)
        # fold the normalisation of q and q_goal into the first layer
        centre, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
        w1, b1 = chain[0][0].copy(), chain[0][1].copy()
        for part in (slice(0, n), slice(n, 2 * n)):
            w1[:, part] /= half
            b1 -= w1[:, part] @ centre
        self._n = n
        self._hidden = tuple(w.shape[0] for w, _ in chain[:-1])
        self._layers_t = tuple((np.ascontiguousarray(w.T), b.copy())
                               for w, b in [(w1, b1), *chain[1:]])
        self._u_max = u_max

    @property
    def u_max(self) -> np.ndarray:
        """(n,) velocity bounds [rad/s] the output is scaled by (read-only)."""
        return self._u_max

    def command_batch(self, Q: np.ndarray, Q_goal: np.ndarray, D: np.ndarray,
                      D_grad: np.ndarray) -> np.ndarray:
        """u for a batch.

        Args:
            Q, Q_goal: (N, n) configurations and goals [rad].
            D: (N,) signed distances [m].
            D_grad: (N, n) ∂d/∂q [m/rad].
        Returns:
            (N, n) commands [rad/s], |u_i| <= u_max_i.
        """
        n = self._n
        Q, Q_goal, D_grad = (np.asarray(a, dtype=np.float64) for a in (Q, Q_goal, D_grad))
        D = np.asarray(D, dtype=np.float64).reshape(-1)
        if Q.ndim != 2 or Q.shape[1] != n or Q_goal.shape != Q.shape \
                or D_grad.shape != Q.shape or D.shape != (len(Q),):
            raise InvalidInputError(f"Q, Q_goal, D_grad: must have shape (N, {n}) and D (N,), "
                                    f"got {Q.shape}, {Q_goal.shape}, {D_grad.shape}, {D.shape}")
        a = np.concatenate([Q, Q_goal, D[:, None], D_grad], axis=1)
        last = len(self._layers_t) - 1
        for i, (w_t, b) in enumerate(self._layers_t):
            a = a @ w_t
            a += b
            if i < last:
                np.maximum(a, 0.0, out=a)
        return self._u_max * np.tanh(a)

    def command(self, q: np.ndarray, q_goal: np.ndarray, d: float,
                d_grad: np.ndarray) -> np.ndarray:
        """u [rad/s] (n,) at one (n,) q, (n,) q_goal [rad], d [m] and (n,) ∂d/∂q [m/rad]."""
        return self.command_batch(np.asarray(q)[None], np.asarray(q_goal)[None],
                                  np.array([d]), np.asarray(d_grad)[None])[0]


class BoundedPolicyController:
    """What every cloned-policy controller shares: the policy and the velocity box it obeys.

    Subclasses set :attr:`policy_type` and implement ``step``.

    Args:
        policy: the network (a :attr:`policy_type`).
        u_max: (n,) the robot's velocity bounds [rad/s]; must equal the policy's.
    """

    policy_type: type[Any]  # Any: isinstance with a bare ``type`` narrows to object

    def __init__(self, policy: Any, u_max: Any) -> None:
        if not isinstance(policy, self.policy_type):
            raise InvalidInputError(f"policy: must be a {self.policy_type.__name__}, got "
                                    f"{type(policy).__name__}")
        bound = np.asarray(u_max, dtype=np.float64)
        if bound.shape != policy.u_max.shape or not np.allclose(bound, policy.u_max,
                                                                rtol=1e-6, atol=0.0):
            raise InvalidInputError(f"u_max: must be the policy's {policy.u_max.tolist()}, got "
                                    f"{bound.tolist()}")
        self.policy = policy
        self._u_max = bound.copy()

    @property
    def u_max(self) -> np.ndarray:
        """(n,) velocity bounds [rad/s]."""
        return self._u_max


class PolicyController(BoundedPolicyController):
    """The policy as a :class:`~cbfinc.control.Controller`: ``step(q, clearance, q_goal)``.

    The observation is a :class:`~cbfinc.geometry.world.Clearance` (d and ∂d/∂q, what
    :class:`~cbfinc.geometry.observation.SignedDistanceObservation` returns). The command is
    the network's, clipped to the box once more (tanh already keeps it inside; the clip makes
    |u_i| <= u_max_i exact in floating point). There is no barrier (h = nan) and no filter.
    Constructed as :class:`BoundedPolicyController`.
    """

    policy_type = NumpyPolicy

    def step(self, q: np.ndarray, obs: Any, q_goal: np.ndarray, t: float = 0.0) -> ControlStep:
        """The policy's command at (n,) q toward (n,) q_goal [rad]; ``t`` is ignored.

        Raises:
            InvalidInputError: ``obs`` is not a clearance (no ``distance``/``grad_q``).
        """
        start = time.perf_counter()
        distance, grad = getattr(obs, "distance", None), getattr(obs, "grad_q", None)
        if distance is None or grad is None:
            raise InvalidInputError(f"obs: must be a Clearance (d and ∂d/∂q), got "
                                    f"{type(obs).__name__}")
        u = self.policy.command(q, q_goal, float(distance), grad)
        u = np.minimum(np.maximum(u, -self._u_max), self._u_max)
        elapsed = time.perf_counter() - start
        return ControlStep(u=u, u_nominal=u.copy(), h=float("nan"), slack=0.0, active=False,
                           timings={"barrier": 0.0, "nominal": elapsed, "qp": 0.0})
