"""The learned point-cloud CBF (oCBF-INF) as a :class:`~cbfinc.control.barrier.Barrier` (no torch).

h(q, o) is evaluated with :class:`~cbfinc.cbf.numpy_pointnet.NumpyPointCloudCbf`, where the
observation o is a :class:`~cbfinc.cbf.link_clouds.LinkClouds` (points in link frames, body
Jacobians, optional mask). The exact Lie derivative (link wrenches × body Jacobians, world points
fixed) is the default; the paper's one-sided finite difference is ``lie_mode="numeric"`` and
needs the observation function, to observe o(q + δe_i) (n extra observations and a batched
network evaluation per step).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cbfinc import _checks
from cbfinc.cbf.link_clouds import FD_STEP, LIE_MODES, LinkClouds
from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf
from cbfinc.errors import InvalidInputError


class PointCloudCbfBarrier:
    """Barrier h(q, o) from a trained oCBF-INF, with o a :class:`LinkClouds`.

    Args:
        model: the network in NumPy form (``dtype="float32"`` is the planner's choice).
        lie_mode: ``"exact"`` (default) or ``"numeric"`` ([h(q + δe_i, o(q + δe_i)) − h(q, o)] / δ;
            the authors' code divided by 2δ, halving it: not reproduced).
        observe: required for ``"numeric"``: q (n,) → :class:`LinkClouds` at q.
        fd_step: δ of the numeric mode [rad] (default 1/60, the authors').
    """

    def __init__(self, model: NumpyPointCloudCbf, *, lie_mode: str = "exact",
                 observe: Callable[[np.ndarray], LinkClouds] | None = None,
                 fd_step: float = FD_STEP) -> None:
        if not isinstance(model, NumpyPointCloudCbf):
            raise InvalidInputError(
                f"model: must be a NumpyPointCloudCbf, got {type(model).__name__}"
            )
        self.lie_mode = _checks.choice(lie_mode, "lie_mode", LIE_MODES)
        if lie_mode == "numeric" and not callable(observe):
            raise InvalidInputError(
                "observe: must be a callable q -> LinkClouds for lie_mode 'numeric', got "
                f"{type(observe).__name__}"
            )
        self.model = model
        self.observe = observe
        self.fd_step = _checks.positive(fd_step, "fd_step")

    def value_and_grad(self, q: np.ndarray, obs: LinkClouds) -> tuple[float, np.ndarray]:
        """(h, dh/dq) at (n,) q [rad] with observation ``obs`` (h < 0 safe); dh/dq (n,) [1/rad]."""
        if not hasattr(obs, "local"):  # structural: any LinkClouds-like object
            raise InvalidInputError(
                f"obs: must be a LinkClouds (local, body_jacobians, mask), got "
                f"{type(obs).__name__}"
            )
        return self.model.value_and_lie(q, obs, lie_mode=self.lie_mode, observe=self.observe,
                                        fd_step=self.fd_step)
