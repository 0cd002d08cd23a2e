"""One CBF-QP filter step of the learned state CBF, fused into one compiled kernel.

The planner's learned steer filters the nominal LQR with the sCBF-INF barrier at every control
step: a ReLU MLP h(q, d) with its hand-written backward pass (cbf/numpy_mlp.py), the chain rule
dh/dq = ∂h/∂q + ∂h/∂d · ∂d/∂q, the saturated LQR (control/lqr.py), the constraint a·u + b <= r
(control/cbf_constraint.py) and the exact one-constraint QP (control/qp_solver.py). Written
with NumPy that is ~40 small calls whose fixed cost (~1 µs each) dominates at this size (a
3×48 MLP is ~10 k flops). Here it is one ``numba`` kernel on the same weights, doing the same
operations; :class:`FusedStateCbfStep` holds the filter's packed parts (its
:class:`~cbfinc.compiled.CbfQpSpec`: the barrier packs its own network) and calls it.

Exactness: the QP walk, the LQR (a diagonal gain) and the integration are the same IEEE
operations as the NumPy path. The MLP's matrix-vector products are plain sequential sums here,
while NumPy's go through BLAS (blocked, vectorised sums), so h and dh/dq agree to round-off
(~1e-15 relative; tests/test_fast_rollout.py checks 1e-12), not bit for bit. With
``CBFINC_KERNELS=numpy`` (:mod:`cbfinc._numba`) there is no kernel: the filter runs the NumPy
classes themselves.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc._numba import numba_enabled
from cbfinc.compiled.specs import CbfQpSpec

#: True when the fused kernel is compiled; False: the filter keeps its NumPy path.
USE_NUMBA = numba_enabled()

#: Status codes of the kernel.
OK, BAD_BARRIER, BAD_NOMINAL = 0, 1, 2


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.qp_walk import root_walk

    _walk = _jit(root_walk)

    @_jit
    def _root_walk(u_nom, a, u_max, g0, p):
        """Root of g on (0, p], or -1.0 when g(p) > 0 (:func:`.qp_walk.root_walk`, the
        source the NumPy path runs too)."""
        n = u_nom.shape[0]
        return _walk(u_nom, a, u_max, g0, p, np.empty(2 * n), np.empty(2 * n))

    @_jit
    def _clip_step(u_nom, a, lam, u_max, u):
        """u = clip(u_nom − (λ/2)·a, −u_max, u_max), as ``np.minimum(np.maximum(...))``."""
        half = 0.5 * lam
        for i in range(u.shape[0]):
            u[i] = min(max(u_nom[i] - half * a[i], -u_max[i]), u_max[i])

    @_jit
    def _dot(x, y):
        s = 0.0
        for i in range(x.shape[0]):
            s += x[i] * y[i]
        return s

    @_jit
    def clipped_lqr(q, goal, gain, u_max, u_nom):
        """The saturated LQR command at (n,) q toward (n,) goal into (n,) ``u_nom``:
        clip(K (goal − q), −u_max, u_max) (control/lqr.py's operations). Returns ‖u_nom‖²
        (not finite where the command is not)."""
        n = q.shape[0]
        dd = 0.0
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += (goal[j] - q[j]) * gain[i, j]
            u_nom[i] = min(max(s, -u_max[i]), u_max[i])
            dd += u_nom[i] * u_nom[i]
        return dd

    @_jit
    def _state_barrier(q, d, d_grad, weights, weights_t, biases, dims, w_out, b_out, a):
        """h of the packed MLP at [q, d]; fills (n,) ``a`` = dh/dq = ∂h/∂q + ∂h/∂d·∂d/∂q.

        Returns (finite, h): finite is False when h or its gradient is not finite.
        """
        n = q.shape[0]
        L = dims.shape[0]
        # rows 0..L: the layers' inputs (row 0 = x = [q, d]) and the last one's output; row
        # L + 1: the backward gradient g; row L + 2: the next g being accumulated
        buf = np.empty((L + 3, weights.shape[1]))
        masks = np.empty((L, weights.shape[1]), dtype=np.bool_)
        for i in range(n):
            buf[0, i] = q[i]
        buf[0, n] = d
        # forward: z = W a + b, keep the ReLU mask. Accumulated column by column from the
        # transposed weights (each z_r is still the sum over c in order), so that the inner
        # loop runs over contiguous rows and vectorises
        for layer in range(L):
            rows, cols = dims[layer, 0], dims[layer, 1]
            z = buf[layer + 1]
            for r in range(rows):
                z[r] = 0.0
            for c in range(cols):
                x = buf[layer, c]
                for r in range(rows):
                    z[r] += weights_t[layer, c, r] * x
            for r in range(rows):
                zr = z[r] + biases[layer, r]
                on = zr > 0.0
                masks[layer, r] = on
                # z·mask as NumPy does: a nan input stays nan (and h then fails its check)
                z[r] = zr * (1.0 if on else 0.0)
        last = dims[L - 1, 0]
        h = 0.0
        for r in range(last):
            h += w_out[r] * buf[L, r]
        h += b_out
        # backward: g ← (g ⊙ mask) W, from the output to the input
        g, nxt = buf[L + 1], buf[L + 2]
        for r in range(last):
            g[r] = w_out[r]
        for layer in range(L - 1, -1, -1):
            rows, cols = dims[layer, 0], dims[layer, 1]
            for c in range(cols):
                nxt[c] = 0.0
            for r in range(rows):
                if masks[layer, r]:
                    gr = g[r]
                    for c in range(cols):
                        nxt[c] += gr * weights[layer, r, c]
            for c in range(cols):
                g[c] = nxt[c]
        for i in range(n):
            a[i] = g[i] + g[n] * d_grad[i]
        check = h + 0.0
        for i in range(n):
            check += a[i]
        return math.isfinite(check), h

    @_jit
    def _relaxed_qp(u_nom, a, b, u_max, penalty, u):
        """The exact one-constraint QP (qp_solver.solve_cbf_qp_unchecked) on a finite (n,)
        ``u_nom``; fills (n,) ``u``. Returns (slack, λ, changed): changed is u != u_nom (λ > 0
        can leave u unchanged when the joints it uses are saturated)."""
        _clip_step(u_nom, a, 0.0, u_max, u)
        g0 = _dot(a, u) + b
        if g0 <= 0.0:
            return 0.0, 0.0, False
        lam = _root_walk(u_nom, a, u_max, g0, penalty)
        slack = 0.0
        if lam < 0.0:
            lam = penalty
            _clip_step(u_nom, a, penalty, u_max, u)
            slack = max(_dot(a, u) + b, 0.0)
        else:
            _clip_step(u_nom, a, lam, u_max, u)
        changed = False
        for i in range(u.shape[0]):
            if u[i] != u_nom[i]:
                changed = True
        return slack, lam, changed

    @_jit
    def cbf_qp_step(q, d, d_grad, goal, weights, weights_t, biases, dims, w_out, b_out, gain, u_max,
                    alpha, penalty, u, u_nom):
        """One filter step; fills (n,) ``u`` and ``u_nom``; returns (status, h, slack, λ).

        Args: q (n,) [rad], d [m] and d_grad (n,) [m/rad] (the observed clearance), goal (n,)
        [rad], the packed MLP (:class:`~cbfinc.compiled.StateMlpSpec`), gain (n, n) LQR gain
        [1/s], u_max (n,) [rad/s], α [1/s], slack price p.

        Returns:
            (status, h, slack r, λ, active): status :data:`OK`, or :data:`BAD_BARRIER` /
            :data:`BAD_NOMINAL` when h, its gradient or the nominal command is not finite (the
            caller then raises the NumPy path's error); active: λ > 0 and u != u_nom.
        """
        n = q.shape[0]
        a = np.empty(n)
        finite, h = _state_barrier(q, d, d_grad, weights, weights_t, biases, dims, w_out,
                                   b_out, a)
        if not finite:
            return BAD_BARRIER, h, 0.0, 0.0, False
        # the constraint a·u + b <= r, b = α h (no L_f h: a static barrier)
        b = 0.0 + alpha * h
        if not math.isfinite(clipped_lqr(q, goal, gain, u_max, u_nom)):
            return BAD_NOMINAL, h, 0.0, 0.0, False
        slack, lam, changed = _relaxed_qp(u_nom, a, b, u_max, penalty, u)
        return OK, h, slack, lam, changed

    @_jit
    def cbf_filter_step(q, d, d_grad, u_nom, weights, weights_t, biases, dims, w_out, b_out,
                        u_max, alpha, penalty, u):
        """:func:`cbf_qp_step` on a given finite (n,) nominal command ``u_nom`` [rad/s] (the
        public safety filter's: any nominal); fills (n,) ``u``.

        Returns:
            (status, h, slack, λ, active) as :func:`cbf_qp_step` (never :data:`BAD_NOMINAL`:
            the caller checks ``u_nom``).
        """
        a = np.empty(q.shape[0])
        finite, h = _state_barrier(q, d, d_grad, weights, weights_t, biases, dims, w_out,
                                   b_out, a)
        if not finite:
            return BAD_BARRIER, h, 0.0, 0.0, False
        slack, lam, changed = _relaxed_qp(u_nom, a, 0.0 + alpha * h, u_max, penalty, u)
        return OK, h, slack, lam, changed
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    cbf_qp_step = cbf_filter_step = clipped_lqr = None


class FusedStateCbfStep:
    """The packed parts of one learned filter (a :class:`~cbfinc.compiled.CbfQpSpec`: see
    :meth:`CbfQpFilter.compiled_spec <cbfinc.control.cbf_filter.CbfQpFilter.compiled_spec>`),
    for :func:`cbf_qp_step`. Build only when :data:`USE_NUMBA`.

    Args:
        spec: the filter's spec (the barrier's packed network, the LQR, α, slack price).
    """

    def __init__(self, spec: CbfQpSpec) -> None:
        self.spec = spec
        (self.weights, self.weights_t, self.biases, self.dims, self.w_out,
         self.b_out) = spec.barrier
        self.gain, self.u_max = spec.nominal
        self.alpha, self.penalty = spec.alpha, spec.penalty
        self.n = int(self.u_max.shape[0])
        # compile (or load from the disk cache) now, not in the first timed control step
        zeros = np.zeros(self.n)
        self(zeros, 1.0, zeros, zeros)

    def __call__(self, q: np.ndarray, d: float, d_grad: np.ndarray, goal: np.ndarray
                 ) -> tuple[int, float, float, float, bool, np.ndarray, np.ndarray]:
        """(status, h, slack, λ, active, u, u_nom) at (n,) q toward (n,) goal with clearance
        (d [m], d_grad (n,) [m/rad]); see :func:`cbf_qp_step`."""
        u = np.empty(self.n)
        u_nom = np.empty(self.n)
        status, h, slack, lam, active = cbf_qp_step(
            q, d, d_grad, goal, self.weights, self.weights_t, self.biases, self.dims,
            self.w_out, self.b_out, self.gain, self.u_max, self.alpha, self.penalty, u, u_nom)
        return status, h, slack, lam, active, u, u_nom
