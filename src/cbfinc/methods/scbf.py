"""``scbf-rrt``: sCBF-INC-RRT, the nominal LQR filtered by the learned sCBF-INF CBF-QP and
rolled out toward the sample (every edge is still validated: the learned CBF is not trusted as
a proof of safety)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from cbfinc.errors import InvalidInputError
from cbfinc.methods.method import Artefact, Method, SteerRecipe

if TYPE_CHECKING:  # the registry is imported by the CLI's --help: no control code at import
    from cbfinc.control.cbf_filter import CbfQpSettings
    from cbfinc.robots.robot import Robot


def tuned_cbf() -> CbfQpSettings:
    """The CBF-QP settings of the learned-CBF steers (sCBF, oCBF): α = 1.0, p = 5000 (see
    :class:`CbfSteerSettings`)."""
    from cbfinc.control.cbf_filter import CbfQpSettings

    return CbfQpSettings(alpha=1.0, penalty=5000.0)


@dataclass(frozen=True)
class CbfSteerSettings:
    """The CBF controllers of sCBF-INC-RRT.

    The authors planned with α = 0.1 (p = 5000). We use α = 1.0: chosen on tuning problem sets
    drawn from seeds disjoint from the shipped test sets (``runs/tuning``; see docs/results.md),
    where α = 0.1 made the filter slow the arm to a crawl far from obstacles (the learned h is
    steep: it goes from −0.1 to +0.1 across the 5 cm boundary band) and roll-outs ended "stuck".

    Attributes:
        cbf: α and the slack price p of the CBF-QP filter; the reject controller of the
            completeness variant uses the same α.
        complete_after: after this many extensions, switch to the paper's "completeness"
            variant (the CBF only rejects unsafe LQR actions); None: never.
        stall_window, stall_ratio: the roll-out's stall test
            (:class:`~cbfinc.planning.ControllerSteer`; None: off).
        fallback: the vanilla steer of :class:`~cbfinc.planning.fallback.FallbackSteer`:
            ``"lqr"`` (the LQR roll-out of RRT), ``"line"`` (the straight line of OMPL's RRT) or
            None (no fallback).
        fallback_after: failed learned extensions from a node before it extends with the
            fallback (None: never by count).
        vanilla_probability: probability of a fallback extension at any time.
        goal_radius: goal extensions from within this distance of the goal [rad] use the
            fallback (None: never).
        goal_probability: with ``goal_radius``: the probability of the fallback there.
        goal_fallback_after: with ``goal_radius``: use the fallback only once this many
            learned goal extensions near the goal have failed (None: at once).
        saturation: how the nominal LQR saturates: ``"clip"`` (per joint, the authors') or
            ``"scale"`` (direction kept; :class:`~cbfinc.control.LqrController`).
        goal_retire_after: the planner's :attr:`~cbfinc.planning.RrtSettings.goal_retire_after`
            (None: RRT's default, never).
        line_first: try the straight line first and roll the filter out only where it is
            blocked (:class:`~cbfinc.planning.fallback.LineFirstSteer`).
    """

    cbf: CbfQpSettings = field(default_factory=tuned_cbf)
    complete_after: int | None = None
    stall_window: int | None = None
    stall_ratio: float = 0.25
    fallback: str | None = None
    fallback_after: int | None = 2
    vanilla_probability: float = 0.0
    goal_radius: float | None = None
    goal_probability: float = 1.0
    goal_fallback_after: int | None = None
    saturation: str = "clip"
    goal_retire_after: int | None = None
    line_first: bool = False

    def __post_init__(self) -> None:
        from cbfinc.control.cbf_filter import CbfQpSettings

        if not isinstance(self.cbf, CbfQpSettings):
            raise InvalidInputError(f"cbf: must be a CbfQpSettings, got {type(self.cbf).__name__}")
        if self.fallback not in FALLBACKS:
            raise InvalidInputError(f"fallback: must be one of {', '.join(map(str, FALLBACKS))}"
                                    f", got {self.fallback!r}")
        if self.fallback is not None and self.complete_after is not None:
            raise InvalidInputError("give either complete_after or fallback, not both")


#: Values of :attr:`CbfSteerSettings.fallback`.
FALLBACKS = (None, "lqr", "line")


def load_cbf_model(robot: Robot, model_path: str | os.PathLike | None = None):
    """The NumPy form of a trained sCBF-INF (torch is needed to read the checkpoint).

    Args:
        robot: the checkpoint's robot name, joint count and limits must be this robot's.
        model_path: the checkpoint (None: the robot's shipped one, see
            :class:`~cbfinc.methods.profiles.RobotProfile`).
    """
    from cbfinc.cbf.checkpoint import load_checkpoint
    from cbfinc.methods.profiles import get_profile

    path = (Path(model_path) if model_path is not None
            else get_profile(robot).model_path(SCBF_MODEL.name))
    return load_checkpoint(path, expected_robot=robot.name, robot=robot).numpy_model


SCBF_MODEL = Artefact(
    name="scbf_model", what="sCBF model", load=load_cbf_model,
    hint="train it with `cbfinc train --robot {robot} ...`",
)


def _model(robot: Robot, artefacts):
    model = artefacts[SCBF_MODEL.name]
    if model.n_dof != robot.n_dof:
        raise InvalidInputError(
            f"the CBF model has {model.n_dof} joints but robot '{robot.name}' has {robot.n_dof}"
        )
    return model


def _filter(robot, artefacts, settings):
    from cbfinc.cbf.barrier import StateCbfBarrier
    from cbfinc.control import CbfQpFilter, LqrController

    cfg = settings or CbfSteerSettings()
    return CbfQpFilter(StateCbfBarrier(_model(robot, artefacts)),
                       LqrController(robot.u_max, saturation=cfg.saturation), cfg.cbf)


def _observation(world, settings=None):
    from cbfinc.geometry.observation import SignedDistanceObservation

    return SignedDistanceObservation(world)


def with_fallback(steer, cfg: CbfSteerSettings):
    """``steer`` wrapped in the :class:`~cbfinc.planning.fallback.FallbackSteer` that ``cfg``
    asks for (``steer`` itself without a fallback)."""
    from cbfinc.planning import ControllerSteer, StraightLineSteer
    from cbfinc.planning.fallback import FallbackSteer, LineFirstSteer

    if cfg.line_first:
        steer = LineFirstSteer(StraightLineSteer(), steer)
    if cfg.fallback is None:
        return steer

    vanilla = ControllerSteer() if cfg.fallback == "lqr" else StraightLineSteer()
    return FallbackSteer(steer, vanilla, after_failures=cfg.fallback_after,
                         vanilla_probability=cfg.vanilla_probability,
                         goal_radius=cfg.goal_radius,
                         goal_probability=cfg.goal_probability,
                         goal_after_failures=cfg.goal_fallback_after)


def _steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import ControllerSteer

    cfg = settings or CbfSteerSettings()
    obs = observation if observation is not None else _observation(world, settings)
    qp = _filter(robot, artefacts, cfg)
    steer = ControllerSteer(qp, observe=obs.observe, stall_window=cfg.stall_window,
                            stall_ratio=cfg.stall_ratio)
    if cfg.complete_after is None:
        return with_fallback(steer, cfg)
    from cbfinc.control.cbf_reject import CbfRejectController
    from cbfinc.planning.switching import SwitchingSteer

    reject = ControllerSteer(CbfRejectController(qp.barrier, qp.nominal, cfg.cbf),
                             observe=obs.observe)
    return SwitchingSteer(steer, reject, switch_after=cfg.complete_after)


def _planner_overrides(settings: CbfSteerSettings | None) -> dict[str, int]:
    cfg = settings or CbfSteerSettings()
    return {} if cfg.goal_retire_after is None else {"goal_retire_after": cfg.goal_retire_after}


def paper_settings(robot_name: str) -> CbfSteerSettings:
    """The defaults of ``scbf-rrt`` (the paper's steer; the same for every robot)."""
    return CbfSteerSettings()


def robust_settings(robot_name: str) -> CbfSteerSettings:
    """The defaults of ``scbf-rrt-robust`` on the robot called ``robot_name``, chosen per robot
    on the structured families' tuning sets only (docs/results.md, "Structured scene
    families"; docs/architecture.md, "Robustness of the learned steer"):

    the ``planner.robust_steer`` of its profile:

    * ``"lqr-near-goal"`` (the Panda, and any robot without a profile): goal extensions from
      within 1 rad of the goal use the plain LQR roll-out, and goal samples stop extending
      from a node after 2 failed goal extensions from it;
    * ``"line-first"`` (the Magician): the straight line first, the CBF-INC roll-out only where
      it is blocked (:class:`~cbfinc.planning.fallback.LineFirstSteer`), with the same goal
      retirement; the Panda's near-goal LQR cost the Magician 5 points on its tuning sets.

    Set ``vanilla_probability > 0`` for the completeness guarantee (docs/architecture.md)."""
    from cbfinc.robots.robot_profile import profile_of

    profile = profile_of(robot_name)
    if profile is not None and profile.robust_steer == "line-first":
        return CbfSteerSettings(line_first=True, goal_retire_after=2)
    return CbfSteerSettings(fallback="lqr", fallback_after=None, goal_radius=1.0,
                            goal_retire_after=2)


#: The learned sCBF-INF CBF-QP over the LQR; its settings (a function per robot: they import
#: control code, which the registry must not import at start-up) are the method's defaults.
SCBF_STEER = SteerRecipe(name="scbf", build_steer=_steer, build_controller=_filter,
                         observation=_observation, artefacts=(SCBF_MODEL,),
                         settings_type=CbfSteerSettings, planner_overrides=_planner_overrides)

SCBF_RRT = Method(
    name="scbf-rrt", label="sCBF-INC-RRT",
    summary="sCBF-INC-RRT: the LQR filtered by the learned sCBF-INF CBF-QP",
    steer=SCBF_STEER, defaults=paper_settings, in_table1=True, in_arena=True,
)

SCBF_RRT_ROBUST = Method(
    name="scbf-rrt-robust", label="sCBF-INC-RRT (robust)",
    summary="the sCBF steer made robust (per robot: plain LQR near the goal or the straight "
            "line first; failing goal nodes retired)",
    steer=SCBF_STEER, defaults=robust_settings, in_table1=True, in_arena=True,
)
