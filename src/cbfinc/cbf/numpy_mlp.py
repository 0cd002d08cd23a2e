"""The state CBF evaluated in NumPy: the planner's inner-loop path (no torch import here).

A CBF-QP step needs h and dh/dq for one configuration. At batch 1 a 3×48 MLP (7 DoF) costs
about 15 µs as NumPy matmuls with a hand-written backward pass, against 110–250 µs for a torch
forward + autograd (measured on this project's 2-core machine), so the planner evaluates the
trained weights here and torch is only needed to train them. With numba, the planner's CBF-QP
filter runs the same network fused with the LQR and the QP in one compiled kernel
(compiled/cbf_qp_kernel.py, ~7 µs for the whole filter step); this class is its reference and
the path without numba.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from cbfinc.compiled import NotCompiled, StateMlpSpec, not_overridden
from cbfinc.errors import InvalidInputError

_LINEAR_KEY = re.compile(r"^linears\.(\d+)\.(weight|bias)$")


def check_chain(layers: list, width: int, part: str) -> int:
    """Check that each (weight, bias) layer of ``part`` takes ``width`` inputs, the first
    ``width`` and each next one the previous one's outputs; return the last output width."""
    for i, (w, b) in enumerate(layers):
        if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
            raise InvalidInputError(
                f"state_dict['{part}.{i}.weight']: must take {width} inputs, got shape "
                f"{w.shape} (bias {b.shape})"
            )
        width = w.shape[0]
    return width


