"""oCBF-INF network: torch PointNet vs its NumPy copy, masks, invariances, exact Lie derivative.

The Lie-derivative tests run the barrier on the real robots' full observation (pinocchio link
frames, world points fixed, the floor point sliding), so the composite h(q) = net(q, observe(q))
can be differentiated by finite differences, in q and, for moving boxes, in t.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf
from cbfinc.cbf.pointcloud_barrier import FD_STEP, PointCloudCbfBarrier
from cbfinc.cbf.pointnet import AUTHORS_SIZES, PointCloudCbfNet, pullback
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.link_frames import LinkCloudSettings
from cbfinc.geometry.point_cloud import FullCloudObservation
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene

torch.set_num_threads(1)

SMALL = {"point_hidden": (16, 24), "link_hidden": (12, 8), "combine_hidden": (16, 6),
         "head_hidden": (10, 10)}


def make_net(n: int, L: int, seed: int = 0, sizes: dict | None = None) -> PointCloudCbfNet:
    """A float64 net whose parameters are all perturbed (so biases and empty_feature matter)."""
    rng = np.random.default_rng(seed)
    net = PointCloudCbfNet(n, L, **(sizes or SMALL), q_lower=-rng.uniform(1, 3, n),
                           q_upper=rng.uniform(0.5, 3, n), seed=seed).double()
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen, dtype=p.dtype))
    return net


def numpy_of(net: PointCloudCbfNet, dtype: str = "float64") -> NumpyPointCloudCbf:
    return NumpyPointCloudCbf({k: v.detach().numpy() for k, v in net.state_dict().items()},
                              dtype=dtype)


def torch_grads(net, q, local, mask=None):
    h, dq, dl = net.value_and_grads(
        torch.tensor(q[None]), torch.tensor(local[None]),
        None if mask is None else torch.tensor(mask[None]))
    return h.item(), dq.numpy()[0], dl.numpy()[0]


def random_local(rng, L, K):
    pts = rng.uniform(-1, 1, (L, K, 3))
    nrm = rng.standard_normal((L, K, 3))
    return np.concatenate((pts, nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)), axis=-1)


def rel_err(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(1.0, np.max(np.abs(b)))


# ============================================================================ torch vs NumPy
@pytest.mark.parametrize(("n", "L", "sizes"), [
    (7, 7, None), (4, 4, None), (3, 2, {**SMALL, "point_hidden": (9,), "link_hidden": (5,)}),
])
def test_numpy_equals_torch_float64(n, L, sizes) -> None:
    net = make_net(n, L, seed=n, sizes=sizes)
    model = numpy_of(net)
    rng = np.random.default_rng(1)
    for _ in range(3):
        q, local = rng.uniform(-2, 2, n), random_local(rng, L, 20)
        mask = rng.random((L, 20)) > 0.4
        for m in (None, mask):
            h, dq, dl = model.value_and_grads(q, local, m)
            ht, dqt, dlt = torch_grads(net, q, local, m)
            assert abs(h - ht) <= 1e-9 * max(1.0, abs(ht))
            assert rel_err(dq, dqt) <= 1e-9
            assert rel_err(dl, dlt) <= 1e-9
            assert np.count_nonzero(np.abs(dl).sum(-1)) > 0  # gradients do reach points


def test_value_batch_and_float32_match() -> None:
    net = make_net(4, 4, seed=3)
    model, model32 = numpy_of(net), numpy_of(net, "float32")
    rng = np.random.default_rng(2)
    Q = rng.uniform(-2, 2, (5, 4))
    local = np.stack([random_local(rng, 4, 16) for _ in range(5)])
    mask = rng.random((5, 4, 16)) > 0.3
    mask[2, 1] = False
    hb = model.value_batch(Q, local, mask)
    ht = net(torch.tensor(Q), torch.tensor(local), torch.tensor(mask)).detach().numpy()
    assert rel_err(hb, ht) <= 1e-9
    single = [model.value_and_grads(Q[i], local[i], mask[i])[0] for i in range(5)]
    assert rel_err(hb, single) <= 1e-12
    assert rel_err(model32.value_batch(Q, local, mask), hb) <= 1e-4
    _, dq32, dl32 = model32.value_and_grads(Q[0], local[0], mask[0])
    _, dq, dl = model.value_and_grads(Q[0], local[0], mask[0])
    assert rel_err(dq32, dq) <= 1e-4 and rel_err(dl32, dl) <= 1e-4
    assert model32.dtype == "float32" and model.sizes["point"] == SMALL["point_hidden"]


# ============================================================================ masks, invariances
def test_masked_points_have_no_effect() -> None:
    net = make_net(4, 4, seed=5)
    model = numpy_of(net)
    rng = np.random.default_rng(3)
    q, local = rng.uniform(-1, 1, 4), random_local(rng, 4, 24)
    mask = np.ones((4, 24), dtype=bool)
    mask[:, 16:] = False
    ref = model.value_and_grads(q, local[:, :16])
    for scale in (1e-3, 1e3):  # masked garbage, tiny or huge, changes nothing
        garbage = local.copy()
        garbage[:, 16:] = scale * rng.standard_normal((4, 8, 6))
        h, dq, dl = model.value_and_grads(q, garbage, mask)
        assert h == pytest.approx(ref[0], rel=1e-12)
        assert rel_err(dq, ref[1]) <= 1e-12 and rel_err(dl[:, :16], ref[2]) <= 1e-12
        assert not dl[:, 16:].any()
    unmasked = local.copy()
    unmasked[:, 16:] *= 1e3  # the same garbage unmasked does change h: the test can fail
    assert model.value_and_grads(q, unmasked)[0] != pytest.approx(ref[0], rel=1e-6)


def test_fully_masked_link_uses_the_empty_feature() -> None:
    net = make_net(4, 4, seed=6)
    model = numpy_of(net)
    rng = np.random.default_rng(4)
    q, local = rng.uniform(-1, 1, 4), random_local(rng, 4, 12)
    mask = np.ones((4, 12), dtype=bool)
    mask[2] = False  # link 2 sees nothing
    h, dq, dl = model.value_and_grads(q, local, mask)
    assert np.isfinite(h) and np.isfinite(dq).all() and not dl[2].any()
    other = local.copy()
    other[2] = random_local(rng, 1, 12)[0]
    assert model.value_and_grads(q, other, mask)[0] == h
    ht, dqt, dlt = torch_grads(net, q, local, mask)
    assert ht == pytest.approx(h, rel=1e-12) and rel_err(dq, dqt) <= 1e-9 and not dlt[2].any()
    # the value is the one with link 2's pooled feature set to empty_feature
    sd = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    sd["empty_feature"] += 1.0
    assert NumpyPointCloudCbf(sd).value_and_grads(q, local, mask)[0] != pytest.approx(h)
    everything = np.zeros((4, 12), dtype=bool)
    assert np.isfinite(model.value_and_grads(q, local, everything)[0])


def test_training_through_masks_and_the_pullback_is_finite() -> None:
    """Double backward (loss on dh/dq) through padding and empty links: no inf·0 = nan."""
    net = PointCloudCbfNet(4, 4, seed=0)
    gen = torch.Generator().manual_seed(0)
    q, local = torch.randn(8, 4, generator=gen), torch.randn(8, 4, 16, 6, generator=gen)
    jac = torch.randn(8, 4, 6, 4, generator=gen)
    mask = torch.rand(8, 4, 16, generator=gen) > 0.5
    mask[0, 1] = False
    mask[3] = False  # a sample that sees nothing at all
    h, dq, dl = net.value_and_grads(q, local, mask, create_graph=True)
    lie = dq + pullback(local, dl, jac, floor_slot=True)
    (h.relu() + (lie.abs().sum(1) + h).relu()).mean().backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters())
    assert net.empty_feature.grad.abs().sum() > 0  # "nothing seen" is learned from such data


def test_permutation_invariance_within_a_link() -> None:
    model = numpy_of(make_net(7, 7, seed=7))
    rng = np.random.default_rng(5)
    q, local = rng.uniform(-1, 1, 7), random_local(rng, 7, 30)
    perm = np.stack([rng.permutation(30) for _ in range(7)])
    h, dq, dl = model.value_and_grads(q, local)
    permuted = np.take_along_axis(local, perm[..., None], axis=1)
    hp, dqp, dlp = model.value_and_grads(q, permuted)
    assert hp == pytest.approx(h, rel=1e-12) and rel_err(dqp, dq) <= 1e-12
    assert rel_err(dlp, np.take_along_axis(dl, perm[..., None], axis=1)) <= 1e-12
    # swapping whole links is not a symmetry (one-hot index + concatenation)
    assert model.value_and_grads(q, local[::-1])[0] != pytest.approx(h, rel=1e-6)


# ============================================================================ Lie derivative
def _scene() -> Scene:
    """Three boxes around both arms' workspaces and the floor."""
    return Scene((Box(np.array([0.35, 0.0, 0.25]), np.array([0.05, 0.08, 0.1])),
                  Box(np.array([0.0, 0.4, 0.5]), np.array([0.1, 0.05, 0.05])),
                  Box(np.array([-0.3, -0.3, 0.3]), np.array([0.05, 0.05, 0.2]),
                      velocity=np.array([0.03, -0.01, 0.02]))))


