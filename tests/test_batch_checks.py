"""The batch state checks (CollisionWorld.check_states, min_distance_batch): many configurations
in one compiled call, each with the one-state query's answer."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.compiled import batch_kernels as _batch_kernels
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld
from cbfinc.methods import get_profile
from cbfinc.scene import Box, Scene

needs_numba = pytest.mark.skipif(not _batch_kernels.USE_NUMBA, reason="numba kernels disabled")


@pytest.fixture(scope="module")
def magician_problem():
    from cbfinc.planning.problem import shipped_problem

    return shipped_problem("magician", "easy", 0)


def _near_contact_states(robot, world, rng, n_segments=30):
    """States along random segments: free, colliding and many near contact."""
    out = []
    for _ in range(n_segments):
        q0, q1 = robot.sample_uniform(rng), robot.sample_uniform(rng)
        out.append(q0 + np.linspace(0.0, 1.0, 40)[:, None] * (q1 - q0))
    return np.concatenate(out)


@needs_numba
@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_check_states_is_in_collision_state_by_state(robot, margin) -> None:
    rng = np.random.default_rng(11)
    free = hit = 0
    for problem in get_profile(robot).problem_set("hard").problems[:2]:
        world = CollisionWorld(robot, problem.scene)
        Q = _near_contact_states(robot, world, rng)
        got = world.check_states(Q, margin=margin)
        ref = np.array([not world.in_collision(q, margin=margin) for q in Q])
        np.testing.assert_array_equal(got, ref)
        np.testing.assert_array_equal(world.in_collision_batch(Q, margin=margin), ~ref)
        # the flags: scene or self pairs left out as in_collision leaves them out
        np.testing.assert_array_equal(
            world.check_states(Q[:300], self_collision=False),
            [not world.in_collision(q, self_collision=False) for q in Q[:300]])
        np.testing.assert_array_equal(
            world.check_states(Q[:300], scene=False),
            [not world.in_collision(q, scene=False) for q in Q[:300]])
        free += got.sum()
        hit += (~got).sum()
    assert free > 200 and hit > 200


@needs_numba
def test_batch_checks_of_moving_obstacles_and_primitives(panda_robot) -> None:
    from test_primitive_geometry import primitive_scene

    rng = np.random.default_rng(12)
    moving = Scene((Box((0.45, 0.0, 0.45), (0.06, 0.06, 0.06), velocity=(-0.3, 0.0, 0.0)),),
                   True)
    for scene in (moving, primitive_scene(2, moving=True)):
        world = CollisionWorld(panda_robot, scene)
        Q = _near_contact_states(panda_robot, world, rng, 10)
        for t in (0.0, 0.7):
            got = world.check_states(Q, t)
            np.testing.assert_array_equal(got, [not world.in_collision(q, t) for q in Q])
            d = world.min_distance_batch(Q, t)
            ref = []
            for q in Q:
                world._memo = None
                ref.append(world.min_distance(q, t))
            np.testing.assert_allclose(d, ref, atol=1e-12, rtol=0)
            assert np.array_equal(d < 0.0, ~got) or np.mean((d < 0.0) == ~got) > 0.99


@needs_numba
def test_min_distance_batch_is_min_distance(robot) -> None:
    rng = np.random.default_rng(13)
    world = CollisionWorld(robot, get_profile(robot).problem_set("hard").problems[3].scene)
    Q = robot.sample_uniform(rng, 400)
    d = world.min_distance_batch(Q)
    ref = []
    for q in Q:
        world._memo = None
        ref.append(world.min_distance(q))
    np.testing.assert_allclose(d, ref, atol=1e-12, rtol=0)
    assert (d < 0).any() and (d > 0).any()


def test_batch_checks_without_compiled_kernels_give_the_same(magician_robot) -> None:
    rng = np.random.default_rng(14)
    world = CollisionWorld(magician_robot,
                           get_profile(magician_robot).problem_set("hard").problems[4].scene)
    Q = magician_robot.sample_uniform(rng, 200)
    fast, d_fast = world.check_states(Q), world.min_distance_batch(Q)
    assert fast.any() and not fast.all()
    batch, consts = world._batch, world._world_constants
    world._batch = world._world_constants = None
    try:
        np.testing.assert_array_equal(world.check_states(Q), fast)
        np.testing.assert_allclose(world.min_distance_batch(Q), d_fast, atol=1e-8)
    finally:
        world._batch, world._world_constants = batch, consts


@pytest.mark.parametrize("bad, match", [
    (np.full((3, 4), np.nan), r"Q\[0\]: must be finite"),
    (np.array([[0.0] * 4, [0.0, 1e308, 1e308, 0.0]]), r"Q\[1\]: must be finite"),
    (np.zeros((3, 5)), r"needs an \(N, 4\) array"),
    (np.zeros((2, 2, 4)), r"needs an \(N, 4\) array"),
    (np.zeros((2, 4), dtype=complex), "complex"),
    ([["a"] * 4], "must be numbers"),
])
def test_batch_checks_refuse_bad_configurations(bad, match, magician_robot, magician_problem
                                                ) -> None:
    world = CollisionWorld(magician_robot, magician_problem.scene)
    for call in (world.check_states, world.min_distance_batch, world.in_collision_batch):
        with pytest.raises(InvalidInputError, match=match) as err:
            call(bad)
        assert "\n" not in str(err.value)
    assert world.check_states(np.zeros((0, 4))).shape == (0,)
    assert world.check_states(magician_problem.start).shape == (1,)
