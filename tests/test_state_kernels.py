"""The many-state collision kernel (compiled/state_kernels.py) gives ``in_collision``'s verdicts.

* Its forward kinematics equals pinocchio's (both robots, a revolute + prismatic chain).
* Each body's oriented box contains every point of the body's hull.
* ``CollisionWorld.first_collision`` (one kernel call, coal only on the pairs no bound
  separates) returns the index that state-by-state ``in_collision`` gives, on states that cross
  into and out of contact, with and without a scene margin, with moving boxes, with the scene or
  self pairs left out, and with a caller's certificate (``sweep`` / ``scene_free``).
* ``piece_first_collision`` examines the states the NumPy ``examined_states`` lists.
* The bounds decide most pairs: far from every obstacle no pair reaches coal.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from cbfinc.compiled import chain_kinematics
from cbfinc.compiled import state_kernels as _state_kernels
from cbfinc.compiled.piece_kernels import examined_states_numpy
from cbfinc.geometry import CollisionWorld
from cbfinc.robots import load_robot
from cbfinc.robots.robot import Robot
from cbfinc.scene import Box, Scene, controller_scene, test_scene

needs_numba = pytest.mark.skipif(not _state_kernels.USE_NUMBA, reason="numba is off")

_REVOLUTE_PRISMATIC_URDF = """<robot name="rp">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="l1"><collision><geometry><box size="0.05 0.05 0.05"/></geometry></collision></link>
  <link name="l2"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0.3 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0" rpy="0 0.2 0.1"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="1.0" velocity="1" effort="1"/></joint>