def _observation(robot, scene=None):
    # "all" slots: no selection can switch between the configurations of a finite difference
    return FullCloudObservation(robot, scene or _scene(), n_points=40, seed=3,
                                link_settings=LinkCloudSettings(selection="all"))


@pytest.mark.parametrize("robot_name", ["magician", "panda"])
def test_exact_lie_derivative_matches_central_differences(robot_name, request) -> None:
    """dh/dq of the barrier = d/dq of net(q, observe(q)) through the real link frames, the
    sliding floor point included; torch's pullback equals the NumPy one."""
    robot = request.getfixturevalue(f"{robot_name}_robot")
    n, L = robot.n_dof, robot.model.njoints - 1
    obs, model = _observation(robot), numpy_of(make_net(n, L, seed=10 + n))
    barrier = PointCloudCbfBarrier(model)

    def h_of(q):
        return model.value_and_grads(q, obs.observe(q).features)[0]

    # The composite is piecewise smooth (LeakyReLU kinks, max-pool switches). With a step of
    # 1e-6 rad a kink lies inside [q − δ, q + δ] with probability ~1e-4 per configuration; the
    # seeds are fixed, so this is deterministic.
    step, rng = 1e-6, np.random.default_rng(n)
    for _ in range(3):
        q = robot.sample_uniform(rng)
        clouds = obs.observe(q)
        h, total = barrier.value_and_grad(q, clouds)
        fd = np.array([(h_of(q + step * e) - h_of(q - step * e)) / (2 * step)
                       for e in np.eye(n)])
        assert rel_err(total, fd) <= 1e-6
        _, dq, dl = model.value_and_grads(q, clouds.features)
        assert rel_err(total, dq) > 1e-3  # the observation's share is not negligible
        t_pull = pullback(torch.tensor(clouds.features[None]), torch.tensor(dl[None]),
                          torch.tensor(clouds.jacobians[None]), clouds.floor_slot)
        assert rel_err(dq + t_pull.numpy()[0], total) <= 1e-12