def state_dict_arrays(state_dict: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Every value of a state dict as a finite float64 array (torch CPU tensors convert too)."""
    arrays: dict[str, np.ndarray] = {}
    for key, value in state_dict.items():
        try:
            arrays[key] = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"state_dict['{key}']: must be a numeric array, got {type(value).__name__}"
            ) from exc
        if not np.all(np.isfinite(arrays[key])):
            raise InvalidInputError(f"state_dict['{key}']: must be finite, got non-finite values")
    return arrays


def state_dict_limits(arrays: Mapping[str, np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
    """The (n,) ``q_lower``/``q_upper`` buffers of a state dict (default ±1), upper > lower."""
    lower = arrays.get("q_lower", np.full(n, -1.0))
    upper = arrays.get("q_upper", np.full(n, 1.0))
    if lower.shape != (n,) or upper.shape != (n,) or not np.all(upper > lower):
        raise InvalidInputError(
            f"state_dict['q_lower'/'q_upper']: must be ({n},) limits with upper > lower, got "
            f"shapes {lower.shape} and {upper.shape}"
        )
    return lower, upper


class MlpShape:
    """The shape of an MLP over the joints: n and the hidden widths (set by the subclass)."""

    _n: int
    _hidden: tuple[int, ...]

    @property
    def n_dof(self) -> int:
        """Number of joints n."""
        return self._n

    @property
    def hidden(self) -> tuple[int, ...]:
        """Hidden layer widths."""
        return self._hidden


class NumpyStateCbf(MlpShape):
    """h(q, d) and its total derivative dh/dq for a ReLU MLP given as plain arrays.

    Built from the state dict of :class:`~cbfinc.cbf.networks.StateCbfNet` with every value
    converted to a NumPy array (torch CPU tensors convert as well): ``q_lower``, ``q_upper``
    (n,) [rad] and ``linears.{i}.weight`` (out, in), ``linears.{i}.bias`` (out,). Computation
    is in float64. The joint-limit normalisation is folded into the first layer once, so an
    evaluation costs the same as an un-normalised MLP.

    Not thread-safe: :meth:`value_and_grad` writes into a preallocated input buffer.
    """

    def __init__(self, state_dict: Mapping[str, Any]) -> None:
        arrays = state_dict_arrays(state_dict)
        weights: dict[int, np.ndarray] = {}
        biases: dict[int, np.ndarray] = {}
        for key, arr in arrays.items():
            match = _LINEAR_KEY.match(key)
            if match is not None:
                target = weights if match.group(2) == "weight" else biases
                target[int(match.group(1))] = arr
            elif key not in ("q_lower", "q_upper"):
                raise InvalidInputError(
                    "state_dict: must hold only linears.N.weight/bias and q_lower/q_upper, got "
                    f"unexpected key '{key}'"
                )
        if (
            not weights
            or sorted(weights) != list(range(len(weights)))
            or (sorted(biases) != sorted(weights))
        ):
            raise InvalidInputError(
                "state_dict: must hold linears.0.weight/bias ... linears.L.weight/bias, "
                f"got {sorted(arrays)}"
            )
        layers = [(weights[i], biases[i]) for i in range(len(weights))]
        if len(layers) < 2:
            raise InvalidInputError(
                "state_dict: must describe at least one hidden layer, got none"
            )
        width = check_chain(layers, layers[0][0].shape[1] if layers[0][0].ndim == 2 else -1,
                            "linears")
        if width != 1:
            raise InvalidInputError(
                f"state_dict: the last layer must have one output (h), got {width}"
            )
        n = layers[0][0].shape[1] - 1
        if n < 1:
            raise InvalidInputError(
                f"state_dict['linears.0.weight']: must have n_dof + 1 >= 2 inputs, got {n + 1}"
            )
        lower, upper = state_dict_limits(arrays, n)

        # Fold x_q = (q - centre) / half into layer 1: W1q x_q + b1 = (W1q / half) q + b1'.
        centre = 0.5 * (upper + lower)
        half = 0.5 * (upper - lower)
        w1, b1 = layers[0]
        w1 = w1.copy()
        w1[:, :n] /= half
        b1 = b1 - w1[:, :n] @ centre
        self._n = n
        self._hidden = tuple(w.shape[0] for w, _ in layers[:-1])
        weights_h = [np.ascontiguousarray(w1)] + [np.ascontiguousarray(w) for w, _ in layers[1:-1]]
        biases_h = [b1] + [b.copy() for _, b in layers[1:-1]]
        # Tuples built once: the batch-1 path is dominated by per-call Python overhead.
        self._layers = tuple(zip(weights_h, biases_h, strict=True))
        self._back = tuple(reversed(weights_h[1:]))
        self._w_in = weights_h[0]
        self._w_out = np.ascontiguousarray(layers[-1][0][0])
        self._b_out = float(layers[-1][1][0])
        self._layers_t = tuple((np.ascontiguousarray(w.T), b) for w, b in self._layers)
        self._x = np.empty(n + 1)

    def compiled_spec(self) -> StateMlpSpec | NotCompiled:
        """The hidden layers as padded arrays (:meth:`StateMlpSpec.pack
        <cbfinc.compiled.StateMlpSpec.pack>`), for the fused CBF-QP kernel
        (:func:`cbfinc.compiled.cbf_qp_kernel.cbf_qp_step`); a :class:`NotCompiled` for a
        subclass that redefines the evaluation."""
        refused = not_overridden(self, NumpyStateCbf, "barrier")
        if refused is not None:
            return refused
        return StateMlpSpec.pack(self._layers, self._w_out, self._b_out)

    def value_and_grad(
        self, q: np.ndarray, d: float, d_grad: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """h and the total derivative dh/dq = ∂h/∂q + ∂h/∂d · ∂d/∂q at one configuration.

        Args:
            q: (n,) configuration [rad].
            d: signed distance to the scene [m].
            d_grad: (n,) ∂d/∂q [m/rad].
        Returns:
            (h, dh/dq) with dh/dq a new (n,) array [1/rad]. At a ReLU kink the one-sided
            derivative with the unit inactive is returned (as torch does).
        """
        n = self._n
        if q.shape != (n,) or d_grad.shape != (n,):
            raise InvalidInputError(
                f"q, d_grad: must have shape ({n},), got {q.shape} and {d_grad.shape}"
            )
        x = self._x
        x[:n] = q
        x[n] = d
        # Forward, keeping the ReLU masks: the backward pass is then masked transposed matmuls.
        masks = []
        a = x
        for w, b in self._layers:
            a = w @ a
            a += b
            m = a > 0
            a *= m
            masks.append(m)
        h = float(self._w_out @ a) + self._b_out
        g = self._w_out
        for w in self._back:
            g = (g * masks.pop()) @ w
        gx = (g * masks.pop()) @ self._w_in
        return h, gx[:n] + gx[n] * d_grad

    def value_batch(self, Q: np.ndarray, D: np.ndarray) -> np.ndarray:
        """h for a batch.

        Args:
            Q: (N, n) configurations [rad].
            D: (N,) or (N, 1) signed distances [m].
        Returns:
            (N,) float64 barrier values.
        """
        Q = np.asarray(Q, dtype=np.float64)
        D = np.asarray(D, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[1] != self._n:
            raise InvalidInputError(f"Q: must have shape (N, {self._n}), got {Q.shape}")
        if D.shape not in ((Q.shape[0],), (Q.shape[0], 1)):
            raise InvalidInputError(f"D: must have shape ({Q.shape[0]},), got {D.shape}")
        X = np.empty((Q.shape[0], self._n + 1))
        X[:, : self._n] = Q
        X[:, self._n] = D.reshape(-1)
        a = X
        for w_t, b in self._layers_t:
            a = a @ w_t
            a += b
            np.maximum(a, 0.0, out=a)
        return a @ self._w_out + self._b_out
