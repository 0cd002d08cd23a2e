"""Exact solvers of the CBF-QP for q̇ = u with a box on u (the filter is control/cbf_filter.py).

The controller of the paper (eq. "qp"), relaxed with a penalised slack so it always has a
solution::

    min_{u, r}  ‖u - u_nom‖² + p r
    s.t.        a·u + b <= r,   r >= 0,   -u_max <= u <= u_max

with a = L_g h = dh/dq (n,) and b = L_f h + α h. One linear constraint plus a box is solved
exactly, without a generic QP solver, from the KKT conditions. With λ the multiplier of the
linear constraint, stationarity in r gives p - λ - μ = 0 with μ >= 0 (multiplier of r >= 0), so
λ ∈ [0, p]; stationarity in u with the box gives

    u(λ) = clip(u_nom - λ a / 2, -u_max, u_max).

g(λ) = a·u(λ) + b is continuous, piecewise linear and non-increasing in λ (each term
a_i clip(u_nom_i - λ a_i / 2) is). Complementarity then leaves three cases:

* g(0) <= 0: the nominal (clipped) command already satisfies the constraint; λ = 0, r = 0.
* g(p) > 0: even the most aggressive correction allowed by the penalty cannot meet it; λ = p and
  the slack is r = g(p) > 0 (μ = 0).
* otherwise the root g(λ*) = 0 in (0, p] is found exactly: g is linear between the breakpoints
  λ = 2 (u_nom_i ∓ u_max_i) / a_i where a component enters or leaves the box. The single-instance
  solver walks the sorted breakpoints tracking g and its slope; the batch solver evaluates g at
  all sorted breakpoints at once and interpolates on the bracketing piece. Both are exact up to
  round-off, and the two independent implementations cross-check each other in the tests.

At n = 7 the solve itself takes ~2 µs (inactive) to ~7 µs (root search), ~5-11 µs through the
validating public function (benchmarks/bench_qp.py), against ~0.8 ms for SciPy's SLSQP; that
matters because the planner's inner loop filters every control step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbfinc._checks import array, bounds, positive, real
from cbfinc.compiled.qp_walk import root_walk
from cbfinc.errors import InvalidInputError

# Batched root finding materialises a (rows, 2n + 2, n) array; chunk so memory stays bounded
# (4096 rows x 16 x 7 doubles ≈ 3.7 MB at n = 7).
_BATCH_CHUNK = 4096


@dataclass(frozen=True)
class QpSolution:
    """Solution of one CBF-QP.

    Attributes:
        u: (n,) optimal command [rad/s].
        slack: optimal relaxation r >= 0 (> 0 only when a·u + b <= 0 is unattainable at the
            price p, i.e. λ = p).
        active: True when the linear constraint binds (λ > 0).
        multiplier: λ ∈ [0, p], the KKT multiplier of a·u + b <= r.
    """

    u: np.ndarray
    slack: float
    active: bool
    multiplier: float


@dataclass(frozen=True)
class QpBatchSolution:
    """Solutions of N independent CBF-QPs (row k solves instance k).

    Attributes:
        u: (N, n) optimal commands [rad/s].
        slack: (N,) optimal relaxations r >= 0.
        active: (N,) bool, linear constraint binds (λ > 0).
        multiplier: (N,) λ ∈ [0, p].
    """

    u: np.ndarray
    slack: np.ndarray
    active: np.ndarray
    multiplier: np.ndarray


def solve_cbf_qp_unchecked(
    u_nom: np.ndarray,
    a: np.ndarray,
    b: float,
    u_max: np.ndarray,
    neg_u_max: np.ndarray,
    penalty: float,
) -> QpSolution:
    """:func:`solve_cbf_qp` without input checks, for callers that validated already.

    The hot path of the filter: ``u_nom``, ``a``, ``u_max`` finite float64 (n,) arrays,
    ``neg_u_max == -u_max``, ``u_max > 0``, ``b`` finite and ``penalty > 0``.
    """
    u0 = np.minimum(np.maximum(u_nom, neg_u_max), u_max)
    g0 = float(a @ u0) + b
    if g0 <= 0.0:
        return QpSolution(u0, 0.0, False, 0.0)
    # on Python floats: at n ~ 7 each NumPy call costs more than the whole walk
    n = len(u_nom)
    lam_star = root_walk(u_nom.tolist(), a.tolist(), u_max.tolist(), g0, penalty,
                         [0.0] * (2 * n), [0.0] * (2 * n))
    if lam_star < 0.0:
        # g(p) > 0: the slack is cheaper than meeting the constraint. Recompute g(p) from u
        # directly (not from the walk's running sum) so slack and u agree to round-off.
        up = np.minimum(np.maximum(u_nom - (0.5 * penalty) * a, neg_u_max), u_max)
        return QpSolution(up, max(float(a @ up) + b, 0.0), True, penalty)
    u = np.minimum(np.maximum(u_nom - (0.5 * lam_star) * a, neg_u_max), u_max)
    return QpSolution(u, 0.0, True, lam_star)


def solve_cbf_qp(u_nom: Any, a: Any, b: float, u_max: Any, penalty: float) -> QpSolution:
    """Solve min ‖u - u_nom‖² + p r s.t. a·u + b <= r, r >= 0, |u| <= u_max exactly.

    Args:
        u_nom: (n,) nominal command [rad/s] (may lie outside the box).
        a: (n,) constraint gradient, L_g h = dh/dq [1/rad]; a = 0 is allowed.
        b: constraint offset L_f h + α h [1/s].
        u_max: (n,) box bound [rad/s], entries > 0 (a scalar is broadcast).
        penalty: slack price p > 0.

    Returns:
        The :class:`QpSolution` (u, slack r, active, multiplier λ).
    """
    fast = _fast_inputs(u_nom, a, b, u_max, penalty)
    if fast is None:
        # Unusual input (wrong type or shape, scalar u_max, non-finite, overflow): the full
        # checks either raise an error naming the field or return the converted values.
        u_arr = array(u_nom, "u_nom", 1)
        n = u_arr.shape[0]
        if n == 0:
            raise InvalidInputError(f"u_nom: must not be empty, got shape {u_arr.shape}")
        a_arr = array(a, "a", 1, n)
        bound = bounds(u_max, "u_max", n)
        fast = (u_arr, a_arr, real(b, "b"), bound, positive(penalty, "penalty"))
    u_arr, a_arr, b_f, bound, p = fast
    return solve_cbf_qp_unchecked(u_arr, a_arr, b_f, bound, -bound, p)


def _fast_inputs(
    u_nom: Any, a: Any, b: Any, u_max: Any, penalty: Any
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, float] | None:
    # Cheap acceptance test for the common, valid call (float64 (n,) arrays, float scalars);
    # None sends the call through the full, message-producing checks. Full validation costs
    # ~6 µs at n = 7, as much as the solve itself.
    if type(b) is not float or type(penalty) is not float:
        return None
    if not (math.isfinite(b) and math.isfinite(penalty) and penalty > 0.0):
        return None
    try:
        u_arr = np.asarray(u_nom, dtype=np.float64)
        a_arr = np.asarray(a, dtype=np.float64)
        bound = np.asarray(u_max, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if u_arr.ndim != 1 or u_arr.shape[0] == 0:
        return None
    if a_arr.shape != u_arr.shape or bound.shape != u_arr.shape:
        return None
    # A sum of squares is finite iff every entry is (nan propagates, inf² = inf, and no inf - inf
    # can occur, so no floating-point warning either); only an overflow of entries > 1e154
    # gives a false alarm, and the full checks then accept them.
    v = np.concatenate((u_arr, a_arr, bound))
    # min() over a Python list is ~3x cheaper than ndarray.min() at n ~ 7 (nan is caught above).
    if not math.isfinite(float(v @ v)) or not min(bound.tolist()) > 0.0:
        return None
    return u_arr, a_arr, b, bound, penalty


def _solve_batch_chunk(
    U: np.ndarray, A: np.ndarray, b: np.ndarray, u_max: np.ndarray, p: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    # Same case analysis as solve_cbf_qp_unchecked, applied row-wise with masks.
    N, n = U.shape
    lo = -u_max
    half_A = 0.5 * A
    u0 = np.minimum(np.maximum(U, lo), u_max)
    g0 = np.einsum("ij,ij->i", A, u0) + b
    up = np.minimum(np.maximum(U - p * half_A, lo), u_max)
    gp = np.einsum("ij,ij->i", A, up) + b
    inactive = g0 <= 0.0
    saturated = ~inactive & (gp > 0.0)
    root = ~inactive & ~saturated

    u = np.where(inactive[:, None], u0, up)
    slack = np.where(saturated, gp, 0.0)
    lam_out = np.where(inactive, 0.0, p)

    if np.any(root):
        Ur, Ar, hAr, br = U[root], A[root], half_A[root], b[root]
        m = Ur.shape[0]
        den = np.where(Ar != 0.0, hAr, np.inf)
        lam = np.empty((m, 2 * n + 2))
        lam[:, 0] = 0.0
        lam[:, -1] = p
        lam[:, 1 : n + 1] = (Ur - u_max) / den
        lam[:, n + 1 : -1] = (Ur + u_max) / den
        inner = lam[:, 1:-1]
        np.minimum(np.maximum(inner, 0.0, out=inner), p, out=inner)
        inner.sort(axis=1)
        V = np.minimum(np.maximum(Ur[:, None, :] - lam[:, :, None] * hAr[:, None, :], lo), u_max)
        G = np.einsum("kjn,kn->kj", V, Ar) + br[:, None]
        G[:, 0] = g0[root]
        G[:, -1] = gp[root]
        k = np.argmax(G <= 0.0, axis=1)
        rows = np.arange(m)
        lam_lo, lam_hi = lam[rows, k - 1], lam[rows, k]
        g_lo, g_hi = G[rows, k - 1], G[rows, k]
        lam_star = lam_lo + g_lo * (lam_hi - lam_lo) / (g_lo - g_hi)
        u[root] = np.minimum(np.maximum(Ur - lam_star[:, None] * hAr, lo), u_max)
        lam_out[root] = lam_star
    return u, slack, ~inactive, lam_out


def solve_cbf_qp_batch(U_nom: Any, A: Any, b: Any, u_max: Any, penalty: float) -> QpBatchSolution:
    """Solve N independent CBF-QPs (same box and penalty) with vectorised NumPy.

    Args:
        U_nom: (N, n) nominal commands [rad/s].
        A: (N, n) constraint gradients [1/rad].
        b: (N,) constraint offsets [1/s].
        u_max: (n,) box bound [rad/s], entries > 0 (a scalar is broadcast).
        penalty: slack price p > 0.

    Returns:
        :class:`QpBatchSolution`; row k equals ``solve_cbf_qp(U_nom[k], A[k], b[k], ...)`` up to
        round-off.
    """
    U = array(U_nom, "U_nom", 2)
    N, n = U.shape
    A_arr = array(A, "A", 2, n)
    if A_arr.shape[0] != N:
        raise InvalidInputError(f"A: must have shape ({N}, {n}), got shape {A_arr.shape}")
    b_arr = array(b, "b", 1, N)
    bound = bounds(u_max, "u_max", n)
    p = positive(penalty, "penalty")
    u = np.empty((N, n))
    slack = np.empty(N)
    active = np.empty(N, dtype=bool)
    lam = np.empty(N)
    for s in range(0, N, _BATCH_CHUNK):
        e = min(s + _BATCH_CHUNK, N)
        u[s:e], slack[s:e], active[s:e], lam[s:e] = _solve_batch_chunk(
            U[s:e], A_arr[s:e], b_arr[s:e], bound, p
        )
    return QpBatchSolution(u=u, slack=slack, active=active, multiplier=lam)