def test_numeric_mode_is_one_sided_and_first_order(magician_robot) -> None:
    robot = magician_robot
    obs, model = _observation(robot), numpy_of(make_net(4, 4, seed=21))
    q = robot.sample_uniform(np.random.default_rng(6))
    clouds = obs.observe(q)
    h, exact = PointCloudCbfBarrier(model).value_and_grad(q, clouds)
    errors = []
    for step in (1e-3, 1e-4, 1e-5):
        numeric = PointCloudCbfBarrier(model, lie_mode="numeric", links=obs.links, fd_step=step)
        hn, grad = numeric.value_and_grad(q, clouds)
        assert hn == pytest.approx(h, rel=1e-12)
        errors.append(np.max(np.abs(grad - exact)))
    # forward difference: error ≈ δ/2 · |h''|, so about 10× smaller per decade of δ
    assert errors[0] > 3 * errors[1] > 9 * errors[2]
    assert errors[2] <= 1e-3 * max(1.0, np.max(np.abs(exact)))
    # the default δ is the paper's 1/60 rad, and the difference is divided by δ (not 2δ)
    _, default = PointCloudCbfBarrier(model, lie_mode="numeric",
                                      links=obs.links).value_and_grad(q, clouds)
    manual = [(h_of_q - h) / FD_STEP for h_of_q in
              (model.value_and_grads(q + FD_STEP * e, obs.observe(q + FD_STEP * e).features)[0]
               for e in np.eye(4))]
    assert FD_STEP == 1.0 / 60.0 and rel_err(default, manual) <= 1e-6


