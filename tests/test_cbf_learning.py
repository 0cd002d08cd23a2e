"""sCBF-INF learning: dataset format, NumPy/torch networks, Lie derivatives, loss, training,
checkpoints.

The synthetic problem used throughout is a 2-DoF "robot" whose configuration is a point in the
plane and a disc obstacle of radius 0.3 per scene: d(q) = ‖q − c‖ − 0.3, ∂d/∂q = (q − c)/‖q − c‖.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from cbfinc.cbf import (
    BOUNDARY,
    SAFE,
    SOURCE_ROLLOUT,
    SOURCE_UNIFORM,
    UNSAFE,
    CbfDataset,
    NumpyStateCbf,
)
from cbfinc.cbf.checkpoint import load_checkpoint, meta_sha256, save_checkpoint
from cbfinc.cbf.loss import (
    CbfBatch,
    CbfLossSettings,
    barrier_and_lie,
    cbf_loss,
    descent_value,
    evaluate_cbf,
)
from cbfinc.cbf.networks import StateCbfNet
from cbfinc.cbf.train import TrainSettings, train_state_cbf
from cbfinc.errors import FileFormatError, InvalidInputError

torch.set_num_threads(1)

RADIUS = 0.3
CLEARANCE = 0.05
FD_STEP = 1e-3
ROBOT = "disc2d"
Q_LOWER = np.array([-2.0, -2.0])
Q_UPPER = np.array([2.0, 2.0])
U_MAX = np.array([1.0, 1.0])


def disc_distance(q: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d (N,) and ∂d/∂q (N, 2) of a disc obstacle, for q (N, 2)."""
    diff = q - centre
    r = np.linalg.norm(diff, axis=-1)
    return r - RADIUS, diff / r[..., None]


def disc_dataset(n_scenes: int = 10, per_scene: int = 300, seed: int = 0) -> CbfDataset:
    """A third of each scene's samples uniform in the limits, the rest within 0.8 of the disc."""
    rng = np.random.default_rng(seed)
    parts = []
    for scene in range(n_scenes):
        centre = rng.uniform(-1.0, 1.0, 2)
        n_uniform = per_scene // 3
        n_near = per_scene - n_uniform
        angle = rng.uniform(0.0, 2 * np.pi, n_near)
        radius = rng.uniform(0.0, 0.8, n_near)
        near = centre + np.stack([np.cos(angle), np.sin(angle)], 1) * radius[:, None]
        q = np.concatenate([rng.uniform(Q_LOWER, Q_UPPER, (n_uniform, 2)), near])
        q = q.astype(np.float32).astype(np.float64)  # d consistent with the stored q
        d, grad = disc_distance(q, centre)
        perturbed = np.stack(
            [disc_distance(q + FD_STEP * np.eye(2)[i], centre)[0] for i in range(2)], 1
        )
        label = np.where(d < 0, UNSAFE, np.where(d >= CLEARANCE, SAFE, BOUNDARY))
        source = np.r_[np.full(n_uniform, SOURCE_UNIFORM), np.full(n_near, SOURCE_ROLLOUT)]
        parts.append(
            CbfDataset(
                q=q,
                obs=d[:, None],
                obs_grad=grad,
                label=label,
                scene_id=np.full(per_scene, scene),
                source=source,
                meta={
                    "robot": ROBOT,
                    "n_dof": 2,
                    "safe_clearance": CLEARANCE,
                    "fd_step": FD_STEP,
                    "seed": seed,
                },
                obs_perturbed=perturbed,
            )
        )
    return CbfDataset.concatenate(parts)


@pytest.fixture(scope="module")
def small_data() -> CbfDataset:
    return disc_dataset(n_scenes=4, per_scene=60, seed=3)


