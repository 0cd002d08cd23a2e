"""What a learned barrier consumes: one class per observation kind, one interface for all.

The learning path (dataset → training batch → network → loss → checkpoint → NumPy evaluator →
barrier → observation model of the controller) is the same for every observation; what differs
is collected here, behind :class:`BarrierInputs`:

=================  ===========================  ============================================
kind               :class:`StateInputs`         :class:`CloudInputs`
=================  ===========================  ============================================
observation o      d(q) and ∂d/∂q               every link's point cloud in its frame
network            ``StateCbfNet`` (MLP)         ``PointCloudCbfNet`` (PointNet per link)
training batch     ``CbfBatch`` (from samples)  ``CloudBatch`` (rebuilt from scene and q)
barrier            ``StateCbfBarrier``          ``PointCloudCbfBarrier``
controller's o     ``SignedDistanceObservation``  ``FullCloudObservation`` / ``LidarObservation``
=================  ===========================  ============================================

A checkpoint records its kind and :meth:`BarrierInputs.to_meta`; :func:`inputs_from_meta` gives
the object back, so nothing downstream asks which network it holds. Torch is imported only by
the methods that build networks or batches.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol

import numpy as np

from cbfinc import _checks
from cbfinc.cbf.pointnet_sizes import DEFAULT_CLOUD_SIZES
from cbfinc.errors import InvalidInputError

if TYPE_CHECKING:
    from cbfinc.cbf.dataset import CbfDataset
    from cbfinc.geometry.link_frames import LinkCloudSettings
    from cbfinc.robots.robot import Robot
    from cbfinc.scene import Scene

#: Observation models a point-cloud barrier can run on.
CLOUD_OBSERVATIONS = ("full", "lidar")
#: Most surface points of a full cloud observation (the shipped models use 1024).
MAX_CLOUD_POINTS = 65536
#: Widest layer of a network the inputs describe (the shipped ones are at most 128 wide).
MAX_WIDTH = 4096


class BarrierInputs(Protocol):
    """The observation-specific half of a learned barrier (module docstring)."""

    #: the checkpoint kind
    kind: ClassVar[str]

    def to_meta(self) -> dict[str, Any]:
        """Plain-JSON description, stored in checkpoints as ``meta["inputs"]``."""
        ...

    def network(self, n_dof: int, q_lower: np.ndarray, q_upper: np.ndarray,
                n_links: int) -> Any:
        """A fresh torch network for these inputs (initialised from torch's global RNG)."""
        ...

    def batch(self, data: CbfDataset, robot: Robot, *, progress: bool = False) -> Any:
        """The training batch of ``data`` (torch tensors with ``barrier_and_lie``)."""
        ...

    def numpy_model(self, state_dict: dict[str, Any]) -> Any:
        """The planner's NumPy evaluator of trained weights."""
        ...

    def barrier(self, numpy_model: Any, observation: Any, **options: Any) -> Any:
        """The :class:`~cbfinc.control.barrier.Barrier` of a trained model."""
        ...

    # a property of callable type, not a method: each kind takes its own keyword options
    # (``CloudInputs``: kind, lidar, seed), which a ``**options`` signature would refuse
    @property
    def observation(self) -> Callable[..., Any]:
        """``observation(robot, world, **options)``: the observation model the barrier
        consumes in ``world``."""
        ...


@dataclass(frozen=True)
class StateInputs:
    """sCBF-INF: the observation is the signed distance d(q) with its exact gradient.

    Attributes:
        hidden: hidden widths of the MLP on [normalised q, d].
    """

    kind: ClassVar[str] = "state"
    hidden: tuple[int, ...] = (48, 48, 48)

    def __post_init__(self) -> None:
        hidden = tuple(self.hidden) if isinstance(self.hidden, list | tuple) else ()
        if not hidden or not all(_checks.is_integer(w) and 1 <= w <= MAX_WIDTH for w in hidden):
            raise InvalidInputError(f"hidden: must be positive layer widths, got {self.hidden!r}")
        object.__setattr__(self, "hidden", tuple(int(w) for w in hidden))

    def to_meta(self) -> dict[str, Any]:
        return {"hidden": list(self.hidden)}

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> StateInputs:
        # state checkpoints keep their widths at the top level (as before kinds existed)
        return cls(hidden=tuple(meta["hidden"]))

    def network(self, n_dof, q_lower, q_upper, n_links=0):
        from cbfinc.cbf.networks import StateCbfNet

        return StateCbfNet(n_dof, self.hidden, q_lower=q_lower, q_upper=q_upper)

    def batch(self, data, robot=None, *, progress=False):
        from cbfinc.cbf.batches import CbfBatch

        return CbfBatch.from_dataset(data)

    def numpy_model(self, state_dict):
        from cbfinc.cbf.numpy_mlp import NumpyStateCbf

        return NumpyStateCbf(state_dict)

    def barrier(self, numpy_model, observation=None, *, lie_mode="exact", **options):
        from cbfinc.cbf.barrier import StateCbfBarrier

        world = getattr(observation, "world", None)
        return StateCbfBarrier(numpy_model, lie_mode=lie_mode, world=world, **options)

    def observation(self, robot, world, **options):
        from cbfinc.geometry.observation import SignedDistanceObservation

        return SignedDistanceObservation(world)


def _default_sizes() -> dict[str, tuple[int, ...]]:
    return dict(DEFAULT_CLOUD_SIZES)


@dataclass(frozen=True)
class CloudInputs:
    """oCBF-INF: the observation is every link's point cloud in that link's frame.

    Training clouds are the *full* observation (N area-weighted box-surface points with normals,
    plus the floor point of each link), rebuilt from each sample's scene and q, never stored.
    Each link takes the ``points_per_link`` points nearest to it (``selection="nearest"``,
    the default chosen by the ablation in docs/results.md) or draws them uniformly
    (``"uniform"``, the authors').

    Attributes:
        n_points: N, surface points of the full observation.
        selection: ``"nearest"`` or ``"uniform"`` (see :mod:`cbfinc.geometry.link_frames`).
        points_per_link: K points per link (plus the floor point). 16 trains at 37 s per epoch
            of 150k Panda samples on one thread, 32 at 61 s (measured; docs/models.md).
        cloud_seed: seeds the surface samples of every scene (with the scene id).
        sizes: the PointNet's layer widths (``point_hidden``, ``link_hidden``,
            ``combine_hidden``, ``head_hidden``).
    """

    kind: ClassVar[str] = "pointcloud"
    n_points: int = 1024
    selection: Literal["nearest", "uniform"] = "nearest"
    points_per_link: int = 16
    cloud_seed: int = 0
    sizes: dict[str, tuple[int, ...]] = field(default_factory=_default_sizes)

    def __post_init__(self) -> None:
        # bounded: a checkpoint's inputs size every cloud before a point is drawn
        _checks.count(self.n_points, "n_points", maximum=MAX_CLOUD_POINTS)
        _checks.choice(self.selection, "selection", ("nearest", "uniform"))
        _checks.count(self.points_per_link, "points_per_link", maximum=self.n_points)
        _checks.seed(self.cloud_seed, "cloud_seed")
        want = ("point_hidden", "link_hidden", "combine_hidden", "head_hidden")
        if not isinstance(self.sizes, dict) or sorted(self.sizes) != sorted(want):
            raise InvalidInputError(f"sizes: must have the keys {', '.join(want)}, got "
                                    f"{self.sizes!r}")
        sizes = {}
        for key in want:
            widths = self.sizes[key]
            widths = tuple(widths) if isinstance(widths, list | tuple) else ()
            if not widths or not all(_checks.is_integer(w) and 1 <= w <= MAX_WIDTH
                                     for w in widths):
                raise InvalidInputError(f"sizes.{key}: must be positive layer widths, got "
                                        f"{self.sizes[key]!r}")
            sizes[key] = tuple(int(w) for w in widths)
        object.__setattr__(self, "sizes", sizes)

    def to_meta(self) -> dict[str, Any]:
        out = asdict(self)
        out["sizes"] = {k: list(v) for k, v in self.sizes.items()}
        return out

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> CloudInputs:
        raw = meta.get("inputs")
        if not isinstance(raw, dict):
            raise InvalidInputError("inputs: must be the JSON object of a CloudInputs, got "
                                    f"{type(raw).__name__}")
        known = {"n_points", "selection", "points_per_link", "cloud_seed", "sizes"}
        if set(raw) != known:
            raise InvalidInputError(f"inputs: must have the keys {', '.join(sorted(known))}, "
                                    f"got {', '.join(sorted(raw))}")
        return cls(**raw)

    # ------------------------------------------------------------------ observation
    def link_settings(self) -> LinkCloudSettings:
        from cbfinc.geometry.link_frames import LinkCloudSettings

        return LinkCloudSettings(selection=self.selection, points_per_link=self.points_per_link)

    def scene_seed(self, scene_id: int) -> int:
        """The surface-sample seed of scene ``scene_id`` (one stream per scene)."""
        return int(np.random.SeedSequence([self.cloud_seed, int(scene_id)]).generate_state(1)[0])

    def observation(self, robot, world, *, kind: str = "full", lidar=None, seed: int = 0):
        """The controller's observation in ``world``: ``"full"`` (default) or ``"lidar"``.

        Args:
            kind: ``"full"`` (N surface points, with their velocities in moving scenes) or
                ``"lidar"`` (the two arm LiDARs; ``lidar`` a :class:`LidarSettings`).
            seed: seeds the full observation's surface samples.
        """
        _checks.choice(kind, "observation", CLOUD_OBSERVATIONS)
        if kind == "full":
            from cbfinc.geometry.point_cloud import FullCloudObservation

            return FullCloudObservation(robot, world.scene, n_points=self.n_points, seed=seed,
                                        link_settings=self.link_settings())
        from cbfinc.geometry.lidar import LidarObservation, LidarSettings

        return LidarObservation(robot, world.scene, settings=lidar or LidarSettings(),
                                link_settings=self.link_settings(), seed=seed)

    def features(self, data: CbfDataset, robot: Robot, *, progress: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
        """Every sample's full observation, rebuilt from its scene and q.

        Returns:
            features (N, L, K + 1, 6) float32, LOCAL joint Jacobians (N, L, 6, n) float32, and
            whether the last point of every link is the floor point.
        Raises:
            InvalidInputError: the dataset does not record its scenes.
        """
        if data.scenes is None:
            raise InvalidInputError(
                "dataset: must record its scenes (meta 'scenes') to rebuild point clouds; "
                "collect it again with `cbfinc collect`"
            )
        return self.cloud_features(data.scenes, data.q, data.scene_id, robot, progress=progress)

    def cloud_features(self, scenes: Mapping[int, Scene], q: np.ndarray, scene_id: np.ndarray,
                       robot: Robot, *, progress: bool = False
                       ) -> tuple[np.ndarray, np.ndarray, bool]:
        """The full observation of each (scene, q) sample (what :meth:`features` returns).

        Args:
            scenes: every scene id of ``scene_id`` → its scene (with a floor).
            q: (N, n) configurations [rad].
            scene_id: (N,) the scene of each sample; scene ``s`` draws its surface samples
                from :meth:`scene_seed` ``(s)``.
        Returns:
            features (N, L, K + 1, 6) float32, LOCAL joint Jacobians (N, L, 6, n) float32, and
            whether the last point of every link is the floor point.
        """
        from tqdm import tqdm

        from cbfinc.geometry.point_cloud import FullCloudObservation

        L, n = robot.model.njoints - 1, robot.n_dof
        M = self.points_per_link + 1
        feats = np.empty((len(q), L, M, 6), dtype=np.float32)
        jac = np.empty((len(q), L, 6, n), dtype=np.float32)
        floor = None
        ids = np.unique(scene_id)
        for sid in tqdm(ids, desc="point clouds", unit="scene", disable=not progress):
            rows = np.flatnonzero(scene_id == sid)
            obs = FullCloudObservation(robot, scenes[int(sid)], n_points=self.n_points,
                                       seed=self.scene_seed(int(sid)),
                                       link_settings=self.link_settings())
            if obs.spec.shape[1] != M:
                raise InvalidInputError(f"scene {int(sid)}: must have a floor (the training "
                                        "scenes do), got a scene without one")
            batch = obs.observe_batch(q[rows].astype(np.float64))
            feats[rows] = batch.features
            jac[rows] = batch.jacobians
            floor = batch.floor_slot
        return feats, jac, bool(floor)

    # ------------------------------------------------------------------ learning
    def network(self, n_dof, q_lower, q_upper, n_links):
        from cbfinc.cbf.pointnet import PointCloudCbfNet

        widths: dict[str, Any] = self.sizes  # Any: the four width tuples (no other keyword)
        return PointCloudCbfNet(n_dof, n_links, q_lower=q_lower, q_upper=q_upper, **widths)

    def batch(self, data, robot, *, progress=False):
        import torch

        from cbfinc.cbf.batches import CloudBatch

        feats, jac, floor = self.features(data, robot, progress=progress)
        return CloudBatch(q=torch.as_tensor(data.q, dtype=torch.float32),
                          features=torch.from_numpy(feats), jacobians=torch.from_numpy(jac),
                          label=torch.as_tensor(data.label.astype(np.int64)), floor_slot=floor)

    def numpy_model(self, state_dict):
        from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf

        return NumpyPointCloudCbf(state_dict, dtype="float32")

    def barrier(self, numpy_model, observation=None, *, lie_mode="exact", velocity_term=False,
                compiled=False, **options):
        from cbfinc.cbf.pointcloud_barrier import PointCloudCbfBarrier

        links = getattr(observation, "links", None)
        return PointCloudCbfBarrier(numpy_model, lie_mode=lie_mode, links=links,
                                    velocity_term=velocity_term, compiled=compiled, **options)


#: The inputs class of every checkpoint kind.
INPUT_KINDS: dict[str, Any] = {StateInputs.kind: StateInputs, CloudInputs.kind: CloudInputs}


def inputs_from_meta(meta: dict[str, Any]) -> StateInputs | CloudInputs:
    """The :class:`BarrierInputs` a checkpoint's metadata describes (its ``kind``)."""
    kind = meta.get("kind")
    cls = INPUT_KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise InvalidInputError(f"kind: must be one of {', '.join(INPUT_KINDS)}, got {kind!r}")
    return cls.from_meta(meta)
