"""Exact geometry: signed distances with witness points and gradients, collision and motion checks.

* :class:`CollisionWorld` - a robot and a scene; ``distance``, ``clearance`` (witnesses, normal,
  ∂d/∂q), ``self_clearance``, ``in_collision`` and batched forms.
* :class:`MotionValidator` - certified (conservative advancement) or discrete segment checks.
* :func:`dense_recheck` - an independent fine-step audit of a path.
* :func:`describe_collision` - why a configuration is unsafe, in one phrase;
  :func:`path_clearance` - a path's clearance at its states and a certified bound between them.
"""

from cbfinc.geometry.collision_report import PathClearance, describe_collision, path_clearance
from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator, dense_recheck
from cbfinc.geometry.world import FLOOR, Clearance, ClearanceBatch, CollisionWorld

__all__ = [
    "FLOOR",
    "Clearance",
    "ClearanceBatch",
    "CollisionWorld",
    "MotionCheckSettings",
    "MotionValidator",
    "PathClearance",
    "dense_recheck",
    "describe_collision",
    "path_clearance",
]
