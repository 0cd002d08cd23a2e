"""Nominal controller: discrete-time LQR for the single integrator q̇ = u.

With the zero-order hold the discrete model is q_{k+1} = q_k + dt u_k, i.e. A = I, B = dt I.
For Q = q_weight I and R = r_weight I the Riccati solution is a multiple of I, so the gain is
K = k I (k ≈ 0.98 at dt = 1/30 s, Q = R = I); the command is u = clip(-K (q - q_goal)).

Saturation. The authors clip each joint at its bound (``saturation="clip"``): a far target then
drives every saturated joint at full speed, so the motion leaves the straight joint-space line
toward the target (it moves diagonally first). ``saturation="scale"`` shrinks the whole
command by one factor instead, so that the most saturated joint is at its bound: the direction
is kept and the closed-loop motion runs along the straight line to the target, as vanilla RRT's
straight-line steer does (through a slot or a window, leaving the line is what collides).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from cbfinc._checks import array, bounds, count, positive
from cbfinc.compiled import LqrSpec, NotCompiled, not_overridden
from cbfinc.control.controller import ControlStep, control_step
from cbfinc.errors import InvalidInputError


def lqr_gain(dt: float, q_weight: float = 1.0, r_weight: float = 1.0, n: int = 1) -> np.ndarray:
    """Discrete LQR gain for A = I, B = dt I, Q = q_weight I, R = r_weight I.

    Args:
        dt: control step [s], > 0.
        q_weight: state cost weight (> 0) [1/rad^2].
        r_weight: control cost weight (> 0) [s^2/rad^2].
        n: number of joints (>= 1).

    Returns:
        (n, n) gain K such that u = -K (q - q_goal) [1/s].
    """
    step = positive(dt, "dt")
    qw = positive(q_weight, "q_weight")
    rw = positive(r_weight, "r_weight")
    dim = count(n, "n")
    eye = np.eye(dim)
    A, B, Q, R = eye, step * eye, qw * eye, rw * eye
    import scipy.linalg  # imported where solved: not on a straight-line planner's start-up

    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    # K = (R + B^T P B)^{-1} B^T P A; solve rather than invert for conditioning.
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


#: Values of ``LqrController(saturation=...)``.
SATURATIONS = ("clip", "scale")


class LqrController:
    """Saturated LQR toward a goal configuration; a :class:`Controller` and a :class:`Nominal`.

    Args:
        u_max: (n,) joint velocity bounds [rad/s], entries > 0.
        control_dt: control step [s] used to discretise the dynamics.
        q_weight: state cost weight (> 0).
        r_weight: control cost weight (> 0).
        saturation: ``"clip"`` (each joint at its bound: the authors') or ``"scale"`` (the
            whole command shrunk to the box, direction kept); see the module docstring.
    """

    def __init__(
        self,
        u_max: Any,
        control_dt: float = 1.0 / 30.0,
        q_weight: float = 1.0,
        r_weight: float = 1.0,
        saturation: str = "clip",
    ) -> None:
        if saturation not in SATURATIONS:
            raise InvalidInputError(f"saturation: must be one of {', '.join(SATURATIONS)}, got "
                                    f"{saturation!r}")
        self.saturation = saturation
        self._scale = saturation == "scale"
        bound = bounds(u_max, "u_max").copy()
        bound.flags.writeable = False
        self._u_max = bound
        self._neg_u_max = -bound
        self.control_dt = positive(control_dt, "control_dt")
        self.q_weight = positive(q_weight, "q_weight")
        self.r_weight = positive(r_weight, "r_weight")
        gain = lqr_gain(self.control_dt, self.q_weight, self.r_weight, bound.shape[0])
        gain.flags.writeable = False
        self._gain = gain

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._u_max.shape[0]

    @property
    def u_max(self) -> np.ndarray:
        """(n,) joint velocity bounds [rad/s] (read-only)."""
        return self._u_max

    @property
    def gain(self) -> np.ndarray:
        """(n, n) LQR gain K [1/s] (read-only)."""
        return self._gain

    def compiled_spec(self) -> LqrSpec | NotCompiled:
        """The gain and box for the compiled roll-out and CBF-QP kernels, which clip joint by
        joint; a :class:`NotCompiled` for ``saturation="scale"`` or a subclass that redefines
        the command."""
        if self._scale:
            return NotCompiled("nominal", "LqrController(saturation='scale'): the kernels "
                                          "clip each joint")
        refused = not_overridden(self, LqrController, "nominal")
        if refused is not None:
            return refused
        return LqrSpec(np.ascontiguousarray(self._gain, dtype=np.float64),
                       np.ascontiguousarray(self._u_max, dtype=np.float64))

    def _command(self, q: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        # Unchecked: q and q_goal are finite float64 arrays of matching shapes. Row-vector form
        # so the same expression serves (n,) and (N, n) inputs.
        u = (q_goal - q) @ self._gain.T
        if self._scale:
            return self._scaled(u)
        return np.minimum(np.maximum(u, self._neg_u_max), self._u_max)

    def _scaled(self, u: np.ndarray) -> np.ndarray:
        """(n,) or (N, n) ``u`` shrunk (per row) so that max_i |u_i| / u_max_i <= 1."""
        ratio = np.max(np.abs(u) / self._u_max, axis=-1, keepdims=True)
        return u / np.maximum(ratio, 1.0)

    def command(self, q: Any, q_goal: Any) -> np.ndarray:
        """Saturated LQR command.

        Args:
            q: (n,) joint angles [rad].
            q_goal: (n,) goal joint angles [rad].

        Returns:
            (n,) joint velocities [rad/s] with |u_i| <= u_max_i.
        """
        n = self._u_max.shape[0]
        # fast path for the CBF filter's inner loop: float64 (n,) arrays whose difference is
        # finite (nan and inf propagate into d·d) skip the conversions, which cost ~2 µs
        if (type(q) is np.ndarray and type(q_goal) is np.ndarray and q.dtype == np.float64
                and q_goal.dtype == np.float64 and q.shape == (n,) and q_goal.shape == (n,)):
            d = q_goal - q
            if math.isfinite(float(d @ d)):
                u = d @ self._gain.T
                if self._scale:
                    return self._scaled(u)
                return np.minimum(np.maximum(u, self._neg_u_max), self._u_max)
        q_arr = array(q, "q", 1, n)
        goal = array(q_goal, "q_goal", 1, n)
        return self._command(q_arr, goal)

    def command_batch(self, Q: Any, q_goal: Any) -> np.ndarray:
        """Saturated LQR commands for many states at once.

        Args:
            Q: (N, n) joint angles [rad].
            q_goal: (n,) goal shared by all rows, or (N, n) one goal per row [rad].

        Returns:
            (N, n) joint velocities [rad/s].
        """
        Q_arr = array(Q, "Q", 2, self.n)
        goal = np.asarray(q_goal, dtype=np.float64)
        if goal.ndim == 2:
            goal = array(goal, "q_goal", 2, self.n)
            if goal.shape[0] != Q_arr.shape[0]:
                raise InvalidInputError(
                    f"q_goal: must have {Q_arr.shape[0]} rows like Q, got {goal.shape[0]}"
                )
        else:
            goal = array(goal, "q_goal", 1, self.n)
        return self._command(Q_arr, goal)

    def step(self, q: Any, obs: Any, q_goal: Any, t: float = 0.0) -> ControlStep:
        """Controller-protocol step: the plain LQR command, no barrier (h = nan).

        Args:
            q: (n,) joint angles [rad].
            obs: ignored (accepted so LQR and CBF-QP are interchangeable in a rollout).
            q_goal: (n,) goal joint angles [rad].
            t: ignored [s].
        """
        start = time.perf_counter()
        u = self.command(q, q_goal)
        elapsed = time.perf_counter() - start
        return control_step(u, u.copy(), math.nan, 0.0, False,
                            {"barrier": 0.0, "nominal": elapsed, "qp": 0.0})
