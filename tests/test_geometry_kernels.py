"""Tests of cbfinc.compiled.bound_kernels and of how CollisionWorld uses them.

* The numba kernels and their pure-NumPy fallbacks give bit-identical bounds, thresholds and
  candidate lists on random inputs (random joint poses, bodies, boxes, with and without floor).
* Both agree with a textbook reference written here (rotation matrices, point-to-box distance),
  and the candidate list is exactly the pairs with bound <= T, sorted by (bound, slot).
* On the real robots, every bound is <= the exact coal distance of its pair and every per-pair
  upper bound (whose minimum is T) is >= it.
* A world on the NumPy kernels, or copying the joint poses instead of viewing them, or
  deep-copied, answers bit-identically to the default world.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from cbfinc.compiled import bound_kernels as _kernels
from cbfinc.geometry.clearance import Clearance, _clearance
from cbfinc.geometry.world import CollisionWorld
from cbfinc.robots.panda import panda
from cbfinc.robots.robot import Robot
from cbfinc.scene import Scene, test_scene

needs_numba = pytest.mark.skipif(not _kernels.USE_NUMBA, reason="numba is not installed")




# ----------------------------------------------------------------------------- random inputs


def _rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False  # the world's joint poses are read-only (one kernel signature)
    return a


@dataclasses.dataclass
class Inputs:
    """Random kernel inputs in the world's layout, with the per-slot reference quantities."""

    P: np.ndarray
    body_f: np.ndarray
    body_joint: np.ndarray
    box_f: np.ndarray
    scene_pid: np.ndarray
    self_ab: np.ndarray
    self_rsum: np.ndarray
    self_pid: np.ndarray
    # references: world centres, rotations and centres of the boxes
    R: list[np.ndarray]
    t: list[np.ndarray]
    box_rot: list[np.ndarray]
    box_c: list[np.ndarray]
    box_h: list[np.ndarray]
    has_floor: bool


def random_inputs(rng: np.random.Generator, n_joints: int = 6, n_bodies: int = 9,
                  n_boxes: int = 5, floor: bool = True) -> Inputs:
    R = [_rotation(rng) for _ in range(n_joints)]
    t = [rng.uniform(-1.0, 1.0, 3) for _ in range(n_joints)]
    P = _readonly(np.array([np.concatenate([Rj.T.ravel(), tj]) for Rj, tj in zip(R, t,
                                                                                  strict=True)]))
    centre = rng.uniform(-0.3, 0.3, (n_bodies, 3))
    radius = rng.uniform(0.0, 0.4, n_bodies)
    radius[0] = 0.0  # a point
    exempt = rng.random(n_bodies) < 0.3
    body_f = np.ascontiguousarray(np.column_stack([centre, radius, np.where(exempt, np.inf,
                                                                            0.0)]))
    body_joint = rng.integers(0, n_joints, n_bodies).astype(np.int64)
    box_rot = [_rotation(rng) for _ in range(n_boxes)]
    box_c = [rng.uniform(-1.5, 1.5, 3) for _ in range(n_boxes)]
    box_h = [rng.uniform(0.01, 0.5, 3) for _ in range(n_boxes)]
    box_f = np.zeros((n_boxes, 15))
    for k in range(n_boxes):
        box_f[k, 0:9] = box_rot[k].ravel()
        box_f[k, 9:12] = box_c[k] @ box_rot[k]
        box_f[k, 12:15] = box_h[k]
    n_cols = n_boxes + int(floor)
    scene_pid = np.arange(n_bodies * n_cols, dtype=np.int64)
    if floor:
        scene_pid.reshape(n_bodies, n_cols)[exempt, n_boxes] = -1
    ab = np.array([(a, b) for a in range(n_bodies) for b in range(a + 2, n_bodies)],
                  dtype=np.int64).reshape(-1, 2)
    self_rsum = radius[ab[:, 0]] + radius[ab[:, 1]]
    self_pid = np.arange(len(ab), dtype=np.int64) + 1000
    return Inputs(P, body_f, body_joint, box_f, scene_pid, ab, self_rsum, self_pid, R, t,
                  box_rot, box_c, box_h, floor)


def reference_scene(x: Inputs) -> tuple[np.ndarray, np.ndarray]:
    """(B * n_cols,) lower and upper bounds, textbook formulas, one pair at a time."""
    lbs, ubs = [], []
    for i in range(len(x.body_f)):
        j = x.body_joint[i]
        c = x.R[j] @ x.body_f[i, :3] + x.t[j]
        r = x.body_f[i, 3]
        for Rk, ck, hk in zip(x.box_rot, x.box_c, x.box_h, strict=True):
            e = np.abs(Rk.T @ (c - ck)) - hk
            outside = float(np.linalg.norm(np.maximum(e, 0.0)))
            lbs.append(outside + min(float(e.max()), 0.0) - r)
            ubs.append(outside + r)
        if x.has_floor:
            exempt = math.isinf(x.body_f[i, 4])
            lbs.append(math.inf if exempt else c[2] - r)
            ubs.append(math.inf if exempt else c[2] + r)
    return np.array(lbs), np.array(ubs)


