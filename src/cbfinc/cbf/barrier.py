"""The learned state CBF as a :class:`~cbfinc.control.barrier.Barrier` (no torch needed).

h(q, d) is evaluated with :class:`~cbfinc.cbf.numpy_mlp.NumpyStateCbf`; its total derivative is the
exact chain rule dh/dq = ∂h/∂q + ∂h/∂d · ∂d/∂q with ∂d/∂q = nᵀJ from the observation. The
paper's one-sided finite difference is offered as ``lie_mode="numeric"`` (it needs the world, to
observe d at the perturbed configurations, and costs n extra distance queries per step).
"""

from __future__ import annotations

import numpy as np

from cbfinc.cbf.numpy_mlp import NumpyStateCbf
from cbfinc.compiled import NotCompiled, StateMlpSpec, not_overridden, spec_of
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import Clearance, CollisionWorld

LIE_MODES = ("exact", "numeric")


class StateCbfBarrier:
    """Barrier h(q, o) from a trained sCBF-INF, with o a :class:`Clearance` (d and ∂d/∂q).

    Args:
        model: the network in NumPy form (``load_checkpoint(...).numpy_model``).
        lie_mode: ``"exact"`` (chain rule, default) or ``"numeric"`` (the paper's
            [h(q + δe_i, d(q + δe_i)) − h(q, d)] / δ).
        world: required for ``"numeric"``: where d(q + δe_i) is observed.
        fd_step: δ of the numeric mode [rad].
    """

    def __init__(self, model: NumpyStateCbf, *, lie_mode: str = "exact",
                 world: CollisionWorld | None = None, fd_step: float = 1e-3) -> None:
        if lie_mode not in LIE_MODES:
            raise InvalidInputError(
                f"lie_mode '{lie_mode}' is unknown; choose one of: {', '.join(LIE_MODES)}"
            )
        if lie_mode == "numeric" and world is None:
            raise InvalidInputError("lie_mode 'numeric' needs the world to observe d(q + δe_i)")
        self.model = model
        self.lie_mode = lie_mode
        self.world = world
        self.fd_step = fd_step
        self._zeros = np.zeros(model.n_dof)

    def compiled_spec(self) -> StateMlpSpec | NotCompiled:
        """The network packed for the fused CBF-QP kernel (the exact chain rule, on a
        :class:`Clearance` observation), or a :class:`NotCompiled` naming the barrier: the
        numeric Lie mode (it queries the world), a subclass that redefines the evaluation, or
        a model without a compiled form."""
        if self.lie_mode != "exact":
            return NotCompiled("barrier", f"StateCbfBarrier(lie_mode={self.lie_mode!r}) "
                                          "observes the world at perturbed states")
        refused = not_overridden(self, StateCbfBarrier, "barrier")
        if refused is not None:
            return refused
        return spec_of(self.model, "barrier")

    def value_and_grad(self, q: np.ndarray, obs: Clearance) -> tuple[float, np.ndarray]:
        """(h, dh/dq) at (n,) q with observation ``obs`` (h < 0 safe)."""
        if self.lie_mode == "exact":
            if obs.grad_q is None:
                raise InvalidInputError("obs: must carry grad_q (a clearance with gradient=True) "
                                        "for lie_mode 'exact'")
            return self.model.value_and_grad(q, obs.distance, obs.grad_q)
        world = self.world
        assert world is not None  # lie_mode "numeric" requires it (__init__)
        h, _ = self.model.value_and_grad(q, obs.distance, self._zeros)
        step = self.fd_step
        grad = np.empty(len(q))
        for i in range(len(q)):
            qi = q.copy()
            qi[i] += step
            d_i = world.distance(qi)
            grad[i] = (self.model.value_and_grad(qi, d_i, self._zeros)[0] - h) / step
        return h, grad
