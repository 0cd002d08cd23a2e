"""Observation models o(q, E): what a controller sees of the scene.

An observation model has ``observe(q, t) -> o`` and declares what ``o`` is in ``spec`` (an
:class:`ObservationSpec`), so that a network and the data collection can be built from the model
alone. The state-based CBF (sCBF-INF) observes the minimum signed distance d(q) to the scene
together with its exact gradient ∂d/∂q = nᵀJ, i.e. a :class:`~cbfinc.geometry.world.Clearance`.
The point-cloud observations (:class:`~cbfinc.geometry.point_cloud.FullCloudObservation`,
:class:`~cbfinc.geometry.lidar.LidarObservation`) return a
:class:`~cbfinc.geometry.link_frames.LinkClouds`: every link's cloud in that link's frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from cbfinc.compiled import NotCompiled, SceneClearanceSpec, not_overridden
from cbfinc.geometry.world import Clearance, CollisionWorld

#: The kinds of observation, with the type ``observe`` returns for each.
ObservationKind = Literal["signed_distance", "link_clouds", "scene"]


@dataclass(frozen=True)
class ObservationSpec:
    """What an observation model's ``observe`` returns, known before any call.

    Attributes:
        kind: ``"signed_distance"`` (a :class:`~cbfinc.geometry.world.Clearance`; the network
            input is the scalar d) or ``"link_clouds"`` (a
            :class:`~cbfinc.geometry.link_frames.LinkClouds`) or ``"scene"`` (the
            :class:`~cbfinc.scene.Scene` at time t: :class:`SceneObservation`).
        shape: shape of the network's observation input: ``()`` for d; ``(L, M, 6)`` for link
            clouds (L links, M points per link including the floor point, [p', n']).
    """

    kind: ObservationKind
    shape: tuple[int, ...]


@runtime_checkable
class Observation(Protocol):
    """An observation model: ``observe(q, t)`` returns the observation at (n,) q, time t [s]."""

    spec: ObservationSpec

    def observe(self, q: np.ndarray, t: float = 0.0) -> Any: ...


class _WorldObservation:
    """An observation computed from a :class:`CollisionWorld` (the robot and the scene; moving
    boxes are placed at time t)."""

    def __init__(self, world: CollisionWorld) -> None:
        self.world = world


class SignedDistanceObservation(_WorldObservation):
    """o(q) = the closest robot-scene pair: distance d [m] and ∂d/∂q (n,) [m/rad]."""

    spec = ObservationSpec(kind="signed_distance", shape=())

    def observe(self, q: np.ndarray, t: float = 0.0) -> Clearance:
        return self.world.clearance(q, t)

    def compiled_spec(self) -> SceneClearanceSpec | NotCompiled:
        """The compiled form of :meth:`observe`: the world's compiled scene search (where the
        world has one: :meth:`CollisionWorld.compiled_spec`); a :class:`NotCompiled` for a
        subclass that redefines :meth:`observe`, or a world without compiled searches."""
        refused = not_overridden(self, SignedDistanceObservation, "observation")
        if refused is not None:
            return refused
        world = self.world.compiled_spec()
        if isinstance(world, NotCompiled):
            return world
        return SceneClearanceSpec(self.world)


class SceneObservation(_WorldObservation):
    """o(q, t) = the scene itself at time t: full knowledge of the boxes (and the floor), as a
    hand-crafted barrier that computes its own geometry needs (the hCBF baseline)."""

    spec = ObservationSpec(kind="scene", shape=())

    def observe(self, q: np.ndarray, t: float = 0.0) -> Any:
        scene = self.world.scene
        return scene if scene.is_static else scene.at(t)