def reference_self(x: Inputs) -> tuple[np.ndarray, np.ndarray]:
    C = np.array([x.R[j] @ x.body_f[i, :3] + x.t[j] for i, j in enumerate(x.body_joint)])
    dist = np.linalg.norm(C[x.self_ab[:, 0]] - C[x.self_ab[:, 1]], axis=1)
    return dist - x.self_rsum, dist + x.self_rsum


def run_scene(k, x: Inputs):
    n_slots = len(x.scene_pid)
    lb, pid, clb = np.empty(n_slots), np.empty(n_slots, np.int64), np.empty(n_slots)
    n, T = k.scene_candidates(x.P, x.body_f, x.body_joint, x.box_f, x.scene_pid, lb, pid, clb)
    return n, T, lb, pid[:n], clb[:n]


def run_self(k, x: Inputs):
    S = len(x.self_pid)
    lb, pid, clb = np.empty(S), np.empty(S, np.int64), np.empty(S)
    n, T = k.self_candidates(x.P, x.body_f, x.body_joint, x.self_ab, x.self_rsum, x.self_pid,
                             lb, pid, clb)
    return n, T, lb, pid[:n], clb[:n]


def run_hit(k, x: Inputs, margin: float, do_self: bool):
    out = np.empty(len(x.scene_pid) + len(x.self_pid), np.int64)
    n, n_all = k.hit_candidates(x.P, x.body_f, x.body_joint, x.box_f, x.scene_pid, margin,
                                x.self_ab, x.self_rsum, x.self_pid, do_self, out)
    return n, n_all, out[:n_all]


def _close(a: float, b: float) -> bool:
    return a == b or abs(a - b) <= 1e-12  # inf == inf included


def _same(a, b) -> bool:
    return all(np.array_equal(u, v) for u, v in zip(a, b, strict=True))


CASES = [dict(), dict(floor=False), dict(n_boxes=0), dict(n_boxes=1, n_bodies=3, n_joints=1),
         dict(n_boxes=12, n_bodies=20, n_joints=9)]


# ----------------------------------------------------------------------------- kernels


@needs_numba
def test_numba_kernels_are_the_default() -> None:
    assert _kernels.KERNELS is _kernels.NUMBA
    world = CollisionWorld(panda(), test_scene(np.random.default_rng(0)))
    assert world._k_scene is _kernels.scene_candidates_numba


@needs_numba
@pytest.mark.parametrize("case", range(len(CASES)))
def test_numba_and_numpy_kernels_are_bit_identical(case: int) -> None:
    rng = np.random.default_rng(100 + case)
    for _ in range(40):
        x = random_inputs(rng, **CASES[case])
        assert _same(run_scene(_kernels.NUMBA, x), run_scene(_kernels.NUMPY, x))
        assert _same(run_self(_kernels.NUMBA, x), run_self(_kernels.NUMPY, x))
        for margin in (0.0, 0.05, -0.05, 0.5):
            for do_self in (True, False):
                assert _same(run_hit(_kernels.NUMBA, x, margin, do_self),
                             run_hit(_kernels.NUMPY, x, margin, do_self))


