"""The states a discrete motion check examines along one roll-out piece, and their sweeps.

:meth:`cbfinc.geometry.motion.MotionValidator.piece_valid` needs, for a piece of a roll-out
((T, n) states on one line), the states the discrete :meth:`~MotionValidator.path_valid` would
examine, in its order: per sim step q_{k−1} → q_k its end state, then, when the step may be
longer than the resolution, its inner states in OMPL's bisection order. And, per examined
state, the reach bound of the motion from the piece's first state. NumPy needs ~10 calls per
sim step for that; here it is one ``numba`` kernel.

Exactness: the examined states, their times and the sweeps are the same operations in both
versions, except the length of a step, ‖q_k − q_{k−1}‖, which NumPy takes from BLAS (its own
summation order). The number of states of a step, ceil(length / resolution), could then differ
where length / resolution is within round-off of an integer: the kernel reports such a step
(returns −1) and the caller uses the NumPy version, so both always examine the same states.
"""

from __future__ import annotations

import collections
import functools
import math

import numpy as np

from cbfinc._numba import numba_enabled

#: True when the numba kernel is in use.
USE_NUMBA = numba_enabled()

#: Relative distance of length / resolution to an integer below which the kernel defers to
#: NumPy (far above the ~1e-16 by which the two lengths can differ).
_TIE = 1e-9


@functools.lru_cache(maxsize=256)
def bisection_order(n: int) -> np.ndarray:
    """Fractions k/n, k = 1..n-1, in OMPL's DiscreteMotionValidator order (breadth-first
    midpoints), as a read-only array."""
    order, queue = [], collections.deque([(1, n - 1)])
    while queue:
        a, b = queue.popleft()
        mid = (a + b) // 2
        order.append(mid)
        if a < mid:
            queue.append((a, mid - 1))
        if mid < b:
            queue.append((mid + 1, b))
    out = np.array(order, dtype=float) / n
    out.flags.writeable = False
    return out


def one_state_per_step(states: np.ndarray, resolution: float) -> bool:
    """Whether every step of the (T, n) polyline is surely shorter than ``resolution`` (its
    largest joint move × √n), so that the discrete check examines its end state only."""
    steps = np.abs(np.diff(states, axis=0)).max(axis=1)
    return bool(steps.max() * math.sqrt(states.shape[1]) <= resolution)


def examined_states_numpy(states: np.ndarray, times: np.ndarray, resolution: float,
                          reach: np.ndarray, v_max: float
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The examined states of a (T, n) piece with times (T,) [s]: (M, n) states, (M,) times
    [s], (M,) the index k of the step each belongs to, and (M,) sweeps reach·|q − q_0| +
    v_max·(t − t_0) [m] (``reach`` (n,) [m/rad], ``v_max`` [m/s])."""
    T = len(states)
    if one_state_per_step(states, resolution):
        X, tx, step_of = states[1:], np.asarray(times[1:], dtype=float), np.arange(1, T)
    else:
        parts, tparts, steps = [], [], []
        for k in range(1, T):
            q_a, q_b = states[k - 1], states[k]
            t_a, t_b = float(times[k - 1]), float(times[k])
            dq = q_b - q_a
            n = max(1, math.ceil(float(np.linalg.norm(dq)) / resolution))
            parts.append(q_b[None, :])
            tparts.append(np.array([t_b]))
            if n > 1:
                s = bisection_order(n)
                parts.append(q_a + s[:, None] * dq)
                tparts.append(t_a + s * (t_b - t_a))
            steps.append(np.full(n, k))
        X, tx, step_of = np.concatenate(parts), np.concatenate(tparts), np.concatenate(steps)
    sweep = np.abs(X - states[0]) @ reach + v_max * (tx - float(times[0]))
    return X, tx, step_of, sweep


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit

    @_jit
    def _bisection_into(n, out):
        """:func:`bisection_order` (n) into ``out[:n-1]`` (a queue of intervals)."""
        qa = np.empty(n, dtype=np.int64)
        qb = np.empty(n, dtype=np.int64)
        head, tail, m = 0, 1, 0
        qa[0], qb[0] = 1, n - 1
        while head < tail:
            a, b = qa[head], qb[head]
            head += 1
            mid = (a + b) // 2
            out[m] = mid / n
            m += 1
            if a < mid:
                qa[tail], qb[tail] = a, mid - 1
                tail += 1
            if mid < b:
                qa[tail], qb[tail] = mid + 1, b
                tail += 1

    @_jit
    def examined_states_numba(states, times, resolution, reach, v_max):
        """As :func:`examined_states_numpy`, after a flag: False (and empty arrays) where a
        step's state count is a near tie."""
        T, n = states.shape
        biggest = 0.0
        for k in range(1, T):
            for j in range(n):
                biggest = max(biggest, abs(states[k, j] - states[k - 1, j]))
        one = biggest * math.sqrt(n) <= resolution
        counts = np.ones(T, dtype=np.int64)
        M = T - 1
        if not one:
            M = 0
            for k in range(1, T):
                s = 0.0
                for j in range(n):
                    d = states[k, j] - states[k - 1, j]
                    s += d * d
                ratio = math.sqrt(s) / resolution
                if abs(ratio - round(ratio)) <= _TIE * max(ratio, 1.0):
                    return (False, np.empty((0, n)), np.empty(0), np.empty(0, dtype=np.int64),
                            np.empty(0))
                counts[k] = max(1, math.ceil(ratio))
                M += counts[k]
        X = np.empty((M, n))
        tx = np.empty(M)
        step_of = np.empty(M, dtype=np.int64)
        frac = np.empty(max(1, np.max(counts)))
        i = 0
        for k in range(1, T):
            X[i] = states[k]
            tx[i] = times[k]
            step_of[i] = k
            i += 1
            c = counts[k]
            if c > 1:
                _bisection_into(c, frac)
                t_a, t_b = times[k - 1], times[k]
                for r in range(c - 1):
                    s = frac[r]
                    for j in range(n):
                        X[i, j] = states[k - 1, j] + s * (states[k, j] - states[k - 1, j])
                    tx[i] = t_a + s * (t_b - t_a)
                    step_of[i] = k
                    i += 1
        sweep = np.empty(M)
        t0 = times[0]
        for i in range(M):
            acc = 0.0
            for j in range(n):
                acc += abs(X[i, j] - states[0, j]) * reach[j]
            sweep[i] = acc + v_max * (tx[i] - t0)
        return True, X, tx, step_of, sweep

    def examined_states(states, times, resolution, reach, v_max):
        """The kernel, with the NumPy version for a near tie (see the module docstring)."""
        ok, X, tx, step_of, sweep = examined_states_numba(states, times, resolution, reach,
                                                          v_max)
        if not ok:
            return examined_states_numpy(states, times, resolution, reach, v_max)
        return X, tx, step_of, sweep
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    examined_states = examined_states_numpy


_WARM = {"done": False}


def warm_up_once() -> None:
    """Compile (or load from numba's disk cache) the kernel once per process, before any timed
    motion check."""
    if _WARM["done"] or not USE_NUMBA:
        return
    _WARM["done"] = True
    states = np.array([[0.0], [0.1]])
    examined_states(states, np.zeros(2), 0.03, np.ones(1), 0.0)
