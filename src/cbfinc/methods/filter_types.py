"""The values a :class:`~cbfinc.methods.safety_filter.SafetyFilter` takes and gives.

:class:`SafetyFilterSettings` (what the filter enforces), :class:`CloudObservation` (a point
cloud with the frame it is in, so that a cloud in a sensor or link frame is refused rather than
misread) and :class:`FilterRecord` (what one call did). Units: metres, seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from cbfinc import _checks
from cbfinc.errors import InvalidInputError

if TYPE_CHECKING:
    from cbfinc.geometry.link_frames import PointCloud

#: The frame a :class:`CloudObservation` must be in.
WORLD_FRAME = "world"
#: How the point-cloud barrier estimates the obstacles' motion from a cloud without velocities.
VELOCITY_ESTIMATES = ("difference", "tracked")


@dataclass(frozen=True)
class SafetyFilterSettings:
    """What the filter enforces.

    Attributes:
        alpha: class-K gain α > 0 in L_f h + L_g h·u + α h <= 0 [1/s] (default 1.0, the
            learned steers' value chosen on tuning sets; the paper's is 0.1).
        slack_weight: price p > 0 of the slack r of the relaxed condition (default 5000).
        u_max: (n,) joint speed bounds [rad/s] of the command box; None: the robot's.
        velocity_term: add ∂h/∂t of moving obstacles to the condition. State barrier: exact,
            ∂h/∂d · ḋ with ḋ = −n·v the closest box's velocity v along the clearance normal
            n. Point-cloud barrier: exact from the cloud's point velocities where it has them,
            else estimated from consecutive frames (``velocity_estimate``). With
            ``distance_margin`` it also puts ḋ into the exact distance condition and lets the
            look-ahead move the obstacles; without it the filter takes the scene as standing
            still at t. Off by default: the estimate lowered the safe episodes of Fig. 6
            (docs/results.md).
        velocity_estimate: point-cloud barrier, cloud without velocities: ``"difference"``
            (the residual of h between consecutive calls, h_k − h_{k−1} − dh/dq·Δq, over Δt)
            or ``"tracked"`` (each point gets the velocity of its cluster, tracked between
            frames and Kalman-filtered: :mod:`cbfinc.control.cloud_velocity`; then the exact
            term of the point velocities).
        velocity_preview: state barrier, with ``velocity_term``: τ >= 0 [s]; the clearance
            the barrier sees is the smaller of d(q, t) and d(q, t + τ), the obstacles advanced
            by τ at their velocities (0: the paper's d(q, t)).
        distance_margin: state barrier only: None (the paper's filter), or a margin m [m] for
            a second condition on the exact signed distance over the control period,
            d(q + Δt·u, t + Δt) >= m + (1 − γ_d)(d − m), linearised in u through ∂d/∂q (and
            ḋ of a moving box, with ``velocity_term``): ∂d/∂q·u + ḋ >= −γ_d (d − m)/Δt. The
            learned filter's command is projected onto it by the same exact QP (it has the
            last word).
        distance_gamma: γ_d ∈ (0, 1] of that condition (1: the margin may be reached in one
            control period).
        control_dt: the control period Δt [s] of that condition (1/30, the roll-outs').
        lookahead: with ``distance_margin``: check the command exactly over the control
            period, the world's signed distance and self-collision at the ``sim_substeps``
            states q + (i/k)·Δt·u (times t + iΔt/k) that the zero-order hold visits; where one
            is closer than ``lookahead_margin`` or self-collides, the step is halved (up to
            5 times, then the candidate with the largest clearance is kept, 0 included).
        lookahead_margin: the clearance [m] the look-ahead requires.
        sim_substeps: k, the states checked per control period (4: the 120 Hz simulation).
    """

    alpha: float = 1.0
    slack_weight: float = 5000.0
    u_max: tuple[float, ...] | None = None
    velocity_term: bool = False
    velocity_estimate: str = "difference"
    velocity_preview: float = 0.0
    distance_margin: float | None = None
    distance_gamma: float = 1.0
    control_dt: float = 1.0 / 30.0
    lookahead: bool = False
    lookahead_margin: float = 0.005
    sim_substeps: int = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", _checks.positive(self.alpha, "alpha"))
        object.__setattr__(self, "slack_weight",
                           _checks.positive(self.slack_weight, "slack_weight"))
        if self.u_max is not None:
            object.__setattr__(self, "u_max",
                               tuple(float(x) for x in _checks.bounds(self.u_max, "u_max")))
        if not isinstance(self.velocity_term, bool):
            raise InvalidInputError(f"velocity_term: must be true or false, got "
                                    f"{self.velocity_term!r}")
        _checks.choice(self.velocity_estimate, "velocity_estimate", VELOCITY_ESTIMATES)
        object.__setattr__(self, "velocity_preview",
                           _checks.nonnegative(self.velocity_preview, "velocity_preview"))
        if self.velocity_preview > 0.0 and not self.velocity_term:
            raise InvalidInputError("velocity_preview: needs velocity_term (the obstacles' "
                                    "velocities)")
        if self.distance_margin is not None:
            object.__setattr__(self, "distance_margin",
                               _checks.nonnegative(self.distance_margin, "distance_margin"))
        object.__setattr__(self, "distance_gamma", _checks.in_range(
            self.distance_gamma, "distance_gamma", 0.0, 1.0, low_open=True))
        object.__setattr__(self, "control_dt", _checks.positive(self.control_dt, "control_dt"))
        if not isinstance(self.lookahead, bool):
            raise InvalidInputError(f"lookahead: must be true or false, got {self.lookahead!r}")
        if self.lookahead and self.distance_margin is None:
            raise InvalidInputError("lookahead: needs distance_margin (the state barrier's "
                                    "exact distance condition)")
        object.__setattr__(self, "lookahead_margin",
                           _checks.nonnegative(self.lookahead_margin, "lookahead_margin"))
        object.__setattr__(self, "sim_substeps",
                           _checks.count(self.sim_substeps, "sim_substeps", maximum=100))


@dataclass(frozen=True)
class FilterRecord:
    """What one :meth:`SafetyFilter.filter` call did.

    Attributes:
        h: barrier value at (q, observation) (h < 0 safe, h > 0 predicted unsafe).
        lie_f: ∂h/∂t, the drift of moving obstacles in the condition [1/s] (0: none).
        active: the barrier's condition changed the command (clipping u_nominal to the
            box alone is not counted; ``correction`` includes it).
        slack: relaxation r >= 0 of the condition (> 0: unattainable inside the box).
        correction: ‖u − u_nominal‖₂ [rad/s].
        status: the QP's outcome, ``"nominal"`` (the condition did not bind; u is u_nominal
            clipped to the box), ``"corrected"`` (it bound and was met exactly) or
            ``"relaxed"`` (met up to the slack).
        u_nominal: (n,) the nominal command as given [rad/s].
        time: wall time of the call [s].
    """

    h: float
    lie_f: float
    active: bool
    slack: float
    correction: float
    status: str
    u_nominal: np.ndarray
    time: float


def _float_array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (None: any size); floats only."""
    arr = value if isinstance(value, np.ndarray) else np.asarray(value)
    if arr.dtype.kind != "f":
        raise InvalidInputError(f"{name}: must be floating-point numbers, got dtype "
                                f"{arr.dtype.name}")
    if arr.ndim != len(shape) or any(w is not None and s != w
                                     for s, w in zip(arr.shape, shape, strict=False)):
        want = "(" + ", ".join("N" if w is None else str(w) for w in shape) + ")"
        raise InvalidInputError(f"{name}: must have shape {want}, got shape {arr.shape}")
    arr = np.asarray(arr, dtype=np.float64)
    if not np.isfinite(arr).all():
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InvalidInputError(f"{name}: must be finite, got {bad} non-finite entries")
    return arr