@pytest.mark.parametrize("kernels", ["numba", "numpy"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_kernels_match_reference_formulas(kernels: str, case: int) -> None:
    k = _kernels.NUMPY if kernels == "numpy" else _kernels.NUMBA
    if k is None:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(200 + case)
    for _ in range(25):
        x = random_inputs(rng, **CASES[case])
        ref_lb, ref_ub = reference_scene(x)
        n, T, lb, pid, clb = run_scene(k, x)
        np.testing.assert_allclose(lb, ref_lb, rtol=0, atol=1e-12)
        assert _close(T, float(ref_ub.min(initial=np.inf)))
        # the candidates: exactly the finite bounds <= T, sorted by (bound, slot)
        slots = [s for s in range(len(lb)) if lb[s] <= T and np.isfinite(lb[s])]
        slots.sort(key=lambda s: (lb[s], s))
        assert pid.tolist() == x.scene_pid[slots].tolist()
        assert clb.tolist() == lb[slots].tolist()
        assert np.all(np.isinf(lb[x.scene_pid < 0]))
        if np.isfinite(T):
            assert n >= 1  # the pair attaining T always qualifies
        ref_lb, ref_ub = reference_self(x)
        n, T, lb, pid, clb = run_self(k, x)
        np.testing.assert_allclose(lb, ref_lb, rtol=0, atol=1e-12)
        assert _close(T, float(ref_ub.min(initial=np.inf)))
        slots = sorted((s for s in range(len(lb)) if lb[s] <= T), key=lambda s: (lb[s], s))
        assert pid.tolist() == x.self_pid[slots].tolist()
        for margin in (0.0, 0.1):
            n_scene, n_all, out = run_hit(k, x, margin, True)
            scene_lb = run_scene(k, x)[2]
            assert out[:n_scene].tolist() == x.scene_pid[scene_lb < margin].tolist()
            assert out[n_scene:].tolist() == x.self_pid[lb < 0.0].tolist()
            assert run_hit(k, x, margin, False)[1] == n_scene


def test_kernels_agree_with_the_previous_numpy_formulas() -> None:
    """The formulas the world used before the kernels (a matrix product with the stacked box
    rotations), to within rounding."""
    rng = np.random.default_rng(300)
    k = _kernels.KERNELS
    for _ in range(20):
        x = random_inputs(rng)
        K = len(x.box_f)
        C = np.array([x.R[j] @ x.body_f[i, :3] + x.t[j] for i, j in enumerate(x.body_joint)])
        rot_stack = np.array(x.box_rot).transpose(1, 2, 0).reshape(3, -1)
        offset = np.einsum("ki,kij->kj", np.array(x.box_c), np.array(x.box_rot)).T.ravel()
        e = np.abs(C @ rot_stack - offset) - np.array(x.box_h).T.ravel()
        p = np.maximum(e, 0.0) ** 2
        box_lb = np.sqrt(p[:, :K] + p[:, K:2 * K] + p[:, 2 * K:])
        box_lb += np.minimum(np.maximum(np.maximum(e[:, :K], e[:, K:2 * K]), e[:, 2 * K:]), 0.0)
        old = np.concatenate((box_lb, (C[:, 2] + x.body_f[:, 4])[:, None]), axis=1)
        old -= x.body_f[:, 3:4]
        lb = run_scene(k, x)[2]
        np.testing.assert_allclose(lb, old.ravel(), rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- real robots


def test_bounds_are_below_exact_distances(robot: Robot) -> None:
    """Per pair: lower bound <= exact coal distance <= upper bound (so T >= the minimum)."""
    rng = np.random.default_rng(400)
    slack = 1e-9  # GJK's tolerance
    for s in range(3):
        world = CollisionWorld(robot, test_scene(rng) if s else Scene(test_scene(rng).boxes,
                                                                       floor=False))
        for q in robot.sample_uniform(rng, 25):
            P = world._place(q, None, False)
            n, T = world._scene_candidates(P)
            lb = world._lb.copy()
            for slot, pid in enumerate(world._scene_pid.tolist()):
                if pid < 0:
                    assert lb[slot] == np.inf
                    continue
                d = pin.computeDistance(world._gm, world._gd, pid).min_distance
                assert lb[slot] <= d + slack
            exact = [pin.computeDistance(world._gm, world._gd, int(p)).min_distance
                     for p in world._scene_pid if p >= 0]
            assert min(exact) <= T + slack
            n, T = world._self_candidates(P)
            for m, pid in enumerate(world._self_pid.tolist()):
                d = pin.computeDistance(world._gm, world._gd, pid).min_distance
                assert world._self_lb[m] <= d + slack
            if len(world._self_pid):
                assert world.self_distance_all_pairs(q) <= T + slack


def _answers(world: CollisionWorld, Q: np.ndarray) -> list:
    out = []
    for q in Q:
        c = world.clearance(q)
        sc = world.self_clearance(q)
        out.append([c.distance, c.body, c.obstacle, c.p_robot, c.p_other, c.normal, c.grad_q,
                    world.distance(q), world.in_collision(q),
                    world.in_collision(q, margin=0.03), world.min_distance(q),
                    None if sc is None else (sc.distance, sc.body, sc.obstacle, sc.grad_q)])
    return out


def _bitwise_equal(a: list, b: list) -> bool:
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            if isinstance(u, tuple):
                if not _bitwise_equal([u], [v]):
                    return False
            elif isinstance(u, np.ndarray):
                if not np.array_equal(u, v):
                    return False
            elif u != v:
                return False
    return True


def test_world_on_numpy_kernels_answers_identically(robot: Robot) -> None:
    rng = np.random.default_rng(500)
    scene = test_scene(rng)
    Q = robot.sample_uniform(rng, 40)
    fast, slow = CollisionWorld(robot, scene), CollisionWorld(robot, scene)
    slow._use_kernels(_kernels.NUMPY)
    # both see the same query sequence, so pinocchio's GJK warm starts stay in step
    assert _bitwise_equal(_answers(fast, Q), _answers(slow, Q))


def test_joint_pose_view(robot: Robot) -> None:
    rng = np.random.default_rng(600)
    scene = test_scene(rng)
    world = CollisionWorld(robot, scene)
    assert world._P is not None, "the in-place view of data.oMi should be available"
    assert not world._P.flags.writeable
    for q in robot.sample_uniform(rng, 5):
        world._place(q, None, False)
        assert np.array_equal(world._P, world._copy_poses())
    copied = CollisionWorld(robot, scene)
    copied._P = None  # the fallback: copy the poses on every query
    Q = robot.sample_uniform(rng, 30)
    assert _bitwise_equal(_answers(CollisionWorld(robot, scene), Q), _answers(copied, Q))


def test_deepcopy_views_its_own_data(robot: Robot) -> None:
    rng = np.random.default_rng(700)
    world = CollisionWorld(robot, test_scene(rng))
    q1, q2 = robot.sample_uniform(rng, 2)
    world.distance(q1)
    twin = copy.deepcopy(world)
    assert twin._P is not None and twin._data is not world._data
    twin.distance(q2)  # must not be seen through the original's poses, nor vice versa
    assert np.array_equal(world._P, CollisionWorld(robot, world.scene)._place(q1, None,
                                                                              False))
    assert twin.distance(q2) == pytest.approx(world.distance(q2), abs=1e-9)
    assert twin.distance(q1) == pytest.approx(world.distance_all_pairs(q1), abs=1e-9)


def test_search_continues_past_the_threshold(robot: Robot) -> None:
    """If coal's best distance ended above T, the pairs beyond T are still visited in order."""
    rng = np.random.default_rng(800)
    world = CollisionWorld(robot, test_scene(rng))
    for q in robot.sample_uniform(rng, 20):
        P = world._place(q, None, False)
        n, T = world._scene_candidates(P)
        full = world._search(n, T, world._lb, world._scene_pid, world._cand_pid,
                             world._cand_lb)
        # pretend the list stopped after its first pair, with T at that pair's bound
        cut = world._search(1, float(world._cand_lb[0]), world._lb, world._scene_pid,
                            world._cand_pid, world._cand_lb)
        assert cut[1] == full[1] and cut[0] == pytest.approx(full[0], abs=1e-9)
        assert full[0] == pytest.approx(world.distance_all_pairs(q), abs=1e-9)


def test_fast_clearance_constructor() -> None:
    a, b, n, g = np.zeros(3), np.ones(3), np.array([0.0, 0.0, 1.0]), np.arange(7.0)
    fast = _clearance(0.25, 3, "link3", -1, False, a, b, n, g)
    slow = Clearance(0.25, 3, "link3", -1, False, a, b, n, g)
    assert type(fast) is Clearance
    assert dataclasses.asdict(fast).keys() == dataclasses.asdict(slow).keys()
    for f in dataclasses.fields(Clearance):
        assert getattr(fast, f.name) is getattr(slow, f.name)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.distance = 1.0  # type: ignore[misc]
    assert dataclasses.replace(fast, distance=0.5).distance == 0.5
    assert repr(fast) == repr(slow)


def test_min_distance_reuses_the_last_scene_distance_exactly() -> None:
    """The one-entry memo (last observed scene distance) never changes an answer."""
    from cbfinc.robots import load_robot
    from cbfinc.scene import test_scene

    robot = load_robot("panda")
    rng = np.random.default_rng(7)
    world = CollisionWorld(robot, test_scene(rng))
    fresh = CollisionWorld(robot, world.scene)
    for q in robot.sample_uniform(rng, 40):
        world.clearance(q)  # the observation a controller makes first
        assert world.min_distance(q) == pytest.approx(fresh.min_distance(q), abs=1e-9)
        q2 = q + 1e-3  # a different state must not hit the memo
        assert world.min_distance(q2) == pytest.approx(fresh.min_distance(q2), abs=1e-9)


def test_public_queries_accept_lists_and_name_a_wrong_length() -> None:
    from cbfinc.errors import InvalidInputError
    from cbfinc.robots import load_robot
    from cbfinc.scene import test_scene

    robot = load_robot("panda")
    world = CollisionWorld(robot, test_scene(np.random.default_rng(1)))
    q = [0.0, -0.6, 0.0, -2.2, 0.0, 1.6, 0.8]
    assert world.min_distance(q) == pytest.approx(world.min_distance(np.array(q)), abs=1e-9)
    assert world.distance(q) == pytest.approx(world.distance(np.array(q)), abs=1e-9)
    with pytest.raises(InvalidInputError, match="needs 7 joint values"):
        world.clearance([0.0, 1.0])
