"""The compiled roll-out equals the NumPy reference it replaced.

* The fused CBF-QP kernel (network + chain rule + LQR + exact QP) gives the NumPy filter's
  command, barrier value, slack and active flag (random MLPs and inputs, 1e-12).
* The roll-out kernels (integration, goal / stuck / stall test) and the examined-states kernel
  of the discrete check equal their NumPy versions.
* ``MotionValidator.piece_valid`` returns what ``path_valid`` returns, with the same ``checks``
  count, on random pieces in random scenes, with and without an observed clearance (both
  validators).
* ``ControllerSteer.extend`` gives the edges of the pre-compilation roll-out
  (tests/rollout_reference.py): bit for bit with the LQR, to round-off with the learned filter.
* With ``CBFINC_KERNELS=numpy`` no kernel is used and the learned roll-out is bit-identical to
  the reference.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cbf.barrier import StateCbfBarrier
from cbfinc.cbf.numpy_mlp import NumpyStateCbf
from cbfinc.compiled import cbf_qp_kernel as _cbf_qp_kernel
from cbfinc.compiled import piece_kernels as _piece_kernels
from cbfinc.compiled import rollout_kernels as _rollout_kernels
from cbfinc.control import CbfQpFilter, CbfQpSettings, LqrController
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator
from cbfinc.geometry.clearance import _clearance
from cbfinc.geometry.observation import SignedDistanceObservation
from cbfinc.planning import ControllerSteer
from cbfinc.robots import load_robot
from cbfinc.scene import test_scene

sys.path.insert(0, str(Path(__file__).parent))
from rollout_reference import reference_extend  # noqa: E402

needs_numba = pytest.mark.skipif(not _cbf_qp_kernel.USE_NUMBA, reason="numba is off")


def random_mlp(robot, rng: np.random.Generator, hidden=(48, 48, 48)) -> NumpyStateCbf:
    """A random sCBF network for ``robot`` (scaled so that h crosses 0 and the QP binds)."""
    n = robot.n_dof
    sizes = (n + 1, *hidden, 1)
    sd = {"q_lower": robot.lower, "q_upper": robot.upper}
    for i, (a, b) in enumerate(zip(sizes, sizes[1:], strict=False)):
        sd[f"linears.{i}.weight"] = rng.normal(size=(b, a)) * (1.5 / np.sqrt(a))
        sd[f"linears.{i}.bias"] = rng.normal(size=b) * 0.1
    return NumpyStateCbf(sd)


def learned_filter(robot, rng, alpha=1.0) -> CbfQpFilter:
    return CbfQpFilter(StateCbfBarrier(random_mlp(robot, rng)), LqrController(robot.u_max),
                       CbfQpSettings(alpha=alpha, penalty=5000.0))


def numpy_copy(qp: CbfQpFilter) -> CbfQpFilter:
    """The same filter on its NumPy path."""
    ref = copy.copy(qp)
    ref._fused = None
    return ref


@pytest.fixture(scope="module", params=["panda", "magician"])
def robot(request):
    return load_robot(request.param)


# ----------------------------------------------------------------------------- kernels
@needs_numba
def test_fused_filter_step_equals_the_numpy_filter(robot) -> None:
    rng = np.random.default_rng(1)
    seen = {"inactive": 0, "root": 0, "slack": 0}
    for trial in range(4):
        qp = learned_filter(robot, rng, alpha=[0.1, 1.0, 10.0, 1000.0][trial])
        assert qp._fused is not None
        ref = numpy_copy(qp)
        for _ in range(150):
            q, goal = robot.sample_uniform(rng), robot.sample_uniform(rng)
            grad = rng.normal(size=robot.n_dof) * rng.choice([0.0, 0.1, 1.0, 30.0])
            obs = _clearance(float(rng.uniform(-0.1, 0.3)), 0, "x", 0, False, None, None,
                             None, grad)
            a, b = qp.step(q, obs, goal), ref.step(q, obs, goal)
            np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(a.u_nominal, b.u_nominal)
            assert abs(a.h - b.h) <= 1e-12 * max(1.0, abs(b.h))
            assert abs(a.slack - b.slack) <= 1e-9 * max(1.0, b.slack)
            assert a.active == b.active
            seen["inactive" if not b.active else "slack" if b.slack > 0 else "root"] += 1
    assert min(seen.values()) > 0, seen  # every case of the QP was exercised


@needs_numba
def test_fused_step_is_used_only_where_it_applies(robot) -> None:
    rng = np.random.default_rng(2)
    model = random_mlp(robot, rng)
    lqr = LqrController(robot.u_max)
    assert CbfQpFilter(StateCbfBarrier(model), lqr)._fused is not None
    world = CollisionWorld(robot, test_scene(rng))
    numeric = StateCbfBarrier(model, lie_mode="numeric", world=world)
    assert CbfQpFilter(numeric, lqr)._fused is None
    # and the filter says which part has no compiled form
    assert CbfQpFilter(StateCbfBarrier(model), lqr).compiled_spec().barrier.n_dof == robot.n_dof
    refused = CbfQpFilter(numeric, lqr).compiled_spec()
    assert refused.part == "barrier" and "numeric" in refused.reason
    scaled = CbfQpFilter(StateCbfBarrier(model), LqrController(robot.u_max, saturation="scale"))
    assert scaled._fused is None and scaled.compiled_spec().part == "nominal"
    # a non-finite observation takes the NumPy path, which names the problem
    qp = CbfQpFilter(StateCbfBarrier(model), lqr)
    bad = _clearance(float("nan"), 0, "x", 0, False, None, None, None, np.zeros(robot.n_dof))
    with pytest.raises(Exception, match="finite"):
        qp.step(robot.sample_uniform(rng), bad, robot.sample_uniform(rng))


@needs_numba
def test_rollout_kernels_equal_their_numpy_versions(robot) -> None:
    rng = np.random.default_rng(3)
    n = robot.n_dof
    offsets = ((1 / 120) * np.arange(1, 5, dtype=float))[:, None]
    lower, upper = robot.lower, robot.upper
    for _ in range(200):
        total = 40
        states = np.empty((total + 1, n))
        states[0] = robot.sample_uniform(rng)
        controls = np.empty((total, n))
        s2, c2 = states.copy(), controls.copy()
        u = rng.normal(size=n) * rng.choice([0.01, 1.0, 30.0])
        mode = int(rng.integers(0, 3))
        a = _rollout_kernels.hold_piece_numba(states, controls, 0, 4, u, offsets, lower, upper,
                                              mode)
        b = _rollout_kernels.hold_piece_numpy(s2, c2, 0, 4, u, offsets, lower, upper, mode)
        assert a == b
        np.testing.assert_array_equal(states[1:5], s2[1:5])
        np.testing.assert_array_equal(controls[:4], c2[:4])
    assert _rollout_kernels.hold_piece_numba(states, controls, 0, 4, np.full(n, np.nan),
                                             offsets, lower, upper, 0) == -1
    # event tests on random walks (slow ones get stuck, some reach, some stall)
    for trial in range(300):
        T = 60
        scale = rng.choice([1e-5, 1e-3, 0.02])
        walk = np.cumsum(rng.normal(size=(T + 1, n)) * scale, axis=0)
        goal = walk[int(rng.integers(1, T + 1))] + rng.normal(size=n) * 0.01
        k, safe = int(rng.integers(0, T - 4)), 4
        stall_w = int(rng.choice([0, 5, 12]))
        d1, a1 = np.linalg.norm(walk - goal, axis=1), np.zeros(T + 1)
        a1[1:] = np.cumsum(np.linalg.norm(np.diff(walk, axis=0), axis=1))
        d2, a2 = d1.copy(), a1.copy()
        args = (walk, k, safe, goal, 0.05, 9, 1e-3, stall_w, 0.25)
        assert (_rollout_kernels.first_event_numba(*args, d1, a1)
                == _rollout_kernels.first_event_numpy(*args, d2, a2)), trial


@needs_numba
def test_examined_states_kernel_equals_numpy(robot) -> None:
    rng = np.random.default_rng(4)
    reach = robot.reach
    for _ in range(200):
        q0 = robot.sample_uniform(rng)
        u = rng.normal(size=robot.n_dof) * rng.choice([0.3, 2.0, 8.0])
        states = q0 + ((1 / 120) * np.arange(5))[:, None] * u
        times = 0.5 + (1 / 120) * np.arange(5)
        res = float(rng.choice([0.03, 0.01, 0.1]))
        ok, *fast = _piece_kernels.examined_states_numba(states, times, res, reach, 0.2)
        ref = _piece_kernels.examined_states_numpy(states, times, res, reach, 0.2)
        assert ok
        for a, b in zip(fast[:3], ref[:3], strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(fast[3], ref[3], rtol=1e-12, atol=1e-15)
    # a step whose length is an exact multiple of the resolution defers to NumPy
    states = np.zeros((2, robot.n_dof))
    states[1, 0] = 0.06
    assert not _piece_kernels.examined_states_numba(states, np.zeros(2), 0.03, reach, 0.0)[0]


# ----------------------------------------------------------------------------- motion checks
@pytest.mark.parametrize("method", ["discrete", "certified"])
def test_piece_valid_equals_path_valid(robot, method) -> None:
    """Same index and checks count, with or without the observed clearance as a certificate."""
    rng = np.random.default_rng(5)
    proved = 0
    for _ in range(6):
        world = CollisionWorld(robot, test_scene(rng))
        fast = MotionValidator(world, MotionCheckSettings(check=method))
        ref = MotionValidator(copy.deepcopy(world), MotionCheckSettings(check=method))
        for _ in range(40):
            q0 = robot.sample_uniform(rng)
            if world.in_collision(q0):
                continue
            u = rng.uniform(-1, 1, robot.n_dof) * robot.u_max
            states = q0 + ((1 / 120) * np.arange(5))[:, None] * u
            times = (1 / 120) * np.arange(5)
            if rng.random() < 0.7:
                world.clearance(q0, 0.0)  # what a learned controller's observation leaves
            c0, r0 = fast.checks, ref.checks
            a = fast.piece_valid(states, times, coarse=False)
            b = ref.path_valid(states, times)
            assert a == b
            assert fast.checks - c0 == ref.checks - r0
        proved += fast.certified
    if method == "discrete":
        assert proved > 0  # the certificate was used


# ----------------------------------------------------------------------------- roll-outs
def _edges_equal(a, b, atol: float) -> None:
    assert a.states.shape == b.states.shape
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=atol)
    np.testing.assert_array_equal(a.times, b.times)
    for name in ("reached", "collided", "stuck", "stalled", "steps", "breaks"):
        assert getattr(a, name) == getattr(b, name), name
    if a.h is not None:
        np.testing.assert_allclose(a.h, b.h, rtol=0, atol=max(atol, 1e-12) * 10)


@pytest.mark.parametrize("method", ["discrete", "certified"])
@pytest.mark.parametrize("kind", ["lqr", "learned"])
def test_fast_rollout_gives_the_reference_edges(robot, method, kind) -> None:
    rng = np.random.default_rng(6)
    certified = 0
    for scene in range(3):
        world = CollisionWorld(robot, test_scene(rng))
        validator = MotionValidator(world, MotionCheckSettings(check=method, resolution=0.03))
        ref_validator = MotionValidator(copy.deepcopy(world), validator.settings)
        stall = 12 if scene == 2 else None
        if kind == "lqr":
            fast = ControllerSteer(stall_window=stall)
            ref = ControllerSteer(stall_window=stall)
            atol = 0.0  # bit for bit
        else:
            qp = learned_filter(robot, rng)
            fast = ControllerSteer(qp, observe=SignedDistanceObservation(world).observe,
                                   stall_window=stall)
            ref = ControllerSteer(numpy_copy(qp), stall_window=stall,
                                  observe=SignedDistanceObservation(ref_validator.world).observe)
            atol = 0.0 if qp._fused is None else 1e-9  # round-off of the network's sums
        for _ in range(8):
            q0 = robot.sample_uniform(rng)
            if world.in_collision(q0):
                continue
            target = robot.sample_uniform(rng)
            is_goal = bool(rng.random() < 0.3)
            c0, r0 = validator.checks, ref_validator.checks
            a = fast.extend(q0, 0.0, target, validator, rng, is_goal)
            b = reference_extend(ref, q0, 0.0, target, ref_validator, rng, is_goal)
            _edges_equal(a, b, atol)
            assert validator.checks - c0 == ref_validator.checks - r0
        certified += validator.certified
    if kind == "learned" and method == "discrete":
        assert certified > 0  # the observation served as a certificate


def test_numpy_kernels_switch_gives_the_reference_bit_for_bit() -> None:
    """``CBFINC_KERNELS=numpy``: no kernel, and the learned roll-out is the reference's."""
    script = r"""
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
from cbfinc.compiled import cbf_qp_kernel as _cbf_qp_kernel, rollout_kernels as _rollout_kernels
from cbfinc.compiled import piece_kernels as _piece_kernels
from cbfinc.geometry import CollisionWorld, MotionValidator, MotionCheckSettings
from cbfinc.geometry.observation import SignedDistanceObservation
from cbfinc.planning import ControllerSteer
from cbfinc.robots import load_robot
from cbfinc.scene import test_scene
from test_fast_rollout import learned_filter, numpy_copy
from rollout_reference import reference_extend
assert not (_cbf_qp_kernel.USE_NUMBA or _rollout_kernels.USE_NUMBA or _piece_kernels.USE_NUMBA)
assert _rollout_kernels.hold_piece is _rollout_kernels.hold_piece_numpy
robot = load_robot("panda")
rng = np.random.default_rng(7)
world = CollisionWorld(robot, test_scene(rng))
v1 = MotionValidator(world, MotionCheckSettings(check="discrete"))
w2 = CollisionWorld(robot, world.scene)
v2 = MotionValidator(w2, v1.settings)
qp = learned_filter(robot, rng)
assert qp._fused is None
fast = ControllerSteer(qp, observe=SignedDistanceObservation(world).observe)
ref = ControllerSteer(numpy_copy(qp), observe=SignedDistanceObservation(w2).observe)
n = 0
for _ in range(10):
    q0 = robot.sample_uniform(rng)
    if world.in_collision(q0):
        continue
    target = robot.sample_uniform(rng)
    a = fast.extend(q0, 0.0, target, v1, rng)
    b = reference_extend(ref, q0, 0.0, target, v2, rng)
    assert np.array_equal(a.states, b.states) and a.collided == b.collided, "differs"
    n += a.steps
assert v1.checks == v2.checks
assert fast.fallback_reason.startswith("kernels: numba is off"), fast.fallback_reason
assert qp.compiled_spec().part == "kernels" and "numba is off" in str(world.compiled_spec())
print("ok", n)
"""
    here = Path(__file__).parent
    env = dict(os.environ, CBFINC_KERNELS="numpy",
               PYTHONPATH=os.pathsep.join([str(here.parent / "src"), str(here)]))
    out = subprocess.run([sys.executable, "-c", script, str(here)], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("ok")
