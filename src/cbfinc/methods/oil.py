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
from cbfinc.methods.method import Artefact, Method, with_default_observation
from cbfinc.methods.ocbf import OBSERVATIONS

if TYPE_CHECKING:  # the registry is imported by the CLI's --help: no torch at import
    from cbfinc.imitation.checkpoint import LoadedPolicy
    from cbfinc.imitation.cloud_policy import CloudPolicyController
    from cbfinc.robots.robot import Robot


@dataclass(frozen=True)
class OilSteerSettings:
    """What the oIL policy observes.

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


def _inputs(artefacts: Any = None) -> Any:
    from cbfinc.cbf.inputs import CloudInputs

    return CloudInputs() if artefacts is None else artefacts[OIL_MODEL.name].inputs


def _observation(world, settings=None, artefacts=None):
    cfg = settings or OilSteerSettings()
    return _inputs(artefacts).observation(world.robot, world, kind=cfg.observation)


def _controller(robot, artefacts, settings) -> CloudPolicyController:
    from cbfinc.imitation.cloud_policy import CloudPolicyController

    return CloudPolicyController(artefacts[OIL_MODEL.name].numpy_model, robot.u_max)


def _steer(robot, world, artefacts, settings, observation):
    from cbfinc.planning import ControllerSteer

    obs = observation if observation is not None else _observation(world, settings, artefacts)
    return ControllerSteer(_controller(robot, artefacts, settings), observe=obs.observe)


def _with_observation(kind: str):
    """The method's functions with ``kind`` as the default observation."""
    return with_default_observation(OilSteerSettings, kind, _steer, _controller, _observation)


OIL_RRT = Method(
    name="oil-rrt", label="oIL-steer", kind="rrt-steer",
    summary="oIL-steer: RRT with a policy cloned from BIT* paths (point-cloud observation, "
            "full; `--observation lidar` for the arm's LiDARs)",
    artefacts=(OIL_MODEL,), settings_type=OilSteerSettings, in_table1=True,
    **_with_observation("full"),
)
#: The same policy seeing the scene through the two arm LiDARs, for result rows of its own.
OIL_RRT_LIDAR = Method(
    name="oil-rrt-lidar", label="oIL-steer (LiDAR)", kind="rrt-steer",
    summary="oIL-steer with the partial observation of two arm LiDARs",
    artefacts=(OIL_MODEL,), settings_type=OilSteerSettings, in_table1=True,
    **_with_observation("lidar"),
)
