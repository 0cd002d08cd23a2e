"""The oCBF-INF PointNet, forward and backward, in one numba kernel on the NumPy twin's weights.

The same network and the same backward pass as
:class:`~cbfinc.cbf.numpy_pointnet.NumpyPointCloudCbf` (float32, the planner's dtype): a shared
per-point MLP on [p', n'] with the one-hot link columns folded into a per-link bias, a max over
each link's points, a shared per-link MLP, the link features concatenated, a combine MLP and a
head on [normalised q (folded into its first layer), feature] → h; LeakyReLU everywhere but the
output. The backward pass gives ∂h/∂q at fixed points and ∂h/∂features, non-zero only at the
max-pool's selected points (the first maximum at a tie, as ``argmax``), through the per-point
MLP on those points only.

Exactness: every product is the NumPy twin's float32 operation. The per-point MLP's products go
through BLAS as the twin's do, but on the points in another arrangement (the twin multiplies
(out × in) by (in × points), this kernel (points × in) by (in × out), with each link's points in
another order), and BLAS's result for one point depends on where it sits; the other stacks' sums
run in index order here (with fused multiply-adds where the compiler contracts them). So h and
the gradients agree to float32 round-off (tests/test_compiled_cloud.py states the tolerance), not
bit for bit; the max-pool's choice of point can differ only where two points' activations tie
to round-off.

The weights come packed from :meth:`NumpyPointCloudCbf.compiled_spec
<cbfinc.cbf.numpy_pointnet.NumpyPointCloudCbf.compiled_spec>` (a
:class:`~cbfinc.compiled.PointNetSpec`): each MLP stack as (layers, W, W) transposed weight
blocks (in × out, top-left), (layers, W) biases and (layers, 2) [out, in] sizes.

Pure NumPy + numba (no cbfinc import): the lowest layer of the compiled path.
"""

from __future__ import annotations

import numpy as np

from cbfinc._numba import numba_enabled

USE_NUMBA = numba_enabled()


def workspace(n_points: int, n_links: int, width: int, n_point_layers: int, depth: int,
              n_link_layers: int, max_width: int) -> tuple[np.ndarray, ...]:
    """Scratch arrays of :func:`pointnet_value_grad` for ``n_points`` = L·M points, the
    per-point stack's widest layer ``width`` and its layers after the first, the layers of the
    link, combine and head stacks together (``depth``) and of the link stack, and the widest
    layer of all."""
    f32 = np.float32
    row = max(n_links * width, max_width) + 64  # a concatenation, or any layer (+ q)
    return (np.empty((n_point_layers + 1, n_points, width), dtype=f32),  # point activations
            np.empty((n_links, width), dtype=np.int64),                 # argmax per channel
            np.empty((n_links, width), dtype=f32),                      # pooled pre-activations
            np.empty((depth + 1, row), dtype=f32),                      # other stacks' outputs
            np.empty((3, row), dtype=f32),                              # forward / backward
            np.empty(n_points, dtype=np.bool_),                         # selected points
            np.empty((n_links, n_link_layers, max_width), dtype=f32))   # link stack outputs


