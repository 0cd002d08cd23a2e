"""Planning methods by name: the steer and validator each method of Table I uses.

=============  ===========================================================================
name           what it is
=============  ===========================================================================
``rrt``        vanilla RRT as the authors ran it: the nominal LQR rolled out toward the sample
``rrt-line``   OMPL-style RRT: straight-line extension of at most ``range`` rad
``scbf-rrt``   sCBF-INC-RRT: the LQR filtered by the learned sCBF-INF CBF-QP, rolled out
``bitstar``    the BIT* expert (OMPL), for reference
=============  ===========================================================================

Every method validates every edge with the same :class:`MotionValidator`: the learned CBF is
not trusted as a proof of safety. :func:`plan_method` runs one method on one problem and returns
the :class:`~cbfinc.planning.result.PlanResult` every planner shares.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbfinc._checks import choice as _choice
from cbfinc.control.cbf_filter import CbfQpSettings
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.motion import MotionCheckSettings, MotionValidator
from cbfinc.geometry.world import CollisionWorld
from cbfinc.planning.result import PlanResult
from cbfinc.robots.robot import Robot

METHODS = ("rrt", "rrt-line", "scbf-rrt", "bitstar")
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"


def default_model_path(robot_name: str) -> Path:
    """The shipped sCBF-INF checkpoint of a robot (``cbfinc/models/<robot>_scbf.pt``)."""
    return MODELS_DIR / f"{robot_name}_scbf.pt"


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
    """

    cbf: CbfQpSettings = CbfQpSettings(alpha=1.0, penalty=5000.0)
    complete_after: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.cbf, CbfQpSettings):
            raise InvalidInputError(f"cbf: must be a CbfQpSettings, got {type(self.cbf).__name__}")


def load_cbf_model(robot_name: str, model_path: str | os.PathLike | None = None, *,
                   robot: Robot | None = None):
    """The NumPy form of a trained sCBF-INF (torch is needed to read the checkpoint).

    With ``robot``, the checkpoint's joint count and limits must be that robot's too.
    """
    from cbfinc.cbf.checkpoint import load_checkpoint

    path = Path(model_path) if model_path is not None else default_model_path(robot_name)
    return load_checkpoint(path, expected_robot=robot_name, robot=robot).numpy_model


def make_validator(world: CollisionWorld, method: str = "certified",
                   resolution: float = 0.03) -> MotionValidator:
    """The motion validator shared by every method of a comparison."""
    return MotionValidator(world, MotionCheckSettings(method=method, resolution=resolution))


def make_steer(name: str, robot: Robot, world: CollisionWorld, *,
               model_path: str | os.PathLike | None = None, cbf_model=None,
               cbf_settings: CbfSteerSettings | None = None, line_range: float | None = None):
    """The steer of method ``name`` (see the module table; ``bitstar`` has none)."""
    from cbfinc.control import CbfQpFilter, LqrController
    from cbfinc.planning import ControllerSteer, StraightLineSteer

    if name == "rrt":
        return ControllerSteer()
    if name == "rrt-line":
        return StraightLineSteer(range=line_range)
    if name == "scbf-rrt":
        from cbfinc.cbf.barrier import StateCbfBarrier
        from cbfinc.geometry.observation import SignedDistanceObservation

        cfg = cbf_settings or CbfSteerSettings()
        model = cbf_model if cbf_model is not None else load_cbf_model(robot.name, model_path,
                                                                        robot=robot)
        if model.n_dof != robot.n_dof:
            raise InvalidInputError(
                f"the CBF model has {model.n_dof} joints but robot '{robot.name}' has "
                f"{robot.n_dof}"
            )
        lqr = LqrController(robot.u_max)
        qp = CbfQpFilter(StateCbfBarrier(model), lqr, cfg.cbf)
        obs = SignedDistanceObservation(world)
        steer = ControllerSteer(qp, observe=obs.observe)
        if cfg.complete_after is None:
            return steer
        from cbfinc.control.cbf_reject import CbfRejectController
        from cbfinc.planning.switching import SwitchingSteer

        reject = ControllerSteer(CbfRejectController(StateCbfBarrier(model), lqr, cfg.cbf),
                                 observe=obs.observe)
        return SwitchingSteer(steer, reject, switch_after=cfg.complete_after)
    raise InvalidInputError(f"method: must be one of rrt, rrt-line, scbf-rrt, got {name!r}")


def plan_method(method: str, robot: Robot, world: CollisionWorld, start: np.ndarray,
                goal: np.ndarray, *, seed: int = 0, max_explored: int | None = None,
                time_limit: float | None = None, validator: str = "certified",
                goal_criterion: str = "exact", model_path: str | os.PathLike | None = None,
                cbf_model=None) -> PlanResult:
    """Plan from (n,) ``start`` to (n,) ``goal`` [rad] in ``world`` with method ``method``.

    Args:
        method: one of :data:`METHODS`.
        robot: the robot; world: it in its scene.
        seed: RRT's random stream (``numpy.random.default_rng(seed)``) or BIT*'s seed.
        max_explored: RRT's exploration limit (None: the authors' limit for the robot); must
            be None for ``bitstar``.
        time_limit: wall-clock limit [s] (None: RRT has none, BIT* its 10 s safety limit).
        validator: ``"certified"`` or ``"discrete"`` motion checks (RRT methods).
        goal_criterion: ``"exact"`` or ``"region"`` (RRT; BIT* always ends at the goal).
        model_path, cbf_model: the sCBF model of ``scbf-rrt`` (see :func:`make_steer`).

    Raises:
        InvalidInputError: an unknown method, bitstar in a moving scene or with max_explored.
        PlanningError: start or goal outside the limits or in collision.
    """
    from cbfinc.planning import RrtSettings, plan_rrt

    _choice(method, "method", METHODS)
    if method == "bitstar":
        from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar

        if not world.scene.is_static:
            raise InvalidInputError(
                "method: 'bitstar' plans in a static scene only, got a scene with moving boxes "
                "(use rrt, rrt-line or scbf-rrt)"
            )
        if max_explored is not None:
            raise InvalidInputError(f"max_explored: must be None for bitstar, got {max_explored}")
        extra = {} if time_limit is None else {"time_limit": time_limit}
        return solve_bitstar(robot, world, start, goal, BitStarSettings(seed=seed, **extra))
    overrides = {"goal_criterion": goal_criterion, "time_limit": time_limit}
    if max_explored is not None:
        overrides["max_explored"] = max_explored
    settings = RrtSettings.for_robot(robot, **overrides)
    steer = make_steer(method, robot, world, model_path=model_path, cbf_model=cbf_model)
    return plan_rrt(robot, make_validator(world, validator), start, goal, steer, settings,
                    np.random.default_rng(seed))
