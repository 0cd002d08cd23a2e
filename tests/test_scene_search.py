"""CollisionWorld.clearance's compiled search (GJK, compiled/scene_search.py) against coal's."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.compiled import scene_search as _scene_search
from cbfinc.geometry import CollisionWorld
from cbfinc.methods import get_profile
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene

needs_numba = pytest.mark.skipif(not _scene_search.USE_NUMBA, reason="numba kernels disabled")


def _coal_clearance(world: CollisionWorld, q, t=None):
    """The same query with coal's search (the compiled one switched off)."""
    consts, world._search_constants = world._search_constants, None
    try:
        return world.clearance(q, t)
    finally:
        world._search_constants = consts


@needs_numba
@pytest.mark.parametrize("name", ["panda", "magician"])
def test_clearance_equals_coals_search(name: str) -> None:
    """Random states in shipped hard scenes: the same distance (1e-8 m), the same pair (or a
    tie within 1e-8), and the same witness point and gradient where the witness is unique."""
    robot = load_robot(name)
    rng = np.random.default_rng(0)
    compared = penetrating = 0
    for problem in get_profile(robot).problem_set("hard").problems[:6]:
        world = CollisionWorld(robot, problem.scene)
        assert world._search_constants is not None
        for q in robot.sample_uniform(rng, 150):
            fast, ref = world.clearance(q), _coal_clearance(world, q)
            compared += 1
            penetrating += ref.distance < 0.0
            assert fast.distance == pytest.approx(ref.distance, abs=1e-8)
            if (fast.body, fast.obstacle) != (ref.body, ref.obstacle):
                continue  # a tie: the distances agree above
            if np.linalg.norm(fast.p_robot - ref.p_robot) < 1e-6:
                np.testing.assert_allclose(fast.grad_q, ref.grad_q, atol=1e-4)
                np.testing.assert_allclose(fast.normal, ref.normal, atol=1e-4)
            # the contract of Clearance: p_robot − p_other = distance · normal
            np.testing.assert_allclose(fast.p_robot - fast.p_other,
                                       fast.distance * fast.normal, atol=1e-9)
    assert compared == 900 and penetrating > 10  # coal's EPA answered the penetrating ones


@needs_numba
def test_panda_polytopes_agree_to_round_off() -> None:
    """The Panda is made of polytopes: distances agree with coal's within the two GJKs' own
    tolerances (ours 1e-10 m absolute, coal's 1e-9 relative; fresh-clone CI runs measured up
    to 2.3e-11 m), far inside the 1e-8 m of the general test, and so do the gradients."""
    robot = load_robot("panda")
    rng = np.random.default_rng(1)
    world = CollisionWorld(robot, get_profile(robot).problem_set("hard").problems[0].scene)
    free = [q for q in robot.sample_uniform(rng, 300) if world.distance(q) > 1e-3][:100]
    for q in free:
        fast, ref = world.clearance(q), _coal_clearance(world, q)
        assert abs(fast.distance - ref.distance) <= 1e-10 + 1e-9 * abs(ref.distance)
        if (fast.body, fast.obstacle) == (ref.body, ref.obstacle) and np.linalg.norm(
                fast.p_robot - ref.p_robot) < 1e-9:
            np.testing.assert_allclose(fast.grad_q, ref.grad_q, atol=1e-9)


@needs_numba
def test_moving_boxes_and_the_floor() -> None:
    """Boxes placed at the query's time, the floor as the body's lowest point."""
    robot = load_robot("panda")
    scene = Scene((Box((0.5, 0.0, 0.4), (0.05, 0.05, 0.05), velocity=(-0.2, 0.0, 0.0)),
                   Box((0.0, 0.5, 0.3), (0.1, 0.05, 0.05), velocity=(0.0, -0.1, 0.05))),
                  floor=True)
    world = CollisionWorld(robot, scene)
    rng = np.random.default_rng(2)
    floor_seen = False
    for q in robot.sample_uniform(rng, 200):
        t = float(rng.uniform(0.0, 2.0))
        fast, ref = world.clearance(q, t), _coal_clearance(world, q, t)
        assert fast.distance == pytest.approx(ref.distance, abs=1e-8)
        floor_seen |= fast.obstacle == -1 and fast.distance > 0
    assert floor_seen


@needs_numba
def test_observation_never_decides_a_collision_verdict() -> None:
    """A state in contact: clearance hands over to coal (its EPA depth), and in_collision is
    coal's either way."""
    robot = load_robot("panda")
    world = CollisionWorld(robot, Scene((Box((0.0, 0.0, 0.6), (0.05, 0.05, 0.05)),),
                                        floor=False))
    rng = np.random.default_rng(3)
    q = next(q for q in robot.sample_uniform(rng, 2000) if world.distance(q) < -1e-3)
    fast, ref = world.clearance(q), _coal_clearance(world, q)
    assert fast.distance == ref.distance
    assert world.in_collision(q) == (ref.distance < 0)


def _coal_distances(world: CollisionWorld, q, t=None) -> tuple[float, float, float]:
    """(distance, self_distance, min_distance) with coal's searches (compiled ones off)."""
    saved = world._search_constants, world._world_constants
    world._search_constants = world._world_constants = None
    world._memo = None
    try:
        return world.distance(q, t), world.self_distance(q), world.min_distance(q, t)
    finally:
        world._search_constants, world._world_constants = saved
        world._memo = None


@needs_numba
@pytest.mark.parametrize("name", ["panda", "magician"])
def test_distances_equal_coals_searches(name: str) -> None:
    """distance, self_distance and min_distance (the certified validator's clearance) from the
    compiled searches equal coal's (1e-8 m; the Panda's polytopes to the GJKs' tolerances), in
    contact and penetration too (there coal answers), and min_distance with the observation's
    remembered scene distance equals it without."""
    robot = load_robot(name)
    rng = np.random.default_rng(4)
    checked = self_close = penetrating = differ = 0
    tol = 1e-8 if name == "magician" else 1e-9
    for problem in get_profile(robot).problem_set("hard").problems[:4]:
        world = CollisionWorld(robot, problem.scene)
        for q in robot.sample_uniform(rng, 150):
            world._memo = None
            fast = world.distance(q), world.self_distance(q), world.min_distance(q)
            world._memo = None
            alone = world.min_distance(q)  # nothing remembered: both searches compiled
            ref = _coal_distances(world, q)
            np.testing.assert_allclose(fast, ref, rtol=0.0, atol=tol)
            differ += fast != ref  # two searches, not one answer twice
            if min(ref) > 1e-6:  # both compiled: bit for bit
                assert alone == fast[2]
            else:  # coal answered (contact): its EPA's warm start moves the last bits
                assert alone == pytest.approx(fast[2], abs=1e-12)
            checked += 1
            self_close += ref[1] < 0.05
            penetrating += ref[0] < 0.0
    assert checked == 600 and self_close > 5 and penetrating > 10
    assert differ > 0  # GJK and coal agree to their tolerances, not bit for bit
