"""The CBF condition on the command, written once for every controller that enforces it.

For q̇ = u (f = 0, g = I) and a barrier h(q, o) with h < 0 safe, the paper's condition is

    L_f h + L_g h·u + α h <= 0,

which keeps ḣ <= -α h: h may approach the unsafe set h > 0 only exponentially slowly. It is
linear in u, a·u + b <= 0 with a = L_g h = dh/dq and b = L_f h + α h. The CBF-QP filter
(control/cbf_filter.py) relaxes it to a·u + b <= r with a priced slack r >= 0; the reject
controller (control/cbf_reject.py) vetoes a nominal command that breaks it. The training loss
(cbf/loss.py) uses its worst case over the box, inf_u (a·u) + α h, vectorised in torch.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from cbfinc.errors import InvalidInputError


class CbfConstraint(NamedTuple):
    """The CBF condition at one state, as a·u + b <= 0 on the command u [rad/s].

    Attributes:
        h: the barrier value (h < 0 safe).
        a: (n,) L_g h = dh/dq [1/rad].
        b: L_f h + α h [1/s].
    """

    h: float
    a: np.ndarray
    b: float

    @classmethod
    def of(cls, h: Any, lie_g: Any, lie_f: float, alpha: float, n: int) -> CbfConstraint:
        """Form the condition from a barrier's outputs, checking them.

        Args:
            h: barrier value (a real scalar or a size-1 array).
            lie_g: (n,) L_g h = dh/dq [1/rad], as the barrier returned it.
            lie_f: L_f h [1/s] (0 for a static scene).
            alpha: class-K gain α > 0 [1/s] (validated by the controller's settings).
            n: the number of joints.

        Raises:
            InvalidInputError: the gradient has the wrong shape, or a value is not finite.
        """
        h_f = float(h)
        a = np.asarray(lie_g, dtype=np.float64)
        if a.shape != (n,):
            raise InvalidInputError(
                f"barrier gradient: must have shape ({n},), got shape {a.shape}"
            )
        # one sum tests all three for finiteness (nan and inf propagate)
        if not math.isfinite(h_f + lie_f + float(a.sum())):
            raise InvalidInputError(
                f"barrier: must return a finite h, L_f h and gradient, got h={h_f!r}, "
                f"lie_f={lie_f!r}, gradient {a.tolist()}"
            )
        return cls(h_f, a, lie_f + alpha * h_f)

    def residual(self, u: np.ndarray) -> float:
        """a·u + b for the (n,) command ``u`` [1/s]: <= 0 where the condition holds."""
        return float(self.a @ u) + self.b
