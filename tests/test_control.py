"""Tests for cbfinc.control: time steps, LQR, the exact CBF-QP, the CBF condition and filters.

The roll-out (cbfinc.control.rollout) is tested in tests/test_rollout.py.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfinc.control import (
    Barrier,
    CbfQpFilter,
    CbfQpSettings,
    Controller,
    ControlStep,
    LqrController,
    SimulationSettings,
    SphereBarrier,
    ZohRollout,
    barrier_lie_f,
    clip_control,
    lqr_gain,
    solve_cbf_qp,
    solve_cbf_qp_batch,
)
from cbfinc.errors import CbfincError, InvalidInputError

# ----------------------------------------------------------------------------- dynamics


def test_simulation_settings_defaults_and_substeps() -> None:
    s = SimulationSettings()
    assert s.sim_dt == pytest.approx(1 / 120)
    assert s.control_dt == pytest.approx(1 / 30)
    assert s.substeps == 4
    assert SimulationSettings(0.01, 0.01).substeps == 1


@pytest.mark.parametrize(
    ("sim_dt", "control_dt", "field"),
    [
        (0.0, 0.1, "sim_dt"),
        (-1.0, 0.1, "sim_dt"),
        (0.01, float("nan"), "control_dt"),
        (0.01, 0.025, "control_dt"),
        (0.02, 0.01, "control_dt"),
        ("0.01", 0.1, "sim_dt"),
    ],
)
def test_simulation_settings_rejects(sim_dt: object, control_dt: object, field: str) -> None:
    with pytest.raises(InvalidInputError, match=field):
        SimulationSettings(sim_dt, control_dt)  # type: ignore[arg-type]


def test_simulation_settings_frozen() -> None:
    s = SimulationSettings()
    with pytest.raises(AttributeError):
        s.sim_dt = 0.5  # type: ignore[misc]


def test_clip_control_rejects_bad_input() -> None:
    with pytest.raises(InvalidInputError, match=r"u_max: must have entries > 0, got min 0\.0"):
        clip_control(np.zeros(2), [1.0, 0.0])
    with pytest.raises(InvalidInputError, match=r"u: must have shape \(n,\) or \(N, n\)"):
        clip_control(np.zeros((1, 1, 2)), [1.0, 1.0])
    with pytest.raises(InvalidInputError, match="u: must be finite"):
        clip_control([np.nan, 0.0], [1.0, 1.0])


def test_clip_control() -> None:
    u_max = np.array([1.0, 2.0])
    np.testing.assert_array_equal(clip_control([3.0, -3.0], u_max), [1.0, -2.0])
    np.testing.assert_array_equal(clip_control([[0.5, 5.0]], u_max), [[0.5, 2.0]])
    np.testing.assert_array_equal(clip_control([3.0, -3.0], 1.5), [1.5, -1.5])


# ----------------------------------------------------------------------------------- LQR


def test_lqr_gain_value_and_dare() -> None:
    K = lqr_gain(1 / 30, n=3)
    assert K.shape == (3, 3)
    np.testing.assert_allclose(K, 0.98347 * np.eye(3), atol=1e-5)
    # Independent check: closed form from the scalar DARE p² dt² = q (r + dt² p).
    dt, qw, rw = 1 / 30, 2.0, 0.5
    p = (qw * dt**2 + np.sqrt(qw**2 * dt**4 + 4 * dt**2 * qw * rw)) / (2 * dt**2)
    k = dt * p / (rw + dt**2 * p)
    np.testing.assert_allclose(lqr_gain(dt, qw, rw, 2), k * np.eye(2), rtol=1e-10)
    # And the matrix formula with SciPy's DARE.
    P = scipy.linalg.solve_discrete_are(np.eye(2), dt * np.eye(2), qw * np.eye(2), rw * np.eye(2))
    K_dare = np.linalg.solve(rw * np.eye(2) + dt**2 * P, dt * P)
    np.testing.assert_allclose(k * np.eye(2), K_dare, rtol=1e-10)


def test_lqr_controller_command_and_batch() -> None:
    ctrl = LqrController(u_max=[1.0, 0.5])
    u = ctrl.command([0.0, 0.0], [0.1, -10.0])
    np.testing.assert_allclose(u, [0.098347, -0.5], atol=1e-6)
    Q = np.random.default_rng(1).uniform(-2, 2, size=(5, 2))
    goal = np.array([0.3, -0.1])
    U = ctrl.command_batch(Q, goal)
    np.testing.assert_allclose(U, np.stack([ctrl.command(q, goal) for q in Q]), atol=1e-15)
    U2 = ctrl.command_batch(Q, np.tile(goal, (5, 1)))
    np.testing.assert_allclose(U2, U, atol=1e-15)
    with pytest.raises(InvalidInputError, match="q_goal"):
        ctrl.command([0.0, 0.0], [0.0])
    with pytest.raises(InvalidInputError, match="u_max"):
        LqrController(u_max=[1.0, -1.0])


def test_lqr_is_a_controller() -> None:
    ctrl = LqrController(u_max=[1.0, 1.0])
    assert isinstance(ctrl, Controller)
    step = ctrl.step(np.zeros(2), None, np.ones(2), 0.0)
    assert isinstance(step, ControlStep)
    assert np.isnan(step.h) and step.slack == 0.0 and step.active is False
    np.testing.assert_array_equal(step.u, step.u_nominal)


# ------------------------------------------------------------------------- QP reference


def _objective(u: np.ndarray, r: float, u_nom: np.ndarray, p: float) -> float:
    return float(np.sum((u - u_nom) ** 2) + p * r)


def _brute_force_qp(
    u_nom: np.ndarray, a: np.ndarray, b: float, u_max: np.ndarray, p: float
) -> float:
    """Optimal objective by enumerating active sets (exact for this convex QP).

    For every assignment of each u_i to {lower bound, upper bound, free} and of the linear
    constraint to {ignored with r = 0, tight with r = 0, tight with r = a·u + b}, solve the
    equality-constrained problem in closed form; the optimum is the best primal-feasible
    candidate (the true active set is among them and every feasible point is no better).
    """
    n = u_nom.size
    best = np.inf
    for status in itertools.product((-1, 0, 1), repeat=n):
        s = np.array(status)
        fixed = s != 0
        free = ~fixed
        base = np.where(fixed, s * u_max, u_nom)
        candidates = [(base, 0.0)]  # linear constraint ignored
        af = a[free]
        if np.any(af != 0):
            # tight with r = 0: project free part onto a·u + b = 0
            resid = a @ base + b
            u = base.copy()
            u[free] -= resid / (af @ af) * af
            candidates.append((u, 0.0))
        # r = a·u + b > 0: free part minimises ‖u - u_nom‖² + p a·u
        u = base.copy()
        u[free] = u_nom[free] - 0.5 * p * af
        candidates.append((u, float(a @ u + b)))
        for u, r in candidates:
            tol = 1e-9 * (1 + np.abs(u).max())
            if (
                np.all(np.abs(u) <= u_max + tol)
                and r >= -tol
                and a @ u + b <= r + 1e-9 * (1 + abs(b))
            ):
                best = min(best, _objective(u, max(r, 0.0), u_nom, p))
    return best


def _random_instance(
    rng: np.random.Generator, n: int, kind: str
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, float]:
    u_max = rng.uniform(0.2, 2.0, n)
    u_nom = rng.uniform(-1.5, 1.5, n) * u_max  # sometimes outside the box
    if rng.random() < 0.3:
        i = rng.integers(n)
        u_nom[i] = rng.choice([-1.0, 1.0]) * u_max[i]  # exactly on the box: breakpoint at λ = 0
    a = rng.normal(size=n)
    if rng.random() < 0.3:
        a[rng.integers(n)] = 0.0  # a component the constraint ignores
    p = float(rng.choice([1.0, 10.0, 5000.0]))
    reach = float(np.abs(a) @ u_max)  # |a·u| <= reach over the box
    if kind == "inactive":
        b = -float(a @ np.clip(u_nom, -u_max, u_max)) - rng.uniform(0.01, 1.0)
    elif kind == "active":
        b = rng.uniform(-0.9, 0.9) * reach
    elif kind == "infeasible":
        b = reach + rng.uniform(0.1, 5.0)  # no u satisfies a·u + b <= 0
    else:  # "zero": constraint independent of u
        a = np.zeros(n)
        b = float(rng.uniform(-1, 1))
    return u_nom, a, float(b), u_max, p


def _check_solution(sol, u_nom, a, b, u_max, p) -> None:  # type: ignore[no-untyped-def]
    tol = 1e-9
    assert sol.u.shape == u_nom.shape
    assert np.all(np.abs(sol.u) <= u_max + tol)
    assert sol.slack >= 0.0
    assert a @ sol.u + b <= sol.slack + tol * (1 + abs(b))
    assert 0.0 <= sol.multiplier <= p
    assert sol.active == (sol.multiplier > 0)


@pytest.mark.parametrize("kind", ["inactive", "active", "infeasible", "zero"])
def test_exact_qp_matches_brute_force(kind: str) -> None:
    rng = np.random.default_rng({"inactive": 0, "active": 1, "infeasible": 2, "zero": 3}[kind])
    outcomes = set()
    for _ in range(60):
        n = int(rng.integers(1, 5))
        u_nom, a, b, u_max, p = _random_instance(rng, n, kind)
        sol = solve_cbf_qp(u_nom, a, b, u_max, p)
        _check_solution(sol, u_nom, a, b, u_max, p)
        ours = _objective(sol.u, sol.slack, u_nom, p)
        ref = _brute_force_qp(u_nom, a, b, u_max, p)
        assert ours == pytest.approx(ref, rel=1e-6, abs=1e-9)
        saturated = bool(np.any(np.abs(np.abs(sol.u) - u_max) < 1e-12))
        outcomes.add(("slack" if sol.slack > 0 else "exact", sol.active, saturated))
    # Each regime must actually have been exercised.
    if kind == "inactive":
        assert all(not active for _, active, _ in outcomes)
    elif kind == "active":
        assert ("exact", True, True) in outcomes and ("exact", True, False) in outcomes
    else:
        assert any(tag == "slack" for tag, _, _ in outcomes)


def test_exact_qp_matches_slsqp_n7() -> None:
    rng = np.random.default_rng(7)
    n = 7
    kinds = ["active", "infeasible", "active", "inactive", "zero"]
    for i in range(20):
        u_nom, a, b, u_max, p = _random_instance(rng, n, kinds[i % len(kinds)])
        sol = solve_cbf_qp(u_nom, a, b, u_max, p)
        _check_solution(sol, u_nom, a, b, u_max, p)
        # Optimise over (u, s = p r): scaling the slack keeps SLSQP well conditioned at p = 5000.
        x0 = np.append(np.clip(u_nom, -u_max, u_max), p * max(0.0, b + np.abs(a) @ u_max))
        res = scipy.optimize.minimize(
            lambda x: np.sum((x[:n] - u_nom) ** 2) + x[n],  # noqa: B023
            x0,
            jac=lambda x: np.append(2 * (x[:n] - u_nom), 1.0),  # noqa: B023
            method="SLSQP",
            bounds=[(-m, m) for m in u_max] + [(0.0, None)],
            constraints=[
                {"type": "ineq", "fun": lambda x: x[n] / p - a @ x[:n] - b},  # noqa: B023
            ],
            options={"ftol": 1e-10, "maxiter": 500},
        )
        assert res.success, res.message
        ours = _objective(sol.u, sol.slack, u_nom, p)
        assert ours == pytest.approx(res.fun, rel=1e-6, abs=1e-8)


def test_exact_qp_edge_cases() -> None:
    u_max = np.ones(3)
    # a = 0 with b > 0: nothing to do but pay the slack.
    sol = solve_cbf_qp(np.array([2.0, 0.0, -0.5]), np.zeros(3), 0.3, u_max, 10.0)
    np.testing.assert_array_equal(sol.u, [1.0, 0.0, -0.5])
    assert sol.slack == pytest.approx(0.3) and sol.multiplier == 10.0
    # a = 0 with b <= 0: inactive.
    sol = solve_cbf_qp(np.zeros(3), np.zeros(3), -0.3, u_max, 10.0)
    assert not sol.active and sol.slack == 0.0
    # Unsaturated interior solution is the plain projection onto the half-space.
    a = np.array([1.0, 0.0, 0.0])
    sol = solve_cbf_qp(np.array([0.5, 0.2, 0.0]), a, -0.1, u_max, 5000.0)
    np.testing.assert_allclose(sol.u, [0.1, 0.2, 0.0], atol=1e-15)
    assert sol.multiplier == pytest.approx(0.8)
    # Scalar u_max and list inputs go through the full checks and still work.
    sol2 = solve_cbf_qp([0.5, 0.2, 0.0], [1.0, 0.0, 0.0], -0.1, 1, 5000)
    np.testing.assert_allclose(sol2.u, sol.u, atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"u_nom": [np.nan, 0.0]}, "u_nom"),
        ({"a": [1.0]}, "a"),
        ({"a": [np.inf, 0.0]}, "a"),
        ({"b": float("nan")}, "b"),
        ({"u_max": [1.0, 0.0]}, "u_max"),
        ({"u_max": [1.0, np.inf]}, "u_max"),
        ({"penalty": 0.0}, "penalty"),
        ({"u_nom": []}, "u_nom"),
    ],
)
def test_qp_rejects_bad_input(kwargs: dict, field: str) -> None:
    args = {"u_nom": [0.0, 0.0], "a": [1.0, 0.0], "b": 0.1, "u_max": [1.0, 1.0], "penalty": 1.0}
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=field):
        solve_cbf_qp(**args)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 8),
    seed=st.integers(0, 2**32 - 1),
    b=st.floats(-20, 20),
    p=st.floats(0.01, 1e4),
)
def test_qp_kkt_property(n: int, seed: int, b: float, p: float) -> None:
    """KKT conditions certify optimality: u = clip(u_nom - λa/2) with λ fitting the case."""
    rng = np.random.default_rng(seed)
    u_max = rng.uniform(0.1, 3.0, n)
    u_nom = rng.uniform(-4, 4, n)
    a = rng.normal(size=n) * rng.choice([0.0, 1.0, 10.0])
    sol = solve_cbf_qp(u_nom, a, b, u_max, p)
    _check_solution(sol, u_nom, a, b, u_max, p)
    lam = sol.multiplier
    np.testing.assert_allclose(sol.u, np.clip(u_nom - 0.5 * lam * a, -u_max, u_max), atol=1e-9)
    g = a @ sol.u + b
    scale = 1e-9 * (1 + abs(b) + np.abs(a) @ u_max)
    if lam == 0.0:
        assert g <= scale and sol.slack == 0.0
    elif lam == p:
        assert sol.slack == pytest.approx(max(g, 0.0), abs=scale)
    else:
        assert abs(g) <= scale and sol.slack == 0.0


def test_batch_equals_scalar() -> None:
    rng = np.random.default_rng(11)
    n, N = 7, 400
    kinds = ["inactive", "active", "infeasible", "zero"]
    inst = [_random_instance(rng, n, kinds[i % 4]) for i in range(N)]
    p = 50.0  # one penalty for the batch
    U = np.stack([x[0] for x in inst])
    A = np.stack([x[1] for x in inst])
    b = np.array([x[2] for x in inst])
    u_max = inst[0][3]
    batch = solve_cbf_qp_batch(U, A, b, u_max, p)
    assert batch.u.shape == (N, n) and batch.slack.shape == (N,)
    for k in range(N):
        s = solve_cbf_qp(U[k], A[k], float(b[k]), u_max, p)
        np.testing.assert_allclose(batch.u[k], s.u, atol=1e-10)
        assert batch.slack[k] == pytest.approx(s.slack, abs=1e-10)
        assert batch.multiplier[k] == pytest.approx(s.multiplier, rel=1e-9, abs=1e-9)
        assert bool(batch.active[k]) == s.active
    assert len(set(batch.active.tolist())) == 2 and np.any(batch.slack > 0)
    with pytest.raises(InvalidInputError, match="b"):
        solve_cbf_qp_batch(U, A, b[:-1], u_max, p)


# ------------------------------------------------------------------------- barrier/filter


def test_sphere_barrier_value_and_grad() -> None:
    bar = SphereBarrier(center=[1.0, 0.0], radius=0.5, margin=0.1)
    assert isinstance(bar, Barrier)
    h, g = bar.value_and_grad(np.array([3.0, 0.0]), None)
    assert h == pytest.approx(0.1 - 1.5) and h < 0
    np.testing.assert_allclose(g, [-1.0, 0.0])
    # Gradient against central finite differences.
    q = np.array([0.2, 0.7])
    _, g = bar.value_and_grad(q, None)
    eps = 1e-6
    fd = [
        (bar.value_and_grad(q + e, None)[0] - bar.value_and_grad(q - e, None)[0]) / (2 * eps)
        for e in np.eye(2) * eps
    ]
    np.testing.assert_allclose(g, fd, atol=1e-8)
    assert barrier_lie_f(bar, q, None, 0.0) == 0.0
    with pytest.raises(InvalidInputError, match="radius"):
        SphereBarrier([0.0], -1.0)


class _DuckBarrier:
    """A barrier known only through the protocol (no lie_f), like a learned one would be."""

    def __init__(self) -> None:
        self.inner = SphereBarrier([0.0, 0.0], 0.5, 0.1)

    def value_and_grad(self, q, obs):  # type: ignore[no-untyped-def]
        return self.inner.value_and_grad(q, obs)


def test_filter_enforces_cbf_condition() -> None:
    rng = np.random.default_rng(5)
    nominal = LqrController(u_max=[1.0, 1.0])
    for barrier in (SphereBarrier([0.0, 0.0], 0.5, 0.1), _DuckBarrier()):
        filt = CbfQpFilter(barrier, nominal, CbfQpSettings(alpha=0.1, penalty=5000.0))
        assert isinstance(filt, Controller)
        seen_active = False
        for _ in range(200):
            q = rng.uniform(-2, 2, 2)
            goal = rng.uniform(-2, 2, 2)
            step = filt.step(q, None, goal)
            h, a = barrier.value_and_grad(q, None)
            assert step.h == h
            assert a @ step.u + 0.1 * h <= step.slack + 1e-12
            assert np.all(np.abs(step.u) <= 1.0)
            assert set(step.timings) >= {"barrier", "qp"}
            seen_active |= step.active
            if not step.active:
                np.testing.assert_array_equal(step.u, step.u_nominal)
        assert seen_active


def test_filter_rejects_bad_barrier_output() -> None:
    class Bad:
        def value_and_grad(self, q, obs):  # type: ignore[no-untyped-def]
            return 0.0, np.zeros(3)

    filt = CbfQpFilter(Bad(), LqrController([1.0, 1.0]))
    with pytest.raises(CbfincError, match="gradient"):
        filt.step(np.zeros(2), None, np.ones(2))
    with pytest.raises(InvalidInputError, match="alpha"):
        CbfQpSettings(alpha=0.0)


def _rollout(controller: Controller, q0: np.ndarray, goal: np.ndarray, seconds: float):  # type: ignore[no-untyped-def]
    sim = SimulationSettings()
    rollout = ZohRollout(q0, sim, round(seconds / sim.sim_dt))
    while not rollout.done:
        k = rollout.steps
        rollout.hold(controller.step(rollout.state, None, goal, float(rollout.times[k])).u)
    return rollout.states


def test_closed_loop_point_robot_avoids_sphere() -> None:
    center, radius, margin = np.array([0.0, 0.0]), 0.5, 0.05
    barrier = SphereBarrier(center, radius, margin)
    nominal = LqrController(u_max=[1.0, 1.0])
    q0, goal = np.array([-2.0, 0.1]), np.array([2.0, 0.0])

    dist_nominal = np.linalg.norm(_rollout(nominal, q0, goal, 6.0) - center, axis=1)
    assert dist_nominal.min() < radius  # the nominal alone drives through the sphere

    # α = 0.1 (the planning default) approaches the sphere very cautiously; α = 1 gets around it
    # within the horizon. Both must stay outside at every simulation step, not just at control
    # steps.
    for alpha, seconds in ((0.1, 6.0), (1.0, 12.0)):
        filt = CbfQpFilter(barrier, nominal, CbfQpSettings(alpha=alpha))
        states = _rollout(filt, q0, goal, seconds)
        dist = np.linalg.norm(states - center, axis=1)
        assert dist.min() > radius  # never enters
        assert dist.min() > radius + margin - 1e-3  # and keeps the margin up to ZOH error
    assert np.linalg.norm(states[-1] - goal) < 0.05  # slides around and still reaches the goal



def test_lqr_scale_saturation_keeps_the_direction():
    """saturation="scale": the command is the unsaturated LQR command shrunk by one factor, so
    it points at the goal; "clip" (the default, the authors') saturates each joint alone."""
    from cbfinc.control import LqrController

    u_max = np.array([1.0, 2.0, 0.5])
    scale = LqrController(u_max, saturation="scale")
    clip = LqrController(u_max)
    q, goal = np.zeros(3), np.array([4.0, 1.0, -0.2])
    u = scale.command(q, goal)
    raw = (goal - q) @ scale.gain.T
    assert np.max(np.abs(u) / u_max) == pytest.approx(1.0)
    np.testing.assert_allclose(u / np.linalg.norm(u), raw / np.linalg.norm(raw), rtol=1e-12)
    assert not np.allclose(clip.command(q, goal) / np.linalg.norm(clip.command(q, goal)),
                           raw / np.linalg.norm(raw))
    near = np.array([0.1, -0.1, 0.05])  # inside the box: both leave the command as it is
    np.testing.assert_allclose(scale.command(q, near), clip.command(q, near))
    np.testing.assert_allclose(scale.command_batch(np.zeros((2, 3)), np.stack([goal, near])),
                               np.stack([u, clip.command(q, near)]))
    with pytest.raises(InvalidInputError, match="saturation"):
        LqrController(u_max, saturation="tanh")
