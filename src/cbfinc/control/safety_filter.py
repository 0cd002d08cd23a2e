"""The CBF-QP on a given nominal command: the one filter every CBF-QP controller runs.

:class:`QpSafetyCore` takes any nominal command u_nom [rad/s] (an LQR's, a teleoperator's, a
policy's), evaluates the barrier h(q, o) with its Lie derivative, forms the condition
L_f h + L_g h·u + α h <= 0 (:class:`~cbfinc.control.cbf_constraint.CbfConstraint`) and solves

    min_u ‖u − u_nom‖² + p·r   s.t.  a·u + b <= r,  r >= 0,  |u_i| <= u_max_i

exactly (:mod:`cbfinc.control.qp_solver`). The planner's controller
:class:`~cbfinc.control.cbf_filter.CbfQpFilter` is its nominal plus this core; the public
:class:`cbfinc.SafetyFilter` (``cbfinc.methods.safety_filter``) is this core with the robot, a
learned barrier and the observation checks around it. For the learned state barrier on a
:class:`~cbfinc.geometry.clearance.Clearance` the whole step is one compiled kernel
(:func:`~cbfinc.compiled.cbf_qp_kernel.cbf_filter_step`; the same operations as the planner's
fused step, which adds the LQR in front).
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

from cbfinc._checks import bounds
from cbfinc.compiled import StateMlpSpec, spec_of
from cbfinc.compiled import cbf_qp_kernel as _cbf_qp_kernel
from cbfinc.compiled.cbf_qp_kernel import OK
from cbfinc.control.cbf_constraint import CbfConstraint
from cbfinc.control.qp_solver import solve_cbf_qp_unchecked
from cbfinc.errors import InvalidInputError

#: Solver outcomes of one filter call (:attr:`FilterOutcome.status`).
STATUS_NOMINAL = "nominal"      # the constraint did not bind: u = clip(u_nom) to the box
STATUS_CORRECTED = "corrected"  # the constraint bound and was met exactly (λ in (0, p))
STATUS_RELAXED = "relaxed"      # unattainable at the slack price: met up to the slack r > 0
STATUSES = (STATUS_NOMINAL, STATUS_CORRECTED, STATUS_RELAXED)


class FilterOutcome(NamedTuple):
    """What one call of :meth:`QpSafetyCore.apply` computed.

    Attributes:
        u: (n,) filtered command [rad/s], inside the box.
        h: barrier value at (q, o) (h < 0 safe).
        lie_f: L_f h, the drift of h that does not depend on u [1/s] (0: static barrier).
        slack: the relaxation r >= 0 of the condition.
        multiplier: the KKT multiplier λ ∈ [0, p] of the condition.
        active: the filter changed the command (u != u_nom).
        status: one of :data:`STATUSES`.
        barrier_time, qp_time: wall time of the barrier (with L_f h) and of the QP [s].
    """

    u: np.ndarray
    h: float
    lie_f: float
    slack: float
    multiplier: float
    active: bool
    status: str
    barrier_time: float
    qp_time: float


def _status(slack: float, multiplier: float) -> str:
    if slack > 0.0:
        return STATUS_RELAXED
    return STATUS_CORRECTED if multiplier > 0.0 else STATUS_NOMINAL


class QpSafetyCore:
    """The CBF-QP on a given nominal command (module docstring).

    Args:
        barrier: a :class:`~cbfinc.control.barrier.Barrier` (``value_and_grad``; optional
            ``lie_f``).
        u_max: (n,) joint velocity bounds [rad/s], entries > 0: the box of the QP.
        alpha: class-K gain α > 0 [1/s].
        penalty: the slack price p > 0.
        compiled: allow the compiled kernel (False: a caller with its own kernel, the
            planner's :class:`~cbfinc.control.cbf_filter.CbfQpFilter`, does not build a second).
    """

    def __init__(self, barrier: Any, u_max: Any, alpha: float, penalty: float, *,
                 compiled: bool = True) -> None:
        if not callable(getattr(barrier, "value_and_grad", None)):
            raise InvalidInputError(
                f"barrier: must provide value_and_grad(q, obs), got {type(barrier).__name__}")
        self.barrier = barrier
        self._u_max = bounds(u_max, "u_max").copy()
        self._u_max.flags.writeable = False
        self._neg_u_max = -self._u_max
        self.n = int(self._u_max.shape[0])
        self.alpha = float(alpha)
        self.penalty = float(penalty)
        self._lie_f = getattr(barrier, "lie_f", None)
        self._fused = self._fused_network() if compiled else None

    @property
    def u_max(self) -> np.ndarray:
        """(n,) joint velocity bounds [rad/s] (read-only)."""
        return self._u_max

    def _fused_network(self) -> StateMlpSpec | None:
        """The packed network when the step can be one kernel: numba on, no drift term, a
        compiled state MLP of n joints (:meth:`StateCbfBarrier.compiled_spec
        <cbfinc.cbf.barrier.StateCbfBarrier.compiled_spec>`)."""
        if not _cbf_qp_kernel.USE_NUMBA or self._lie_f is not None:
            return None
        spec = spec_of(self.barrier, "barrier")
        if not isinstance(spec, StateMlpSpec) or spec.n_dof != self.n:
            return None
        fused = spec
        # compile (or load from the disk cache) now, not in the first timed call
        zeros = np.zeros(self.n)
        _cbf_qp_kernel.cbf_filter_step(zeros, 1.0, zeros, zeros, *fused, self._u_max,
                                       self.alpha, self.penalty, np.empty(self.n))
        return fused

    def apply(self, q: np.ndarray, u_nom: np.ndarray, obs: Any, t: float) -> FilterOutcome:
        """Filter ``u_nom`` at (q, obs, t).

        Args:
            q: (n,) finite float64 joint angles [rad] (checked by the caller).
            u_nom: (n,) finite float64 nominal command [rad/s] (checked by the caller).
            obs: the barrier's observation.
            t: time [s] (for L_f h).

        Raises:
            InvalidInputError: the barrier returned a non-finite value or gradient, or a
                gradient of the wrong shape.
        """
        fused = self._fused
        if fused is not None:
            grad, dist = getattr(obs, "grad_q", None), getattr(obs, "distance", None)
            if (type(dist) is float and type(grad) is np.ndarray and grad.dtype == np.float64
                    and grad.shape == (self.n,)):
                u = np.empty(self.n)
                t0 = time.perf_counter()
                status, h, slack, lam, active = _cbf_qp_kernel.cbf_filter_step(
                    q, dist, grad, u_nom, *fused, self._u_max, self.alpha, self.penalty, u)
                t1 = time.perf_counter()
                if status == OK:
                    # one kernel: its whole time is under "barrier"
                    return FilterOutcome(u, h, 0.0, slack, lam, active, _status(slack, lam),
                                         t1 - t0, 0.0)
                # a non-finite barrier: the NumPy path below raises its error
        t0 = time.perf_counter()
        h_raw, grad_raw = self.barrier.value_and_grad(q, obs)
        lie_f = 0.0 if self._lie_f is None else float(self._lie_f(q, obs, t))
        t1 = time.perf_counter()
        con = CbfConstraint.of(h_raw, grad_raw, lie_f, self.alpha, self.n)
        sol = solve_cbf_qp_unchecked(u_nom, con.a, con.b, self._u_max, self._neg_u_max,
                                     self.penalty)
        t2 = time.perf_counter()
        # λ = 0 returns clip(u_nom), the nominal itself when it is inside the box; λ > 0 can
        # still leave u unchanged when every joint the constraint uses is saturated
        active = sol.active and bool(np.any(sol.u != u_nom))
        return FilterOutcome(sol.u, con.h, lie_f, sol.slack, sol.multiplier, active,
                             _status(sol.slack, sol.multiplier), t1 - t0, t2 - t1)


    def apply_then(self, q: np.ndarray, u_nom: np.ndarray, obs: Any, t: float,
                   row: np.ndarray, rhs: float) -> FilterOutcome:
        """:meth:`apply`, then its command projected onto a second condition ``row·u <= rhs``
        [1/s] by the same exact QP (relaxed at the same price): the second condition has the
        last word (the safety net of ``SafetyFilterSettings.distance_margin``); the first
        holds where the projection leaves it.

        Args:
            row: (n,) the condition's row [1/rad]; rhs: its right-hand side [1/s].

        Returns:
            The outcome: ``slack`` the larger of the two, ``multiplier`` the second's when it
            bound, else the first's.
        """
        first = self.apply(q, u_nom, obs, t)
        t0 = time.perf_counter()
        row = np.ascontiguousarray(row, dtype=np.float64)
        sol = solve_cbf_qp_unchecked(first.u, row, -float(rhs), self._u_max, self._neg_u_max,
                                     self.penalty)
        t1 = time.perf_counter()
        if not sol.active:
            return first
        clipped = np.minimum(np.maximum(u_nom, self._neg_u_max), self._u_max)
        slack = max(first.slack, sol.slack)
        return FilterOutcome(sol.u, first.h, first.lie_f, slack, sol.multiplier,
                             bool(np.any(sol.u != clipped)),
                             STATUS_RELAXED if slack > 0.0 else STATUS_CORRECTED,
                             first.barrier_time, first.qp_time + (t1 - t0))