def test_velocity_term_is_the_time_derivative_of_h(magician_robot) -> None:
    """lie_f = ∂h/∂t of h(q, observe(q, t)) for moving boxes; 0 when disabled or static."""
    robot = magician_robot
    obs, model = _observation(robot), numpy_of(make_net(4, 4, seed=22))
    barrier = PointCloudCbfBarrier(model, velocity_term=True)
    rng, step = np.random.default_rng(8), 1e-5
    for _ in range(3):
        q, t = robot.sample_uniform(rng), float(rng.uniform(0, 2))
        clouds = obs.observe(q, t)
        barrier.value_and_grad(q, clouds)
        drift = barrier.lie_f(q, clouds, t)
        fd = (model.value_and_grads(q, obs.observe(q, t + step).features)[0]
              - model.value_and_grads(q, obs.observe(q, t - step).features)[0]) / (2 * step)
        assert drift == pytest.approx(fd, rel=1e-5, abs=1e-9) and drift != 0.0
        # the cached gradient and a fresh evaluation agree
        fresh = PointCloudCbfBarrier(model, velocity_term=True)
        assert fresh.lie_f(q, clouds, t) == pytest.approx(drift, rel=1e-12)
    assert PointCloudCbfBarrier(model).lie_f(q, clouds, t) == 0.0  # off by default
    static = _observation(robot, Scene(_scene().boxes[:2]))
    assert barrier.lie_f(q, static.observe(q), 0.0) == 0.0


def test_velocity_term_is_estimated_when_the_cloud_has_no_velocities(magician_robot) -> None:
    """Without point velocities (a LiDAR) the drift comes from consecutive observations along
    the roll-out; on the full cloud, with its velocities hidden, it approaches the exact one."""
    robot = magician_robot
    obs, model = _observation(robot), numpy_of(make_net(4, 4, seed=23))
    exact = PointCloudCbfBarrier(model, velocity_term=True)
    rng = np.random.default_rng(9)
    q0, qdot = robot.sample_uniform(rng), rng.uniform(-0.3, 0.3, 4)

    def hidden(q, t):  # the cloud as a LiDAR would give it: no velocities
        lc = obs.observe(q, t)
        return dataclasses.replace(lc, cloud=dataclasses.replace(lc.cloud, velocities=None))

    for dt in (1e-3, 1e-5):
        estimated = PointCloudCbfBarrier(model, velocity_term=True)
        t0, t1 = 0.5, 0.5 + dt
        q1 = q0 + qdot * dt
        assert estimated.lie_f(q0, hidden(q0, t0), t0) == 0.0  # first step: no history
        est = estimated.lie_f(q1, hidden(q1, t1), t1)
        ref = exact.lie_f(q1, obs.observe(q1, t1), t1)
        assert est == pytest.approx(ref, rel=50 * dt / 1e-3 * 1e-2, abs=1e-7)
    # a new roll-out (time going back) restarts the history
    assert estimated.lie_f(q0, hidden(q0, 0.0), 0.0) == 0.0


# ============================================================================ init, validation
def test_seeded_init_is_deterministic() -> None:
    a, b = PointCloudCbfNet(7, 7, seed=3), PointCloudCbfNet(7, 7, seed=3)
    c = PointCloudCbfNet(7, 7, seed=4)
    state = torch.get_rng_state()
    PointCloudCbfNet(7, 7, seed=5)
    assert torch.equal(state, torch.get_rng_state())  # the global RNG is left alone
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not torch.equal(sa["point.0.weight"], sc["point.0.weight"])
    big = PointCloudCbfNet(7, 7, **AUTHORS_SIZES, seed=0)
    assert big.point[-1].out_features == 512 and big.combine[0].in_features == 7 * 64


