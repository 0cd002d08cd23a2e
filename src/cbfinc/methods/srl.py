"""``srl-rrt`` and ``sopt-rrt``: RRT steered by the DDPG actor (sRL) and by the actor projected
onto the CBF condition on the exact signed distance (sOpt, OptLayer).

Both observe the exact clearance d(q) and ∂d/∂q (:class:`~cbfinc.geometry.observation.
SignedDistanceObservation`). sOpt's h = margin − d uses the exact scene geometry at every
control step, as the paper's OptLayer row does; it is not a learned barrier. Every edge is
still validated by the planner's motion validator.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from cbfinc.methods.method import Artefact, Method, SteerRecipe
from cbfinc.rl.settings import SoptSettings

if TYPE_CHECKING:  # the registry is imported by the CLI's --help: no control code at import
    from cbfinc.rl.actor import NumpyActor
    from cbfinc.robots.robot import Robot


def load_srl_actor(robot: Robot, path: str | os.PathLike) -> NumpyActor:
    """The NumPy actor of an sRL checkpoint (``cbfinc.rlactor``) trained for ``robot``."""
    from cbfinc.rl.actor import load_actor

    return load_actor(path, robot).actor


SRL_MODEL = Artefact(
    name="srl_model", what="sRL actor", load=load_srl_actor,
    hint="train it with `cbfinc train-rl --robot {robot} ...`",
)


def _observation(world, settings=None):
    from cbfinc.geometry.observation import SignedDistanceObservation

    return SignedDistanceObservation(world)


def _actor(robot, artefacts, settings):
    from cbfinc.rl.actor import ActorController

    return ActorController(artefacts[SRL_MODEL.name], robot.u_max)


def _sopt(robot, artefacts, settings):
    from cbfinc.rl.actor import SoptController

    return SoptController(artefacts[SRL_MODEL.name], robot.u_max, settings)


def _steer_of(build):
    def steer(robot, world, artefacts, settings, observation):
        from cbfinc.planning import ControllerSteer

        obs = observation if observation is not None else _observation(world, settings)
        return ControllerSteer(build(robot, artefacts, settings), observe=obs.observe)

    return steer


SRL_STEER = SteerRecipe(name="srl", build_steer=_steer_of(_actor), build_controller=_actor,
                        observation=_observation, artefacts=(SRL_MODEL,))
SOPT_STEER = SteerRecipe(name="sopt", build_steer=_steer_of(_sopt), build_controller=_sopt,
                         observation=_observation, artefacts=(SRL_MODEL,),
                         settings_type=SoptSettings)
SRL_RRT = Method(
    name="srl-rrt", label="sRL",
    summary="sRL-steer: RRT steered by the DDPG actor on [q, q_goal, d, dd/dq]",
    steer=SRL_STEER, in_table1=True,
)
SOPT_RRT = Method(
    name="sopt-rrt", label="sOpt",
    summary="sOpt-steer (OptLayer): the sRL actor projected by the CBF-QP with h = -d, the "
            "exact signed distance",
    steer=SOPT_STEER, in_table1=True,
)
