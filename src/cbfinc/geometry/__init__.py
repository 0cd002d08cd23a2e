"""Exact geometry: signed distances with witness points and gradients, collision and motion checks.

* :class:`CollisionWorld` - a robot and a scene; ``distance``, ``clearance`` (witnesses, normal,
  ∂d/∂q), ``self_clearance``, ``in_collision`` and batched forms.
* :class:`MotionValidator` - certified (conservative advancement) or discrete segment checks.
* :func:`dense_recheck` - an independent fine-step audit of a path.
"""

from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator, dense_recheck
from cbfinc.geometry.world import FLOOR, Clearance, ClearanceBatch, CollisionWorld

__all__ = [
    "FLOOR",
    "Clearance",
    "ClearanceBatch",
    "CollisionWorld",
    "MotionCheckSettings",
    "MotionValidator",
    "dense_recheck",
]
