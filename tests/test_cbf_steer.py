"""The learned steer: barrier adapter, CBF-QP roll-out, completeness variant, shipped models."""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.cbf.barrier import StateCbfBarrier
from cbfinc.control import CbfQpSettings, CbfRejectController, LqrController
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.methods import CbfSteerSettings, load_cbf_model, make_steer
from cbfinc.methods.planner import make_validator
from cbfinc.planning import RrtSettings, plan_rrt
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.planning.switching import SwitchingSteer
from cbfinc.robots import load_robot


@pytest.fixture(scope="module", params=["panda", "magician"])
def setup(request):
    robot = load_robot(request.param)
    model = load_cbf_model(robot)
    problem = shipped_problem_set(robot.name, "easy")[0]
    return robot, model, problem


def test_exact_lie_derivative_matches_the_numeric_one(setup) -> None:
    """dh/dq by the chain rule (∂d/∂q = nᵀJ) equals the paper's finite difference."""
    robot, model, problem = setup
    world = CollisionWorld(robot, problem.scene)
    exact = StateCbfBarrier(model)
    numeric = StateCbfBarrier(model, lie_mode="numeric", world=world, fd_step=1e-6)
    rng = np.random.default_rng(3)
    errors = []
    for q in robot.sample_uniform(rng, 60):
        if world.in_collision(q):
            continue
        obs = world.clearance(q)
        h1, g1 = exact.value_and_grad(q, obs)
        h2, g2 = numeric.value_and_grad(q, obs)
        assert h1 == pytest.approx(h2, abs=1e-12)
        errors.append(np.max(np.abs(g1 - g2)) / max(1.0, np.max(np.abs(g1))))
    assert len(errors) >= 10
    # ReLU kinks or a change of closest pair inside the 1e-6 step can spoil a few samples
    assert np.median(errors) < 1e-4
    assert np.mean(np.array(errors) < 1e-3) >= 0.9


def test_learned_barrier_separates_safe_from_unsafe(setup) -> None:
    robot, model, problem = setup
    world = CollisionWorld(robot, problem.scene)
    barrier = StateCbfBarrier(model)
    h_start, _ = barrier.value_and_grad(problem.start, world.clearance(problem.start))
    assert h_start < 0.0  # starts are safe at 5 cm


def test_reject_controller_vetoes_only_unsafe_commands() -> None:
    class Linear:
        """h(q) = q0 − 1 (unsafe beyond q0 = 1)."""

        def value_and_grad(self, q, obs):
            return float(q[0] - 1.0), np.array([1.0, 0.0])

    lqr = LqrController(np.array([1.0, 1.0]))
    ctrl = CbfRejectController(Linear(), lqr, CbfQpSettings(alpha=1.0))
    toward = ctrl.step(np.array([0.99, 0.0]), None, np.array([3.0, 0.0]))
    assert toward.active and np.all(toward.u == 0.0)  # LQR pushes into h > 0: vetoed
    away = ctrl.step(np.array([0.5, 0.0]), None, np.array([0.0, 0.0]))
    assert not away.active and np.allclose(away.u, away.u_nominal)


def test_switching_steer_counts_extensions() -> None:
    calls = []

    class Tag:
        def __init__(self, name):
            self.name = name

        def extend(self, *args, **kwargs):
            calls.append(self.name)
            return self.name

    steer = SwitchingSteer(Tag("qp"), Tag("reject"), switch_after=2)
    for _ in range(4):
        steer.extend(None, 0.0, None, None, None)
    assert calls == ["qp", "qp", "reject", "reject"]
    steer.reset()
    steer.extend(None, 0.0, None, None, None)
    assert calls[-1] == "qp"


@pytest.mark.parametrize("complete_after", [None, 5])
def test_scbf_rrt_paths_pass_the_dense_recheck(setup, complete_after) -> None:
    robot, model, problem = setup
    solved = 0
    for p in list(shipped_problem_set(robot.name, "easy"))[:3]:
        world = CollisionWorld(robot, p.scene)
        steer = make_steer("scbf-rrt", robot, world, artefacts={"scbf_model": model},
                           settings=CbfSteerSettings(complete_after=complete_after))
        res = plan_rrt(robot, make_validator(world), p.start, p.goal, steer,
                       RrtSettings.for_robot(robot), np.random.default_rng(0))
        assert res.online_time > 0.0
        if res.success:
            solved += 1
            assert dense_recheck(world, res.path.states, res.path.times, step=0.005)
    assert solved >= 1
