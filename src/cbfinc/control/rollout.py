"""The one roll-out of q̇ = u: zero-order hold at the control step, integrated at the sim step.

A controller recomputes its command every ``control_dt`` (1/30 s) and holds it while the
simulator advances ``substeps`` steps of ``sim_dt`` (1/120 s). With u held, forward Euler is
exact, so the states of one held piece are computed as ``q_k + i·sim_dt·u`` (i = 1..substeps)
rather than by repeated addition: no round-off accumulates within a piece.

:class:`ZohRollout` owns the buffers and integrates one piece per :meth:`ZohRollout.hold`; in
between, the caller computes the next command at :attr:`ZohRollout.state`, may inspect every
sim step of the new piece, and may stop early (the planner's steer keeps the buffers' states up
to the first unsafe sim step). Joint limits are handled as the caller needs: saturated (a joint
stop; data collection) or reported (the steer ends its edge before them).
"""

from __future__ import annotations

import functools
from typing import Any, Literal, NamedTuple

import numpy as np

from cbfinc._checks import array, count, instance, real, vector
from cbfinc.compiled import RolloutSpec
from cbfinc.compiled.rollout_kernels import hold_piece as _hold_piece
from cbfinc.control.dynamics import SimulationSettings
from cbfinc.errors import InvalidInputError

#: What :class:`ZohRollout` does at the joint limits: ``"clip"`` saturates each state at the
#: limits (a joint stop); ``"stop"`` leaves the states alone and keeps only the sim steps of a
#: piece before the first one outside the limits.
AtLimit = Literal["clip", "stop"]


@functools.lru_cache(maxsize=64)
def _offsets(count: int, dt: float, first: int = 1) -> np.ndarray:
    """(count, 1) read-only i·dt for i = first, first + 1, ... [s] (kept: a roll-out is built
    per extension, and these are the same every time)."""
    out = (dt * np.arange(first, first + count, dtype=np.float64))[:, None]
    out.flags.writeable = False
    return out


class ZohPiece(NamedTuple):
    """One held command, as integrated by :meth:`ZohRollout.hold`.

    Attributes:
        start: buffer index of the state the command was computed at.
        steps: sim steps integrated: ``substeps``, or fewer at the end of the horizon. The
            piece's states are ``states[start : start + steps + 1]``.
        inside: leading sim steps of the piece within the joint limits (== ``steps`` without
            limits or with ``at_limit="clip"``); the roll-out keeps only these.
    """

    start: int
    steps: int
    inside: int


