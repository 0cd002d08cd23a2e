"""The controller variants of ``cbfinc bench controller`` (Fig. 6), as data.

A *variant* is a registered method's stand-alone controller (:func:`cbfinc.methods.make_controller`)
with one settings object, and the observation model that method's controller consumes
(:func:`cbfinc.methods.make_observation`; none for the plain LQR). Adding a variant is one
entry in :data:`VARIANTS`.

oCBF-INC (method ``ocbf-rrt``, :mod:`cbfinc.methods.ocbf`) needs the robot's oCBF model; a
variant whose method or settings cannot be built is refused with one line when named.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from cbfinc.errors import InvalidInputError
from cbfinc.experiments.controller_problems import SCENE_SETTINGS
from cbfinc.methods import METHODS

OCBF_METHOD = "ocbf-rrt"


@dataclass(frozen=True)
class ControllerVariant:
    """One controller of the benchmark.

    Attributes:
        name: its name on the command line and in rows (``"scbf"``).
        method: the registered method whose controller and observation it uses.
        label: its name in tables and figures.
        make_settings: ``() -> settings object`` of the method (None: the method's defaults).
        scene_settings: the Fig. 6 settings it is run in (``"static"``, ``"moving"``).
        note: what it observes, for the report.
        filter_tweak: for a learned-CBF method, changes its
            :class:`~cbfinc.methods.safety_filter.SafetyFilterSettings` (None: the method's
            filter as it is).
        sensor: for a learned-CBF method, its simulated observation (None: the method's).
    """

    name: str
    method: str
    label: str
    make_settings: Callable[[], Any] | None = None
    scene_settings: tuple[str, ...] = SCENE_SETTINGS
    note: str = ""
    filter_tweak: Callable[[Any], Any] | None = None
    sensor: str | None = None

    def unavailable_reason(self) -> str | None:
        """Why this build cannot run the variant (one line), or None if it can."""
        if self.method not in METHODS:
            return f"method {self.method} is not available in this cbfinc (variant {self.name})"
        try:
            self.settings()
        except InvalidInputError as exc:
            return str(exc)
        return None

    def available(self) -> bool:
        """Whether this build can run the variant."""
        return self.unavailable_reason() is None

    def supports(self, robot: str) -> bool:
        """Whether the variant's method is defined for ``robot`` (hCBF: the Panda only)."""
        return self.method in METHODS and METHODS[self.method].supports(robot)

    def settings(self) -> Any:
        """The method's settings object (None: its defaults)."""
        return None if self.make_settings is None else self.make_settings()


def _ocbf_settings(observation: Literal["full", "lidar"], velocity_term: bool
                   ) -> Callable[[], Any]:
    """A factory of ``OcbfSteerSettings(observation=…, velocity_term=…)``."""

    def make() -> Any:
        from cbfinc.methods.ocbf import OcbfSteerSettings

        return OcbfSteerSettings(observation=observation, velocity_term=velocity_term)

    return make


def _tweak(**changes: Any) -> Callable[[Any], Any]:
    """``settings -> dataclasses.replace(settings, **changes)`` for a filter variant."""

    def tweak(settings: Any) -> Any:
        from dataclasses import replace

        return replace(settings, **changes)

    return tweak


#: The exact-distance condition of ``scbf-safe``: margin [m] and γ_d, chosen on the controller
#: tuning problems 20-39 (base seed 1; benchmarks/tune_filter.py; docs/results.md, "A safer
#: filter"), with the exact look-ahead over the control period.
SAFE_MARGIN, SAFE_GAMMA = 0.05, 0.5

#: The velocity preview τ [s] of ``scbf-preview``, chosen on tuning problems 30-59 of base seed 2
#: (benchmarks/tune_filter.py --configs vel,pv05,pv1,pv2 --settings moving; docs/results.md,
#: "The velocity term, measured").
PREVIEW = 2.0

#: Every variant, in the order tables list them.
VARIANTS: tuple[ControllerVariant, ...] = (
    ControllerVariant("lqr", "rrt", "LQR (no filter)",
                      note="the nominal LQR alone; observes nothing"),
    ControllerVariant("scbf", "scbf-rrt", "sCBF-INC",
                      note="LQR + learned sCBF-QP on the exact clearance d(q, t)"),
    ControllerVariant("scbf-vel", "scbf-rrt", "sCBF-INC (exact vel.)",
                      scene_settings=("moving",), filter_tweak=_tweak(velocity_term=True),
                      note="as scbf with the drift ∂h/∂d·ḋ of the closest box's exact "
                           "velocity (moving scenes only: in a static scene it is zero)"),
    ControllerVariant("scbf-preview", "scbf-rrt", "sCBF-INC (vel. preview)",
                      scene_settings=("moving",),
                      filter_tweak=_tweak(velocity_term=True, velocity_preview=PREVIEW),
                      note="as scbf-vel with the clearance the smaller of d now and d with the "
                           "boxes advanced by the preview (moving scenes only)"),
    ControllerVariant("scbf-safe", "scbf-rrt", "sCBF-INC (safe)",
                      filter_tweak=_tweak(velocity_term=True, distance_margin=SAFE_MARGIN,
                                          distance_gamma=SAFE_GAMMA, lookahead=True),
                      note="scbf-vel plus the exact signed distance as a second condition "
                           "over the control period (linearised), and the command checked "
                           "exactly at the sim states it leads to (shortened where unsafe)"),
    ControllerVariant("scbf-safe-novel", "scbf-rrt", "sCBF-INC (safe, no vel.)",
                      scene_settings=("moving",),
                      filter_tweak=_tweak(distance_margin=SAFE_MARGIN, distance_gamma=SAFE_GAMMA,
                                          lookahead=True),
                      note="as scbf-safe without the boxes' velocities: no drift term, ḋ = 0 "
                           "in the distance condition, the look-ahead with the boxes held "
                           "still (moving scenes only)"),
    ControllerVariant("hcbf", "hcbf-rrt", "hCBF",
                      note="LQR + hand-crafted CBF-QP on the exact scene (Panda only)"),
    # --- oCBF-INC: the variants of Fig. 6 (they need the shipped oCBF model) --------------
    ControllerVariant("ocbf-full", OCBF_METHOD, "oCBF-INC (full)",
                      _ocbf_settings("full", True),
                      note="LQR + learned oCBF-QP on 1024 surface points; moving boxes: with the "
                           "exact velocity term from the points' velocities"),
    ControllerVariant("ocbf-full-novel", OCBF_METHOD, "oCBF-INC (full, no vel.)",
                      _ocbf_settings("full", False), scene_settings=("moving",),
                      note="as ocbf-full without the velocity term (moving scenes only)"),
    ControllerVariant("ocbf-lidar", OCBF_METHOD, "oCBF-INC (LiDAR)",
                      _ocbf_settings("lidar", True),
                      note="LQR + learned oCBF-QP on two arm LiDARs; moving boxes: with the "
                           "velocity term estimated from consecutive observations"),
    ControllerVariant("ocbf-lidar-track", OCBF_METHOD, "oCBF-INC (LiDAR, tracked vel.)",
                      _ocbf_settings("lidar", True), scene_settings=("moving",),
                      filter_tweak=_tweak(velocity_estimate="tracked"),
                      note="as ocbf-lidar with the velocity of each point's cluster, tracked "
                           "between LiDAR frames and Kalman-filtered (control/cloud_velocity.py)"
                           " (moving scenes only)"),
    ControllerVariant("ocbf-lidar-exact", OCBF_METHOD, "oCBF-INC (LiDAR, exact vel.)",
                      _ocbf_settings("lidar", True), scene_settings=("moving",),
                      sensor="lidar-exact",
                      note="as ocbf-lidar with the true velocity of the box each hit lies on "
                           "(a reference: a LiDAR does not measure it; moving scenes only)"),
    ControllerVariant("ocbf-lidar-novel", OCBF_METHOD, "oCBF-INC (LiDAR, no vel.)",
                      _ocbf_settings("lidar", False), scene_settings=("moving",),
                      note="as ocbf-lidar without the velocity term (moving scenes only: "
                           "in a static scene the term is zero)"),
    # --- the learned baselines (state observation: the exact clearance d and ∂d/∂q) -------
    ControllerVariant("sil", "sil-rrt", "sIL", note="the policy behaviour-cloned from BIT* "
                      "paths; no safety filter"),
    ControllerVariant("srl", "srl-rrt", "sRL", note="the DDPG actor; no safety filter"),
    ControllerVariant("sopt", "sopt-rrt", "sOpt", note="the DDPG actor behind the exact "
                      "projection QP on h = -d (OptLayer)"),
    ControllerVariant("oil", "oil-rrt", "oIL (full)", note="the policy behaviour-cloned from "
                      "BIT* paths on the full point cloud; no safety filter"),
    ControllerVariant("oil-lidar", "oil-rrt-lidar", "oIL (LiDAR)", note="the same policy on "
                      "the two arm LiDARs' points; no safety filter"),
    ControllerVariant("orl", "orl-rrt", "oRL (full)", note="the DDPG actor on the full point "
                      "cloud (PointNet features); no safety filter"),
    ControllerVariant("orl-lidar", "orl-rrt-lidar", "oRL (LiDAR)", note="the same actor on the "
                      "two arm LiDARs' points; no safety filter"),
)
VARIANT_NAMES: tuple[str, ...] = tuple(v.name for v in VARIANTS)
_BY_NAME = {v.name: v for v in VARIANTS}


def get_variant(name: str) -> ControllerVariant:
    """The variant called ``name``.

    Raises:
        InvalidInputError: ``methods: must be one of lqr, …, got '…'``.
    """
    if name not in _BY_NAME:
        raise InvalidInputError(f"methods: must be one of {', '.join(VARIANT_NAMES)}, got "
                                f"{name!r}")
    return _BY_NAME[name]


def default_variants(robots: Sequence[str]) -> tuple[str, ...]:
    """Every variant this build can run that supports at least one of ``robots``."""
    return tuple(v.name for v in VARIANTS
                 if v.available() and any(v.supports(r) for r in robots))


def check_variants(names: Sequence[str], robots: Sequence[str]) -> tuple[str, ...]:
    """``names`` checked: known, available in this build, each defined for one of ``robots``.

    Raises:
        InvalidInputError: an unknown or unavailable variant (one line), or one defined for
            none of the robots.
    """
    for name in names:
        v = get_variant(name)
        why = v.unavailable_reason()
        if why is not None:
            raise InvalidInputError(why)
        if not any(v.supports(r) for r in robots):
            allowed = ", ".join(METHODS[v.method].robots or ())
            raise InvalidInputError(f"methods: {name} must be used with robot {allowed}, got "
                                    f"{', '.join(robots)}")
    return tuple(names)