@dataclass(frozen=True, eq=False)
class CloudObservation:
    """A point cloud for the point-cloud barrier, with the frame it is expressed in.

    Attributes:
        points: (N, 3) surface points [m] (float).
        normals: (N, 3) outward unit normals of the surface at the points (float).
        valid: (N,) bool, True where a slot holds a real point (False: LiDAR padding, a copy
            of a real point or a far sentinel); None: every slot is real.
        velocities: (N, 3) world velocity of each point [m/s]; None: unknown (a LiDAR) or a
            static scene.
        frame: the frame of points, normals and velocities; the filter accepts only
            ``"world"`` (the robot's base frame).
        floor: the scene has the floor z = 0 (each link then also sees its nearest floor
            point, as the model was trained).

    Raises:
        InvalidInputError: a wrong shape or dtype, a non-finite value, N = 0, or a frame that
            is not a non-empty string.
    """

    points: np.ndarray
    normals: np.ndarray
    valid: np.ndarray | None = None
    velocities: np.ndarray | None = None
    frame: str = WORLD_FRAME
    floor: bool = True

    def __post_init__(self) -> None:
        pts = _float_array(self.points, "observation.points", (None, 3))
        if not len(pts):
            raise InvalidInputError("observation.points: must hold at least one point, got 0")
        n = len(pts)
        nrm = _float_array(self.normals, "observation.normals", (n, 3))
        valid = self.valid
        if valid is not None:
            valid = np.asarray(valid)
            if valid.dtype != np.bool_ or valid.shape != (n,):
                raise InvalidInputError(f"observation.valid: must be a ({n},) bool array, got "
                                        f"{valid.dtype.name} of shape {valid.shape}")
        vel = (None if self.velocities is None
               else _float_array(self.velocities, "observation.velocities", (n, 3)))
        if not isinstance(self.frame, str) or not self.frame:
            raise InvalidInputError(f"observation.frame: must be a frame name, got "
                                    f"{self.frame!r}")
        if not isinstance(self.floor, bool):
            raise InvalidInputError(f"observation.floor: must be true or false, got "
                                    f"{self.floor!r}")
        for name, value in (("points", pts), ("normals", nrm), ("valid", valid),
                            ("velocities", vel)):
            object.__setattr__(self, name, value)

    @classmethod
    def from_point_cloud(cls, cloud: PointCloud, *, floor: bool = True,
                         frame: str = WORLD_FRAME) -> CloudObservation:
        """The observation of a world-frame :class:`~cbfinc.geometry.link_frames.PointCloud`
        (what the simulated full cloud and LiDARs of :mod:`cbfinc.geometry` produce)."""
        return cls(cloud.points, cloud.normals, None if bool(np.all(cloud.valid))
                   else cloud.valid, cloud.velocities, frame, floor)

    def point_cloud(self) -> PointCloud:
        """The geometry layer's :class:`~cbfinc.geometry.link_frames.PointCloud` of it."""
        from cbfinc.geometry.link_frames import PointCloud

        n = len(self.points)
        valid = np.ones(n, dtype=bool) if self.valid is None else self.valid
        return PointCloud(points=self.points, normals=self.normals, valid=valid,
                          obstacle=np.zeros(n, dtype=np.int64), velocities=self.velocities)