def test_invalid_inputs_are_rejected() -> None:
    net = make_net(3, 2, seed=0)
    model = numpy_of(net)
    q, local = np.zeros(3), np.zeros((2, 5, 6))
    bad_calls = [
        lambda: model.value_and_grads(np.zeros(4), local),
        lambda: model.value_and_grads(q, np.zeros((3, 5, 6))),
        lambda: model.value_and_grads(q, np.zeros((2, 0, 6))),
        lambda: model.value_and_grads(q, local, np.ones((2, 5))),  # not bool
        lambda: model.value_and_grads(q, np.full((2, 5, 6), np.nan)),
        lambda: model.value_batch(np.zeros((2, 3)), np.zeros((3, 2, 5, 6))),
        lambda: net(torch.zeros(1, 3), torch.zeros(1, 2, 5, 5)),
        lambda: net(torch.zeros(1, 3), torch.zeros(1, 2, 5, 6), torch.ones(1, 2, 5)),
        lambda: PointCloudCbfNet(3, 0),
        lambda: PointCloudCbfNet(3, 2, point_hidden=()),
        lambda: PointCloudCbfNet(3, 2, negative_slope=0.0),
        lambda: NumpyPointCloudCbf({**net.state_dict(), "extra": np.zeros(1)}),
        lambda: NumpyPointCloudCbf({k: v for k, v in net.state_dict().items()
                                    if k != "empty_feature"}),
        lambda: NumpyPointCloudCbf(net.state_dict(), dtype="float16"),
    ]
    for call in bad_calls:
        with pytest.raises(InvalidInputError):
            call()


def test_numpy_module_imports_without_torch() -> None:
    code = ("import sys; sys.modules['torch'] = None\n"
            "from cbfinc.cbf import NumpyPointCloudCbf\n"
            "from cbfinc.cbf.pointcloud_barrier import PointCloudCbfBarrier\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "ok"


# ============================================================================ as a barrier
def test_barrier_in_the_cbf_qp_filter(magician_robot) -> None:
    from cbfinc.control import CbfQpFilter, CbfQpSettings, LqrController

    robot = magician_robot
    obs, model = _observation(robot), numpy_of(make_net(4, 4, seed=31), "float32")
    q = robot.sample_uniform(np.random.default_rng(7))
    clouds = obs.observe(q)
    exact = PointCloudCbfBarrier(model, velocity_term=True)
    h, grad = exact.value_and_grad(q, clouds)
    h_ref, dq, dl = model.value_and_grads(q, clouds.features)
    assert h == h_ref and np.array_equal(grad, dq + clouds.pullback(dl))
    settings = CbfQpSettings(alpha=1.0, penalty=1e6)
    step = CbfQpFilter(exact, LqrController(robot.u_max), settings).step(q, clouds, -q)
    # the filtered command satisfies the CBF condition up to the slack; one box moves, so the
    # condition holds the drift term ∂h/∂t too
    drift = exact.lie_f(q, clouds, 0.0)
    assert drift != 0.0
    assert drift + grad @ step.u + settings.alpha * h <= step.slack + 1e-9
    for bad in (lambda: PointCloudCbfBarrier(model, lie_mode="numeric"),
                lambda: PointCloudCbfBarrier(model, lie_mode="fd"),
                lambda: PointCloudCbfBarrier(object()),
                lambda: PointCloudCbfBarrier(model, fd_step=0.0),
                lambda: PointCloudCbfBarrier(model, velocity_term=1),
                lambda: exact.value_and_grad(q, clouds.features),
                lambda: exact.value_and_grad(q, _observation(load_robot("panda")).observe(
                    np.zeros(7)))):
        with pytest.raises(InvalidInputError):
            bad()


def test_a_new_observation_with_a_reused_id_is_not_the_last_one(magician_robot,
                                                                monkeypatch) -> None:
    """The barrier remembers its last observation for lie_f; a freed observation's id() is
    reused by the next allocation, so an id-keyed memory took a new cloud for the old one (a
    flaky stale drift in the full test run). Every id made equal: the new cloud must still be
    used."""
    import cbfinc.cbf.pointcloud_barrier as module

    robot = magician_robot
    obs, model = _observation(robot), numpy_of(make_net(4, 4, seed=23))
    monkeypatch.setattr(module, "id", lambda _: 7, raising=False)
    barrier, fresh = PointCloudCbfBarrier(model, velocity_term=True), \
        PointCloudCbfBarrier(model, velocity_term=True)
    rng = np.random.default_rng(10)
    q0, q1 = robot.sample_uniform(rng), robot.sample_uniform(rng)
    barrier.value_and_grad(q0, obs.observe(q0, 0.5))
    o1 = obs.observe(q1, 0.5)
    assert barrier.lie_f(q1, o1, 0.5) == fresh.lie_f(q1, o1, 0.5)
