"""The point-cloud CBF (oCBF-INF) evaluated in NumPy, with its exact Lie derivative (no torch).

The same network as :class:`~cbfinc.cbf.pointnet.PointCloudCbfNet`, built from its state dict,
with a hand-written backward pass. Two facts make the backward pass cheap:

* the max-pool passes gradient only to the selected point of each (link, channel): at most
  L·C of the L·K points; the backward pass through the per-point MLP runs on those M columns
  only and never builds a dense (L, K, C) gradient;
* the observation's derivative in q is applied by the observation itself
  (:meth:`~cbfinc.geometry.link_frames.LinkClouds.pullback`: one wrench per link), so this
  module returns only ∂h/∂q at fixed points and ∂h/∂local.

The per-point MLP runs in the transposed layout (channels × points), so that the max-pool's
argmax is over contiguous memory (3–7× faster than along a strided axis on this machine).

The barrier that combines the two is :class:`~cbfinc.cbf.pointcloud_barrier.PointCloudCbfBarrier`.
The encoder half (:class:`NumpyPointNetEncoder`: everything up to the scene feature) is shared
with the oIL policy's NumPy twin (:mod:`cbfinc.imitation.cloud_policy`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from cbfinc import _checks
from cbfinc.cbf.numpy_mlp import check_chain as _check_chain
from cbfinc.cbf.numpy_mlp import state_dict_arrays, state_dict_limits
from cbfinc.compiled import NotCompiled, PointNetSpec, not_overridden
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_frames import POINT_FEATURES as POINT_DIM

DTYPES = ("float64", "float32")
_PARTS = ("point", "link", "combine", "head")
_LINEAR_KEY = re.compile(r"^(point|link|combine|head)\.(\d+)\.(weight|bias)$")
_OTHER_KEYS = ("empty_feature", "q_lower", "q_upper", "negative_slope")


def _leaky(x: np.ndarray, slope: float) -> np.ndarray:
    return np.maximum(x, slope * x, out=x)


def _dleaky(g: np.ndarray, a: np.ndarray, coef: tuple) -> np.ndarray:
    """g · leaky'(z) in place, from a = leaky(z) (same sign as z); coef = (1 − slope, slope).

    Branch-free arithmetic: np.where or a masked multiply is 4–8× slower on random signs.
    """
    g *= (a > 0) * coef[0] + coef[1]
    return g


def parse_state_dict(state_dict: Mapping[str, Any], extra_keys: tuple[str, ...] = ()
                     ) -> tuple[dict[str, list], dict[str, np.ndarray]]:
    """Split a state dict into the four layer stacks and the other arrays, checking keys
    (``extra_keys``: arrays allowed besides :data:`_OTHER_KEYS`)."""
    arrays = state_dict_arrays(state_dict)
    found: dict[str, dict[int, dict[str, np.ndarray]]] = {p: {} for p in _PARTS}
    other = {}
    for key, arr in arrays.items():
        match = _LINEAR_KEY.match(key)
        if match is not None:
            found[match.group(1)].setdefault(int(match.group(2)), {})[match.group(3)] = arr
        elif key in _OTHER_KEYS or key in extra_keys:
            other[key] = arr
        else:
            raise InvalidInputError(
                "state_dict: must hold only point/link/combine/head.N.weight/bias and "
                f"{', '.join((*_OTHER_KEYS, *extra_keys))}, got unexpected key '{key}'"
            )
    stacks: dict[str, list] = {}
    for part, layers in found.items():
        if not layers or sorted(layers) != list(range(len(layers))) or any(
            set(layer) != {"weight", "bias"} for layer in layers.values()
        ):
            raise InvalidInputError(
                f"state_dict: must hold {part}.0.weight/bias ... {part}.N.weight/bias, got "
                f"{sorted(k for k in arrays if k.startswith(part + '.'))}"
            )
        stacks[part] = [(layers[i]["weight"], layers[i]["bias"]) for i in range(len(layers))]
    missing = [k for k in ("empty_feature", "negative_slope") if k not in other]
    if missing:
        raise InvalidInputError(f"state_dict: must hold {', '.join(missing)}, got none")
    return stacks, other


def _pack_stack(stack: list, width: int) -> tuple[np.ndarray, ...]:
    """(weights (layers, W, W) float32 (in × out blocks), the same as (out × in) blocks, biases
    (layers, W), dims (layers, 2) [out, in]) of a stack of (in × out) matrices and biases."""
    w = np.zeros((len(stack), width, width), dtype=np.float32)
    b = np.zeros((len(stack), width), dtype=np.float32)
    dims = np.zeros((len(stack), 2), dtype=np.int64)
    for i, (w_t, bias) in enumerate(stack):
        n_in, n_out = w_t.shape
        w[i, :n_in, :n_out] = w_t
        b[i, :n_out] = bias
        dims[i] = (n_out, n_in)
    return w, np.ascontiguousarray(np.transpose(w, (0, 2, 1))), b, dims


class NumpyPointNetEncoder:
    """The per-link PointNet of :class:`~cbfinc.cbf.pointnet.PointNetEncoder` in NumPy: the
    scene feature (D,) of link-frame points, shared by the oCBF barrier
    (:class:`NumpyPointCloudCbf`) and the oIL policy
    (:class:`~cbfinc.imitation.cloud_policy.NumpyCloudPolicy`), which add their heads.

    The one-hot link columns are folded into a per-link bias of the per-point MLP's first
    layer. Thread-safe (no state is written after construction).
    """

    def _build_encoder(self, stacks: dict[str, list], other: dict[str, np.ndarray],
                       dtype: str) -> int:
        """Set up the per-point, link and combine MLPs from :func:`parse_state_dict`'s output.

        Returns:
            D, the feature width (the head's input is [its own inputs, feature]).
        """
        dt = np.dtype(_checks.choice(dtype, "dtype", DTYPES))
        w0 = stacks["point"][0][0]
        if w0.ndim != 2 or w0.shape[1] <= POINT_DIM:
            raise InvalidInputError(
                f"state_dict['point.0.weight']: must have 6 + n_links inputs, got shape "
                f"{w0.shape}"
            )
        L = w0.shape[1] - POINT_DIM
        C = _check_chain(stacks["point"], POINT_DIM + L, "point")
        F = _check_chain(stacks["link"], C, "link")
        D = _check_chain(stacks["combine"], L * F, "combine")
        empty = other["empty_feature"]
        if empty.shape != (C,):
            raise InvalidInputError(
                f"state_dict['empty_feature']: must have shape ({C},), got {empty.shape}"
            )
        slope = other["negative_slope"]
        if slope.shape != () or not 0.0 < float(slope) <= 1.0:
            raise InvalidInputError(
                f"state_dict['negative_slope']: must be a scalar in (0, 1], got {slope!r}"
            )
        self._L, self._C = L, C
        self._slope = float(slope)
        self._dslope = (dt.type(1.0 - float(slope)), dt.type(float(slope)))
        self._dtype = dt
        self._sizes = {part: tuple(w.shape[0] for w, _ in stacks[part]) for part in _PARTS}
        self._sizes["head"] = self._sizes["head"][:-1]

        point = stacks["point"]
        self._w_geo = self._cast(point[0][0][:, :POINT_DIM])  # (H1, 6)
        self._link_bias = self._cast(
            (point[0][0][:, POINT_DIM:] + point[0][1][:, None])[:, :, None])
        self._point = tuple((self._cast(w), self._cast(b[:, None])) for w, b in point[1:])
        # Backward: W_geoᵀ, then W2ᵀ … W_lastᵀ.
        self._point_t = (self._cast(self._w_geo.T), *(self._cast(w.T) for w, _ in point[1:]))
        self._empty = self._cast(empty)
        # Row-major stacks (x @ Wᵀ + b) for the link, combine and head MLPs.
        self._link = tuple((self._cast(w.T), self._cast(b)) for w, b in stacks["link"])
        self._combine = tuple((self._cast(w.T), self._cast(b)) for w, b in stacks["combine"])
        return D

    @staticmethod
    def _head_joints(head: list, D: int, blocks: int) -> int:
        """n of a head on ``blocks`` joint vectors and the feature (blocks·n + D inputs) with n
        outputs (a policy's head: oIL's on [q, q_goal], oRL's on [q, q_goal, q_goal − q])."""
        w1 = head[0][0]
        head_in = w1.shape[1] if w1.ndim == 2 else 0
        if (head_in - D) % blocks or head_in - D < blocks:
            raise InvalidInputError(f"state_dict['head.0.weight']: must have {blocks}n + {D} "
                                    f"inputs (n >= 1), got {head_in}")
        n = (head_in - D) // blocks
        if _check_chain(head, head_in, "head") != n:
            raise InvalidInputError(f"state_dict: the last head layer must have n = {n} outputs")
        return n

    def _cast(self, a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=self._dtype)

    def _head_stack(self, head: list, n_q: int, n: int, lower: np.ndarray,
                    upper: np.ndarray) -> tuple:
        """The head's row-major stack with x_q = (q − centre) / half folded into its first
        layer for each of the ``n_q`` leading blocks of n joint inputs."""
        centre, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
        w1, b1 = head[0]
        w1, b1 = w1.copy(), b1.copy()
        for block in range(n_q):
            part = slice(block * n, (block + 1) * n)
            w1[:, part] /= half
            b1 -= w1[:, part] @ centre
        return tuple((self._cast(w.T), self._cast(b)) for w, b in [(w1, b1), *head[1:]])

    _n: int  # n, set by each subclass from its head

    @property
    def n_dof(self) -> int:
        """Number of joints n."""
        return self._n

    @property
    def n_links(self) -> int:
        """Number of link frames L."""
        return self._L

    @property
    def sizes(self) -> dict[str, tuple[int, ...]]:
        """Layer widths: point, link, combine (outputs of each layer) and head (hidden)."""
        return dict(self._sizes)

    @property
    def dtype(self) -> str:
        """The compute dtype name."""
        return self._dtype.name

    # ------------------------------------------------------------------ checks
    def _check_local(self, local: Any, mask: Any, batch: int | None) -> tuple[np.ndarray, Any]:
        ndim = 3 if batch is None else 4
        loc = _checks.array(local, "local", ndim, POINT_DIM)
        lead = loc.shape[:-2]
        want = (self._L,) if batch is None else (batch, self._L)
        if lead != want or loc.shape[-2] < 1:
            shape = ", ".join(str(s) for s in want)
            raise InvalidInputError(
                f"local: must have shape ({shape}, K, 6) with K >= 1, got {loc.shape}"
            )
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != loc.shape[:-1]:
                raise InvalidInputError(
                    f"mask: must be a bool array of shape {loc.shape[:-1]}, got {mask.dtype} "
                    f"{mask.shape}"
                )
        return loc, mask

    # ------------------------------------------------------------------ forward
    def _points(self, local: np.ndarray, mask: np.ndarray | None
                ) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray | None]:
        """Per-point MLP and max-pool over (B, L, K, 6) points.

        Returns the hidden activations (each (H, B·L·K)), the argmax (C, B, L) over K, the
        pooled pre-activations (C, B, L), and the (B, L) empty-link flags (None if no mask).
        """
        B, L, K, _ = local.shape
        s = self._slope
        x = np.ascontiguousarray(local.reshape(-1, POINT_DIM).T, dtype=self._dtype)
        z = self._w_geo @ x
        z.reshape(-1, B, L, K)[...] += self._link_bias[:, None]
        acts = []
        for w, b in self._point:
            acts.append(_leaky(z, s))
            z = w @ acts[-1]
            z += b
        z = z.reshape(-1, B, L, K)  # the last layer's pre-activations
        empty: np.ndarray | None = None
        if mask is not None:
            z[:, ~mask] = -np.inf
            empty = np.logical_not(mask.any(axis=-1))  # ~: numpy's stubs type it bool | array
        idx = z.argmax(axis=3)
        pre = np.take_along_axis(z, idx[..., None], axis=3)[..., 0]
        return acts, idx, pre, empty

    def _pooled(self, pre: np.ndarray, empty: np.ndarray | None) -> np.ndarray:
        """(B, L, C) link features after the activation, empty links replaced."""
        pooled = _leaky(np.ascontiguousarray(np.moveaxis(pre, 0, -1)), self._slope)
        if empty is not None and empty.any():
            pooled[empty] = self._empty
        return pooled

    @staticmethod
    def _mlp(x: np.ndarray, layers: tuple, slope: float, keep: list | None,
             last_linear: bool = False) -> np.ndarray:
        for i, (w_t, b) in enumerate(layers):
            x = x @ w_t
            x += b
            if not (last_linear and i == len(layers) - 1):
                x = _leaky(x, slope)
            if keep is not None:
                keep.append(x)
        return x

    def _features(self, pooled: np.ndarray, keep: list | None) -> np.ndarray:
        """Link MLP, concatenation and combine MLP: (B, L, C) pooled → (B, D) feature."""
        s, B = self._slope, pooled.shape[0]
        x = self._mlp(pooled.reshape(B * self._L, -1), self._link, s, keep)
        return self._mlp(x.reshape(B, -1), self._combine, s, keep)


class NumpyPointCloudCbf(NumpyPointNetEncoder):
    """h(q, local), ∂h/∂q and ∂h/∂local of a :class:`PointCloudCbfNet`, from plain arrays.

    Args:
        state_dict: ``PointCloudCbfNet.state_dict()`` with values convertible to NumPy arrays
            (torch CPU tensors are).
        dtype: ``"float64"`` (default; equal to the torch model in float64 to ~1e-12) or
            ``"float32"`` (the planner's: 1.3–2.9× faster here, relative error of h and dh/dq
            ≤ 1e-6 measured; docs/performance.md); outputs are float64 either way.

    The joint-limit normalisation is folded into the head's first layer and the one-hot link
    columns into a per-link bias of the per-point MLP's first layer. Thread-safe (no state is
    written after construction).
    """

    def __init__(self, state_dict: Mapping[str, Any], *, dtype: str = "float64") -> None:
        stacks, other = parse_state_dict(state_dict)
        D = self._build_encoder(stacks, other, dtype)
        head_in = stacks["head"][0][0].shape[1] if stacks["head"][0][0].ndim == 2 else 0
        n = head_in - D
        if n < 1:
            raise InvalidInputError(
                f"state_dict['head.0.weight']: must have n_dof + {D} inputs (n_dof >= 1), got "
                f"{head_in}"
            )
        if _check_chain(stacks["head"], n + D, "head") != 1:
            raise InvalidInputError("state_dict: the last head layer must have one output (h)")
        lower, upper = state_dict_limits(other, n)
        self._n = n
        self._head = self._head_stack(stacks["head"], 1, n, lower, upper)

    def compiled_spec(self) -> PointNetSpec | NotCompiled:
        """The network packed for the compiled kernel (:mod:`cbfinc.compiled.pointnet_kernel`:
        the same operations in float32, sums in index order), or a :class:`NotCompiled` for
        ``dtype="float64"`` or a subclass that redefines what the kernel computes."""
        refused = not_overridden(self, NumpyPointCloudCbf, "barrier")
        if refused is not None:
            return refused
        if self._dtype != np.float32:
            return NotCompiled("barrier", "NumpyPointCloudCbf(dtype='float64'): the compiled "
                                          "PointNet runs the planner's float32")
        spec = getattr(self, "_spec", None)
        if spec is None:
            # (in, out) blocks: the per-point stack stores (out, in) matrices
            stacks = [[(w.T, b[:, 0]) for w, b in self._point], list(self._link),
                      list(self._combine), list(self._head)]
            # each stack in blocks of its own widest layer: padding every block to the widest
            # of all (the combine input, L·F) spread the small layers over megabytes
            widths = [max(max(w.shape) for w, _ in stack) for stack in stacks]
            widths[0] = max(widths[0], self._w_geo.shape[0])
            packed = [_pack_stack(stack, w) for stack, w in zip(stacks, widths, strict=True)]
            s = np.float32(self._slope)
            on = np.float32(self._dslope[0]) + np.float32(self._dslope[1])
            fields: list[Any] = [  # PointNetSpec's fields in order (the stacks spread)
                np.ascontiguousarray(self._w_geo.T),
                np.ascontiguousarray(self._link_bias[:, :, 0].T), *packed,
                np.array([s, on, self._dslope[1]], dtype=np.float32), self._n, self._L,
                tuple(np.ascontiguousarray(w_t) for w_t in self._point_t[:1])
                + tuple(np.ascontiguousarray(w.T) for w, _ in self._point)
                + (np.ascontiguousarray(self._w_geo),)
                + tuple(np.ascontiguousarray(w) for w, _ in self._point)]
            spec = self._spec = PointNetSpec(*fields)
        return spec

    def _rest(self, q: np.ndarray, pooled: np.ndarray, keep: list | None) -> np.ndarray:
        """Link MLP, concatenation, combine MLP and head: (B, n), (B, L, C) → (B,) h."""
        x = np.concatenate((q.astype(self._dtype), self._features(pooled, keep)), axis=1)
        return self._mlp(x, self._head, self._slope, keep, last_linear=True)[:, 0]

    def value_batch(self, Q: Any, local: Any, mask: Any = None) -> np.ndarray:
        """h for a batch.

        Args:
            Q: (B, n) configurations [rad].
            local: (B, L, K, 6) points in link frames.
            mask: optional (B, L, K) bool, True for real points.
        Returns:
            (B,) float64 barrier values.
        """
        Q = _checks.array(Q, "Q", 2, self._n)
        loc, mask = self._check_local(local, mask, Q.shape[0])
        _, _, pre, empty = self._points(loc, mask)
        return self._rest(Q, self._pooled(pre, empty), None).astype(np.float64)

    # ------------------------------------------------------------------ backward
    def _backward(self, keep: list, acts: list, idx: np.ndarray, pre: np.ndarray,
                  empty: np.ndarray | None, K: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """∂h/∂q and the gradient of the selected points: (n,), (M,) flat indices, (M, 6)."""
        s, n, L = self._dslope, self._n, self._L
        # keep[i] = the output of layers[i] (after its activation, except for h itself).
        layers = (*self._link, *self._combine, *self._head)
        n_link, n_comb = len(self._link), len(self._combine)
        g = np.ones((1, 1), dtype=self._dtype)
        for i in range(len(layers) - 1, -1, -1):
            if i != len(layers) - 1:
                g = _dleaky(g, keep[i], s)
            g = g @ layers[i][0].T  # gradient with respect to the layer's input
            if i == n_link + n_comb:  # head input [q, feature]
                dq = g[0, :n].astype(np.float64)
                g = g[:, n:]
            elif i == n_link:  # combine input: the L link features, concatenated
                g = g.reshape(L, -1)
        # g: (L, C) ∂h/∂pooled; through the activation to the pooled pre-activations.
        g = _dleaky(g, pre[:, 0].T, s)
        if empty is not None:
            g[empty[0]] = 0.0
        cols = idx[:, 0] + np.arange(L) * K  # (C, L) selected columns of the L·K points
        selected = np.zeros(L * K, dtype=bool)
        selected[cols] = True
        rows = np.flatnonzero(selected)
        where = np.empty(L * K, dtype=np.intp)
        where[rows] = np.arange(rows.size)
        grad = np.zeros((self._C, rows.size), dtype=self._dtype)
        grad[np.arange(self._C)[:, None], where[cols]] = g.T
        for w_t, a in zip(reversed(self._point_t[1:]), reversed(acts), strict=True):
            grad = _dleaky(w_t @ grad, a[:, rows], s)
        grad = self._point_t[0] @ grad  # (6, M)
        return dq, rows, grad.T.astype(np.float64)

    def _evaluate(self, q: Any, local: Any, mask: Any
                  ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        q = _checks.array(q, "q", 1, self._n)
        loc, mask = self._check_local(local, mask, None)
        K = loc.shape[1]
        m = None if mask is None else mask[None]
        acts, idx, pre, empty = self._points(loc[None], m)
        keep: list = []
        h = float(self._rest(q[None], self._pooled(pre, empty), keep)[0])
        dq, rows, grad = self._backward(keep, acts, idx, pre, empty, K)
        return h, dq, rows, grad, loc

    def value_and_grads(self, q: Any, local: Any, mask: Any = None
                        ) -> tuple[float, np.ndarray, np.ndarray]:
        """h and its partial derivatives at one configuration.

        Args:
            q: (n,) configuration [rad].
            local: (L, K, 6) points (p' [m], n') in link frames.
            mask: optional (L, K) bool, True for real points, False for padding; a link with
                no real point uses the learned ``empty_feature`` and gets zero gradient.
        Returns:
            (h, ∂h/∂q (n,) [1/rad] at fixed ``local``, ∂h/∂local (L, K, 6)), float64. Only the
            max-pool's selected points have non-zero ∂h/∂local; at a tie the first tied point
            is selected. At a LeakyReLU kink the slope of the negative side is used.
        """
        h, dq, rows, grad, loc = self._evaluate(q, local, mask)
        dlocal = np.zeros((loc.shape[0] * loc.shape[1], POINT_DIM))
        dlocal[rows] = grad
        return h, dq, dlocal.reshape(loc.shape)
