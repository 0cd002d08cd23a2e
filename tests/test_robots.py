"""Tests of the robot factories and registry (cbfinc.robots)."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from cbfinc.errors import InvalidInputError, RobotModelError
from cbfinc.robots import (
    ROBOT_NAMES,
    CollisionBody,
    Robot,
    load_robot,
)
from cbfinc.robots.magician_description import (
    DEFAULT_SRDF_PATH,
    DEFAULT_URDF_PATH,
    JOINT_NAMES,
    magician_urdf,
)
from cbfinc.robots.panda import panda_description_dir

PANDA_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
PANDA_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
PANDA_U_MAX = [2.175] * 4 + [2.61] * 3


def _link_pairs(robot: Robot) -> set[frozenset[str]]:
    """Link-name pairs of the robot's self-collision body pairs."""
    return {frozenset((robot.bodies[i].link, robot.bodies[k].link)) for i, k in robot.self_pairs}


def _srdf_disabled(path: Path | str) -> set[frozenset[str]]:
    root = ET.parse(path).getroot()
    return {frozenset((el.get("link1"), el.get("link2"))) for el in root.iter("disable_collisions")}


def _world_points(robot: Robot, q: np.ndarray) -> list[np.ndarray]:
    """World positions (P, 3) of every body's points, through ``body_poses``."""
    out = []
    for body, pose in zip(robot.bodies, robot.body_poses(q), strict=True):
        # ``points`` are in the joint frame; the body pose is joint pose @ placement.
        joint_pose = pose @ np.linalg.inv(body.placement)
        out.append(body.points @ joint_pose[:3, :3].T + joint_pose[:3, 3])
    return out


# ---------------------------------------------------------------------------------- loading
def test_registry_names() -> None:
    assert ROBOT_NAMES == ("magician", "mbm-panda", "panda")


def test_panda_loads_with_urdf_limits_and_datasheet_velocities(panda_robot: Robot) -> None:
    r = panda_robot
    assert isinstance(r, Robot) and r.name == "panda" and r.n_dof == 7
    assert r.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    np.testing.assert_allclose(r.lower, PANDA_LOWER, atol=1e-12)
    np.testing.assert_allclose(r.upper, PANDA_UPPER, atol=1e-12)
    np.testing.assert_allclose(r.u_max, PANDA_U_MAX, atol=1e-12)
    assert all(isinstance(b, CollisionBody) for b in r.bodies)


def test_magician_loads_with_generator_limits(magician_robot: Robot) -> None:
    r = magician_robot
    assert r.name == "magician" and r.n_dof == 4
    assert r.joint_names == JOINT_NAMES
    limits = {
        j.get("name"): j.find("limit") for j in ET.fromstring(magician_urdf()).findall("joint")
    }
    np.testing.assert_allclose(r.lower, [float(limits[n].get("lower")) for n in JOINT_NAMES])
    np.testing.assert_allclose(r.upper, [float(limits[n].get("upper")) for n in JOINT_NAMES])
    np.testing.assert_allclose(r.lower, [-math.pi, 0.0, 0.0, -math.pi])
    np.testing.assert_allclose(r.upper, [math.pi, math.pi / 2, math.pi / 2, math.pi])
    np.testing.assert_allclose(r.u_max, [3.15] * 4)
    assert [b.link for b in r.bodies] == [
        "magician_base",
        "magician_link1",
        "magician_link2",
        "magician_link3",
        "magician_link4",
    ]


def test_magician_scale_is_passed_on() -> None:
    small = load_robot("magician", scale=1.0)
    default = load_robot("magician")
    np.testing.assert_allclose(default.reach, 2.0 * small.reach, atol=1e-12)
    q = np.array([0.3, 0.8, 0.4, 1.0])
    np.testing.assert_allclose(
        default.joint_poses(q)[-1][:3, 3], 2.0 * small.joint_poses(q)[-1][:3, 3], atol=1e-12
    )
    with pytest.raises(InvalidInputError, match="scale"):
        load_robot("magician", scale=-1.0)


@pytest.mark.parametrize(
    ("robot_name", "links"),
    [("panda", {"panda_link0", "panda_link1"}), ("magician", {"magician_base", "magician_link1"})],
)
def test_floor_exempt_bodies_are_base_and_first_link(
    robot_name: str, links: set[str], panda_robot: Robot, magician_robot: Robot
) -> None:
    r = {"panda": panda_robot, "magician": magician_robot}[robot_name]
    expected = tuple(i for i, b in enumerate(r.bodies) if b.link in links)
    assert r.floor_exempt == expected
    assert {r.bodies[i].link for i in r.floor_exempt} == links


