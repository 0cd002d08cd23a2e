"""The roll-out's per-control-step bookkeeping, compiled: integrate one held piece, find its first
goal / stuck / stall event.

A learned roll-out step is an observation, a controller call and a motion check; around them
:class:`~cbfinc.control.rollout.ZohRollout` integrates the held command (with the joint-limit
test) and :class:`~cbfinc.planning.ControllerSteer` tests every new sim step for reaching the
target, being stuck and stalling. Written with NumPy that is ~25 small array calls per control
step, more than the geometry costs. Each is one ``numba`` kernel here.

The NumPy versions (``*_numpy``) are the reference and the fallback (``CBFINC_KERNELS=numpy``,
:mod:`cbfinc._numba`). The integration is the same IEEE operations in both (bit-identical
states); the event tests compare Euclidean norms with thresholds, and NumPy sums the squares of
a norm in its own order (pairwise, or BLAS for a dot product), so a norm may differ in its last
bit and a state exactly on a threshold could be classified differently (tests compare both on
random roll-outs).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cbfinc._numba import numba_enabled

#: True when the numba kernels are in use.
USE_NUMBA = numba_enabled()

#: Event codes of :func:`first_event`: none among the new steps, reached, stuck, stalled.
NO_EVENT, REACHED, STUCK, STALLED = 0, 1, 2, 3


# ----------------------------------------------------------------------------- NumPy versions
#: The ``limits`` codes of the hold kernels: no limits, clip the states at them, stop at them.
LIMITS_NONE, LIMITS_CLIP, LIMITS_STOP = 0, 1, 2


def hold_piece_numpy(states: np.ndarray, controls: np.ndarray, k: int, m: int, u: np.ndarray,
                     offsets: np.ndarray, lower: np.ndarray, upper: np.ndarray, limits: int
                     ) -> int:
    """Integrate ``u`` held from ``states[k]`` for ``m`` sim steps, into ``states[k+1 : k+m+1]``
    (``q_k + i·dt·u``, i = 1..m; ``offsets`` (substeps, 1) holds the i·dt [s]) and
    ``controls[k : k+m]``.

    ``limits``: 0 none, 1 clip the states at [lower, upper], 2 stop: return the number of
    leading sim steps inside the limits (m when all are). Returns that number (m unless 2), or
    −1, writing nothing, when ``u`` is not finite.
    """
    # u·u is finite iff every entry is (only entries > 1e154 overflow, and those are no joint
    # velocity either)
    if not math.isfinite(float(u @ u)):
        return -1
    piece = states[k + 1 : k + m + 1]
    np.add(states[k], offsets[:m] * u, out=piece)
    controls[k : k + m] = u
    if limits == 1:
        np.clip(piece, lower, upper, out=piece)
    elif limits == 2:
        out = np.flatnonzero(np.any((piece < lower) | (piece > upper), axis=1))
        if len(out):
            return int(out[0])
    return m


def first_event_numpy(states: np.ndarray, k: int, safe: int, goal: np.ndarray, tol: float,
                      window: int, stuck_tol: float, stall_w: int, stall_ratio: float,
                      dist: np.ndarray, arc: np.ndarray) -> tuple[int, int]:
    """The first of the new states ``states[k+1 : k+safe+1]`` where the roll-out ends.

    Tests, at each new state j: reached, ‖q_j − goal‖ <= tol; stuck, j >= window and
    ‖q_j − q_{j−window}‖ < stuck_tol; stalled (``stall_w`` > 0), j >= stall_w and the
    distance to the goal gained over the last ``stall_w`` steps is below ``stall_ratio`` × the
    path length travelled in them. ``dist``/``arc`` (stall test only) hold the distance to the
    goal and the path length of every state so far; they are filled for the new states.

    Returns:
        (end, event): ``end`` the number of new states kept (the event's state included;
        ``safe`` when there is none) and the event code (:data:`REACHED` before
        :data:`STUCK` before :data:`STALLED` at the same state; :data:`NO_EVENT`).
    """
    idx = np.arange(k + 1, k + safe + 1)
    if not len(idx):
        return safe, NO_EVENT
    near = np.linalg.norm(states[idx] - goal, axis=1) <= tol
    old = idx[idx >= window]
    slow = np.zeros(len(idx), dtype=bool)
    if len(old):
        disp = np.linalg.norm(states[old] - states[old - window], axis=1)
        slow[len(idx) - len(old):] = disp < stuck_tol
    stall = np.zeros(len(idx), dtype=bool)
    if stall_w > 0:
        dist[idx] = np.linalg.norm(states[idx] - goal, axis=1)
        arc[idx] = arc[k] + np.cumsum(np.linalg.norm(states[idx] - states[idx - 1], axis=1))
        old = idx[idx >= stall_w]
        if len(old):
            gain = dist[old - stall_w] - dist[old]
            moved = arc[old] - arc[old - stall_w]
            stall[len(idx) - len(old):] = gain < stall_ratio * moved
    event = np.flatnonzero(near | slow | stall)
    if not len(event):
        return safe, NO_EVENT
    e = int(event[0])
    code = REACHED if near[e] else STUCK if slow[e] else STALLED
    return e + 1, code


NUMPY = (hold_piece_numpy, first_event_numpy)

# ----------------------------------------------------------------------------- numba versions
if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit

    @_jit
    def hold_piece_numba(states, controls, k, m, u, offsets, lower, upper, limits):
        """As :func:`hold_piece_numpy` (the same operations: bit-identical states)."""
        n = u.shape[0]
        for j in range(n):
            if not math.isfinite(u[j]):
                return -1
        inside = m
        for i in range(m):
            off = offsets[i, 0]
            out = False
            for j in range(n):
                x = states[k, j] + off * u[j]
                if limits == 1:
                    x = min(max(x, lower[j]), upper[j])
                elif limits == 2 and (x < lower[j] or x > upper[j]):
                    out = True
                states[k + 1 + i, j] = x
                controls[k + i, j] = u[j]
            if out and inside == m:
                inside = i
        return inside

    @_jit
    def _norm_diff(states, a, b):
        s = 0.0
        for j in range(states.shape[1]):
            d = states[a, j] - states[b, j]
            s += d * d
        return math.sqrt(s)

    @_jit
    def _norm_to(states, a, goal):
        s = 0.0
        for j in range(states.shape[1]):
            d = states[a, j] - goal[j]
            s += d * d
        return math.sqrt(s)

    @_jit
    def first_event_numba(states, k, safe, goal, tol, window, stuck_tol, stall_w, stall_ratio,
                          dist, arc):
        """As :func:`first_event_numpy`."""
        run = 0.0
        for i in range(1, safe + 1):
            j = k + i
            to_goal = _norm_to(states, j, goal)
            near = to_goal <= tol
            slow = j >= window and _norm_diff(states, j, j - window) < stuck_tol
            stall = False
            if stall_w > 0:
                dist[j] = to_goal
                run += _norm_diff(states, j, j - 1)
                arc[j] = arc[k] + run
                if j >= stall_w:
                    gain = dist[j - stall_w] - dist[j]
                    stall = gain < stall_ratio * (arc[j] - arc[j - stall_w])
            if near:
                return i, REACHED
            if slow:
                return i, STUCK
            if stall:
                return i, STALLED
        return safe, NO_EVENT

    NUMBA: tuple[Any, Any] | None = (hold_piece_numba, first_event_numba)
else:  # pragma: no cover
    NUMBA = None

#: (hold_piece, first_event) as used by the roll-out.
hold_piece, first_event = NUMBA if USE_NUMBA and NUMBA is not None else NUMPY

_WARM = {"done": False}


def warm_up_once() -> None:
    """Compile (or load from numba's disk cache) both kernels once per process, before any
    timed roll-out: the first call would otherwise pay 0.1-3 s of JIT work."""
    if _WARM["done"] or not USE_NUMBA:
        return
    _WARM["done"] = True
    states, controls = np.zeros((5, 1)), np.zeros((4, 1))
    one = np.ones(1)
    hold_piece(states, controls, 0, 4, one, np.ones((4, 1)), -one, one, 2)
    first_event(states, 0, 4, one, 0.05, 9, 1e-3, 2, 0.25, np.zeros(5), np.zeros(5))
