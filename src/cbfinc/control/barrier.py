"""The barrier-function interface the CBF-QP filter consumes, plus an analytic example.

Sign convention (the paper's): h(q, o) < 0 on the safe set, h > 0 in collision. The filter needs
h and its total derivative dh/dq (through the observation too, since o = o(q, E)); for q̇ = u
(f = 0, g = I) that gives L_g h = dh/dq. A time-varying scene adds a drift term L_f h = ∂h/∂o · ȯ
that does not depend on u; barriers for static scenes need not implement it.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from cbfinc._checks import array, real
from cbfinc.errors import InvalidInputError


@runtime_checkable
class Barrier(Protocol):
    """A (learned or analytic) control barrier function h(q, o).

    Required: :meth:`value_and_grad`. Optional: ``lie_f(q, obs, t) -> float``, the part of
    ḣ that does not depend on u [1/s]; use :func:`barrier_lie_f` to read it, which treats a
    missing method as 0 (static scene). It is kept out of the protocol's required members so
    any object with ``value_and_grad`` qualifies.
    """

    def value_and_grad(self, q: np.ndarray, obs: Any) -> tuple[float, np.ndarray]:
        """Barrier value and gradient.

        Args:
            q: (n,) joint angles [rad].
            obs: observation of the environment (barrier-specific; may be None).

        Returns:
            (h, dh_dq): h (h < 0 safe) and its total derivative w.r.t. q, shape (n,) [1/rad].
        """
        ...


def barrier_lie_f(barrier: Barrier, q: np.ndarray, obs: Any, t: float) -> float:
    """L_f h for ``barrier`` at (q, obs, t): its ``lie_f`` if it has one, else 0.

    Args:
        barrier: any :class:`Barrier`.
        q: (n,) joint angles [rad].
        obs: observation passed through to the barrier.
        t: time [s].

    Returns:
        Drift term of ḣ (independent of u).
    """
    lie_f = getattr(barrier, "lie_f", None)
    if lie_f is None:
        return 0.0
    return float(lie_f(q, obs, t))


class SphereBarrier:
    """Analytic barrier keeping a point robot q ∈ R^n at least ``margin`` outside a sphere.

    h(q) = margin - (‖q - c‖ - radius), so h < 0 exactly when the distance to the sphere's
    surface exceeds ``margin``. dh/dq = -(q - c)/‖q - c‖. The observation is ignored.

    Args:
        center: (n,) sphere center c [rad].
        radius: sphere radius >= 0 [rad].
        margin: safety margin >= 0 [rad].
    """

    def __init__(self, center: Any, radius: float, margin: float = 0.0) -> None:
        c = array(center, "center", 1).copy()
        if c.size == 0:
            raise InvalidInputError(f"center: must not be empty, got shape {c.shape}")
        c.flags.writeable = False
        self.center = c
        self.radius = real(radius, "radius")
        self.margin = real(margin, "margin")
        if self.radius < 0.0:
            raise InvalidInputError(f"radius: must be >= 0, got {self.radius!r}")
        if self.margin < 0.0:
            raise InvalidInputError(f"margin: must be >= 0, got {self.margin!r}")

    def value_and_grad(self, q: np.ndarray, obs: Any = None) -> tuple[float, np.ndarray]:
        """h and dh/dq at q.

        Args:
            q: (n,) point position [rad].
            obs: ignored.

        Returns:
            (h, (n,) gradient). At q == center the gradient is undefined; the unit vector
            -e_0 is returned there so the filter still pushes the robot somewhere.
        """
        q_arr = np.asarray(q, dtype=np.float64)
        if q_arr.shape != self.center.shape:
            raise InvalidInputError(
                f"q: must have shape {self.center.shape}, got shape {q_arr.shape}"
            )
        d = q_arr - self.center
        dist = float(np.sqrt(d @ d))
        h = self.margin - (dist - self.radius)
        if dist == 0.0:
            grad = np.zeros_like(d)
            grad[0] = -1.0
            return h, grad
        return h, d * (-1.0 / dist)

    def lie_f(self, q: np.ndarray, obs: Any, t: float) -> float:
        """Static sphere: no drift term."""
        return 0.0
