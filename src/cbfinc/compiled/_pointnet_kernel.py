"""The oCBF-INF PointNet, forward and backward, in one numba kernel on the NumPy twin's weights.

The same network and the same backward pass as
:class:`~cbfinc.cbf.numpy_pointnet.NumpyPointCloudCbf` (float32, the planner's dtype): a shared
per-point MLP on [p', n'] with the one-hot link columns folded into a per-link bias, a max over
each link's points, a shared per-link MLP, the link features concatenated, a combine MLP and a
head on [normalised q (folded into its first layer), feature] → h; LeakyReLU everywhere but the
output. The backward pass gives ∂h/∂q at fixed points and ∂h/∂features, non-zero only at the
max-pool's selected points (the first maximum at a tie, as ``argmax``), through the per-point
MLP on those points only.

Exactness: every product is the NumPy twin's float32 operation, but the sums of a matrix product
run in index order here (with fused multiply-adds where the compiler contracts them), while NumPy's
go through BLAS (blocked, vectorised): h and the gradients agree to float32 round-off
(tests/test_compiled_cloud.py states the tolerance), not bit for bit. The max-pool's choice of
point can differ only where two points' activations tie to round-off.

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
    from numba import njit

    # contract: multiply-adds may be fused (as BLAS does); no reassociation, so each sum still
    # runs in index order and the kernel's result does not depend on the data's alignment
    _jit = njit(cache=True, nogil=True, fastmath={"contract"})

    @_jit
    def _leaky(z, slope):
        return max(z, slope * z)

    @_jit
    def _dense_rows(x, n_rows, n_in, w_t, n_out, b, out, slope, activate):
        """out[r, :n_out] = x[r, :n_in] @ w_t[:n_in, :n_out] + b (then LeakyReLU)."""
        for r in range(n_rows):
            for o in range(n_out):
                out[r, o] = np.float32(0.0)
            for i in range(n_in):
                xi = x[r, i]
                for o in range(n_out):
                    out[r, o] += xi * w_t[i, o]
            for o in range(n_out):
                z = out[r, o] + b[o]
                out[r, o] = _leaky(z, slope) if activate else z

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
            cb_b, cb_dims, hd_w, hd_wn, hd_b, hd_dims, consts = net
        L, M = feats.shape[0], feats.shape[1]
        P = L * M
        n = q.shape[0]
        slope, d_on, d_off = consts[0], consts[1], consts[2]
        H1 = geo_t.shape[1]
        n_pt = pt_dims.shape[0]
        # ---- per-point MLP: the first layer on [p', n'] plus the link's bias
        a0 = acts[0]
        for li in range(L):
            for m in range(M):
                r = li * M + m
                for o in range(H1):
                    a0[r, o] = np.float32(0.0)
                for i in range(6):
                    xi = np.float32(feats[li, m, i])
                    for o in range(H1):
                        a0[r, o] += geo_t[i, o] * xi
                for o in range(H1):
                    a0[r, o] = _leaky(a0[r, o] + link_bias[li, o], slope)
        for layer in range(n_pt):
            n_out, n_in = pt_dims[layer, 0], pt_dims[layer, 1]
            _dense_rows(acts[layer], P, n_in, pt_w[layer], n_out, pt_b[layer],
                        acts[layer + 1], slope, layer < n_pt - 1)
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
        for r in range(P):
            if not chosen[r]:
                continue
            li, m = r // M, r % M
            # the gradient at the last layer's pre-activations: the channels r is chosen for
            # (the others are 0: leaving them out of the sums changes nothing)
            n_out, n_in = pt_dims[n_pt - 1, 0], pt_dims[n_pt - 1, 1]
            for i in range(n_in):
                tmp[i] = np.float32(0.0)
            for c in range(C):
                if idx[li, c] == m:
                    gc = gpool[li, c]
                    for i in range(n_in):
                        tmp[i] += gc * pt_wn[n_pt - 1, c, i]
            a = acts[n_pt - 1]
            for i in range(n_in):
                g[i] = tmp[i] * (d_on if a[r, i] > 0 else d_off)
            width = n_in
            for layer in range(n_pt - 2, -1, -1):
                n_out, n_in = pt_dims[layer, 0], pt_dims[layer, 1]
                for i in range(n_in):
                    tmp[i] = np.float32(0.0)
                for o in range(n_out):
                    go = g[o]
                    for i in range(n_in):
                        tmp[i] += go * pt_wn[layer, o, i]
                a = acts[layer]  # the layer's input activations
                for i in range(n_in):
                    g[i] = tmp[i] * (d_on if a[r, i] > 0 else d_off)
                width = n_in
            # Wᵀ g of the first layer: six sums over its outputs, in order, side by side
            s0 = s1 = s2 = s3 = s4 = s5 = np.float32(0.0)
            for o in range(width):
                go = g[o]
                s0 += geo_t[0, o] * go
                s1 += geo_t[1, o] * go
                s2 += geo_t[2, o] * go
                s3 += geo_t[3, o] * go
                s4 += geo_t[4, o] * go
                s5 += geo_t[5, o] * go
            dfeat[li, m, 0], dfeat[li, m, 1], dfeat[li, m, 2] = s0, s1, s2
            dfeat[li, m, 3], dfeat[li, m, 4], dfeat[li, m, 5] = s3, s4, s5
        return h
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    pointnet_value_grad = None
