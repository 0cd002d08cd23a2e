"""Exact geometry: signed distances with witness points and gradients, collision and motion checks.

* :class:`CollisionWorld` - a robot and a scene; ``distance``, ``clearance`` (witnesses, normal,
  ∂d/∂q), ``self_clearance``, ``in_collision`` and batched forms.
* :class:`MotionValidator` - certified (conservative advancement) or discrete segment checks.
* :func:`dense_recheck` - an independent fine-step audit of a path.
* :func:`describe_collision` - why a configuration is unsafe, in one phrase;
  :func:`path_clearance` - a path's clearance at its states and a certified bound between them.
* Observations (``observe(q, t)``, declared by an :class:`ObservationSpec`):
  :class:`SignedDistanceObservation`; :class:`FullCloudObservation` (area-weighted box surface
  points) and :class:`LidarObservation` (two arm-mounted LiDARs), both returning
  :class:`LinkClouds` (every link's cloud in its frame, with the exact derivative in q).
"""

from typing import TYPE_CHECKING

from cbfinc._lazy import lazy_attributes
from cbfinc.geometry.collision_report import PathClearance, describe_collision, path_clearance
from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator, dense_recheck
from cbfinc.geometry.world import FLOOR, Clearance, ClearanceBatch, CollisionWorld

#: The observations' names, imported on first use (PEP 562): a planner without a learned
#: steer (``cbfinc plan --planner rrt-line``) needs none of their modules before its answer.
_LAZY = {
    "LidarObservation": "lidar", "LidarSettings": "lidar",
    "LinkCloudBatch": "link_frames", "LinkClouds": "link_frames",
    "LinkCloudSettings": "link_frames", "PointCloud": "link_frames",
    "Observation": "observation", "ObservationSpec": "observation",
    "SignedDistanceObservation": "observation",
    "FullCloudObservation": "point_cloud", "sample_surfaces": "point_cloud",
}

if TYPE_CHECKING:
    from cbfinc.geometry.lidar import LidarObservation, LidarSettings
    from cbfinc.geometry.link_frames import (
        LinkCloudBatch,
        LinkClouds,
        LinkCloudSettings,
        PointCloud,
    )
    from cbfinc.geometry.observation import (
        Observation,
        ObservationSpec,
        SignedDistanceObservation,
    )
    from cbfinc.geometry.point_cloud import FullCloudObservation, sample_surfaces


__getattr__ = lazy_attributes(__name__, _LAZY, globals())

__all__ = [
    "FLOOR",
    "Clearance",
    "ClearanceBatch",
    "CollisionWorld",
    "FullCloudObservation",
    "LidarObservation",
    "LidarSettings",
    "LinkCloudBatch",
    "LinkCloudSettings",
    "LinkClouds",
    "MotionCheckSettings",
    "MotionValidator",
    "dense_recheck",
    "describe_collision",
    "Observation",
    "ObservationSpec",
    "path_clearance",
    "PathClearance",
    "PointCloud",
    "sample_surfaces",
    "SignedDistanceObservation",
]