# ---------------------------------------------------------------------------------- kinematics
def test_point_jacobian_matches_finite_difference(robot: Robot) -> None:
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in robot.sample_uniform(rng, 4):
        H = robot.joint_poses(q)
        for body in (robot.bodies[-1], robot.bodies[len(robot.bodies) // 2]):
            # a hull point (joint-frame coordinates, fixed while q moves), nudged off the vertex
            local_h = np.append(body.points[rng.integers(len(body.points))] * 0.9, 1.0)
            world = (H[body.joint] @ local_h)[:3]
            J = robot.point_jacobian(q, body.joint, world)
            assert J.shape == (3, robot.n_dof)
            fd = np.empty((3, robot.n_dof))
            for i in range(robot.n_dof):
                dq = np.zeros(robot.n_dof)
                dq[i] = h
                plus = (robot.joint_poses(q + dq)[body.joint] @ local_h)[:3]
                minus = (robot.joint_poses(q - dq)[body.joint] @ local_h)[:3]
                fd[:, i] = (plus - minus) / (2.0 * h)
            np.testing.assert_allclose(J, fd, atol=1e-7)


def test_point_jacobian_of_a_world_fixed_point_is_zero(robot: Robot) -> None:
    q = robot.sample_uniform(np.random.default_rng(0))
    np.testing.assert_array_equal(robot.point_jacobian(q, 0, np.ones(3)), 0.0)


@pytest.mark.parametrize("step", [1e-3, 0.05, 0.3])
def test_reach_bounds_every_body_point_displacement(robot: Robot, step: float) -> None:
    rng = np.random.default_rng(11)
    assert robot.reach.shape == (robot.n_dof,) and np.all(robot.reach > 0)
    for _ in range(15):
        q = robot.sample_uniform(rng)
        dq = rng.uniform(-step, step, robot.n_dof)
        bound = float(robot.reach @ np.abs(dq)) + 1e-9
        for before, after in zip(
            _world_points(robot, q), _world_points(robot, q + dq), strict=True
        ):
            assert np.max(np.linalg.norm(after - before, axis=1)) <= bound


def test_body_points_follow_joint_poses(robot: Robot) -> None:
    """``body_poses`` / ``placement`` agree with ``joint_poses`` for moving the points."""
    q = robot.sample_uniform(np.random.default_rng(5))
    H = robot.joint_poses(q)
    for body, pts in zip(robot.bodies, _world_points(robot, q), strict=True):
        np.testing.assert_allclose(
            pts, body.points @ H[body.joint][:3, :3].T + H[body.joint][:3, 3], atol=1e-12
        )


# ---------------------------------------------------------------------------------- self pairs
def test_panda_srdf_disabled_pairs_are_honoured(panda_robot: Robot) -> None:
    r = panda_robot
    pairs = r.self_pairs
    assert pairs.ndim == 2 and pairs.shape[1] == 2 and len(pairs) > 0
    assert np.all(pairs[:, 0] < pairs[:, 1]) and np.all(pairs < len(r.bodies))
    links = _link_pairs(r)
    assert frozenset(("panda_link0", "panda_link1")) not in links
    link0 = {i for i, b in enumerate(r.bodies) if b.link == "panda_link0"}
    link1 = {i for i, b in enumerate(r.bodies) if b.link == "panda_link1"}
    assert not any((i in link0 and k in link1) or (i in link1 and k in link0) for i, k in pairs)
    disabled = _srdf_disabled(os.path.join(panda_description_dir(), "srdf", "panda.srdf"))
    assert not links & disabled
    # Pairs the SRDF leaves enabled are checked, e.g. the base against the hand.
    assert frozenset(("panda_link0", "panda_hand")) in links
    for i, k in pairs:
        assert r.bodies[i].joint != r.bodies[k].joint


def test_magician_self_pairs_follow_srdf(magician_robot: Robot) -> None:
    assert _link_pairs(magician_robot) == {
        frozenset(("magician_base", "magician_link4")),
        frozenset(("magician_link1", "magician_link3")),
    }


# ---------------------------------------------------------------------------------- registry
def test_load_robot_by_name(panda_robot: Robot) -> None:
    r = load_robot("panda")
    assert r.name == "panda" and r.n_dof == 7 and len(r.bodies) == len(panda_robot.bodies)
    assert load_robot("magician").n_dof == 4


def test_unknown_robot_name_lists_the_valid_ones() -> None:
    with pytest.raises(
        InvalidInputError,
        match=r"robot: must be one of magician, mbm-panda, panda or the path of a \.urdf file, "
        r"got unknown robot 'ur5'",
    ):
        load_robot("ur5")


def test_unknown_factory_option_is_rejected() -> None:
    with pytest.raises(InvalidInputError, match="scale"):
        load_robot("panda", scale=2.0)


@pytest.mark.parametrize("as_path", [False, True])
def test_load_user_urdf_path(as_path: bool, magician_robot: Robot) -> None:
    urdf = DEFAULT_URDF_PATH if as_path else str(DEFAULT_URDF_PATH)
    r = load_robot(urdf, srdf=DEFAULT_SRDF_PATH, floor_exempt_links=("magician_base",))
    assert r.name == "magician" and r.n_dof == 4
    np.testing.assert_allclose(r.lower, magician_robot.lower)
    np.testing.assert_allclose(r.upper, magician_robot.upper)
    np.testing.assert_allclose(r.u_max, [3.15] * 4)
    np.testing.assert_array_equal(r.self_pairs, magician_robot.self_pairs)
    assert r.floor_exempt == (0, 1)  # link1 turns about the vertical: always exempt
    q = np.array([0.3, 0.8, 0.4, 1.0])
    np.testing.assert_allclose(r.body_poses(q), magician_robot.body_poses(q), atol=1e-12)


def test_load_user_urdf_without_srdf_checks_more_pairs(magician_robot: Robot) -> None:
    # srdf=None: none (without srdf= the SRDF beside the URDF would be read); the base (fixed
    # to the world) and link1 (turning about the vertical) are exempt from the floor anyway
    r = load_robot(str(DEFAULT_URDF_PATH), name="my_arm", srdf=None)
    assert r.name == "my_arm" and r.floor_exempt == (0, 1)
    # every pair of bodies on different joints: 5 bodies on 5 joints
    assert len(r.self_pairs) == 10 > len(magician_robot.self_pairs)


def test_missing_user_urdf_is_a_model_error(tmp_path: Path) -> None:
    with pytest.raises(RobotModelError, match="not found"):
        load_robot(tmp_path / "nope.urdf")