if USE_NUMBA:
    from cbfinc._numba import cached_njit

    # contract: multiply-adds may be fused (as BLAS does); no reassociation, so each sum still
    # runs in index order and the kernel's result does not depend on the data's alignment
    _jit = cached_njit(fastmath={"contract"})

    @_jit
    def _leaky(z, slope):
        return max(z, slope * z)

    @_jit
    def _stack_forward(x, w, b, dims, keep, first, slope, last_linear):
        """A row-vector MLP on x (D,) float32: ``keep[first + i]`` gets layer i's output."""
        layers = dims.shape[0]
        for li in range(layers):
            n_out, n_in = dims[li, 0], dims[li, 1]
            src = x if li == 0 else keep[first + li - 1]
            dst = keep[first + li]
            for o in range(n_out):
                dst[o] = np.float32(0.0)
            for i in range(n_in):
                xi = src[i]
                for o in range(n_out):
                    dst[o] += xi * w[li, i, o]
            act = not (last_linear and li == layers - 1)
            for o in range(n_out):
                z = dst[o] + b[li, o]
                dst[o] = _leaky(z, slope) if act else z

    @_jit
    def _stack_backward(g, w_n, dims, keep, first, d_on, d_off, skip_last, tmp):
        """g (out,) ← the gradient at the stack's input, through its layers from the last
        (``skip_last``: the last layer is linear, no activation factor); ``w_n`` the (out ×
        in) blocks, so that each output's row is added along the input (vectorised; each
        input's sum still runs over the outputs in order)."""
        layers = dims.shape[0]
        for li in range(layers - 1, -1, -1):
            n_out, n_in = dims[li, 0], dims[li, 1]
            if not (skip_last and li == layers - 1):
                a = keep[first + li]
                for o in range(n_out):
                    g[o] *= d_on if a[o] > 0 else d_off
            for i in range(n_in):
                tmp[i] = np.float32(0.0)
            for o in range(n_out):
                go = g[o]
                for i in range(n_in):
                    tmp[i] += go * w_n[li, o, i]
            for i in range(n_in):
                g[i] = tmp[i]

    @_jit
    def pointnet_value_grad(q, feats, net, acts, idx, pre, keep, vec, chosen, lk, dq, dfeat):
        """h (float64) at (n,) ``q`` [rad] with (L, M, 6) float64 link-frame ``feats``; fills
        ``dq`` (n,) ∂h/∂q at fixed points and ``dfeat`` (L, M, 6) ∂h/∂feats (float64).

        ``net``: :attr:`PointNetSpec.arrays <cbfinc.compiled.PointNetSpec.arrays>`, whose last
        array (3,) float32 holds the LeakyReLU slope and its derivative's two values (on the
        positive side, (1 − s) + s in float32, and s). The scratch arrays come from
        :func:`workspace`.
        """
        geo_t, link_bias, pt_w, pt_wn, pt_b, pt_dims, ln_w, ln_wn, ln_b, ln_dims, cb_w, cb_wn, \
            cb_b, cb_dims, hd_w, hd_wn, hd_b, hd_dims, consts, exact = net
        L, M = feats.shape[0], feats.shape[1]
        P = L * M
        n = q.shape[0]
        slope, d_on, d_off = consts[0], consts[1], consts[2]
        H1 = geo_t.shape[1]
        n_pt = pt_dims.shape[0]
        # ---- per-point MLP over all L·M points at once (BLAS products: their sums run in
        # BLAS's order, as the NumPy twin's do, though over another arrangement of points)
        X = np.empty((P, 6), dtype=np.float32)
        for li in range(L):
            for m in range(M):
                for i in range(6):
                    X[li * M + m, i] = np.float32(feats[li, m, i])
        Z = np.dot(X, exact[0])
        a0 = acts[0]
        for li in range(L):
            for m in range(M):
                r = li * M + m
                for o in range(H1):
                    a0[r, o] = _leaky(Z[r, o] + link_bias[li, o], slope)
        for layer in range(n_pt):
            n_out, n_in = pt_dims[layer, 0], pt_dims[layer, 1]
            Z = np.dot(np.ascontiguousarray(acts[layer][:, :n_in]), exact[layer + 1])
            dst = acts[layer + 1]
            activate = layer < n_pt - 1
            for r in range(P):
                for o in range(n_out):
                    z = Z[r, o] + pt_b[layer, o]
                    dst[r, o] = _leaky(z, slope) if activate else z
        z = acts[n_pt]  # the last layer's pre-activations
        C = pt_dims[n_pt - 1, 0]
        # ---- max-pool over each link's points (the first maximum), then the activation
        x = keep[0]
        depth0 = 1  # keep[0]: the concatenated pooled features; stacks from keep[1]
        for li in range(L):
            for c in range(C):
                best = z[li * M, c]
                at = 0
                for m in range(1, M):
                    v = z[li * M + m, c]
                    if v > best:
                        best = v
                        at = m
                idx[li, c] = at
                pre[li, c] = best
                x[li * C + c] = _leaky(best, slope)
        # ---- link MLP per link (rows of keep), concatenated into the combine input
        n_ln, n_cb, n_hd = ln_dims.shape[0], cb_dims.shape[0], hd_dims.shape[0]
        F = ln_dims[n_ln - 1, 0]
        cat = vec[2]
        for li in range(L):  # each link's layer outputs in its own contiguous block
            _stack_forward(x[li * C:(li + 1) * C], ln_w, ln_b, ln_dims, lk[li], 0, slope,
                           False)
            for f in range(F):
                cat[li * F + f] = lk[li, n_ln - 1, f]
        first_cb = depth0
        _stack_forward(cat, cb_w, cb_b, cb_dims, keep, first_cb, slope, False)
        D = cb_dims[n_cb - 1, 0]
        first_hd = first_cb + n_cb
        head_in = vec[1]
        for i in range(n):
            head_in[i] = np.float32(q[i])
        feat = keep[first_cb + n_cb - 1]
        for i in range(D):
            head_in[n + i] = feat[i]
        _stack_forward(head_in, hd_w, hd_b, hd_dims, keep, first_hd, slope, True)
        h = np.float64(keep[first_hd + n_hd - 1, 0])
        # ---- backward: head, combine, then each link's MLP
        g = vec[0]
        tmp = vec[1]
        g[0] = np.float32(1.0)
        _stack_backward(g, hd_wn, hd_dims, keep, first_hd, d_on, d_off, True, tmp)
        for i in range(n):
            dq[i] = np.float64(g[i])
        for i in range(D):
            g[i] = g[n + i]
        _stack_backward(g, cb_wn, cb_dims, keep, first_cb, d_on, d_off, False, tmp)
        gcat = vec[2]
        for i in range(L * F):
            gcat[i] = g[i]
        gpool = pre  # overwritten in place: ∂h/∂(pooled pre-activations)
        for li in range(L):
            for f in range(F):
                g[f] = gcat[li * F + f]
            _stack_backward(g, ln_wn, ln_dims, lk[li], 0, d_on, d_off, False, tmp)
            for c in range(C):
                gpool[li, c] = g[c] * (d_on if pre[li, c] > 0 else d_off)
        # ---- the selected points only, through the per-point MLP
        for r in range(P):
            chosen[r] = False
        for li in range(L):
            for c in range(C):
                chosen[li * M + idx[li, c]] = True
        for li in range(L):
            for m in range(M):
                for i in range(6):
                    dfeat[li, m, i] = 0.0
        rows = np.flatnonzero(chosen)  # the selected points, in order
        S = rows.shape[0]
        n_last = pt_dims[n_pt - 1, 0]
        G = np.zeros((S, n_last), dtype=np.float32)  # ∂h/∂(last pre-activations) per point
        for j in range(S):
            li, m = rows[j] // M, rows[j] % M
            for c in range(C):
                if idx[li, c] == m:
                    G[j, c] = gpool[li, c]
        # back through the per-point layers, BLAS products over the selected points at once
        for layer in range(n_pt - 1, -1, -1):
            G = np.dot(G, exact[n_pt + 2 + layer])  # × W (out × in): the layer's input
            a = acts[layer]
            for j in range(S):
                r = rows[j]
                for i in range(G.shape[1]):
                    G[j, i] *= d_on if a[r, i] > 0 else d_off
        D = np.dot(G, exact[n_pt + 1])  # the first layer's (H1 × 6): ∂h/∂[p', n']
        for j in range(S):
            li, m = rows[j] // M, rows[j] % M
            for i in range(6):
                dfeat[li, m, i] = np.float64(D[j, i])
        return h
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    # numba off: the name exists (USE_NUMBA is False) but there is nothing to call
    pointnet_value_grad = None
