"""The hand-crafted CBF baseline: link ellipsoids, exact scaling factors, gradients, the QP."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from cbfinc.compiled.ellipsoid_scaling import box_scaling, fit_ellipsoid, floor_scaling
from cbfinc.control import (
    Controller,
    HandCraftedCbf,
    HandCraftedCbfController,
    HcbfSettings,
    LqrController,
    hcbf_controller,
    solve_multi_cbf_qp,
)
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_ellipsoids import fit_link_ellipsoids
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.scene.box import Box
from cbfinc.scene.scene import Scene


@pytest.fixture(scope="module")
def panda(panda_robot):
    return panda_robot


@pytest.fixture(scope="module")
def hard():
    return shipped_problem_set("panda", "hard")


def _random_pair(rng, seed):
    L = rng.normal(size=(3, 3))
    A = (L @ L.T + 0.3 * np.eye(3)) * rng.uniform(5.0, 60.0)
    c = rng.normal(size=3) * 0.3
    R = Rotation.random(random_state=seed).as_matrix()
    b = rng.normal(size=3) * 0.2
    h = rng.uniform(0.02, 0.3, 3)
    return A, c, R, b, h


def _reference_alpha(A, c, R, b, h):
    """min over the box of sqrt((x − c)ᵀA(x − c)) by L-BFGS-B from several starts."""
    def f(y):
        d = b + R @ y - c
        return d @ A @ d

    starts = [np.zeros(3), *(np.array(s) * h * 0.9 for s in ((1, 1, 1), (-1, -1, -1)))]
    best = min(minimize(f, y0, bounds=list(zip(-h, h, strict=True)), method="L-BFGS-B",
                        options={"ftol": 1e-15, "gtol": 1e-13}).fun for y0 in starts)
    return np.sqrt(max(best, 0.0))


def test_box_scaling_matches_an_optimiser_separated_and_overlapping():
    rng = np.random.default_rng(3)
    x, w = np.empty(3), np.empty(3)
    n_in = n_out = 0
    for seed in range(60):
        A, c, R, b, h = _random_pair(rng, seed)
        a = box_scaling(A, c, R, b, h, x, w)
        assert a == pytest.approx(_reference_alpha(A, c, R, b, h), abs=1e-6)
        # x* lies in the box and attains α
        y = R.T @ (x - b)
        assert np.all(np.abs(y) <= h * (1 + 1e-9))
        assert np.sqrt((x - c) @ A @ (x - c)) == pytest.approx(a, abs=1e-9)
        n_in += a < 1.0
        n_out += a > 1.0
    assert n_in > 5 and n_out > 5  # both regimes exercised


def test_box_scaling_compiled_equals_interpreted():
    rng = np.random.default_rng(4)
    kernel = getattr(box_scaling, "py_func", box_scaling)
    for seed in range(20):
        A, c, R, b, h = _random_pair(rng, seed)
        x1, w1, x2, w2 = (np.empty(3) for _ in range(4))
        assert box_scaling(A, c, R, b, h, x1, w1) == kernel(A, c, R, b, h, x2, w2)
        assert np.array_equal(x1, x2) and np.array_equal(w1, w2)


def test_box_scaling_centre_inside_is_zero_and_axis_case_is_analytic():
    x, w = np.empty(3), np.empty(3)
    A = np.diag([1 / 0.2**2, 1 / 0.1**2, 1 / 0.05**2])  # semi-axes 0.2, 0.1, 0.05 m
    eye, h = np.eye(3), np.array([0.1, 0.1, 0.1])
    assert box_scaling(A, np.zeros(3), eye, np.zeros(3), h, x, w) == 0.0
    # box 0.5 m along +x: the gap is 0.4 m, the x semi-axis 0.2 m -> α = 2
    assert box_scaling(A, np.zeros(3), eye, np.array([0.5, 0, 0]), h, x, w) == pytest.approx(2)
    np.testing.assert_allclose(x, [0.4, 0, 0], atol=1e-12)


def test_floor_scaling_is_analytic():
    x, w = np.empty(3), np.empty(3)
    R = Rotation.from_euler("x", 0.7).as_matrix()
    A = R @ np.diag([25.0, 100.0, 400.0]) @ R.T
    c = np.array([0.1, -0.2, 0.3])
    a = floor_scaling(np.linalg.inv(A), c, x, w)
    # brute force: the smallest α with the scaled ellipsoid's lowest point at z = 0
    L = np.linalg.cholesky(np.linalg.inv(A))
    dirs = Rotation.random(20000, random_state=1).apply([0.0, 0.0, 1.0])
    lowest = c[2] + np.min(dirs @ L.T, axis=0)[2]
    assert a == pytest.approx(c[2] / (c[2] - lowest), rel=1e-3)
    assert x[2] == pytest.approx(0.0, abs=1e-15)
    assert floor_scaling(np.linalg.inv(A), np.array([0, 0, -0.1]), x, w) == 0.0


def test_fitted_ellipsoids_enclose_every_hull_vertex(panda):
    shapes = fit_link_ellipsoids(panda)
    # the paper's groups (FACTS.md, "Baselines"), from the Panda's profile
    assert [e.name for e in shapes] == ["link3", "link4", "link5", "link6", "link7", "hand"]
    assert shapes[-1].links == ("panda_hand", "panda_leftfinger", "panda_rightfinger")
    for e in shapes:
        pts = np.concatenate([b.points for b in panda.bodies if b.link in e.links])
        d = pts - e.center
        assert np.max(np.einsum("ij,jk,ik->i", d, e.A, d)) <= 1.0 + 1e-9
        # minimum volume: a tight fit is at most ~2x the hull (measured 1.58-1.87)
        assert 1.0 < e.volume / e.hull_volume < 2.0
    again = fit_link_ellipsoids(panda)
    assert all(np.array_equal(a.A, b.A) for a, b in zip(shapes, again, strict=True))


def test_fit_rejects_bad_groups(panda):
    with pytest.raises(InvalidInputError, match="groups"):
        fit_link_ellipsoids(panda, {"x": ("no_such_link",)})
    with pytest.raises(InvalidInputError, match="one joint"):
        fit_link_ellipsoids(panda, {"x": ("panda_link3", "panda_link4")})
    with pytest.raises(InvalidInputError, match="points"):
        fit_ellipsoid(np.zeros((3, 3)))


def test_gradient_matches_finite_differences(panda, hard):
    rng = np.random.default_rng(5)
    checked_close = 0
    for p in list(hard)[:3]:
        cbf = HandCraftedCbf(panda, p.scene)
        for _ in range(3):
            q = panda.sample_uniform(rng)
            ev = cbf.pairs(q)
            fd = np.zeros_like(ev.grad)
            eps = 1e-6
            for i in range(panda.n_dof):
                d = np.zeros(panda.n_dof)
                d[i] = eps
                hi = cbf.scalings.evaluate(q + d, p.scene, gradient=False).alpha
                lo = cbf.scalings.evaluate(q - d, p.scene, gradient=False).alpha
                fd[..., i] = (hi - lo) / (2 * eps)
            ok = np.isfinite(ev.alpha) & (ev.alpha > 1e-3)
            err = np.abs(ev.grad[ok] - fd[ok])
            assert np.all(err <= 1e-6 * (1 + np.abs(fd[ok]))), err.max()
            checked_close += int(np.sum(ok & (ev.alpha < 1.0)))
    assert checked_close > 0  # overlapping pairs were differentiated too


def test_moving_box_time_derivative(panda):
    box = Box([0.5, 0.0, 0.5], [0.1, 0.1, 0.1], velocity=[-0.2, 0.1, 0.05])
    cbf = HandCraftedCbf(panda, Scene((box,), floor=False))
    q = np.zeros(7)
    ev = cbf.pairs(q, None, 0.3)
    dt = 1e-6
    hi = cbf.pairs(q, None, 0.3 + dt).alpha[:, 0]
    lo = cbf.pairs(q, None, 0.3 - dt).alpha[:, 0]
    assert np.any(ev.dalpha_dt[:, 0] != 0)
    np.testing.assert_allclose(ev.dalpha_dt[:, 0], (hi - lo) / (2 * dt), atol=1e-6)
    assert np.all(np.isinf(ev.alpha[:, 1]))  # no floor in this scene


def test_barrier_protocol_is_the_worst_pair(panda, hard):
    p = hard[0]
    cbf = HandCraftedCbf(panda, p.scene)
    h, g = cbf.value_and_grad(p.start, None)
    ev = cbf.pairs(p.start)
    assert h == pytest.approx(1.0 - ev.alpha.min())
    assert g.shape == (7,) and np.any(g != 0)
    with pytest.raises(InvalidInputError, match="obs"):
        cbf.value_and_grad(p.start, "scene")


def test_multi_qp_is_optimal_against_slsqp():
    rng = np.random.default_rng(6)
    n, m, p = 7, 10, 5000.0
    u_max = np.full(n, 2.0)
    for _ in range(10):
        u_nom = rng.uniform(-2, 2, n)
        G, b = rng.normal(size=(m, n)), rng.normal(size=m) * 2
        u, r = solve_multi_cbf_qp(u_nom, G, b, u_max, p)

        def cost(v, u_nom=u_nom, G=G, b=b):
            return np.sum((v - u_nom) ** 2) + p * np.sum(np.maximum(0.0, b - G @ v))

        z0 = np.concatenate([np.zeros(n), np.maximum(0.0, b)])
        ref = minimize(lambda z, u_nom=u_nom: np.sum((z[:n] - u_nom) ** 2) + p * z[n:].sum(),
                       z0, method="SLSQP", bounds=[(-2, 2)] * n + [(0, None)] * m,
                       constraints=[{"type": "ineq",
                                     "fun": lambda z, G=G, b=b: G @ z[:n] + z[n:] - b}],
                       options={"ftol": 1e-12, "maxiter": 500})
        assert np.all(np.abs(u) <= u_max)
        np.testing.assert_allclose(r, np.maximum(0.0, b - G @ u), atol=1e-12)
        assert cost(u) <= cost(np.clip(ref.x[:n], -2, 2)) + 1e-6 * cost(u)


def test_controller_keeps_constraints_and_pair_selection_is_exact(panda, hard):
    p = hard[2]
    ctrl = hcbf_controller(panda, p.scene, LqrController(panda.u_max))
    assert isinstance(ctrl, Controller)
    full = HandCraftedCbfController(ctrl.barrier, ctrl.nominal,
                                    HcbfSettings(alpha_enter=1e6))
    s = ctrl.settings
    q = p.start.copy()
    for _ in range(60):
        st = ctrl.step(q, None, p.goal)
        st_full = full.step(q, None, p.goal)
        np.testing.assert_allclose(st.u, st_full.u, atol=1e-7)
        ev = ctrl.barrier.pairs(q)
        ok = np.isfinite(ev.alpha)
        lhs = ev.grad[ok] @ st.u
        rhs = -s.gamma * (ev.alpha[ok] - s.margin)
        assert np.all(lhs >= rhs - st.slack - 1e-7)
        assert st.h == pytest.approx(1 - ev.alpha.min())
        q = q + st.u / 30.0
    assert ctrl.last is not None and ctrl.last.n_pairs <= full.last.n_pairs


def test_controller_uses_slack_when_already_inside(panda):
    # an ellipsoid overlapping a box cannot reach α >= 1.03 in one step: the QP needs slack
    q = np.zeros(7)
    hand = fit_link_ellipsoids(panda)[5]
    H = panda.joint_poses(q)[hand.joint]
    box = Box(H[:3, :3] @ hand.center + H[:3, 3], [0.05, 0.05, 0.05])
    ctrl = hcbf_controller(panda, Scene((box,), floor=True), LqrController(panda.u_max))
    st = ctrl.step(q, None, np.full(7, 0.1))
    assert st.slack > 0 and st.h == pytest.approx(1.0)  # centre inside: α = 0
    assert ctrl.last.alpha_min == 0.0


def test_settings_reject_bad_values():
    with pytest.raises(InvalidInputError, match="gamma"):
        HcbfSettings(gamma=-1)
    with pytest.raises(InvalidInputError, match="alpha_enter"):
        HcbfSettings(alpha_enter=1.0)