</robot>"""


@pytest.fixture(scope="module", params=["panda", "magician"])
def robot(request) -> Robot:
    return load_robot(request.param)


def _pinocchio_poses(robot: Robot, q: np.ndarray) -> np.ndarray:
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    H = np.concatenate([M.homogeneous[:3] for M in data.oMi.tolist()])
    return H.reshape(-1, 3, 4).transpose(0, 2, 1).reshape(-1, 12)


def _crossing_states(robot: Robot, world: CollisionWorld, rng: np.random.Generator,
                     n_lines: int, step: float = 0.02) -> np.ndarray:
    """States every ``step`` rad along lines from free states to random states: they go into
    contact and out again, so that many are within millimetres of it."""
    out = []
    for _ in range(200 * n_lines):  # a scene may leave few free states (or none)
        if len(out) == n_lines:
            break
        q0 = robot.sample_uniform(rng)
        if world.in_collision(q0):
            continue
        q1 = robot.sample_uniform(rng)
        n = max(2, int(np.linalg.norm(q1 - q0) / step))
        out.append(q0 + np.linspace(0.0, 1.0, n)[:, None] * (q1 - q0))
    return np.ascontiguousarray(np.concatenate(out)) if out else np.zeros((0, robot.n_dof))


def _first_by_state(world: CollisionWorld, X, tx, margin, skip=None, **flags) -> int:
    for i in range(len(X)):
        scene = flags.get("scene", True) and not (skip is not None and skip[i])
        if world.in_collision(X[i], float(tx[i]), margin=margin, scene=scene,
                              self_collision=flags.get("self_collision", True)):
            return i
    return len(X)


@needs_numba
def test_kinematics_equals_pinocchio(robot) -> None:
    chain = _state_kernels.chain_constants(robot.model)
    assert chain is not None
    P = np.empty((robot.model.njoints, 12))
    for q in robot.sample_uniform(np.random.default_rng(0), 100):
        chain_kinematics.joint_poses_numba(q, *chain, P)
        np.testing.assert_allclose(P, _pinocchio_poses(robot, q), rtol=0, atol=1e-12)


@needs_numba
def test_kinematics_of_a_prismatic_and_unaligned_chain() -> None:
    r = Robot.from_urdf_string(_REVOLUTE_PRISMATIC_URDF)
    chain = _state_kernels.chain_constants(r.model)
    assert chain is not None and list(chain[2][1:]) == [chain_kinematics.REVOLUTE,
                                                         chain_kinematics.PRISMATIC]
    P = np.empty((r.model.njoints, 12))
    for q in r.sample_uniform(np.random.default_rng(1), 50):
        chain_kinematics.joint_poses_numba(q, *chain, P)
        np.testing.assert_allclose(P, _pinocchio_poses(r, q), rtol=0, atol=1e-12)


def test_body_boxes_contain_the_hulls(robot) -> None:
    boxes = _state_kernels.body_boxes([b.points for b in robot.bodies],
                                      _state_kernels.geometry_frames(robot))
    for body, box in zip(robot.bodies, boxes, strict=True):
        axes = box[3:12].reshape(3, 3).T  # columns: the box's axes in the joint frame
        np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)
        local = (body.points - box[0:3]) @ axes
        assert np.all(np.abs(local) <= box[12:15] + 1e-12), body.name
        if type(body.shape).__name__ == "Box":  # a box body's box is the body itself
            np.testing.assert_allclose(np.sort(box[12:15]), np.sort(body.shape.halfSide),
                                       atol=1e-12)


@needs_numba
@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_first_collision_equals_state_by_state(robot, margin) -> None:
    rng = np.random.default_rng(2)
    compared = hits = 0
    for _ in range(4):
        world = CollisionWorld(robot, test_scene(rng))
        assert world._batch is not None
        X = _crossing_states(robot, world, rng, 5)
        tx = np.zeros(len(X))
        # windows of a few states, as a roll-out's pieces have, starting anywhere
        for start in range(0, len(X) - 6, 3):
            W, tw = X[start:start + 6], tx[start:start + 6]
            assert world.first_collision(W, tw, margin=margin) == _first_by_state(
                world, W, tw, margin)
            compared += 1
        verdicts = [world.in_collision(x, margin=margin) for x in X]
        hits += sum(verdicts)
        # every state on its own
        for x, v in zip(X, verdicts, strict=True):
            assert (world.first_collision(x[None, :], np.zeros(1), margin=margin) == 0) == v
    assert compared > 100 and hits > 0


@needs_numba
def test_first_collision_with_moving_boxes_and_flags(robot) -> None:
    rng = np.random.default_rng(3)
    for _ in range(3):
        world = CollisionWorld(robot, controller_scene(rng, moving=True, speed=0.3))
        X = _crossing_states(robot, world, rng, 6)
        tx = np.linspace(0.0, 2.0, len(X))
        for start in range(0, len(X) - 5, 4):
            W, tw = X[start:start + 5], tx[start:start + 5]
            for flags in ({}, {"scene": False}, {"self_collision": False}):
                got = world.first_collision(W, tw, margin=0.01, **flags)
                assert got == _first_by_state(world, W, tw, 0.01, **flags), flags


@needs_numba
def test_certificate_leaves_out_the_scene_part_of_proved_states(robot) -> None:
    rng = np.random.default_rng(4)
    world = CollisionWorld(robot, test_scene(rng))
    X = _crossing_states(robot, world, rng, 8)
    tx = np.zeros(len(X))
    sweep = rng.uniform(0.0, 0.1, len(X))
    for start in range(0, len(X) - 5, 5):
        W, tw, sw = X[start:start + 5], tx[start:start + 5], sweep[start:start + 5]
        got = world.first_collision(W, tw, sweep=sw, scene_free=0.05)
        assert got == _first_by_state(world, W, tw, 0.0, skip=sw <= 0.05)


@needs_numba
def test_piece_first_collision_examines_the_numpy_states(robot) -> None:
    rng = np.random.default_rng(5)
    world = CollisionWorld(robot, test_scene(rng))
    for _ in range(60):
        q0 = robot.sample_uniform(rng)
        if world.in_collision(q0):
            continue
        u = rng.uniform(-1, 1, robot.n_dof) * robot.u_max * rng.choice([0.5, 3.0])
        states = q0 + ((1 / 120) * np.arange(5))[:, None] * u
        times = (1 / 120) * np.arange(5)
        X, step_of, sweep, i = world.piece_first_collision(states, times, 0.03, robot.reach,
                                                           0.0)
        Xr, txr, step_r, sweep_r = examined_states_numpy(states, times, 0.03, robot.reach, 0.0)
        np.testing.assert_array_equal(X, Xr)
        np.testing.assert_array_equal(step_of, step_r)
        np.testing.assert_allclose(sweep, sweep_r, rtol=1e-12, atol=1e-15)
        assert i == _first_by_state(world, Xr, txr, 0.0)


@needs_numba
def test_far_from_obstacles_no_pair_reaches_coal(robot) -> None:
    """A box far away and the robot upright: every pair is decided by a bound."""
    world = CollisionWorld(robot, Scene((Box((3.0, 3.0, 0.5), (0.1, 0.1, 0.1)),), floor=False))
    rng = np.random.default_rng(6)
    far = [q for q in robot.sample_uniform(rng, 400) if world.self_distance(q) > 0.05][:50]
    assert len(far) >= 10
    counts, pids = _state_kernels.pairs_to_decide_numba(
        np.ascontiguousarray(far), np.zeros(len(far)), np.zeros(len(far), dtype=bool), True,
        True, 0.0, *world._batch)
    assert counts.sum() == 0 and len(pids) == 0


@needs_numba
def test_compiled_gradient_equals_pinocchios(robot) -> None:
    """clearance / self_clearance with the compiled nᵀJ equal the pinocchio-Jacobian path."""
    rng = np.random.default_rng(7)
    world = CollisionWorld(robot, test_scene(rng))
    reference = CollisionWorld(robot, world.scene)
    reference._batch = None  # pinocchio's Jacobians
    for q in robot.sample_uniform(rng, 100):
        a, b = world.clearance(q), reference.clearance(q)
        assert a.distance == b.distance and a.body == b.body
        np.testing.assert_allclose(a.grad_q, b.grad_q, rtol=0, atol=1e-12)
        sa, sb = world.self_clearance(q), reference.self_clearance(q)
        if sa is not None:
            np.testing.assert_allclose(sa.grad_q, sb.grad_q, rtol=0, atol=1e-12)


@needs_numba
def test_compiled_gradient_of_a_prismatic_chain() -> None:
    r = Robot.from_urdf_string(_REVOLUTE_PRISMATIC_URDF)
    scene = Scene((Box((0.4, 0.3, 0.3), (0.05, 0.05, 0.05)),), floor=False)
    world, reference = CollisionWorld(r, scene), CollisionWorld(r, scene)
    reference._batch = None
    for q in r.sample_uniform(np.random.default_rng(8), 50):
        np.testing.assert_allclose(world.clearance(q).grad_q, reference.clearance(q).grad_q,
                                   rtol=0, atol=1e-12)
