"""The CBF-QP controller: a nominal command, minimally changed to meet the CBF condition.

Each control step asks the nominal for its command and filters it with
:class:`~cbfinc.control.safety_filter.QpSafetyCore` (the barrier, the
:class:`~cbfinc.control.cbf_constraint.CbfConstraint` and the exact relaxed QP of
control/qp_solver.py), the one CBF-QP filter of cbfinc. :class:`CbfQpSettings` is the one place
α and the slack price are set, for this filter and for the reject controller.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbfinc._checks import array, bounds, positive, real
from cbfinc.compiled import (
    CbfQpSpec,
    CloudCbfQpSpec,
    LqrSpec,
    NotCompiled,
    PointNetSpec,
    StateMlpSpec,
    not_overridden,
    spec_of,
)
from cbfinc.compiled import cbf_qp_kernel as _cbf_qp_kernel
from cbfinc.compiled.cbf_qp_kernel import OK, FusedStateCbfStep
from cbfinc.control.barrier import Barrier
from cbfinc.control.controller import ControlStep, Nominal, control_step
from cbfinc.control.safety_filter import QpSafetyCore
from cbfinc.errors import InvalidInputError


@dataclass(frozen=True)
class CbfQpSettings:
    """Parameters of the CBF controllers (the CBF-QP filter and the reject controller).

    Attributes:
        alpha: class-K gain α > 0 in L_f h + L_g h·u + α h <= 0 [1/s]. The default is the
            paper's 0.1; the shipped learned steer uses 1.0 (``CbfSteerSettings``).
        penalty: slack price p > 0 of the QP's relaxation (5000 for the state-based CBF);
            the reject controller has no slack and ignores it.
    """

    alpha: float = 0.1
    penalty: float = 5000.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", positive(self.alpha, "alpha"))
        object.__setattr__(self, "penalty", positive(self.penalty, "penalty"))


def check_cbf_parts(barrier: Any, nominal: Any, settings: Any) -> tuple[CbfQpSettings, np.ndarray]:
    """Check the parts of a CBF controller; returns the settings and a read-only (n,) u_max.

    Args:
        barrier: must have ``value_and_grad(q, obs)``.
        nominal: must be a :class:`~cbfinc.control.controller.Nominal` with a valid ``u_max``.
        settings: a :class:`CbfQpSettings`, or None for the defaults.
    """
    if not callable(getattr(barrier, "value_and_grad", None)):
        raise InvalidInputError(
            f"barrier: must provide value_and_grad(q, obs), got {type(barrier).__name__}"
        )
    if not isinstance(nominal, Nominal):
        raise InvalidInputError(
            f"nominal: must provide u_max and command(q, q_goal), got {type(nominal).__name__}"
        )
    if settings is None:
        settings = CbfQpSettings()
    elif not isinstance(settings, CbfQpSettings):
        raise InvalidInputError(f"settings: must be a CbfQpSettings, got {type(settings).__name__}")
    u_max = bounds(nominal.u_max, "nominal.u_max").copy()
    u_max.flags.writeable = False
    return settings, u_max


class CbfQpFilter:
    """CBF-QP controller: the nominal command minimally modified to keep h decreasing.

    Works with any :class:`~cbfinc.control.barrier.Barrier` through its protocol only
    (``value_and_grad`` and the optional ``lie_f``) and any
    :class:`~cbfinc.control.controller.Nominal` (the LQR in the planner). Satisfies
    :class:`~cbfinc.control.controller.Controller`.

    Args:
        barrier: the barrier h(q, o) (h < 0 safe).
        nominal: reference controller; its ``u_max`` defines the box and n.
        settings: α and the slack penalty.
    """

    def __init__(
        self,
        barrier: Barrier,
        nominal: Nominal,
        settings: CbfQpSettings | None = None,
    ) -> None:
        self.settings, self._u_max = check_cbf_parts(barrier, nominal, settings)
        self.barrier = barrier
        self.nominal = nominal
        self._n = self._u_max.shape[0]
        # Resolved once: getattr per step would cost ~0.1 µs for nothing.
        self._lie_f = getattr(barrier, "lie_f", None)
        # the filter itself, on the nominal's command (its own kernel is the fused one below)
        self._core = QpSafetyCore(barrier, self._u_max, self.settings.alpha,
                                  self.settings.penalty, compiled=False)
        # the learned state CBF over the LQR: one compiled kernel per step (same operations,
        # round-off apart; see compiled/cbf_qp_kernel.py); None: the NumPy path below
        self._parts = self._compiled_parts()
        self._fused = (FusedStateCbfStep(self._parts) if isinstance(self._parts, CbfQpSpec)
                       else None)

    def _compiled_parts(self) -> CbfQpSpec | CloudCbfQpSpec | NotCompiled:
        """The spec of :func:`~cbfinc.compiled.cbf_qp_kernel.cbf_qp_step` (or, for the
        point-cloud CBF, of the compiled roll-out's cloud step: its spec says its drift term
        is 0) from the barrier's and the nominal's own specs, or why there is none."""
        if not _cbf_qp_kernel.USE_NUMBA:
            return NotCompiled("kernels", "numba is off (CBFINC_KERNELS=numpy)")
        barrier = spec_of(self.barrier, "barrier")
        declared = callable(getattr(self.barrier, "compiled_spec", None))
        kind: type[CbfQpSpec] | type[CloudCbfQpSpec]
        if isinstance(barrier, PointNetSpec):
            kind = CloudCbfQpSpec
        elif isinstance(barrier, NotCompiled) and declared:
            return barrier
        elif self._lie_f is not None:
            return NotCompiled("barrier", f"{type(self.barrier).__name__} has a drift term "
                                          "(lie_f), which the kernel does not evaluate")
        elif not isinstance(barrier, StateMlpSpec):
            return barrier if isinstance(barrier, NotCompiled) else NotCompiled(
                "barrier", f"{type(self.barrier).__name__}'s compiled form is not a state CBF")
        else:
            kind = CbfQpSpec
        nominal = spec_of(self.nominal, "nominal")
        if not isinstance(nominal, LqrSpec):
            return nominal if isinstance(nominal, NotCompiled) else NotCompiled(
                "nominal", f"{type(self.nominal).__name__}'s compiled form is not the LQR")
        if nominal.gain.shape[0] != barrier.n_dof:
            return NotCompiled("filter", f"the nominal has {nominal.gain.shape[0]} joints, "
                                         f"the barrier {barrier.n_dof}")
        # the filter's own box (the nominal's, checked) serves the LQR's clip and the QP
        return kind(barrier, LqrSpec(nominal.gain, np.ascontiguousarray(
            self._u_max, dtype=np.float64)), float(self.settings.alpha),
            float(self.settings.penalty))

    def compiled_spec(self) -> CbfQpSpec | CloudCbfQpSpec | NotCompiled:
        """The filter's compiled form (what :meth:`step` computes, as one kernel), or a
        :class:`NotCompiled` naming the part without one: numba off, a barrier other than an
        exact-mode state CBF (:meth:`StateCbfBarrier.compiled_spec
        <cbfinc.cbf.barrier.StateCbfBarrier.compiled_spec>`) or with a drift term, a nominal
        other than the clipped LQR (:meth:`LqrController.compiled_spec
        <cbfinc.control.lqr.LqrController.compiled_spec>`), or a subclass that redefines
        :meth:`step`."""
        refused = not_overridden(self, CbfQpFilter, "filter")
        if refused is not None:
            return refused
        if self._fused is None:
            parts = self._parts
            if isinstance(parts, CloudCbfQpSpec):
                return parts  # the compiled roll-out runs it (no one-step kernel)
            return parts if isinstance(parts, NotCompiled) else NotCompiled(
                "filter", "its compiled step is switched off")
        return self._fused.spec

    def step(self, q: Any, obs: Any, q_goal: Any, t: float = 0.0) -> ControlStep:
        """Filtered command at state q.

        Args:
            q: (n,) joint angles [rad].
            obs: observation passed to the barrier (may be None for analytic barriers).
            q_goal: (n,) goal joint angles [rad] for the nominal.
            t: time [s], passed to ``barrier.lie_f``.

        Returns:
            :class:`ControlStep` with u satisfying a·u + b <= slack (the
            :class:`~cbfinc.control.cbf_constraint.CbfConstraint`) and the box.
        """
        n = self._n
        # fast path for the planner's inner loop (already-validated float64 vectors); anything
        # else goes through the validating conversions, which name the bad argument
        if (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (n,)
                and type(q_goal) is np.ndarray and q_goal.dtype == np.float64
                and q_goal.shape == (n,) and type(t) is float and math.isfinite(t)):
            q_arr, goal, time_s = q, q_goal, t
        else:
            q_arr = array(q, "q", 1, n)
            goal = array(q_goal, "q_goal", 1, n)
            time_s = real(t, "t")

        fused = self._fused
        # the barrier reads obs.distance and obs.grad_q (a Clearance); anything else, or an
        # unusual type, takes the NumPy path, whose checks name the problem
        grad, dist = getattr(obs, "grad_q", None), getattr(obs, "distance", None)
        if (fused is not None and type(dist) is float and type(grad) is np.ndarray
                and grad.dtype == np.float64 and grad.shape == (n,)):
            t0 = time.perf_counter()
            status, h, slack, _, active, u, u_nom = fused(q_arr, dist, grad, goal)
            t1 = time.perf_counter()
            if status == OK:
                # one kernel: its whole time is under "barrier"
                return control_step(u, u_nom, h, slack, active,
                                    {"barrier": t1 - t0, "nominal": 0.0, "qp": 0.0})
            # a non-finite barrier or nominal: the NumPy path below raises its error

        t0 = time.perf_counter()
        u_nom = self.nominal.command(q_arr, goal)
        t1 = time.perf_counter()
        # the core needs a finite float64 (n,) nominal command
        if (type(u_nom) is not np.ndarray or u_nom.dtype != np.float64 or u_nom.shape != (n,)
                or not math.isfinite(float(u_nom @ u_nom))):
            u_nom = array(u_nom, "nominal command", 1, n)
        out = self._core.apply(q_arr, u_nom, obs, time_s)
        return ControlStep(
            u=out.u, u_nominal=u_nom, h=out.h, slack=out.slack, active=out.active,
            timings={"barrier": out.barrier_time, "nominal": t1 - t0, "qp": out.qp_time},
        )
