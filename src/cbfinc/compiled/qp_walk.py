"""The root walk of the one-constraint CBF-QP, written once for Python and for numba.

:func:`cbfinc.control.qp_solver.solve_cbf_qp_unchecked` runs :func:`root_walk` as Python on
Python floats (at n ~ 7 each NumPy call would cost more than the whole walk), and
:mod:`cbfinc.compiled.cbf_qp_kernel` compiles the same function with numba: one source, the
same IEEE operations in the same order, so both paths find the same λ bit for bit. Plain Python
here (no numba import): the NumPy path (``CBFINC_KERNELS=numpy``) imports it too. In the
compiled package so that numba's cache stamp (:func:`cbfinc._numba.kernel_sources_digest`)
covers it.
"""

from __future__ import annotations


def root_walk(u_nom, a, u_max, g0, p, ev_x, ev_w):
    """Root of g(λ) = a·clip(u_nom − λa/2, −u_max, u_max) + b on (0, p] by walking its sorted
    breakpoints, given g(0) = ``g0`` > 0; -1.0 when g(p) > 0 (the slack is cheaper).

    ``u_nom``, ``a``, ``u_max``: (n,) sequences of floats (lists or arrays); ``p``: the slack
    price; ``ev_x``, ``ev_w``: (2n,) scratch for the breakpoints and their slope changes.
    Component i is unclipped for λ in (L_i, H_i), the two λ where u_nom_i − λ a_i / 2 =
    ±u_max_i, and there contributes slope −a_i² / 2 to g; elsewhere it is constant. So g is
    tracked exactly piece by piece from g(0) = g0 until it crosses zero. The breakpoints are
    sorted by (λ, slope change), as Python sorts those tuples (a stable insertion sort: n is
    small).
    """
    m = 0
    slope = 0.0  # -dg/dλ on the current piece
    for i in range(len(u_nom)):
        a_i = a[i]
        if a_i == 0.0:
            continue  # never moves with λ
        un_i, um_i = u_nom[i], u_max[i]
        half = 0.5 * a_i
        w = a_i * half
        if a_i > 0.0:
            lo, hi = (un_i - um_i) / half, (un_i + um_i) / half
        else:
            lo, hi = (un_i + um_i) / half, (un_i - um_i) / half
        if hi <= 0.0 or lo >= p:
            continue  # clipped on all of (0, p)
        if lo <= 0.0:
            slope += w
        else:
            ev_x[m], ev_w[m] = lo, w
            m += 1
        if hi < p:
            ev_x[m], ev_w[m] = hi, -w
            m += 1
    for s in range(1, m):  # stable insertion sort by (x, w)
        x, w = ev_x[s], ev_w[s]
        r = s
        while r > 0 and (ev_x[r - 1] > x or (ev_x[r - 1] == x and ev_w[r - 1] > w)):
            ev_x[r], ev_w[r] = ev_x[r - 1], ev_w[r - 1]
            r -= 1
        ev_x[r], ev_w[r] = x, w
    lam, g = 0.0, g0
    for s in range(m):
        x = ev_x[s]
        g_next = g - slope * (x - lam)
        if g_next <= 0.0:
            # g_next <= 0 < g implies slope > 0; min() guards round-off past the node
            return min(lam + g / slope, x)
        lam, g = x, g_next
        slope += ev_w[s]
    g_end = g - slope * (p - lam)
    if g_end > 0.0:
        return -1.0
    return min(lam + g / slope, p)
