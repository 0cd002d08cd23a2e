"""The packers of cbfinc.compiled: specs turned into the arrays the kernels read."""

from __future__ import annotations

import numpy as np

from cbfinc.cbf.numpy_mlp import NumpyStateCbf
from cbfinc.compiled import StateMlpSpec


def _state_dict(rng: np.random.Generator, sizes: tuple[int, ...]) -> dict[str, np.ndarray]:
    """A random sCBF network of layer ``sizes`` (n + 1, hidden..., 1) with joint limits ±2."""
    n = sizes[0] - 1
    sd = {"q_lower": np.full(n, -2.0), "q_upper": np.full(n, 2.0)}
    for i, (a, b) in enumerate(zip(sizes, sizes[1:], strict=False)):
        sd[f"linears.{i}.weight"] = rng.normal(size=(b, a))
        sd[f"linears.{i}.bias"] = rng.normal(size=b)
    return sd


def test_mlp_blocks_hold_each_layer_in_their_top_left_corner() -> None:
    """Unequal widths: each layer's matrix (and its transpose) fills the top-left corner of a
    zero block as wide as the widest side; the rest of the block stays 0."""
    rng = np.random.default_rng(3)
    layers = [(rng.normal(size=(5, 3)), rng.normal(size=5)),
              (rng.normal(size=(7, 5)), rng.normal(size=7)),
              (rng.normal(size=(2, 7)), rng.normal(size=2))]
    w_out = rng.normal(size=2)
    spec = StateMlpSpec.pack(layers, w_out, 0.25)
    assert spec.weights.shape == spec.weights_t.shape == (3, 7, 7)
    assert spec.biases.shape == (3, 7)
    assert spec.dims.dtype == np.int64 and spec.dims.tolist() == [[5, 3], [7, 5], [2, 7]]
    for k, (w, b) in enumerate(layers):
        rows, cols = w.shape
        assert np.array_equal(spec.weights[k, :rows, :cols], w)
        assert np.array_equal(spec.weights_t[k, :cols, :rows], w.T)
        assert np.array_equal(spec.biases[k, :rows], b)
        # nothing outside the corner: the kernel loops over dims only, but a stray entry
        # would show a packing bug
        assert np.count_nonzero(spec.weights[k]) == np.count_nonzero(w)
        assert np.count_nonzero(spec.biases[k, rows:]) == 0
    assert np.array_equal(spec.w_out, w_out) and spec.b_out == 0.25
    assert spec.n_dof == 2


def test_numpy_state_cbf_spec_is_its_layers_packed() -> None:
    """The network's compiled form is its hidden layers packed (the joint-limit normalisation
    folded into the first), and evaluating the blocks gives the network's h."""
    rng = np.random.default_rng(4)
    model = NumpyStateCbf(_state_dict(rng, (4, 6, 9, 1)))
    spec = model.compiled_spec()
    assert isinstance(spec, StateMlpSpec) and spec.n_dof == 3
    q, d = rng.uniform(-2.0, 2.0, size=3), 0.1
    a = np.concatenate([q, [d]])
    for k in range(spec.dims.shape[0]):
        rows, cols = spec.dims[k]
        a = np.maximum(spec.weights[k, :rows, :cols] @ a + spec.biases[k, :rows], 0.0)
    h = float(spec.w_out @ a) + spec.b_out
    h_ref, _ = model.value_and_grad(q, d, np.zeros(3))
    assert abs(h - h_ref) <= 1e-12 * max(1.0, abs(h_ref))
