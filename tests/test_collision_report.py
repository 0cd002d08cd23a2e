"""geometry.collision_report: the clearance of a path between its waypoints, and collision phrases.

The scene reproduces the gap the minimum over waypoints hides: the Magician's wrist sweeps past
a small box between two yaw angles, so the clearance at the two ends is ~9.5 cm while the
arm passes 1 cm from the box half-way.
"""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld, describe_collision, path_clearance
from cbfinc.robots import magician
from cbfinc.scene import Box, Scene

Q0 = np.array([-0.4, 0.6, 0.6, 0.0])
Q1 = np.array([0.4, 0.6, 0.6, 0.0])


@pytest.fixture(scope="module")
def world():
    robot = magician()
    wrist = robot.link_poses(0.5 * (Q0 + Q1))["magician_link4"][:3, 3]
    return CollisionWorld(robot, Scene((Box(wrist + [0.0, 0.0, 0.08], [0.03, 0.03, 0.03]),)))


def _dense_min(world, states, step=0.0005):
    out = np.inf
    for a, b in zip(states[:-1], states[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out = min(out, min(world.distance(a + s * (b - a)) for s in np.linspace(0, 1, n + 1)))
    return out


def test_waypoint_minimum_misses_the_gap_and_the_bound_does_not(world):
    states = np.stack([Q0, Q1])
    dense = _dense_min(world, states)
    pc = path_clearance(world, states, tol=1e-4)
    # the gap: the waypoints see ~9.5 cm, the path comes within ~1 cm
    assert pc.at_states == pytest.approx(min(world.distance(Q0), world.distance(Q1)))
    assert pc.at_states - dense > 0.05
    # the bound is below the true minimum, and within tol of it
    assert pc.lower_bound <= dense + 1e-9
    assert pc.lower_bound >= dense - 1e-4 - 1e-6
    assert pc.evaluations > 2


def test_bound_on_a_resampled_path_and_inputs(world):
    # more waypoints: the same true minimum, so the same bound within tol
    states = Q0 + np.linspace(0, 1, 13)[:, None] * (Q1 - Q0)
    dense = _dense_min(world, states[[0, -1]])
    pc = path_clearance(world, states, np.linspace(0.0, 1.0, 13), tol=1e-3)
    assert dense - 1e-3 - 1e-6 <= pc.lower_bound <= dense + 1e-9
    assert pc.at_states >= dense
    one = path_clearance(world, Q0[None, :])
    assert one.at_states == one.lower_bound == pytest.approx(world.distance(Q0), abs=1e-12)
    assert one.evaluations == 1
    with pytest.raises(InvalidInputError, match="states"):
        path_clearance(world, Q0)
    with pytest.raises(InvalidInputError, match="times"):
        path_clearance(world, states, np.zeros(3))
    with pytest.raises(InvalidInputError, match="tol"):
        path_clearance(world, states, tol=0.0)


def test_describe_collision_lives_in_geometry(world):
    assert describe_collision(world, Q0) is None
    wrist = world.robot.link_poses(Q0)["magician_link4"][:3, 3]
    hit = CollisionWorld(world.robot, Scene((Box(wrist, [0.03, 0.03, 0.03]),)))
    assert describe_collision(hit, Q0).startswith("distance -")
    assert "box 0" in describe_collision(hit, Q0)
    assert "below the margin 0.2 m" in describe_collision(world, Q0, margin=0.2)
