"""Settings of the sOpt projection (no control code here: the method registry imports it)."""

from __future__ import annotations

from dataclasses import dataclass

from cbfinc._checks import positive, real
from cbfinc.errors import InvalidInputError


@dataclass(frozen=True)
class SoptSettings:
    """The projection of sOpt (OptLayer) onto the CBF condition with h = margin − d.

    Attributes:
        alpha: class-K gain α > 0 [1/s] in ∂h/∂q·u + α h <= 0 (1.0, as our sCBF steer).
        penalty: slack price p > 0 of the relaxed QP (5000, as the CBF-QP).
        margin: clearance kept [m], >= 0 (0: h is the signed distance itself, as the paper).
    """

    alpha: float = 1.0
    penalty: float = 5000.0
    margin: float = 0.0

    def __post_init__(self) -> None:
        positive(self.alpha, "alpha")
        positive(self.penalty, "penalty")
        if real(self.margin, "margin") < 0:
            raise InvalidInputError(f"margin: must be >= 0 m, got {self.margin!r}")