class BarrierOfDistance(torch.nn.Module):
    """h = k (d_mid − d) with d_mid halfway between contact and the safe clearance."""

    def __init__(self, k: float) -> None:
        super().__init__()
        self.k = k

    def forward(self, q: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return self.k * (0.5 * CLEARANCE - d[:, 0]) + 0.0 * q.sum(1)


class LinearBarrier(torch.nn.Module):
    """h = w · q + c, independent of d."""

    def __init__(self, w: np.ndarray, c: float) -> None:
        super().__init__()
        self.w = torch.as_tensor(w, dtype=torch.float32)
        self.c = c

    def forward(self, q: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return q @ self.w.to(q.dtype) + self.c + 0.0 * d[:, 0]


# ============================================================================ imports
def test_package_imports_without_torch() -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "import cbfinc.cbf as c\n"
        "from cbfinc.cbf import numpy_mlp, dataset\n"
        "assert (c.SAFE, c.UNSAFE, c.BOUNDARY) == (0, 1, 2)\n"
        "sd = {'linears.0.weight': np.ones((3, 3)), 'linears.0.bias': np.zeros(3),\n"
        "      'linears.1.weight': np.ones((1, 3)), 'linears.1.bias': np.zeros(1)}\n"
        "print(c.NumpyStateCbf(sd).value_and_grad(np.zeros(2), 1.0, np.ones(2))[0])\n"
        "try:\n"
        "    c.train_state_cbf\n"
        "except ImportError as e:\n"
        "    print(e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    lines = out.stdout.splitlines()
    assert float(lines[0]) == 3.0
    assert "needs torch" in lines[1]


def test_lazy_names_resolve() -> None:
    import cbfinc.cbf as c

    assert c.StateCbfNet is StateCbfNet
    assert c.train_state_cbf is train_state_cbf
    with pytest.raises(AttributeError):
        _ = c.not_a_name


# ============================================================================ dataset
def test_dataset_round_trip(tmp_path: Path, small_data: CbfDataset) -> None:
    path = small_data.save(tmp_path / "sub" / "data.npz")
    assert path == tmp_path / "sub" / "data.npz"
    assert sorted(p.name for p in path.parent.iterdir()) == ["data.npz"]  # no temp file left
    loaded = CbfDataset.load(path)
    for name in ("q", "obs", "obs_grad", "label", "scene_id", "source", "obs_perturbed"):
        a, b = getattr(small_data, name), getattr(loaded, name)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert loaded.meta == small_data.meta
    assert loaded.meta["format"] == "cbfinc.cbfdata" and loaded.meta["version"] == 1
    assert loaded.fd_step == FD_STEP


def test_dataset_without_perturbed_round_trip(tmp_path: Path) -> None:
    data = CbfDataset(
        q=[[0.0, 1.0]],
        obs=[[0.5]],
        obs_grad=[[1.0, 0.0]],
        label=[SAFE],
        scene_id=[7],
        source=[SOURCE_UNIFORM],
        meta={
            "robot": "r",
            "n_dof": 2,
            "safe_clearance": 0.05,
            "fd_step": None,
            "seed": 1,
            "note": "free-form keys survive",
        },
    )
    assert data.q.dtype == np.float32 and data.label.dtype == np.int8
    loaded = CbfDataset.load(data.save(tmp_path / "d.npz"))
    assert loaded.obs_perturbed is None and loaded.fd_step is None
    assert loaded.meta["note"] == "free-form keys survive"


def test_class_counts(small_data: CbfDataset) -> None:
    counts = small_data.class_counts()
    assert set(counts) == {"safe", "unsafe", "boundary"}
    assert sum(counts.values()) == len(small_data)
    assert counts["unsafe"] == int(np.sum(small_data.obs[:, 0] < 0))


def _raw_arrays(data: CbfDataset) -> dict[str, np.ndarray]:
    arrays = {n: getattr(data, n) for n in ("q", "obs", "obs_grad", "label", "scene_id", "source")}
    arrays["obs_perturbed"] = data.obs_perturbed
    arrays["meta"] = np.array(json.dumps(data.meta))
    return arrays


def _meta_with(data: CbfDataset, **changes) -> np.ndarray:
    meta = dict(data.meta)
    for key, value in changes.items():
        if value is _DELETE:
            del meta[key]
        else:
            meta[key] = value
    return np.array(json.dumps(meta))


_DELETE = object()


def _set(name, value_fn):
    def mutate(arrays, data):
        arrays[name] = value_fn(arrays[name].copy(), data)

    return mutate


def _drop(name):
    def mutate(arrays, data):
        del arrays[name]

    return mutate


def _nan_at(a, data):
    a.flat[0] = np.nan
    return a


def _inf_at(a, data):
    a.flat[-1] = np.inf
    return a


def _first(value):
    def fn(a, data):
        a[0] = value
        return a

    return fn


# (id, mutation, fragment the error message must contain)
LOAD_FAILURES = [
    *[
        (f"missing-{n}", _drop(n), f"'{n}'")
        for n in ("q", "obs", "obs_grad", "label", "scene_id", "source", "meta")
    ],
    ("unexpected-array", lambda a, d: a.update(extra=np.zeros(3)), "'extra'"),
    ("q-dtype", _set("q", lambda a, d: a.astype(np.float64)), "'q'"),
    ("label-dtype", _set("label", lambda a, d: a.astype(np.int64)), "'label'"),
    ("scene-dtype", _set("scene_id", lambda a, d: a.astype(np.int64)), "'scene_id'"),
    ("q-1d", _set("q", lambda a, d: a[:, 0].copy()), "q:"),
    ("obs-2-columns", _set("obs", lambda a, d: np.repeat(a, 2, 1)), "obs:"),
    ("obs-grad-columns", _set("obs_grad", lambda a, d: a[:, :1].copy()), "obs_grad:"),
    ("label-length", _set("label", lambda a, d: a[:-1].copy()), "label:"),
    ("scene-length", _set("scene_id", lambda a, d: a[:-1].copy()), "scene_id:"),
    ("source-length", _set("source", lambda a, d: a[1:].copy()), "source:"),
    ("perturbed-shape", _set("obs_perturbed", lambda a, d: a[:, :1].copy()), "obs_perturbed:"),
    ("label-value", _set("label", _first(3)), "label:"),
    ("source-value", _set("source", _first(2)), "source:"),
    ("q-nan", _set("q", _nan_at), "q:"),
    ("obs-nan", _set("obs", _nan_at), "obs:"),
    ("obs-grad-inf", _set("obs_grad", _inf_at), "obs_grad:"),
    ("perturbed-nan", _set("obs_perturbed", _nan_at), "obs_perturbed:"),
    ("safe-too-close", lambda a, d: _mislabel(a, d, SAFE, 0.01), "label:"),
    ("penetrating-not-unsafe", lambda a, d: _mislabel(a, d, BOUNDARY, -0.01), "label:"),
    ("meta-not-json", lambda a, d: a.update(meta=np.array("{not json")), "'meta'"),
    ("meta-not-object", lambda a, d: a.update(meta=np.array("[1, 2]")), "'meta'"),
    ("meta-1d", lambda a, d: a.update(meta=np.array(["{}"])), "'meta'"),
    ("meta-bytes", lambda a, d: a.update(meta=np.array(b"{}")), "'meta'"),
    ("format", lambda a, d: a.update(meta=_meta_with(d, format="other")), "format:"),
    ("version", lambda a, d: a.update(meta=_meta_with(d, version=2)), "version:"),
    ("no-robot", lambda a, d: a.update(meta=_meta_with(d, robot=_DELETE)), "meta.robot"),
    ("n-dof", lambda a, d: a.update(meta=_meta_with(d, n_dof=3)), "meta.n_dof"),
    ("clearance", lambda a, d: a.update(meta=_meta_with(d, safe_clearance=-1)),
     "meta.safe_clearance"),
    ("seed", lambda a, d: a.update(meta=_meta_with(d, seed="x")), "meta.seed"),
    ("seed-negative", lambda a, d: a.update(meta=_meta_with(d, seed=-1)), "meta.seed"),
    ("fd-null", lambda a, d: a.update(meta=_meta_with(d, fd_step=None)), "meta.fd_step"),
    ("fd-huge", lambda a, d: a.update(meta=_meta_with(d, fd_step=1e300)),
     "meta.fd_step: must be in (0, 0.1] rad or null, got 1e+300"),
    ("fd-without-array", _drop("obs_perturbed"), "meta.fd_step"),
]


def _mislabel(arrays, data, label, distance):
    arrays["label"] = arrays["label"].copy()
    arrays["obs"] = arrays["obs"].copy()
    arrays["label"][0] = label
    arrays["obs"][0, 0] = distance


@pytest.mark.parametrize(
    ("mutate", "fragment"), [f[1:] for f in LOAD_FAILURES], ids=[f[0] for f in LOAD_FAILURES]
)
def test_dataset_load_rejects(tmp_path: Path, small_data: CbfDataset, mutate, fragment) -> None:
    arrays = _raw_arrays(small_data)
    mutate(arrays, small_data)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(FileFormatError) as info:
        CbfDataset.load(path)
    assert fragment in str(info.value)
    assert str(path) in str(info.value)


def test_dataset_load_rejects_pickled_objects_and_garbage(tmp_path: Path) -> None:
    pickled = tmp_path / "obj.npz"
    np.savez(pickled, q=np.array([{"a": 1}], dtype=object))
    with pytest.raises(FileFormatError, match="Python objects"):
        CbfDataset.load(pickled)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"definitely not a zip file")
    with pytest.raises(FileFormatError, match="not a readable .npz"):
        CbfDataset.load(garbage)
    with pytest.raises(FileFormatError, match="no such file"):
        CbfDataset.load(tmp_path / "missing.npz")


def test_dataset_constructor_validates() -> None:
    base = dict(
        q=np.zeros((2, 2)),
        obs=np.ones((2, 1)),
        obs_grad=np.zeros((2, 2)),
        label=[SAFE, SAFE],
        scene_id=[0, 1],
        source=[0, 0],
        meta={"robot": "r", "n_dof": 2, "safe_clearance": 0.05, "fd_step": None, "seed": 0},
    )
    CbfDataset(**base)
    with pytest.raises(InvalidInputError, match="label"):
        CbfDataset(**{**base, "label": [SAFE, 5]})
    with pytest.raises(InvalidInputError, match="label"):
        CbfDataset(**{**base, "label": [0.0, 1.0]})  # floats are not labels
    with pytest.raises(InvalidInputError, match="scene_id"):
        CbfDataset(**{**base, "scene_id": [0, 2**40]})
    with pytest.raises(InvalidInputError, match="meta.seed"):
        CbfDataset(**{**base, "meta": {**base["meta"], "seed": 1.5}})
    with pytest.raises(InvalidInputError, match="meta.version"):
        CbfDataset(**{**base, "meta": {**base["meta"], "version": True}})
    with pytest.raises(InvalidInputError, match="no samples"):
        CbfDataset(**{**base, **{k: np.asarray(v)[:0] for k, v in base.items() if k != "meta"}})


def test_concatenate(small_data: CbfDataset) -> None:
    other = disc_dataset(n_scenes=1, per_scene=30, seed=9)
    both = CbfDataset.concatenate([small_data, other])
    assert len(both) == len(small_data) + len(other)
    assert both.meta["seeds"] == [3, 9]
    np.testing.assert_array_equal(both.q[len(small_data) :], other.q)
    with pytest.raises(InvalidInputError, match="at least one"):
        CbfDataset.concatenate([])
    no_pert = CbfDataset(
        q=other.q,
        obs=other.obs,
        obs_grad=other.obs_grad,
        label=other.label,
        scene_id=other.scene_id,
        source=other.source,
        meta={**other.meta, "fd_step": None},
    )
    with pytest.raises(InvalidInputError, match="'fd_step'"):
        CbfDataset.concatenate([small_data, no_pert])
    wrong_robot = CbfDataset(
        q=other.q,
        obs=other.obs,
        obs_grad=other.obs_grad,
        label=other.label,
        scene_id=other.scene_id,
        source=other.source,
        meta={**other.meta, "robot": "panda"},
        obs_perturbed=other.obs_perturbed,
    )
    with pytest.raises(InvalidInputError, match="'robot'"):
        CbfDataset.concatenate([small_data, wrong_robot])


def test_split_by_scene() -> None:
    data = disc_dataset(n_scenes=20, per_scene=10, seed=1)
    train, val = data.split(0.1, np.random.default_rng(5))
    train_scenes, val_scenes = set(train.scene_id.tolist()), set(val.scene_id.tolist())
    assert not train_scenes & val_scenes
    assert train_scenes | val_scenes == set(range(20))
    assert len(val_scenes) == 2 and len(train) + len(val) == len(data)
    again = data.split(0.1, np.random.default_rng(5))[1]
    np.testing.assert_array_equal(again.q, val.q)
    # Tiny fractions still hold out one scene, large ones still leave one for training.
    assert len(set(data.split(0.001, np.random.default_rng(0))[1].scene_id.tolist())) == 1
    assert len(set(data.split(0.999, np.random.default_rng(0))[0].scene_id.tolist())) == 1
    with pytest.raises(InvalidInputError, match="val_fraction"):
        data.split(1.0, np.random.default_rng(0))
    with pytest.raises(InvalidInputError, match="scene_id"):
        data.subset(data.scene_id == 0).split(0.5, np.random.default_rng(0))


def test_unsafe_clearance_relabels_only_the_near_boundary_band() -> None:
    data = disc_dataset(n_scenes=4, per_scene=50, seed=2)
    d = data.obs[:, 0]
    clearance = 0.5 * data.meta["safe_clearance"]
    inflated = data.with_unsafe_clearance(clearance)
    near = d < clearance
    assert near.any() and (~near).any()
    assert np.all(inflated.label[near] == UNSAFE)
    np.testing.assert_array_equal(inflated.label[~near], data.label[~near])
    assert inflated.meta["unsafe_clearance"] == clearance
    assert data.with_unsafe_clearance(0.0) is data
    with pytest.raises(InvalidInputError, match="unsafe_clearance"):
        data.with_unsafe_clearance(2 * data.meta["safe_clearance"])
    with pytest.raises(InvalidInputError, match="unsafe_clearance"):
        TrainSettings(unsafe_clearance=-0.01)

    def first_epoch(unsafe_clearance: float) -> dict[str, float]:
        return train_state_cbf(data, ROBOT, Q_LOWER, Q_UPPER, U_MAX, TrainSettings(
            epochs=1, batch_size=64, num_threads=1, val_fraction=0.25,
            unsafe_clearance=unsafe_clearance), progress=False).history[0]

    # More samples are unsafe: the unsafe term of the same initial network changes.
    assert first_epoch(clearance)["train_unsafe"] != first_epoch(0.0)["train_unsafe"]


# ============================================================================ networks
@pytest.mark.parametrize("n_dof", [2, 7])
def test_numpy_model_equals_torch(n_dof: int) -> None:
    rng = np.random.default_rng(n_dof)
    lower = rng.uniform(-3.0, -0.5, n_dof)
    upper = lower + rng.uniform(0.5, 4.0, n_dof)
    torch.manual_seed(n_dof)
    net = StateCbfNet(n_dof, q_lower=lower, q_upper=upper)
    for p in net.parameters():  # larger weights than the default init: a harder comparison
        p.data.mul_(2.0)
    fast = NumpyStateCbf({k: v.numpy() for k, v in net.state_dict().items()})
    assert fast.n_dof == n_dof and fast.hidden == (48, 48, 48)
    n = 200
    Q = rng.uniform(lower, upper, (n, n_dof))
    D = rng.uniform(-0.2, 1.0, n)
    G = rng.normal(size=(n, n_dof))
    q_t = torch.tensor(Q, dtype=torch.float32, requires_grad=True)
    d_t = torch.tensor(D[:, None], dtype=torch.float32, requires_grad=True)
    h_t = net(q_t, d_t)
    dh_dq, dh_dd = torch.autograd.grad(h_t.sum(), (q_t, d_t))
    total = (dh_dq + dh_dd * torch.tensor(G, dtype=torch.float32)).numpy()
    h_ref = h_t.detach().numpy()
    for i in range(n):
        h, grad = fast.value_and_grad(Q[i], float(D[i]), G[i])
        assert h == pytest.approx(float(h_ref[i]), abs=1e-5)
        np.testing.assert_allclose(grad, total[i], atol=1e-5)
    np.testing.assert_allclose(fast.value_batch(Q, D), h_ref, atol=1e-5)


def test_numpy_model_chain_rule_by_finite_differences() -> None:
    torch.manual_seed(0)
    fast = NumpyStateCbf({k: v.numpy() for k, v in StateCbfNet(2).state_dict().items()})
    centre = np.array([0.2, -0.1])
    q = np.array([0.7, 0.4])
    d, grad_d = disc_distance(q[None], centre)
    _, grad = fast.value_and_grad(q, float(d[0]), grad_d[0])
    step = 1e-6
    for i in range(2):
        qp = q + step * np.eye(2)[i]
        qm = q - step * np.eye(2)[i]
        hp = fast.value_batch(qp[None], disc_distance(qp[None], centre)[0])[0]
        hm = fast.value_batch(qm[None], disc_distance(qm[None], centre)[0])[0]
        assert grad[i] == pytest.approx((hp - hm) / (2 * step), abs=1e-6)


def test_network_and_numpy_model_reject_bad_input() -> None:
    with pytest.raises(InvalidInputError, match="q_upper"):
        StateCbfNet(2, q_lower=[0, 0], q_upper=[1, 0])
    with pytest.raises(InvalidInputError, match="q_lower"):
        StateCbfNet(2, q_lower=[0, 0, 0], q_upper=[1, 1])
    with pytest.raises(InvalidInputError, match="q_lower"):
        StateCbfNet(2, q_lower=[-np.inf, 0], q_upper=[1, 1])
    with pytest.raises(InvalidInputError, match="hidden"):
        StateCbfNet(2, hidden=())
    net = StateCbfNet(2)
    with pytest.raises(InvalidInputError, match="q:"):
        net(torch.zeros(4, 3), torch.zeros(4, 1))
    state = {k: v.numpy() for k, v in net.state_dict().items()}
    with pytest.raises(InvalidInputError, match="unexpected key"):
        NumpyStateCbf({**state, "other": np.zeros(1)})
    with pytest.raises(InvalidInputError, match="linears"):
        NumpyStateCbf({k: v for k, v in state.items() if k != "linears.1.bias"})
    with pytest.raises(InvalidInputError, match="linears.2.weight"):
        NumpyStateCbf({**state, "linears.2.weight": np.zeros((48, 5))})
    fast = NumpyStateCbf(state)
    with pytest.raises(InvalidInputError, match="must have shape"):
        fast.value_and_grad(np.zeros(3), 0.0, np.zeros(3))


# ============================================================================ Lie derivatives
def test_exact_and_numeric_lie_derivatives_agree() -> None:
    """On a smooth d(q), the finite difference converges to the chain rule (float64)."""
    torch.manual_seed(1)
    net = StateCbfNet(2, q_lower=Q_LOWER, q_upper=Q_UPPER).double()
    rng = np.random.default_rng(2)
    centre = np.array([0.3, -0.2])
    q = rng.uniform(Q_LOWER, Q_UPPER, (500, 2))
    d, grad = disc_distance(q, centre)
    step = 1e-6
    perturbed = np.stack([disc_distance(q + step * np.eye(2)[i], centre)[0] for i in range(2)], 1)

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(a, dtype=torch.float64)

    batch = CbfBatch(
        q=t(q),
        d=t(d[:, None]),
        d_grad=t(grad),
        label=torch.zeros(500, dtype=torch.long),
        d_perturbed=t(perturbed),
        fd_step=step,
    )
    h_exact, g_exact = barrier_and_lie(net, batch, "exact", create_graph=False)
    h_num, g_num = barrier_and_lie(net, batch, "numeric", create_graph=False)
    torch.testing.assert_close(h_exact, h_num)
    assert float(g_exact.abs().max()) > 1e-2  # the comparison is not between zeros
    torch.testing.assert_close(g_num, g_exact, atol=1e-5, rtol=0)


def test_exact_and_numeric_losses_agree_on_stored_data(small_data: CbfDataset) -> None:
    """Through the float32 file arrays and δ = 1e-3, the two losses agree to 1e-3."""
    torch.manual_seed(2)
    net = StateCbfNet(2, q_lower=Q_LOWER, q_upper=Q_UPPER)
    batch = CbfBatch.from_dataset(small_data)
    exact = cbf_loss(net, batch, U_MAX, CbfLossSettings(lie_mode="exact"))
    numeric = cbf_loss(net, batch, U_MAX, CbfLossSettings(lie_mode="numeric"))
    assert exact.safe.item() == numeric.safe.item()
    assert exact.unsafe.item() == numeric.unsafe.item()
    assert numeric.descent.item() == pytest.approx(exact.descent.item(), rel=1e-3)
    # Both are trainable: gradients reach the weights.
    numeric.total.backward()
    assert all(p.grad is not None for p in net.parameters())


def test_numeric_mode_needs_perturbed_observations() -> None:
    batch = CbfBatch(
        q=torch.zeros(3, 2),
        d=torch.ones(3, 1),
        d_grad=torch.zeros(3, 2),
        label=torch.zeros(3, dtype=torch.long),
    )
    with pytest.raises(InvalidInputError, match="obs_perturbed"):
        cbf_loss(StateCbfNet(2), batch, U_MAX, CbfLossSettings(lie_mode="numeric"))


# ============================================================================ loss
def _batch(labels: list[int], n_dof: int = 2, seed: int = 0) -> CbfBatch:
    rng = np.random.default_rng(seed)
    return CbfBatch(
        q=torch.as_tensor(rng.uniform(-1, 1, (len(labels), n_dof)), dtype=torch.float32),
        d=torch.ones(len(labels), 1),
        d_grad=torch.zeros(len(labels), n_dof),
        label=torch.as_tensor(labels),
    )


def test_loss_of_a_constant_barrier() -> None:
    batch = _batch([SAFE, SAFE, UNSAFE, BOUNDARY])
    terms = cbf_loss(LinearBarrier(np.zeros(2), 0.0), batch, U_MAX)
    # h = 0, dh/dq = 0: safe 20·γ, unsafe 20·γ, descent 2·ε.
    assert terms.safe.item() == pytest.approx(20 * 0.1)
    assert terms.unsafe.item() == pytest.approx(20 * 0.1)
    assert terms.descent.item() == pytest.approx(2 * 0.02)
    assert terms.total.item() == pytest.approx(4.04)
    terms = cbf_loss(LinearBarrier(np.zeros(2), -0.05), batch, U_MAX)
    assert terms.safe.item() == pytest.approx(20 * 0.05)
    assert terms.unsafe.item() == pytest.approx(20 * 0.15)
    assert terms.descent.item() == 0.0  # ε + α h = 0.02 − 0.05 < 0


def test_descent_term_uses_the_bang_bang_vertex() -> None:
    w = np.array([0.3, -0.5])
    batch = _batch([BOUNDARY] * 5)
    settings = CbfLossSettings(alpha_h=2.0)
    terms = cbf_loss(LinearBarrier(w, 0.4), batch, U_MAX, settings)
    h = batch.q.double().numpy() @ w + 0.4
    inf_lgh_u = -np.sum(0.5 * U_MAX * np.abs(w))  # u_max_scale = 0.5
    expected = 2.0 * np.mean(np.maximum(0.02 + inf_lgh_u + 2.0 * h, 0.0))
    assert terms.descent.item() == pytest.approx(expected, rel=1e-5)
    assert terms.safe.item() == 0.0 and terms.unsafe.item() == 0.0  # no such samples: not NaN


@settings(max_examples=40, deadline=None)
@given(
    grad=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    u_max=st.lists(st.floats(0.1, 3), min_size=3, max_size=3),
)
def test_closed_form_infimum_matches_vertex_enumeration(grad, u_max) -> None:
    """inf over the box of L_g h · u, from the loss, equals the minimum over its 8 vertices."""
    grad = np.array(grad)
    u_max = np.array(u_max)
    _, dh_dq = barrier_and_lie(
        LinearBarrier(grad, 0.0), _batch([BOUNDARY], n_dof=3), create_graph=False
    )
    # α_h h left out (h = 0): what remains is inf_u L_g h · u.
    value = float(descent_value(torch.zeros(1), dh_dq.double(), torch.as_tensor(u_max), 1.0)[0])
    vertices = min(
        float(grad @ (np.array(s) * u_max)) for s in itertools.product((-1, 1), repeat=3)
    )
    assert value == pytest.approx(vertices, abs=1e-5)


def test_loss_vanishes_when_conditions_hold_with_margin(small_data: CbfDataset) -> None:
    # h = 4 (0.025 − d): h ≤ −0.1 on safe (d ≥ 0.05), h ≥ 0.1 on unsafe (d < 0); descent:
    # −0.5·4·|∂d/∂q|₁ + h ≤ −2 + 4·0.325 < −0.02 since |∂d/∂q|₁ ≥ 1 and d ≥ −0.3.
    good = BarrierOfDistance(4.0)
    batch = CbfBatch.from_dataset(small_data)
    for mode in ("exact", "numeric"):
        terms = cbf_loss(good, batch, U_MAX, CbfLossSettings(lie_mode=mode))
        assert terms.total.item() == 0.0, mode
        rates = evaluate_cbf(good, small_data, U_MAX, CbfLossSettings(lie_mode=mode))[1]
        assert all(rate == 1.0 for rate in rates.values()), rates
    bad = BarrierOfDistance(-4.0)  # the opposite sign violates everything
    terms = cbf_loss(bad, batch, U_MAX)
    assert terms.safe.item() > 0 and terms.unsafe.item() > 0 and terms.descent.item() > 0
    rates = evaluate_cbf(bad, small_data, U_MAX)[1]
    assert rates["safe"] == 0.0 and rates["unsafe"] == 0.0 and rates["descent"] < 1.0


def test_satisfaction_definitions_at_the_boundary() -> None:
    """h = 0 exactly: h ≤ 0 counts as safe, h > 0 is needed for unsafe, margins are strict."""
    batch = _batch([SAFE, UNSAFE, BOUNDARY])
    rates = evaluate_cbf(LinearBarrier(np.zeros(2), 0.0), batch, U_MAX)[1]
    assert rates == {
        "safe": 1.0,
        "unsafe": 0.0,
        "descent": 1.0,
        "safe_margin": 0.0,
        "unsafe_margin": 0.0,
        "descent_margin": 0.0,
    }
    only_safe = evaluate_cbf(LinearBarrier(np.zeros(2), -1.0), _batch([SAFE]), U_MAX)[1]
    assert math.isnan(only_safe["unsafe"]) and only_safe["safe_margin"] == 1.0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"margin": -0.1}, "margin"),
        ({"eps": float("nan")}, "eps"),
        ({"alpha_h": 0}, "alpha_h"),
        ({"weights": (1, 2)}, "weights"),
        ({"weights": (1, 2, -3)}, "weights"),
        ({"u_max_scale": 0}, "u_max_scale"),
        ({"lie_mode": "analytic"}, "lie_mode"),
    ],
)
def test_loss_settings_validate(kwargs, field) -> None:
    with pytest.raises(InvalidInputError, match=field):
        CbfLossSettings(**kwargs)


