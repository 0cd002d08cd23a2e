"""Observation models o(q, E): what a controller sees of the scene.

An observation model has ``observe(q, t) -> o``. The state-based CBF (sCBF-INF) observes the
minimum signed distance d(q) to the scene together with its exact gradient ∂d/∂q = nᵀJ, i.e. a
:class:`~cbfinc.geometry.world.Clearance`. The point-cloud observations of the LiDAR variant will
implement the same protocol.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from cbfinc.geometry.world import Clearance, CollisionWorld


@runtime_checkable
class Observation(Protocol):
    """An observation model: ``observe(q, t)`` returns the observation at (n,) q, time t [s]."""

    def observe(self, q: np.ndarray, t: float = 0.0) -> Any: ...


class SignedDistanceObservation:
    """o(q) = the closest robot-scene pair: distance d [m] and ∂d/∂q (n,) [m/rad].

    Args:
        world: the robot and scene (moving boxes are placed at time t).
    """

    def __init__(self, world: CollisionWorld) -> None:
        self.world = world

    def observe(self, q: np.ndarray, t: float = 0.0) -> Clearance:
        return self.world.clearance(q, t)
