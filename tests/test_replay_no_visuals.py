"""A URDF without ``<visual>`` elements (only collision geometry) still gets a replay page and a
viewer model: its collision geometry is drawn (it crashed with "need at least one array to
stack", exit 3, before)."""

from __future__ import annotations

import numpy as np
from test_robot_setup import CHAIN

from cbfinc.geometry import CollisionWorld
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene
from cbfinc.view.meshes import visual_meshes
from cbfinc.view.recording import record_still
from cbfinc.view.replay import replay_data


def test_a_urdf_without_visuals_is_drawn_with_its_collision_geometry() -> None:
    assert "<visual" not in CHAIN
    robot = Robot.from_urdf_string(CHAIN, name="chain")
    meshes = visual_meshes(robot, use_cache=False)
    assert meshes and all(len(m.vertices) and len(m.faces) for m in meshes)
    scene = Scene(boxes=(), floor=False)
    rec = record_still(robot, CollisionWorld(robot, scene), np.zeros((2, robot.n_dof)),
                       title="chain")
    data = replay_data(robot, scene, rec)
    assert len(data["meshes"]) == len(meshes)
