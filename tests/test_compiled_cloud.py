"""The compiled point-cloud steer (compiled/cloud_rollout.py) against the step-by-step one.

* the grid index's K nearest slots per link are the brute-force set (``link_distance`` +
  ``argpartition``), for the shipped clouds and for 16k-point ones, cold or warm started;
* one compiled control step gives the step-by-step observation's point sets exactly, and h,
  dh/dq and u to float32 round-off: |Δh| <= 1e-5 (1 + |h|), |Δ dh/dq|∞ <= 1e-5 (1 + |dh/dq|∞),
  |Δu|∞ <= 1e-5 rad/s (measured: 4e-7, 1e-6 and 2.3e-6 on 200 Panda states);
* whole extensions and plans with the compiled loop equal the step-by-step ones (edge flags and
  lengths exactly, states to 1e-6 rad; the same trees);
* a setting the loop does not cover keeps the step-by-step path, with its reason.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import cbfinc
import cbfinc.planning.steer as steer_module
from cbfinc.compiled import CloudCbfQpSpec, LinkCloudSpec, NotCompiled
from cbfinc.compiled.cloud_index import build_grid, nearest_slots, nearest_tracked
from cbfinc.compiled.cloud_rollout import SKIN, cloud_cbf_step, cloud_scratch, obs_arrays
from cbfinc.compiled.obs_kernels import LINK_DISTANCE
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator
from cbfinc.methods import get_method, get_profile, load_artefacts, make_steer
from cbfinc.methods.ocbf import OcbfSteerSettings
from cbfinc.planning import ControllerSteer
from cbfinc.scene import Box, Scene

#: ocbf-rrt's steer with the compiled roll-out loop (ocbf-rrt keeps it off by default)
COMPILED = OcbfSteerSettings(compiled_rollout=True)

pytestmark = pytest.mark.skipif(build_grid is None, reason="numba is off")


@pytest.fixture(scope="module")
def ocbf(request):
    """(robot, its oCBF artefacts, a shipped hard problem) per robot name."""
    cache = {}

    def get(name):
        if name not in cache:
            robot = request.getfixturevalue(f"{name}_robot")
            cache[name] = (robot, load_artefacts(get_method("ocbf-rrt"), robot),
                           get_profile(name).problem_set("hard")[0])
        return cache[name]
    return get


def _brute(points, cand, R, o, builder, K):
    d = LINK_DISTANCE(points, cand, R, o, builder._sphere_c, builder._sphere_r,
                      builder._sphere_start)
    return cand[np.argpartition(d, K - 1, axis=1)[:, :K]]


@pytest.mark.parametrize("name", ["panda", "magician"])
@pytest.mark.parametrize("n_points", [1024, 16384])
def test_grid_index_gives_the_brute_force_sets(ocbf, name, n_points):
    robot, art, p = ocbf(name)
    world = CollisionWorld(robot, p.scene)
    obs = art["ocbf_model"].inputs.observation(robot, world)
    if n_points != obs.n_points:
        obs = type(obs)(robot, p.scene, n_points=n_points, seed=3,
                        link_settings=obs.links.settings)
    spec = obs.compiled_spec()
    assert isinstance(spec, LinkCloudSpec)
    b, cloud, K = obs.links, obs.cloud(), spec.k
    cand = np.flatnonzero(cloud.valid)
    g = spec.grid
    assert np.array_equal(np.sort(g.order), cand)
    rng = np.random.default_rng(1)
    out = np.empty(K, dtype=np.int64)
    best = np.empty(K)
    stamp = np.zeros(len(cloud) + 1, dtype=np.int64)
    link = np.repeat(np.arange(len(b.joints)), np.diff(spec.sphere_start))
    for q in robot.sample_uniform(rng, 30):
        R, o, _ = b.frames(q)
        want = _brute(cloud.points, cand, R, o, b, K)
        centres = np.einsum("sij,sj->si", R[link], spec.sphere_c) + o[link]
        for li in range(len(b.joints)):
            # warm starts: K distinct random slots, then the answer itself
            out[:] = rng.choice(cand, K, replace=False)
            for _ in range(2):
                nearest_slots(cloud.points, g.lower, g.cell, g.dims, g.start, g.order,
                              centres, spec.sphere_r, spec.sphere_start[li],
                              spec.sphere_start[li + 1], K, out, best, stamp)
                assert set(out.tolist()) == set(want[li].tolist())
                assert np.all(np.diff(best) >= 0)


@pytest.mark.parametrize("name", ["panda", "magician"])
def test_neighbour_lists_give_the_brute_force_sets_along_a_path(ocbf, name):
    robot, art, p = ocbf(name)
    world = CollisionWorld(robot, p.scene)
    obs = art["ocbf_model"].inputs.observation(robot, world)
    spec = obs.compiled_spec()
    b, cloud, K = obs.links, obs.cloud(), spec.k
    g, cand = spec.grid, np.flatnonzero(cloud.valid)
    L = len(b.joints)
    out = np.tile(g.order[:K], (L, 1))
    best, stamp = np.empty(K), np.zeros(len(cloud) + 1, dtype=np.int64)
    near = np.full((L, 513), -1, dtype=np.int64)
    built = np.zeros((len(spec.sphere_r), 3))
    link = np.repeat(np.arange(L), np.diff(spec.sphere_start))
    rng = np.random.default_rng(4)
    q0, q1 = robot.sample_uniform(rng, 2)
    served = 0
    for s in np.linspace(0.0, 1.0, 80):  # small steps (and a few rebuilds) along a line
        q = q0 + s * (q1 - q0)
        R, o, _ = b.frames(q)
        want = _brute(cloud.points, cand, R, o, b, K)
        centres = np.einsum("sij,sj->si", R[link], spec.sphere_c) + o[link]
        before = built.copy()
        for li in range(L):
            s0, s1 = spec.sphere_start[li], spec.sphere_start[li + 1]
            nearest_tracked(cloud.points, g.lower, g.cell, g.dims, g.start, g.order, centres,
                            spec.sphere_r, s0, s1, K, out[li], best, stamp, near[li],
                            built[s0:s1], SKIN)
            assert set(out[li].tolist()) == set(want[li].tolist())
            served += bool(np.array_equal(before[s0:s1], built[s0:s1]))
    assert served > L * 20  # many answers came from the lists (the rest: rebuilds)


def test_few_candidates_are_repeated_in_order_of_distance(panda_robot):
    points = np.random.default_rng(2).uniform(-1, 1, (10, 3))
    cand = np.array([1, 4, 7])
    g = build_grid(points, cand)
    centres, radii = np.zeros((1, 3)), np.array([0.05])
    out, best, stamp = np.zeros(5, dtype=np.int64), np.empty(5), np.zeros(11, dtype=np.int64)
    nearest_slots(points, g.lower, g.cell, g.dims, g.start, g.order, centres, radii, 0, 1, 5,
                  out, best, stamp)
    d = np.linalg.norm(points[cand], axis=1) - 0.05
    assert out.tolist() == cand[np.argsort(d, kind="stable")[np.arange(5) % 3]].tolist()


@pytest.mark.parametrize("name", ["panda", "magician"])
def test_compiled_step_equals_the_step_by_step_one(ocbf, name):
    robot, art, p = ocbf(name)
    world = CollisionWorld(robot, p.scene)
    steer = make_steer("ocbf-rrt", robot, world, artefacts=art, settings=COMPILED)
    controller, observation = steer.controller, steer.observe.__self__
    spec, seen = controller.compiled_spec(), observation.compiled_spec()
    assert isinstance(spec, CloudCbfQpSpec) and isinstance(seen, LinkCloudSpec)
    n = robot.n_dof
    scratch = cloud_scratch(seen, spec.barrier, n)
    grad, u, u_nom = np.empty(n), np.empty(n), np.empty(n)
    rng = np.random.default_rng(5)
    goal = robot.sample_uniform(rng, 1)[0]
    for q in robot.sample_uniform(rng, 60):
        status, h = cloud_cbf_step(q, goal, obs_arrays(seen), seen.grid.cell, seen.k,
                                   seen.floor, spec.barrier.arrays, spec.nominal.gain,
                                   spec.nominal.u_max, spec.alpha, spec.penalty, scratch, grad,
                                   u, u_nom)
        assert status == 0
        o = observation.observe(q, 0.0)
        assert np.array_equal(np.sort(scratch[9], axis=1), np.sort(o.indices, axis=1))
        np.testing.assert_allclose(scratch[10], o.features, rtol=0, atol=1e-12)
        h_ref, g_ref = controller.barrier.value_and_grad(q, o)
        cs = controller.step(q, o, goal, 0.0)
        assert abs(h - h_ref) <= 1e-5 * (1 + abs(h_ref))
        assert np.max(np.abs(grad - g_ref)) <= 1e-5 * (1 + np.max(np.abs(g_ref)))
        assert np.max(np.abs(u - cs.u)) <= 1e-5
        np.testing.assert_allclose(u_nom, cs.u_nominal, rtol=0, atol=1e-12)


def _python_only(monkeypatch):
    monkeypatch.setattr(steer_module, "compiled_rollout",
                        lambda c, o, v: NotCompiled("kernels", "off for the test"))


@pytest.mark.parametrize("name, method", [("panda", "discrete"), ("magician", "certified")])
def test_compiled_extensions_equal_the_step_by_step_ones(ocbf, name, method, monkeypatch):
    robot, art, p = ocbf(name)
    world = CollisionWorld(robot, p.scene)
    validator = MotionValidator(world, MotionCheckSettings(check=method))
    rng = np.random.default_rng(11)
    starts = [q for q in robot.sample_uniform(rng, 40) if not world.in_collision(q)][:12]
    targets = robot.sample_uniform(rng, len(starts))
    edges = {}
    for mode in ("compiled", "python"):
        if mode == "python":
            _python_only(monkeypatch)
        steer = make_steer("ocbf-rrt", robot, world, artefacts=art, settings=COMPILED)
        checks0 = validator.checks
        edges[mode] = [steer.extend(q, 0.0, t, validator, rng) for q, t in zip(starts, targets,
                                                                               strict=True)]
        edges[mode + " checks"] = validator.checks - checks0
        assert (steer.fallback_reason is None) == (mode == "compiled")
    assert edges["compiled checks"] == edges["python checks"]
    for a, b in zip(edges["compiled"], edges["python"], strict=True):
        assert (a.collided, a.reached, a.stuck, a.stalled, a.breaks, len(a.states)) == \
            (b.collided, b.reached, b.stuck, b.stalled, b.breaks, len(b.states))
        np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-6)
        assert (a.h is None) == (b.h is None)  # an edge that kept no motion has none
        if a.h is not None:
            np.testing.assert_allclose(a.h, b.h, rtol=1e-5, atol=1e-5)
    assert sum(len(e.states) > 1 for e in edges["compiled"]) >= 6  # most moved


def test_compiled_plans_equal_the_step_by_step_ones(ocbf, monkeypatch):
    robot, art, p = ocbf("magician")
    results = []
    for mode in ("compiled", "python"):
        if mode == "python":
            _python_only(monkeypatch)
        world = CollisionWorld(robot, p.scene)
        res = cbfinc.plan(robot, world, p.start, p.goal, method="ocbf-rrtc", seed=0,
                          max_explored=150, artefacts=art)
        results.append(res)
    a, b = results
    assert (a.success, a.tree_size, a.stop_reason) == (b.success, b.tree_size, b.stop_reason)
    np.testing.assert_allclose(a.tree.states, b.tree.states, rtol=0, atol=1e-6)


def test_uncovered_settings_keep_the_step_by_step_path(ocbf):
    robot, art, p = ocbf("magician")
    world = CollisionWorld(robot, p.scene)
    validator = MotionValidator(world)
    q = p.start

    def reason(settings=None, scene=None):
        w = world if scene is None else CollisionWorld(robot, scene)
        s = make_steer("ocbf-rrt", robot, w, artefacts=art, settings=settings or COMPILED)
        return str(s.compiled_loop(validator if scene is None else MotionValidator(w)))

    lidar = dataclasses.replace(COMPILED, observation="lidar")
    assert "LidarObservation has no compiled form" in reason(lidar)
    drift = dataclasses.replace(COMPILED, velocity_term=True)
    assert "velocity_term=True" in reason(drift)
    numeric = dataclasses.replace(COMPILED, lie_mode="numeric")
    assert "lie_mode='numeric'" in reason(numeric)
    # ocbf-rrt's default: the step-by-step path its shipped rows were made with
    assert "compiled=False" in reason(OcbfSteerSettings())
    moving = Scene((Box([0.3, 0.0, 0.2], [0.05, 0.05, 0.05], velocity=[0.0, 0.1, 0.0]),))
    assert "moving boxes" in reason(scene=moving)
    # the full observation of a static scene: the compiled loop runs (ocbf-rrtc's default)
    assert get_method("ocbf-rrtc").settings_for("magician", None).compiled_rollout
    s = make_steer("ocbf-rrtc", robot, world, artefacts=art)
    assert not isinstance(s.compiled_loop(validator), NotCompiled)
    s.extend(q, 0.0, p.goal, validator, np.random.default_rng(0))
    assert s.fallback_reason is None
    assert isinstance(s, ControllerSteer)
