"""The compiled certified segment check (compiled/certified_kernels.py) against its Python loop."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.compiled import certified_kernels as _certified_kernels
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator
from cbfinc.methods import get_profile
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene

needs_numba = pytest.mark.skipif(not _certified_kernels.USE_NUMBA,
                                 reason="numba kernels disabled")


def _both(validator: MotionValidator, q0, q1, t0: float, t1: float) -> tuple:
    """(verdict, queries) of the compiled check and of the Python loop."""
    c0 = validator.checks
    fast = validator._segment_certified(q0, q1, t0, t1)
    c1 = validator.checks
    slow = validator._segment_certified_python(q0, q1, t0, t1)
    return (fast, c1 - c0), (slow, validator.checks - c1)


@needs_numba
@pytest.mark.parametrize("name", ["panda", "magician"])
@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_compiled_segment_check_is_the_python_loop(name: str, margin: float) -> None:
    """Random segments of shipped hard scenes, short (roll-out pieces) and long (straight-line
    edges): the same verdict and the same number of clearance queries, so every plan and every
    ``checks`` count is the one the Python loop gives."""
    robot = load_robot(name)
    rng = np.random.default_rng(5)
    free = collides = 0
    for problem in get_profile(robot).problem_set("hard").problems[:3]:
        validator = MotionValidator(CollisionWorld(robot, problem.scene),
                                    MotionCheckSettings(margin=margin))
        world = validator.world
        starts = [q for q in robot.sample_uniform(rng, 200) if world.min_distance(q) > 0.01]
        for q0 in starts[:40]:
            for length in (0.05, 0.4, 2.0):
                step = rng.normal(size=robot.n_dof)
                q1 = np.clip(q0 + length * step / np.linalg.norm(step), robot.lower, robot.upper)
                world._memo = None
                fast, slow = _both(validator, q0, q1, 0.0, 0.0)
                assert fast == slow
                free += fast[0]
                collides += not fast[0]
    assert free > 50 and collides > 50


@needs_numba
def test_moving_boxes_and_the_observed_start() -> None:
    """A moving scene (boxes placed at each query's time) and a start whose scene distance the
    observation has just computed (the roll-out's order): the same answers as the loop."""
    robot = load_robot("panda")
    scene = Scene((Box((0.45, 0.0, 0.45), (0.06, 0.06, 0.06), velocity=(-0.3, 0.0, 0.0)),
                   Box((0.0, 0.45, 0.35), (0.1, 0.05, 0.05), velocity=(0.0, -0.2, 0.05))),
                  floor=True)
    validator = MotionValidator(CollisionWorld(robot, scene))
    world = validator.world
    rng = np.random.default_rng(6)
    outcomes = set()
    for q0 in robot.sample_uniform(rng, 150):
        if world.in_collision(q0, 0.5):
            continue
        q1 = np.clip(q0 + rng.normal(size=7) * 0.3, robot.lower, robot.upper)
        world.clearance(q0, 0.5)  # the observation: remembered as q0's scene distance
        assert world.recalled_scene_distance(q0, 0.5) is not None
        fast, slow = _both(validator, q0, q1, 0.5, 1.2)
        assert fast == slow
        outcomes.add(fast[0])
    assert outcomes == {True, False}