def test_loss_rejects_bad_u_max(small_data: CbfDataset) -> None:
    batch = CbfBatch.from_dataset(small_data)
    with pytest.raises(InvalidInputError, match="u_max"):
        cbf_loss(StateCbfNet(2), batch, [1.0, -1.0])
    with pytest.raises(InvalidInputError, match="u_max"):
        cbf_loss(StateCbfNet(2), batch, [1.0, 1.0, 1.0])


# ============================================================================ training
TINY = TrainSettings(epochs=30, batch_size=64, val_fraction=0.2, seed=0, num_threads=1)


@pytest.fixture(scope="module")
def tiny_data() -> CbfDataset:
    return disc_dataset(n_scenes=10, per_scene=300, seed=0)  # 3000 samples


@pytest.fixture(scope="module")
def tiny_run(tiny_data: CbfDataset, tmp_path_factory: pytest.TempPathFactory):
    log_dir = tmp_path_factory.mktemp("train_log")
    result = train_state_cbf(
        tiny_data, ROBOT, Q_LOWER, Q_UPPER, U_MAX, TINY, log_dir=log_dir, progress=False
    )
    return result, log_dir


def test_tiny_training_satisfies_the_cbf_conditions(tiny_data, tiny_run) -> None:
    result, log_dir = tiny_run
    assert len(result.history) == 30
    assert result.n_train + result.n_val == len(tiny_data)
    best = result.history[result.best_epoch - 1]
    assert best["val_total"] == min(row["val_total"] for row in result.history)
    # Recompute on the validation scenes with the returned model (the split is seeded).
    _, val = tiny_data.split(TINY.val_fraction, np.random.default_rng(TINY.seed))
    rates = evaluate_cbf(result.model, val, U_MAX, TINY.loss)[1]
    for key in ("safe", "unsafe", "descent"):
        assert rates[key] > 0.95, rates
        assert rates[key] == best[f"val_sat_{key}"]
    assert best["val_total"] < result.history[0]["val_total"]
    with (log_dir / "history.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 30 and float(rows[-1]["epoch"]) == 30
    assert (log_dir / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"
    json.dumps(result.summary())
    json.dumps(TINY.to_dict())


def test_training_is_deterministic(tiny_data, tiny_run) -> None:
    rng_state = torch.get_rng_state()
    threads = torch.get_num_threads()
    again = train_state_cbf(tiny_data, ROBOT, Q_LOWER, Q_UPPER, U_MAX, TINY, progress=False)
    first = tiny_run[0]
    assert torch.equal(torch.get_rng_state(), rng_state)  # the caller's RNG is untouched
    assert torch.get_num_threads() == threads
    assert again.best_epoch == first.best_epoch
    for key, value in first.model.state_dict().items():
        assert torch.equal(value, again.model.state_dict()[key]), key
    strip = [{k: v for k, v in row.items() if k != "seconds"} for row in first.history]
    assert strip == [{k: v for k, v in row.items() if k != "seconds"} for row in again.history]


def test_training_rejects_bad_input(small_data: CbfDataset) -> None:
    with pytest.raises(InvalidInputError, match="'disc2d', not 'panda'"):
        train_state_cbf(small_data, "panda", Q_LOWER, Q_UPPER, U_MAX, progress=False)
    with pytest.raises(InvalidInputError, match="u_max"):
        train_state_cbf(small_data, ROBOT, Q_LOWER, Q_UPPER, [1.0], progress=False)
    no_pert = CbfDataset(
        q=small_data.q,
        obs=small_data.obs,
        obs_grad=small_data.obs_grad,
        label=small_data.label,
        scene_id=small_data.scene_id,
        source=small_data.source,
        meta={**small_data.meta, "fd_step": None},
    )
    numeric = TrainSettings(loss=CbfLossSettings(lie_mode="numeric"))
    with pytest.raises(InvalidInputError, match="obs_perturbed"):
        train_state_cbf(no_pert, ROBOT, Q_LOWER, Q_UPPER, U_MAX, numeric, progress=False)
    for kwargs, field in [
        ({"epochs": 0}, "epochs"),
        ({"lr": -1.0}, "lr"),
        ({"val_fraction": 0.0}, "val_fraction"),
        ({"hidden": (48, 0)}, "hidden"),
        ({"batch_size": 2.5}, "batch_size"),
        ({"seed": None}, "seed"),
        ({"lr_schedule": "step"}, "lr_schedule"),
    ]:
        with pytest.raises(InvalidInputError, match=field):
            TrainSettings(**kwargs)


def test_cosine_schedule_decays_the_learning_rate(small_data: CbfDataset) -> None:
    """Same seed and data: the cosine run equals the constant run in its first epoch (the rate
    decays after it) and differs later."""
    def run(schedule: str):
        return train_state_cbf(small_data, ROBOT, Q_LOWER, Q_UPPER, U_MAX, TrainSettings(
            epochs=3, batch_size=64, num_threads=1, val_fraction=0.25, lr_schedule=schedule),
            progress=False).history

    constant, cosine = run("constant"), run("cosine")
    assert constant[0]["train_total"] == cosine[0]["train_total"]
    assert constant[-1]["train_total"] != cosine[-1]["train_total"]


def test_numeric_mode_trains(small_data: CbfDataset) -> None:
    result = train_state_cbf(
        small_data,
        ROBOT,
        Q_LOWER,
        Q_UPPER,
        U_MAX,
        TrainSettings(
            epochs=3,
            batch_size=64,
            num_threads=1,
            val_fraction=0.25,
            loss=CbfLossSettings(lie_mode="numeric"),
        ),
        progress=False,
    )
    assert result.history[-1]["train_total"] < result.history[0]["train_total"]


# ============================================================================ checkpoints
def _save(path: Path, model: StateCbfNet, robot: str = "magician") -> Path:
    return save_checkpoint(
        path,
        model,
        robot_name=robot,
        n_dof=model.n_dof,
        settings_dict=TINY.to_dict(),
        train_info={"best_epoch": 3},
    )


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(4)
    lower, upper = np.array([-np.pi, 0, 0, -np.pi]), np.array([np.pi, np.pi / 2, np.pi / 2, np.pi])
    model = StateCbfNet(4, q_lower=lower, q_upper=upper)
    path = _save(tmp_path / "ckpt" / "m.pt", model)
    assert sorted(p.name for p in path.parent.iterdir()) == ["m.pt"]
    loaded = load_checkpoint(path, expected_robot="magician")
    meta = loaded.meta
    assert (meta["format"], meta["version"], meta["kind"]) == ("cbfinc.cbfmodel", 2, "state")
    assert meta["robot"] == "magician" and meta["n_dof"] == 4 and meta["hidden"] == [48, 48, 48]
    np.testing.assert_allclose(meta["q_lower"], lower, rtol=1e-6)
    assert meta["settings"]["loss"]["weights"] == [20.0, 20.0, 2.0]
    assert meta["train"] == {"best_epoch": 3}
    q = torch.rand(16, 4)
    d = torch.rand(16, 1)
    torch.testing.assert_close(loaded.torch_model(q, d), model(q, d), rtol=0, atol=0)
    grad = np.ones(4)
    h, _ = loaded.numpy_model.value_and_grad(q[0].double().numpy(), float(d[0]), grad)
    assert h == pytest.approx(model(q[:1], d[:1])[0].item(), abs=1e-5)
    # Only tensors and plain types inside: the safe loader reads it.
    payload = torch.load(path, weights_only=True)
    assert isinstance(payload["meta"], str)


def test_checkpoint_errors(tmp_path: Path) -> None:
    model = StateCbfNet(4)
    path = _save(tmp_path / "m.pt", model)
    with pytest.raises(InvalidInputError) as info:
        load_checkpoint(path, expected_robot="panda")
    assert str(info.value) == f"checkpoint {path} was trained for robot 'magician', not 'panda'"
    with pytest.raises(FileFormatError, match="no such file"):
        load_checkpoint(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(FileFormatError, match="not a readable"):
        load_checkpoint(corrupt)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(FileFormatError):
        load_checkpoint(truncated)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(FileFormatError, match="not a cbfinc checkpoint"):
        load_checkpoint(foreign)
    unsafe = tmp_path / "pickled.pt"
    torch.save({"state_dict": {}, "meta": Path("x")}, unsafe)  # not loadable weights-only
    with pytest.raises(FileFormatError, match="refused: it pickles a reference to pathlib"):
        load_checkpoint(unsafe)
    payload = torch.load(path, weights_only=True)
    for change, fragment in [
        ({"format": "other"}, "format:"),
        ({"version": 9}, "version:"),
        ({"kind": "lidar"}, "'kind'"),
        ({"hidden": [48, 48]}, "weights"),
        ({"q_lower": [-2.0] * 4}, "q_lower"),
    ]:
        meta = {**json.loads(payload["meta"]), **change}
        meta["meta_sha256"] = meta_sha256(meta)  # re-signed: the checks behind the checksum
        bad = tmp_path / "bad.pt"
        torch.save({"state_dict": payload["state_dict"], "meta": json.dumps(meta)}, bad)
        with pytest.raises(FileFormatError, match=fragment):
            load_checkpoint(bad)
    # an edit that is not re-signed, even of a field nothing else checks, is refused
    meta = {**json.loads(payload["meta"]), "train": {"best_epoch": float("nan")}}
    torch.save({"state_dict": payload["state_dict"], "meta": json.dumps(meta)}, bad)
    with pytest.raises(FileFormatError, match="metadata does not match its checksum"):
        load_checkpoint(bad)
    with pytest.raises(InvalidInputError, match="n_dof"):
        save_checkpoint(
            tmp_path / "n.pt", model, robot_name="r", n_dof=7, settings_dict={}, train_info={}
        )
    with pytest.raises(InvalidInputError, match="JSON"):
        save_checkpoint(
            tmp_path / "j.pt",
            model,
            robot_name="r",
            n_dof=4,
            settings_dict={"x": object()},
            train_info={},
        )
    assert not (tmp_path / "j.pt").exists()


def test_evaluate_matches_loss_and_rates_in_chunks(small_data: CbfDataset) -> None:
    torch.manual_seed(5)
    net = StateCbfNet(2, q_lower=Q_LOWER, q_upper=Q_UPPER)
    terms, rates = evaluate_cbf(net, small_data, U_MAX, chunk_size=7)
    reference = cbf_loss(net, CbfBatch.from_dataset(small_data), U_MAX, create_graph=False)
    for name in ("total", "safe", "unsafe", "descent"):
        assert getattr(terms, name).item() == pytest.approx(getattr(reference, name).item())
    assert rates == evaluate_cbf(net, small_data, U_MAX)[1]
    with pytest.raises(InvalidInputError, match="chunk_size"):
        evaluate_cbf(net, small_data, U_MAX, chunk_size=0)
