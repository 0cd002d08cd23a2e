"""Bugs the type checker (tests/test_types.py) found, each reproduced here."""

from __future__ import annotations

import pytest

from cbfinc.cbf.barrier import StateCbfBarrier
from cbfinc.errors import InvalidInputError
from cbfinc.geometry import CollisionWorld
from cbfinc.methods import load_cbf_model
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.robots import load_robot


def test_the_exact_barrier_refuses_a_clearance_without_its_gradient():
    """``world.clearance(q, gradient=False)`` has ``grad_q`` None: the exact chain rule needs
    it (it raised AttributeError from inside the network before)."""
    robot = load_robot("magician")
    problem = shipped_problem_set("magician", "easy")[0]
    world = CollisionWorld(robot, problem.scene)
    barrier = StateCbfBarrier(load_cbf_model(robot))
    with pytest.raises(InvalidInputError, match=r"^obs: must carry grad_q"):
        barrier.value_and_grad(problem.start, world.clearance(problem.start, gradient=False))
    h, grad = barrier.value_and_grad(problem.start, world.clearance(problem.start))
    assert h < 0.0 and grad.shape == (robot.n_dof,)
