"""Minimum uniform scaling factors between link ellipsoids and boxes (or the floor), exactly.

The hand-crafted CBF baseline (after Dai et al. 2023) measures how far an ellipsoid
E = {x : (x − c)ᵀA(x − c) <= 1} is from an obstacle O by the smallest factor α by which E,
scaled about its centre c, touches O:

    α² = min_{x ∈ O} (x − c)ᵀ A (x − c),        α > 1 ⇔ E and O are disjoint.

For a box O = {x : |Rᵀ(x − b)|_i <= h_i} this is a strictly convex 3-D QP with bound
constraints in the box frame (y = Rᵀ(x − b), A_b = RᵀAR, c_b = Rᵀ(c − b)). Its minimiser has
some set of coordinates at a bound (−h_i or +h_i) and the others stationary; for each of the 27
patterns (free / lower / upper per axis) the stationary free coordinates solve a ≤ 3×3 linear
system. Every pattern whose solution lies in the box is a feasible point, and the true
minimiser is one of them, so the smallest objective over the feasible candidates is the exact
minimum (no iteration, no tolerance on multipliers; all-fixed patterns, the 8 corners, are
always feasible). For the floor (the half-space z <= 0) it is closed-form:
α = c_z / sqrt((A⁻¹)_zz) for c_z > 0, else 0, at x* = c − c_z A⁻¹e_z / (A⁻¹)_zz.

Gradient. The obstacle set does not move with the robot, so by the envelope theorem the
derivative of α² with respect to the ellipsoid's pose is that of the objective with x* held
fixed. Seen from the link, the fixed world point x* moves with minus the velocity v(x*) of the
link-attached point at x*, hence dα²/dq = −2 wᵀ J_p(x*) with w = A(x* − c) (world frame) and
dα/dq = −wᵀ J_p(x*) / α. The kernels return x* and w; the caller multiplies by the Jacobian.
A box moving at velocity v gives ∂α/∂t = wᵀv / α the same way. α = 0 (the centre inside the
obstacle) has no gradient (w = 0 there).

Ellipsoids are fitted to the links once (:func:`fit_ellipsoid`, Khachiyan's minimum-volume
enclosing ellipsoid, then grown so that every point is inside exactly).

The kernels are compiled with numba (``cache=True``); without numba the same Python functions
run uncompiled (slow, same results; ``kernel.py_func`` runs one uncompiled under numba).
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc._numba import numba_enabled
from cbfinc.errors import InvalidInputError

#: True when the numba kernels are in use; False: the same functions, interpreted
#: (numba not installed, or CBFINC_KERNELS=numpy: see :mod:`cbfinc._numba`).
USE_NUMBA = numba_enabled()
if USE_NUMBA:
    from cbfinc._numba import cached_njit


def _jit(func):
    """Compile ``func`` with numba (cached on disk) when available, else return it as is."""
    return cached_njit(func, nogil=False) if USE_NUMBA else func


#: Relative tolerance with which a pattern's stationary point counts as inside the box; the
#: point is then clipped, so α is never taken at an infeasible point.
_FEAS_TOL = 1e-12


def fit_ellipsoid(points: np.ndarray, tol: float = 1e-4, max_iter: int = 100_000
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-volume ellipsoid enclosing ``points`` (Khachiyan's algorithm), made exact.

    Khachiyan's barycentric coordinate ascent converges to the minimum-volume enclosing
    ellipsoid; stopped at relative step ``tol`` it may leave points marginally outside, so the
    result is scaled up by the largest (x − c)ᵀA(x − c) over the points: every point is then
    inside (value <= 1 up to rounding). Deterministic (no randomness, fixed iteration order).
    The default ``tol`` = 1e-4 takes ~0.3 s per Panda link; on those links the volume is within
    0.03% of the one at 1e-7 (which takes ~3 s), so the tighter fit is not worth its time.

    Args:
        points: (P, 3) points [m], P >= 4, not all on one plane.
        tol: stopping threshold on the largest coordinate step.
        max_iter: iteration cap.

    Returns:
        (A, c): (3, 3) symmetric positive definite shape matrix [1/m²] and (3,) centre [m] of
        E = {x : (x − c)ᵀA(x − c) <= 1}.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 4 or not np.all(np.isfinite(P)):
        raise InvalidInputError(f"points: must be (P, 3) finite with P >= 4, got {P.shape}")
    N = len(P)
    Q = np.vstack([P.T, np.ones(N)])  # (4, N) lifted points
    if np.linalg.matrix_rank(Q) < 4:
        raise InvalidInputError("points: must not all lie on one plane")
    u = np.full(N, 1.0 / N)
    for _ in range(max_iter):
        X = (Q * u) @ Q.T
        M = np.einsum("ij,ji->i", Q.T, np.linalg.solve(X, Q))
        j = int(np.argmax(M))
        step = (M[j] - 4.0) / (4.0 * (M[j] - 1.0))
        if step <= tol:
            break
        u *= 1.0 - step
        u[j] += step
    c = P.T @ u
    A = np.linalg.inv((P.T * u) @ P - np.outer(c, c)) / 3.0
    d = P - c
    A = A / float(np.max(np.einsum("ij,jk,ik->i", d, A, d)))
    return 0.5 * (A + A.T), c


def ellipsoid_volume(A: np.ndarray) -> float:
    """Volume [m³] of {x : (x − c)ᵀA(x − c) <= 1} for a (3, 3) positive definite A."""
    return 4.0 / 3.0 * math.pi / math.sqrt(float(np.linalg.det(A)))


@_jit
def box_scaling(A, c, R, b, h, x_out, w_out):
    """α for one world ellipsoid (A (3, 3), c (3,)) and one box (R (3, 3) box-to-world, centre
    b (3,), half extents h (3,)); writes x* (3,) and w = A(x* − c) (3,) into the outputs."""
    cb = np.empty(3)
    for a in range(3):
        cb[a] = R[0, a] * (c[0] - b[0]) + R[1, a] * (c[1] - b[1]) + R[2, a] * (c[2] - b[2])
    Ab = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            s = 0.0
            for m in range(3):
                for n in range(3):
                    s += R[m, i] * A[m, n] * R[n, k]
            Ab[i, k] = s
    best = math.inf
    y_best = np.zeros(3)
    y = np.empty(3)
    free = np.empty(3, dtype=np.int64)
    M = np.empty((3, 4))
    for pat in range(27):
        p = pat
        nf = 0
        for a in range(3):
            s = p % 3 - 1  # -1 lower bound, 0 free, +1 upper bound
            p //= 3
            if s == 0:
                free[nf] = a
                nf += 1
                y[a] = 0.0
            else:
                y[a] = s * h[a]
        # stationary free coordinates: A_SS (y_S − c_S) = −A_SF (y_F − c_F)
        for r in range(nf):
            i = free[r]
            rhs = 0.0
            for k in range(3):
                is_free = False
                for r2 in range(nf):
                    if free[r2] == k:
                        is_free = True
                if not is_free:
                    rhs -= Ab[i, k] * (y[k] - cb[k])
            for r2 in range(nf):
                M[r, r2] = Ab[i, free[r2]]
            M[r, 3] = rhs
        # Gaussian elimination with partial pivoting on the nf × nf system (A_SS is SPD)
        for col in range(nf):
            piv = col
            for r in range(col + 1, nf):
                if abs(M[r, col]) > abs(M[piv, col]):
                    piv = r
            if piv != col:
                for k in range(4):
                    M[col, k], M[piv, k] = M[piv, k], M[col, k]
            for r in range(col + 1, nf):
                f = M[r, col] / M[col, col]
                for k in range(col, 4):
                    M[r, k] -= f * M[col, k]
        ok = True
        for col in range(nf - 1, -1, -1):
            s = M[col, 3]
            for k in range(col + 1, nf):
                s -= M[col, k] * M[k, 3]
            M[col, 3] = s / M[col, col]
            a = free[col]
            v = cb[a] + M[col, 3]
            if abs(v) > h[a] * (1.0 + _FEAS_TOL):
                ok = False
            y[a] = min(max(v, -h[a]), h[a])
        if not ok:
            continue
        f = 0.0
        for i in range(3):
            for k in range(3):
                f += (y[i] - cb[i]) * Ab[i, k] * (y[k] - cb[k])
        if f < best:
            best = f
            for a in range(3):
                y_best[a] = y[a]
    for i in range(3):
        x_out[i] = b[i] + R[i, 0] * y_best[0] + R[i, 1] * y_best[1] + R[i, 2] * y_best[2]
    for i in range(3):
        w_out[i] = (A[i, 0] * (x_out[0] - c[0]) + A[i, 1] * (x_out[1] - c[1])
                    + A[i, 2] * (x_out[2] - c[2]))
    return math.sqrt(max(best, 0.0))


@_jit
def floor_scaling(Ainv, c, x_out, w_out):
    """α for one world ellipsoid (A⁻¹ (3, 3), centre c (3,)) and the half-space z <= 0."""
    s = Ainv[2, 2]
    if c[2] <= 0.0:
        for i in range(3):
            x_out[i] = c[i]
            w_out[i] = 0.0
        return 0.0
    for i in range(3):
        x_out[i] = c[i] - c[2] * Ainv[i, 2] / s
    w_out[0] = 0.0
    w_out[1] = 0.0
    w_out[2] = -c[2] / s
    return c[2] / math.sqrt(s)


@_jit
def all_scalings(P, ell_joint, ell_c, ell_A, ell_Ainv, box_R, box_b, box_h, floor,
                  alpha, X, W, C):
    """Every ellipsoid-obstacle α at one configuration.

    Args:
        P: (J, 12) world joint poses (rotation column by column, then translation).
        ell_joint: (E,) joint of each ellipsoid; ell_c (E, 3), ell_A, ell_Ainv (E, 3, 3): its
            centre, shape matrix and inverse in that joint's frame.
        box_R, box_b, box_h: (K, 3, 3), (K, 3), (K, 3) the boxes.
        floor: (E,) bool, whether ellipsoid e is checked against the floor z <= 0.
        alpha: (E, K + 1) output, column K the floor (inf where unchecked); X, W: (E, K + 1, 3)
            outputs x* and w; C: (E, 3) output world centres.
    """
    E = len(ell_joint)
    K = len(box_b)
    Rw = np.empty((3, 3))
    Aw = np.empty((3, 3))
    Aiw = np.empty((3, 3))
    T = np.empty((3, 3))
    for e in range(E):
        j = ell_joint[e]
        for i in range(3):
            for k in range(3):
                Rw[i, k] = P[j, 3 * k + i]
        for i in range(3):
            C[e, i] = (P[j, 9 + i] + Rw[i, 0] * ell_c[e, 0] + Rw[i, 1] * ell_c[e, 1]
                       + Rw[i, 2] * ell_c[e, 2])
        for src in range(2):
            L = ell_A[e] if src == 0 else ell_Ainv[e]
            out = Aw if src == 0 else Aiw
            for i in range(3):
                for k in range(3):
                    T[i, k] = Rw[i, 0] * L[0, k] + Rw[i, 1] * L[1, k] + Rw[i, 2] * L[2, k]
            for i in range(3):
                for k in range(3):
                    out[i, k] = T[i, 0] * Rw[k, 0] + T[i, 1] * Rw[k, 1] + T[i, 2] * Rw[k, 2]
        for kb in range(K):
            alpha[e, kb] = box_scaling(Aw, C[e], box_R[kb], box_b[kb], box_h[kb], X[e, kb],
                                        W[e, kb])
        if floor[e]:
            alpha[e, K] = floor_scaling(Aiw, C[e], X[e, K], W[e, K])
        else:
            alpha[e, K] = math.inf
            for i in range(3):
                X[e, K, i] = 0.0
                W[e, K, i] = 0.0
