"""``sil-rrt``: the paper's sIL-steer, RRT whose steer rolls out a behaviour-cloned policy.

The policy (:mod:`cbfinc.imitation`) maps the state observation [q, q_goal, d, ∂d/∂q] to a
velocity command inside the bounds; it was cloned from BIT* paths in the training scenes. As a
steer it is sent toward the RRT's samples; there is no safety filter, so its edges are only as
safe as the planner's motion validator makes them (every edge is checked).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, cast

from cbfinc.methods.method import Artefact, Method, SteerRecipe

if TYPE_CHECKING:  # the registry is imported by the CLI's --help: no torch at import
    from cbfinc.imitation.policy import NumpyPolicy, PolicyController
    from cbfinc.robots.robot import Robot


def load_sil_model(robot: Robot, model_path: str | os.PathLike) -> NumpyPolicy:
    """The NumPy form of a trained sIL policy for ``robot`` (torch reads the checkpoint)."""
    from cbfinc.imitation.checkpoint import load_policy

    # kind="state": load_policy refuses a cloud policy, so this is a NumpyPolicy
    return cast("NumpyPolicy", load_policy(Path(model_path), robot=robot, kind="state").numpy_model)


SIL_MODEL = Artefact(
    name="sil_model", what="sIL policy", load=load_sil_model,
    hint="make it with `cbfinc il demos --robot {robot} ...` then `cbfinc il train --robot "
         "{robot} ...`",
)


def _controller(robot, artefacts, settings) -> PolicyController:
    from cbfinc.imitation.policy import PolicyController

    return PolicyController(artefacts[SIL_MODEL.name], robot.u_max)


def _observation(world, settings=None):
    from cbfinc.geometry.observation import SignedDistanceObservation

    return SignedDistanceObservation(world)


def _steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import ControllerSteer

    obs = observation if observation is not None else _observation(world, settings)
    return ControllerSteer(_controller(robot, artefacts, settings), observe=obs.observe)


SIL_STEER = SteerRecipe(name="sil", build_steer=_steer, build_controller=_controller,
                        observation=_observation, artefacts=(SIL_MODEL,))
SIL_RRT = Method(
    name="sil-rrt", label="sIL-steer",
    summary="sIL-steer: RRT with a policy cloned from BIT* paths (state observation)",
    steer=SIL_STEER, in_table1=True,
)