class ZohRollout:
    """A roll-out of q̇ = u under zero-order hold, grown one control step at a time.

    Args:
        q0: (n,) start joint angles [rad].
        sim: the sim and control steps.
        max_steps: horizon in sim steps, >= 1.
        t0: scene time of ``q0`` [s].
        limits: (lower, upper) joint limits, (n,) each [rad], or None for none.
        at_limit: see :data:`AtLimit`.

    Attributes:
        states: (max_steps + 1, n) joint angles [rad]; ``states[: steps + 1]`` are kept.
        controls: (max_steps, n) commands [rad/s]; ``controls[k]`` is held from ``states[k]`` to
            ``states[k + 1]`` (repeated for the sim steps of one control step).
        times: (max_steps + 1,) scene times ``t0 + k·sim_dt`` [s], from the integer step count
            so they do not drift.
        steps: sim steps kept so far.
    """

    def __init__(self, q0: Any, sim: SimulationSettings, max_steps: int, *, t0: float = 0.0,
                 limits: tuple[Any, Any] | None = None, at_limit: AtLimit = "stop") -> None:
        instance(sim, SimulationSettings, "sim")
        q = array(q0, "q0", 1)
        n = q.shape[0]
        if n == 0:
            raise InvalidInputError(f"q0: must not be empty, got shape {q.shape}")
        total = count(max_steps, "max_steps")
        start_time = real(t0, "t0")
        if at_limit not in ("clip", "stop"):
            raise InvalidInputError(f"at_limit: must be 'clip' or 'stop', got {at_limit!r}")
        if limits is None:
            self._limits = None
        else:
            if not (isinstance(limits, tuple) and len(limits) == 2):
                raise InvalidInputError(f"limits: must be a (lower, upper) pair, got {limits!r}")
            lower, upper = vector(limits[0], "limits[0]", n), vector(limits[1], "limits[1]", n)
            if np.any(lower > upper):
                raise InvalidInputError(
                    f"limits: must have lower <= upper, got {lower.tolist()} > {upper.tolist()}"
                )
            self._limits = (lower, upper)
        # the kernel's limit mode: 0 none, 1 clip, 2 stop
        mode = 0 if self._limits is None else 1 if at_limit == "clip" else 2
        self._set_up(q, sim, total, start_time, self._limits or (q, q), mode)

    def _set_up(self, q: np.ndarray, sim: SimulationSettings, total: int, start_time: float,
                limits: tuple[np.ndarray, np.ndarray], mode: int) -> None:
        """The buffers and constants of checked arguments (``mode``: 0 none, 1 clip, 2 stop)."""
        n = q.shape[0]
        self._limit_mode = mode
        self._lower, self._upper = limits
        self._n = n
        self._max = total
        self._sub = sim.substeps
        dt = sim.sim_dt
        # the offsets i·dt of one piece, (substeps, 1); the same products for every piece
        self._offsets = _offsets(self._sub, dt)
        self.states = np.empty((total + 1, n))
        self.controls = np.empty((total, n))
        self.times = start_time + _offsets(total + 1, dt, first=0)[:, 0]
        self.states[0] = q
        self.steps = 0
        self._spec: RolloutSpec | None = None

    @classmethod
    def _checked_inputs(cls, q0: np.ndarray, sim: SimulationSettings, max_steps: int,
                        t0: float, lower: np.ndarray, upper: np.ndarray) -> ZohRollout:
        """The ``at_limit="stop"`` roll-out of arguments the caller has already checked:
        (n,) float64 ``q0``, ``max_steps`` >= 1, a real ``t0``, (n,) float64 limits with
        lower <= upper (a robot's). The planner's steer builds one per extension, and the
        checks of :meth:`__init__` cost ~20 µs, as much as a control step."""
        self = cls.__new__(cls)
        self._limits = (lower, upper)
        self._set_up(q0, sim, max_steps, t0, self._limits, 2)
        return self

    def compiled_spec(self) -> RolloutSpec:
        """The constant arrays of the hold kernel (:func:`~cbfinc.compiled.rollout_kernels.
        hold_piece_numba`) for a compiled loop that integrates into :attr:`states` /
        :attr:`controls` itself (it then sets :attr:`steps`). Made once per roll-out."""
        if self._spec is None:
            self._spec = RolloutSpec(self._offsets, self._lower, self._upper, self._limit_mode)
        return self._spec

    @property
    def state(self) -> np.ndarray:
        """(n,) the last kept state [rad] (a view into :attr:`states`)."""
        return self.states[self.steps]

    @property
    def done(self) -> bool:
        """Whether the horizon is used up."""
        return self.steps >= self._max

    def hold(self, u: Any) -> ZohPiece:
        """Hold ``u`` from :attr:`state` for one control step (or to the end of the horizon).

        Args:
            u: (n,) joint velocities [rad/s], finite.

        Returns:
            The :class:`ZohPiece`; :attr:`steps` grows by its ``inside``.
        """
        u_arr = u if type(u) is np.ndarray and u.dtype == np.float64 else np.asarray(
            u, dtype=np.float64)
        if u_arr.shape != (self._n,):
            raise InvalidInputError(f"u: must have shape ({self._n},), got shape {u_arr.shape}")
        k = self.steps
        if k >= self._max:
            raise InvalidInputError(
                f"hold: must not be called past the horizon of {self._max} sim steps, "
                f"got a call at step {k}"
            )
        m = min(self._sub, self._max - k)
        # one compiled kernel (compiled/rollout_kernels.py): finiteness test, integration and
        # limit test
        inside = _hold_piece(self.states, self.controls, k, m, u_arr, self._offsets,
                             self._lower, self._upper, self._limit_mode)
        if inside < 0:
            raise InvalidInputError(f"u: must be finite, got {u_arr.tolist()}")
        self.steps = k + inside
        return ZohPiece(k, m, inside)
