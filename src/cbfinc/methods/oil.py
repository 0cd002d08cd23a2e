"""``oil-rrt``: the paper's oIL-steer, RRT whose steer rolls out a policy cloned from BIT* paths
on the point-cloud observation.

The policy (:class:`~cbfinc.imitation.network.CloudPolicyNet`) maps [q, q_goal, every link's
point cloud in its frame] to a velocity command inside the bounds, through the oCBF-INF's
PointNet encoder; it sees the scene as the oCBF does (:class:`~cbfinc.cbf.inputs.CloudInputs`
of its checkpoint: the full observation of N box-surface points by default, or the two arm
LiDARs with ``observation="lidar"``). There is no safety filter: its edges are only as safe as
the planner's motion validator makes them (every edge is checked).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from cbfinc import _checks
from cbfinc.methods.method import Artefact, SteerRecipe, full_and_lidar
from cbfinc.methods.ocbf import OBSERVATIONS

if TYPE_CHECKING:  # the registry is imported by the CLI's --help: no torch at import
    from cbfinc.imitation.checkpoint import LoadedPolicy
    from cbfinc.imitation.cloud_policy import CloudPolicyController
    from cbfinc.robots.robot import Robot


@dataclass(frozen=True)
class OilSteerSettings:
    """What a point-cloud policy (oIL, oRL) observes.

    Attributes:
        observation: ``"full"`` (N surface points, the default) or ``"lidar"`` (the arm's two
            LiDARs), each link's cloud built as in training.
    """

    observation: Literal["full", "lidar"] = "full"

    def __post_init__(self) -> None:
        _checks.choice(self.observation, "observation", OBSERVATIONS)


def load_oil_model(robot: Robot, model_path: str | os.PathLike) -> LoadedPolicy:
    """A trained oIL policy for ``robot`` with its observation settings (torch reads it).

    Raises:
        InvalidInputError: another robot's checkpoint, or a state (sIL) policy.
    """
    from cbfinc.imitation.checkpoint import load_policy

    return load_policy(Path(model_path), robot=robot, kind="pointcloud")


OIL_MODEL = Artefact(
    name="oil_model", what="oIL policy", load=load_oil_model,
    hint="make it with `cbfinc il demos --robot {robot} ...` then `cbfinc il train --robot "
         "{robot} --observation pointcloud ...`",
)


def cloud_steer(name: str, artefact: Artefact, build_controller: Any) -> SteerRecipe:
    """The steer recipe of a point-cloud policy (oIL, oRL) whose loaded ``artefact`` has the
    ``inputs`` it was trained on; its settings are :class:`OilSteerSettings` (None: the full
    observation)."""

    def observation(world, settings, artefacts=None):
        from cbfinc.cbf.inputs import CloudInputs

        cfg = settings or OilSteerSettings()
        inputs = CloudInputs() if artefacts is None else artefacts[artefact.name].inputs
        return inputs.observation(world.robot, world, kind=cfg.observation)

    def steer(robot, world, artefacts, settings, obs):
        from cbfinc.planning import ControllerSteer

        obs = obs if obs is not None else observation(world, settings, artefacts)
        return ControllerSteer(build_controller(robot, artefacts, settings), observe=obs.observe)

    return SteerRecipe(name=name, build_steer=steer, build_controller=build_controller,
                       observation=observation, artefacts=(artefact,),
                       settings_type=OilSteerSettings)


def _controller(robot, artefacts, settings) -> CloudPolicyController:
    from cbfinc.imitation.cloud_policy import CloudPolicyController

    return CloudPolicyController(artefacts[OIL_MODEL.name].numpy_model, robot.u_max)


OIL_STEER = cloud_steer("oil", OIL_MODEL, _controller)
#: ``oil-rrt`` and the same policy seeing the scene through the arm's LiDARs, ``oil-rrt-lidar``.
OIL_RRT, OIL_RRT_LIDAR = full_and_lidar(
    "oil-rrt", "oIL-steer",
    "oIL-steer: RRT with a policy cloned from BIT* paths (point-cloud observation, full; "
    "`--observation lidar` for the arm's LiDARs)", OIL_STEER)
