"""oCBF-INF network: torch PointNet vs its NumPy copy, masks, invariances, exact Lie derivative.

The Lie-derivative tests use a synthetic serial chain (random fixed offsets, revolute joints about
each frame's z) whose link poses and body Jacobians are written out here independently of the
library, with world points held fixed, so the composite h(q) = net(q, transform(q, points)) can
be differentiated by finite differences.
"""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from cbfinc.cbf.link_clouds import FD_STEP, LinkClouds, lie_derivative
from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf
from cbfinc.cbf.pointnet import AUTHORS_SIZES, PointCloudCbfNet
from cbfinc.cbf.pointnet import lie_derivative as torch_lie_derivative
from cbfinc.errors import InvalidInputError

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


def test_training_through_masks_and_the_lie_derivative_is_finite() -> None:
    """Double backward (loss on dh/dq) through padding and empty links: no inf·0 = nan."""
    net = PointCloudCbfNet(4, 4, seed=0)
    gen = torch.Generator().manual_seed(0)
    q, local = torch.randn(8, 4, generator=gen), torch.randn(8, 4, 16, 6, generator=gen)
    jac = torch.randn(8, 4, 6, 4, generator=gen)
    mask = torch.rand(8, 4, 16, generator=gen) > 0.5
    mask[0, 1] = False
    mask[3] = False  # a sample that sees nothing at all
    h, dq, dl = net.value_and_grads(q, local, mask, create_graph=True)
    lie = torch_lie_derivative(local, dq, dl, jac)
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
def _rotation(rng) -> np.ndarray:
    quat = rng.standard_normal(4)
    w, x, y, z = quat / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class Chain:
    """n revolute joints about each frame's z after a random fixed offset; link ℓ = frame ℓ."""

    def __init__(self, n: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.n = n
        self.offsets = [(_rotation(rng), rng.uniform(-0.3, 0.3, 3)) for _ in range(n)]
        self.world = random_local(rng, 1, 40)[0] * [0.8, 0.8, 0.8, 1, 1, 1]  # fixed (p, n)

    def poses(self, q):
        R, o, out = np.eye(3), np.zeros(3), []
        for (Rf, tf), qj in zip(self.offsets, q, strict=True):
            c, s = np.cos(qj), np.sin(qj)
            o = o + R @ tf
            R = R @ Rf @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            out.append((R, o))
        return out

    def observe(self, q) -> LinkClouds:
        poses = self.poses(q)
        p, nrm = self.world[:, :3], self.world[:, 3:]
        local = np.stack([np.hstack(((p - o) @ R, nrm @ R)) for R, o in poses])
        jac = np.zeros((self.n, 6, self.n))
        for ell, (R, o) in enumerate(poses):
            for j in range(ell + 1):
                axis, origin = poses[j][0][:, 2], poses[j][1]
                jac[ell, :3, j] = R.T @ np.cross(axis, o - origin)  # v' = Rᵀ ∂o/∂q_j
                jac[ell, 3:, j] = R.T @ axis  # ω' = Rᵀ ω_j
        return LinkClouds(local, jac)


@pytest.mark.parametrize(("n", "masked"), [(4, False), (7, False), (7, True)])
def test_exact_lie_derivative_matches_central_differences(n, masked) -> None:
    chain, model = Chain(n, seed=n), numpy_of(make_net(n, n, seed=10 + n))
    rng = np.random.default_rng(n)
    mask = None
    if masked:  # LiDAR-like: padding, and one link that sees nothing
        mask = rng.random((n, 40)) > 0.5
        mask[1] = False

    def h_of(q):
        return model.value_and_grads(q, chain.observe(q).local, mask)[0]

    # The composite is piecewise smooth (LeakyReLU kinks, max-pool switches). With a step of
    # 1e-6 rad a kink lies inside [q − δ, q + δ] with probability ~1e-4 per configuration; the
    # seeds are fixed, so this is deterministic. Away from kinks the central difference is exact
    # to ~δ²·h''' + 1e-16/δ ≈ 1e-10.
    step = 1e-6
    for _ in range(4):
        q = rng.uniform(-2, 2, n)
        observed = chain.observe(q)
        clouds = LinkClouds(observed.local, observed.body_jacobians, mask)
        h, total = model.value_and_lie(q, clouds)
        fd = np.array([(h_of(q + step * e) - h_of(q - step * e)) / (2 * step)
                       for e in np.eye(n)])
        assert rel_err(total, fd) <= 1e-7
        _, dq, dl = model.value_and_grads(q, clouds.local, mask)
        assert rel_err(lie_derivative(clouds.local, dq, dl, clouds.body_jacobians), total) <= 1e-12
        assert rel_err(total, dq) > 1e-3  # the observation's share is not negligible
        t_total = torch_lie_derivative(torch.tensor(clouds.local[None]), torch.tensor(dq[None]),
                                       torch.tensor(dl[None]),
                                       torch.tensor(clouds.body_jacobians[None]))
        assert rel_err(t_total.numpy()[0], total) <= 1e-12


def test_numeric_mode_is_one_sided_and_first_order() -> None:
    n = 4
    chain, model = Chain(n, seed=20), numpy_of(make_net(n, n, seed=21))
    q = np.random.default_rng(6).uniform(-2, 2, n)
    clouds = chain.observe(q)
    h, exact = model.value_and_lie(q, clouds)
    errors = []
    for step in (1e-3, 1e-4, 1e-5):
        hn, numeric = model.value_and_lie(q, clouds, lie_mode="numeric", observe=chain.observe,
                                          fd_step=step)
        assert hn == pytest.approx(h, rel=1e-12)
        errors.append(np.max(np.abs(numeric - exact)))
    # forward difference: error ≈ δ/2 · |h''|, so about 10× smaller per decade of δ
    assert errors[0] > 3 * errors[1] > 9 * errors[2]
    assert errors[2] <= 1e-3 * max(1.0, np.max(np.abs(exact)))
    # the default δ is the paper's 1/60 rad, and the difference is divided by δ (not 2δ)
    _, default = model.value_and_lie(q, clouds, lie_mode="numeric", observe=chain.observe)
    manual = [(model.value_and_grads(q + FD_STEP * e, chain.observe(q + FD_STEP * e).local)[0]
               - h) / FD_STEP for e in np.eye(n)]
    assert FD_STEP == 1.0 / 60.0 and rel_err(default, manual) <= 1e-12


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
        lambda: model.value_and_lie(q, LinkClouds(local)),  # exact needs the Jacobians
        lambda: model.value_and_lie(q, LinkClouds(local), lie_mode="numeric"),
        lambda: model.value_and_lie(q, LinkClouds(local, np.zeros((2, 6, 3))), lie_mode="fd"),
        lambda: model.value_and_lie(q, LinkClouds(local, np.zeros((2, 3, 3)))),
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
            "from cbfinc.cbf import NumpyPointCloudCbf, LinkClouds\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "ok"


# ============================================================================ as a barrier
def test_barrier_in_the_cbf_qp_filter() -> None:
    from cbfinc.cbf.pointcloud_barrier import PointCloudCbfBarrier
    from cbfinc.control import CbfQpFilter, CbfQpSettings, LqrController

    n = 4
    chain, model = Chain(n, seed=30), numpy_of(make_net(n, n, seed=31), "float32")
    q = np.random.default_rng(7).uniform(-2, 2, n)
    clouds = chain.observe(q)
    exact = PointCloudCbfBarrier(model)
    h, grad = exact.value_and_grad(q, clouds)
    h_ref, grad_ref = model.value_and_lie(q, clouds)
    assert h == h_ref and np.array_equal(grad, grad_ref)
    # structural: an observation module's own type with the same three attributes works
    own = SimpleNamespace(local=clouds.local, body_jacobians=clouds.body_jacobians, mask=None)
    assert np.array_equal(exact.value_and_grad(q, own)[1], grad)
    numeric = PointCloudCbfBarrier(model, lie_mode="numeric", observe=chain.observe)
    assert rel_err(numeric.value_and_grad(q, clouds)[1], model.value_and_lie(
        q, clouds, lie_mode="numeric", observe=chain.observe)[1]) <= 1e-12
    settings = CbfQpSettings(alpha=1.0, penalty=1e6)
    step = CbfQpFilter(exact, LqrController(np.full(n, 3.0)), settings).step(q, clouds, -q)
    # the filtered command satisfies the CBF condition up to the slack
    assert grad @ step.u + settings.alpha * h <= step.slack + 1e-9
    for bad in (lambda: PointCloudCbfBarrier(model, lie_mode="numeric"),
                lambda: PointCloudCbfBarrier(model, lie_mode="fd"),
                lambda: PointCloudCbfBarrier(object()),
                lambda: PointCloudCbfBarrier(model, fd_step=0.0),
                lambda: exact.value_and_grad(q, clouds.local)):
        with pytest.raises(InvalidInputError):
            bad()
