"""``orl-rrt`` and ``orl-rrt-lidar``: RRT whose steer rolls out the oRL actor, DDPG trained on
the point-cloud observation (:mod:`cbfinc.rl.cloud_actor`).

The actor maps [q, q_goal, every link's point cloud in its frame] through the oCBF/oIL PointNet
encoder to an action a ∈ [-1, 1]ⁿ, commanded as u = a ⊙ u_max with no joint past its goal
within a control step; it sees the scene as oIL and the oCBF do (the full observation of N
box-surface points, or the two arm LiDARs for ``orl-rrt-lidar``). No safety filter: its edges
are only as safe as the planner's motion validator makes them.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from cbfinc.methods.method import Artefact, full_and_lidar
from cbfinc.methods.oil import cloud_steer

if TYPE_CHECKING:  # the registry is imported by the CLI's --help: no control code at import
    from cbfinc.rl.cloud_actor import CloudActorController, LoadedCloudActor
    from cbfinc.robots.robot import Robot


def load_orl_actor(robot: Robot, path: str | os.PathLike) -> LoadedCloudActor:
    """An oRL checkpoint (``cbfinc.orlactor``) trained for ``robot``, with its cloud inputs."""
    from cbfinc.rl.cloud_actor import load_cloud_actor

    return load_cloud_actor(path, robot)


ORL_MODEL = Artefact(
    name="orl_model", what="oRL actor", load=load_orl_actor,
    hint="train it with `cbfinc train-rl --robot {robot} --observation pointcloud ...`",
)


def _controller(robot, artefacts, settings) -> CloudActorController:
    from cbfinc.rl.cloud_actor import CloudActorController

    return CloudActorController(artefacts[ORL_MODEL.name].actor, robot.u_max)


ORL_STEER = cloud_steer("orl", ORL_MODEL, _controller)
#: ``orl-rrt`` and the same actor seeing the scene through the arm's LiDARs, ``orl-rrt-lidar``.
ORL_RRT, ORL_RRT_LIDAR = full_and_lidar(
    "orl-rrt", "oRL-steer",
    "oRL-steer: RRT steered by the DDPG actor on [q, q_goal, link point clouds] (full "
    "observation; `--observation lidar` for the arm's LiDARs)", ORL_STEER)
