"""The learned point-cloud CBF (oCBF-INF) as a :class:`~cbfinc.control.barrier.Barrier` (no torch).

h(q, o) is evaluated with :class:`~cbfinc.cbf.numpy_pointnet.NumpyPointCloudCbf`, where the
observation o is a :class:`~cbfinc.geometry.link_frames.LinkClouds` (every link's points in its
frame, the LOCAL joint Jacobians, the world cloud they came from). Its total derivative is

    dh/dq = ∂h/∂q + ``LinkClouds.pullback``(∂h/∂features),

exact for the full cloud, the floor point included (it slides with the link); LiDAR hits are held
fixed in the world (docs/architecture.md, "Observations"). The paper's one-sided finite difference
is ``lie_mode="numeric"``: it rebuilds the link clouds of the same world cloud at q + δe_i (the
world points held fixed, as the authors), so it needs the observation's
:class:`~cbfinc.geometry.link_frames.LinkCloudBuilder`.

**Moving obstacles** (:meth:`PointCloudCbfBarrier.lie_f`). When the cloud carries the world
velocity of each point (the full observation of a scene with moving boxes), the CBF condition
gains the drift term the paper drops (Sec. IV-A):

    ∂h/∂t = Σ_ℓ Σ_k ∂h/∂p'_ℓk · R_ℓᵀ ṗ_k        (p' = Rᵀ(p − o); normals do not turn: boxes
                                                  only translate)

A LiDAR does not observe velocities: its clouds carry none. The term is then *estimated* from
consecutive observations (when ``velocity_term`` is on): over the last control period,
Δh ≈ dh/dq·Δq + ∂h/∂t·Δt, so

    ∂h/∂t ≈ [h_k − h_{k−1} − (dh/dq)_k · (q_k − q_{k−1})] / (t_k − t_{k−1}),

from what the controller saw (h, q, t of the previous call); the first call of a roll-out (t not
after the previous t) gives 0 (docs/architecture.md, "Moving obstacles").
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cbfinc import _checks
from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf
from cbfinc.compiled import NotCompiled, PointNetSpec, not_overridden
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_frames import LinkCloudBuilder, LinkClouds

LIE_MODES = ("exact", "numeric")
#: The paper's finite-difference step for the numeric Lie derivative [rad].
FD_STEP = 1.0 / 60.0


class PointCloudCbfBarrier:
    """Barrier h(q, o) from a trained oCBF-INF, with o a :class:`LinkClouds`.

    Args:
        model: the network in NumPy form (``dtype="float32"`` is the planner's choice).
        lie_mode: ``"exact"`` (default) or ``"numeric"`` ([h(q + δe_i, o(q + δe_i)) − h(q, o)] / δ;
            the authors' code divided by 2δ, halving it: not reproduced).
        links: the observation's :class:`LinkCloudBuilder` (``observation.links``); required
            for ``"numeric"``.
        fd_step: δ of the numeric mode [rad] (default 1/60, the authors').
        velocity_term: add ∂h/∂t to the CBF condition (module docstring): exact from the points'
            velocities when the cloud has them, else estimated from consecutive observations.
            Off by default: in a static scene the exact term is 0 and the estimate only noise.
        compiled: offer the compiled roll-out loop a compiled form (:meth:`compiled_spec`):
            equal to this class's step-by-step values to float32 round-off, not bit for bit,
            so off by default (the shipped oCBF-INC-RRT rows were made step by step).
    """

    def __init__(self, model: NumpyPointCloudCbf, *, lie_mode: str = "exact",
                 links: LinkCloudBuilder | None = None, fd_step: float = FD_STEP,
                 velocity_term: bool = False, compiled: bool = False) -> None:
        if not isinstance(model, NumpyPointCloudCbf):
            raise InvalidInputError(
                f"model: must be a NumpyPointCloudCbf, got {type(model).__name__}"
            )
        self.lie_mode = _checks.choice(lie_mode, "lie_mode", LIE_MODES)
        if lie_mode == "numeric" and not isinstance(links, LinkCloudBuilder):
            raise InvalidInputError(
                "links: must be the observation's LinkCloudBuilder for lie_mode 'numeric', got "
                f"{type(links).__name__}"
            )
        if not isinstance(velocity_term, bool):
            raise InvalidInputError(f"velocity_term: must be a bool, got {velocity_term!r}")
        if not isinstance(compiled, bool):
            raise InvalidInputError(f"compiled: must be a bool, got {compiled!r}")
        self.compiled = compiled
        self.model = model
        self.links = links
        self.fd_step = _checks.positive(fd_step, "fd_step")
        self.velocity_term = velocity_term
        # (obs, h, dh/dq, ∂h/∂features) of the last value_and_grad, for lie_f;
        # the last observation itself, not its id(): a freed observation's id is reused by the
        # next one CPython allocates, which then passed for it (a flaky stale drift)
        self._last: tuple[LinkClouds, float, np.ndarray, np.ndarray] | None = None
        # (t, q, h) of the previous lie_f call, for the estimated drift of a LiDAR cloud
        self._previous: tuple[float, np.ndarray, float] | None = None

    def reset(self) -> None:
        """Forget the previous calls (a new roll-out: the estimated drift starts at 0)."""
        self._last = None
        self._previous = None

    def _check(self, obs: Any) -> LinkClouds:
        if not isinstance(obs, LinkClouds):
            raise InvalidInputError(f"obs: must be a LinkClouds, got {type(obs).__name__}")
        if obs.n_links != self.model.n_links:
            raise InvalidInputError(
                f"obs: must have the model's {self.model.n_links} links, got {obs.n_links}"
            )
        return obs

    def compiled_spec(self) -> PointNetSpec | NotCompiled:
        """The packed network (:meth:`NumpyPointCloudCbf.compiled_spec
        <cbfinc.cbf.numpy_pointnet.NumpyPointCloudCbf.compiled_spec>`) for the compiled
        roll-out, which forms dh/dq = ∂h/∂q + pullback(∂h/∂features) as :meth:`value_and_grad`
        does and takes :meth:`lie_f` as 0; a :class:`NotCompiled` for ``compiled=False``,
        ``lie_mode="numeric"``, ``velocity_term=True`` (a drift term) or a subclass that
        redefines a method."""
        refused = not_overridden(self, PointCloudCbfBarrier, "barrier")
        if refused is not None:
            return refused
        if not self.compiled:
            return NotCompiled("barrier", "PointCloudCbfBarrier(compiled=False): every control "
                                          "step on the step-by-step path (bit for bit; the "
                                          "compiled loop agrees to float32 round-off)")
        if self.lie_mode != "exact":
            return NotCompiled("barrier", "PointCloudCbfBarrier(lie_mode='numeric'): the "
                                          "compiled roll-out forms the exact Lie derivative")
        if self.velocity_term:
            return NotCompiled("barrier", "PointCloudCbfBarrier(velocity_term=True): the "
                                          "compiled roll-out has no drift term")
        return self.model.compiled_spec()

    def value_and_grad(self, q: np.ndarray, obs: LinkClouds) -> tuple[float, np.ndarray]:
        """(h, dh/dq) at (n,) q [rad] with observation ``obs`` (h < 0 safe); dh/dq (n,) [1/rad]."""
        obs = self._check(obs)
        h, dq, dfeat = self.model.value_and_grads(q, obs.features)
        if self.lie_mode == "exact":
            grad = dq + obs.pullback(dfeat)
        else:
            step, links = self.fd_step, self.links
            assert links is not None  # lie_mode "numeric" requires it (__init__)
            Q = np.asarray(q, dtype=float) + step * np.eye(len(dq))
            feats = np.stack([links.build(qi, obs.cloud).features for qi in Q])
            grad = (self.model.value_batch(Q, feats) - h) / step
        self._last = (obs, h, grad, dfeat)
        return h, grad

    def lie_f(self, q: np.ndarray, obs: LinkClouds, t: float) -> float:
        """∂h/∂t [1/s]: exact from the cloud's point velocities, else estimated from the previous
        call (module docstring); 0 when disabled."""
        obs = self._check(obs)
        if not self.velocity_term:
            return 0.0
        if self._last is None or self._last[0] is not obs:
            self.value_and_grad(q, obs)
        assert self._last is not None  # value_and_grad sets it
        _, h, grad, dfeat = self._last
        velocity = obs.cloud.velocities
        if velocity is None:
            return self._estimated_drift(np.asarray(q, dtype=float), float(t), h, grad)
        L, M = obs.features.shape[:2]
        K = M - int(obs.floor_slot)  # the floor point does not move
        slots = (np.broadcast_to(np.arange(K), (L, K)) if obs.indices is None
                 else obs.indices)
        v_local = np.einsum("lji,lkj->lki", obs.rotations, velocity[slots])  # Rᵀ ṗ
        return float(np.einsum("lki,lki->", dfeat[:, :K, :3], v_local))

    def _estimated_drift(self, q: np.ndarray, t: float, h: float, grad: np.ndarray) -> float:
        previous, self._previous = self._previous, (t, q.copy(), h)
        if previous is None or not t > previous[0]:
            return 0.0  # a roll-out's first step: nothing to difference against
        t0, q0, h0 = previous
        return (h - h0 - float(grad @ (q - q0))) / (t - t0)
