"""Tests of cbfinc.geometry: exact distances, culling, gradients, collision and motion checks.

Every answer of :class:`CollisionWorld` is checked against something that does not share its
shortcuts: its own all-pairs references (culling), coal pair queries built here from the robot's
body poses (an independent path through the kinematics), closed-form cases (a box translated
along the normal, the floor's distance as the lowest hull point), finite differences (gradients),
static copies of a moving scene, and a fine-step re-check (certified motion).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import coal
import numpy as np
import pytest

from cbfinc.geometry import (
    FLOOR,
    CollisionWorld,
    MotionCheckSettings,
    MotionValidator,
    dense_recheck,
)
from cbfinc.robots.panda import panda
from cbfinc.robots.robot import Robot
from cbfinc.scene import Box, Scene, controller_scene, test_scene, training_scene

#: Agreement between two evaluations of one pair. coal's GJK stops at a relative tolerance of
#: 1e-6 and pinocchio warm-starts it from the pair's previous query, so the same pair can answer
#: differently, by up to ~1e-6 m, depending on call history (see
#: test_distance_is_a_function_of_q below); EPA penetration depths vary by ~1e-7.
TOL = 2e-6

# world.py sets the deprecated DistanceRequest.enable_nearest_points (reported)
pytestmark = pytest.mark.filterwarnings("ignore:enable_nearest_points:DeprecationWarning")




# ----------------------------------------------------------------------------- references


def _request() -> coal.DistanceRequest:
    """A fresh, tight request: no warm start, GJK converged far below the world's 1e-6."""
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = 1e-12
    return req


def _tf(H: np.ndarray) -> coal.Transform3s:
    return coal.Transform3s(np.ascontiguousarray(H[:3, :3]), np.ascontiguousarray(H[:3, 3]))


def _obstacles(scene: Scene) -> list[tuple[coal.CollisionGeometry, coal.Transform3s]]:
    """The scene's boxes (then the floor, if any) as coal shapes with world transforms."""
    out = []
    for b in scene.boxes:
        shape = coal.Box(*(2.0 * np.asarray(b.half_extents)))
        out.append((shape, coal.Transform3s(np.array(b.rotation), np.array(b.center))))
    if scene.floor:
        out.append((coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0), coal.Transform3s()))
    return out


def coal_scene_matrix(robot: Robot, scene: Scene, q: np.ndarray) -> np.ndarray:
    """(B, n_obstacles) signed distances from direct coal calls (inf: floor-exempt pair)."""
    poses = robot.body_poses(q)
    obstacles = _obstacles(scene)
    D = np.full((len(robot.bodies), len(obstacles)), np.inf)
    req = _request()
    for i, body in enumerate(robot.bodies):
        T = _tf(poses[i])
        for k, (shape, T2) in enumerate(obstacles):
            if scene.floor and k == len(obstacles) - 1 and i in robot.floor_exempt:
                continue
            D[i, k] = coal.distance(body.shape, T, shape, T2, req, coal.DistanceResult())
    return D


def coal_self_distances(robot: Robot, q: np.ndarray) -> np.ndarray:
    """(P,) signed distances of ``robot.self_pairs`` from direct coal calls."""
    poses = robot.body_poses(q)
    req = _request()
    out = np.empty(len(robot.self_pairs))
    for m, (a, b) in enumerate(robot.self_pairs):
        out[m] = coal.distance(robot.bodies[a].shape, _tf(poses[a]), robot.bodies[b].shape,
                               _tf(poses[b]), req, coal.DistanceResult())
    return out


def lowest_z(robot: Robot, q: np.ndarray, body: int) -> float:
    """Exact lowest world z of a body: hull points, or the closed form of a round primitive."""
    b = robot.bodies[body]
    H = robot.joint_poses(q)[b.joint]
    shape = b.shape
    if isinstance(shape, coal.Cylinder | coal.Capsule | coal.Sphere):
        G = H @ b.placement
        cz, az = G[2, 3], G[2, 2]  # centre height, z component of the shape's axis
        if isinstance(shape, coal.Sphere):
            return float(cz - shape.radius)
        if isinstance(shape, coal.Capsule):
            return float(cz - shape.halfLength * abs(az) - shape.radius)
        return float(cz - shape.halfLength * abs(az)
                     - shape.radius * math.sqrt(max(0.0, 1.0 - az * az)))
    # convex hulls and boxes: the hull's own points are its vertices
    return float(np.min(b.points @ H[:3, :3].T[:, 2] + H[2, 3]))


def point_box_signed_distance(p: np.ndarray, box: Box) -> float:
    e = np.abs(box.to_local(p[None])[0]) - box.half_extents
    return float(np.linalg.norm(np.maximum(e, 0.0)) + min(float(np.max(e)), 0.0))


def second_gap(values: np.ndarray) -> float:
    """Gap between the smallest and the second smallest finite value (inf with one value)."""
    v = np.sort(values[np.isfinite(values)].ravel())
    return float(v[1] - v[0]) if len(v) > 1 else np.inf


def mixed_configs(robot: Robot, world: CollisionWorld, rng: np.random.Generator, n: int,
                  n_free: int, tries: int = 2000) -> np.ndarray:
    """(≤ n, dof) configurations: up to ``n_free`` collision-free ones, the rest uniform."""
    free, other = [], []
    for _ in range(tries):
        q = robot.sample_uniform(rng)
        if len(free) < n_free and not world.in_collision(q):
            free.append(q)
        elif len(other) < n - n_free:
            other.append(q)
        if len(free) >= n_free and len(other) >= n - n_free:
            break
    return np.array(free + other)


def roomy_test_scene(robot: Robot, rng: np.random.Generator, min_free: float = 0.05,
                     make: Callable[[np.random.Generator], Scene] = test_scene) -> Scene:
    """A test scene in which at least ``min_free`` of uniform configurations are free (some
    scenes block the Magician's whole workspace)."""
    for _ in range(100):
        scene = make(rng)
        world = CollisionWorld(robot, scene)
        free = np.mean([not world.in_collision(q) for q in robot.sample_uniform(rng, 100)])
        if free >= min_free:
            return scene
    raise AssertionError("no roomy scene found")


def free_config(robot: Robot, world: CollisionWorld, rng: np.random.Generator,
                tries: int = 5000) -> np.ndarray:
    for _ in range(tries):
        q = robot.sample_uniform(rng)
        if not world.in_collision(q):
            return q
    raise AssertionError("no collision-free configuration found")


# ----------------------------------------------------------------------------- culling


def test_culling_never_changes_the_answer(robot: Robot) -> None:
    rng = np.random.default_rng(11)
    n_free = n_hit = n_self_hit = 0
    for s in range(5):
        scene = roomy_test_scene(robot, rng) if s < 4 else training_scene(rng)
        world = CollisionWorld(robot, scene)
        for q in mixed_configs(robot, world, rng, 60, 30):
            d, ref = world.distance(q), world.distance_all_pairs(q)
            assert d == pytest.approx(ref, abs=TOL), (s, q.tolist())
            sd, sref = world.self_distance(q), world.self_distance_all_pairs(q)
            assert sd == pytest.approx(sref, abs=TOL), (s, q.tolist())
            assert world.min_distance(q) == pytest.approx(min(ref, sref), abs=TOL)
            assert world.clearance(q).distance == pytest.approx(ref, abs=TOL)
            n_free += d > 0
            n_hit += d < 0
            n_self_hit += sd < 0
    assert n_free >= 60 and n_hit >= 60  # ~300 configurations, both kinds well represented
    assert n_free + n_hit >= 290


def test_self_clearance_matches_self_distance(robot: Robot) -> None:
    rng = np.random.default_rng(12)
    world = CollisionWorld(robot, test_scene(rng))
    for q in robot.sample_uniform(rng, 50):
        c = world.self_clearance(q)
        assert c is not None and c.is_self
        assert c.distance == pytest.approx(world.self_distance(q), abs=TOL)
        assert c.body != c.obstacle
        assert {c.body, c.obstacle} in [set(p) for p in robot.self_pairs.tolist()]


# ----------------------------------------------------------------------------- references


def test_matches_direct_coal_queries(robot: Robot) -> None:
    """Distances equal coal pair queries built from ``body_poses``; witnesses lie on surfaces."""
    rng = np.random.default_rng(21)
    for _ in range(3):
        scene = roomy_test_scene(robot, rng)
        world = CollisionWorld(robot, scene)
        for q in mixed_configs(robot, world, rng, 30, 15):
            D = coal_scene_matrix(robot, scene, q)
            assert world.distance(q) == pytest.approx(D.min(), abs=TOL)
            S = coal_self_distances(robot, q)
            assert world.self_distance(q) == pytest.approx(S.min(), abs=TOL)
            c = world.clearance(q)
            col = len(scene.boxes) if c.obstacle == FLOOR else c.obstacle
            assert D[c.body, col] == pytest.approx(c.distance, abs=TOL)
            if c.distance <= 0:
                continue
            # witnesses: p_other on the obstacle's surface, p_robot on the body's surface
            if c.obstacle == FLOOR:
                assert abs(c.p_other[2]) < 1e-7
            else:
                box = scene.boxes[c.obstacle]
                assert abs(point_box_signed_distance(c.p_other, box)) < 1e-7
            probe = coal.Sphere(1e-9)
            G = robot.body_poses(q)[c.body]
            d_probe = coal.distance(robot.bodies[c.body].shape, _tf(G), probe,
                                    coal.Transform3s(np.eye(3), c.p_robot), _request(),
                                    coal.DistanceResult())
            assert abs(d_probe) < 1e-6


def test_box_translated_along_normal(robot: Robot) -> None:
    """One box, fixed q: moving the box by δ along the normal changes the distance by δ."""
    q = 0.5 * (robot.lower + robot.upper)
    poses = robot.body_poses(q)
    tip = poses[-1][:3, 3]
    rng = np.random.default_rng(31)
    checked = 0
    for _ in range(40):
        yaw = rng.uniform(0, 2 * math.pi)
        rot = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                        [0, 0, 1.0]])
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        center = tip + rng.uniform(0.15, 0.3) * direction
        half = rng.uniform(0.03, 0.08, size=3)
        box = Box(center, half, rot)
        world = CollisionWorld(robot, Scene((box,), floor=False))
        c = world.clearance(q)
        if c.distance < 0.06:
            continue
        gap = second_gap(coal_scene_matrix(robot, world.scene, q))
        for delta in (1e-3, 1e-2, 0.05):
            toward = Box(center + delta * c.normal, half, rot)  # normal points to the robot
            d_toward = CollisionWorld(robot, Scene((toward,), floor=False)).distance(q)
            # every other pair loses at most δ, the closest exactly δ: the minimum is d − δ
            assert d_toward == pytest.approx(c.distance - delta, abs=TOL)
            away = Box(center - delta * c.normal, half, rot)
            d_away = CollisionWorld(robot, Scene((away,), floor=False)).distance(q)
            if gap > 2 * delta:  # the closest pair stays the closest
                assert d_away == pytest.approx(c.distance + delta, abs=TOL)
            else:  # another body may come closer, by at most δ
                assert c.distance - delta - TOL <= d_away <= c.distance + delta + TOL
        checked += 1
    assert checked >= 10


def test_far_box_gives_floor_distance(robot: Robot) -> None:
    """With the only box far away, the distance is the lowest non-exempt hull point's z."""
    far = Box((20.0, 20.0, 0.5), (0.1, 0.1, 0.1))
    world = CollisionWorld(robot, Scene((far,), floor=True))
    rng = np.random.default_rng(41)
    exempt = set(robot.floor_exempt)
    for q in robot.sample_uniform(rng, 60):
        expected = min(lowest_z(robot, q, i) for i in range(len(robot.bodies)) if i not in exempt)
        assert world.distance(q) == pytest.approx(expected, abs=1e-7)
        c = world.clearance(q)
        assert c.obstacle == FLOOR and c.body not in exempt
        assert c.distance == pytest.approx(expected, abs=1e-7)
        assert c.normal == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)
        assert c.p_other[2] == pytest.approx(0.0, abs=1e-9)


def test_penetration_is_negative(robot: Robot) -> None:
    rng = np.random.default_rng(51)
    exempt = set(robot.floor_exempt)
    for _ in range(20):
        q = robot.sample_uniform(rng)
        poses = robot.joint_poses(q)
        i = int(rng.choice([k for k in range(len(robot.bodies)) if k not in exempt]))
        b = robot.bodies[i]
        center = poses[b.joint][:3, :3] @ b.sphere_center + poses[b.joint][:3, 3]
        scene = Scene((Box(center, (0.02, 0.02, 0.02)),), floor=False)
        world = CollisionWorld(robot, scene)
        d = world.distance(q)
        assert d < 0
        assert world.in_collision(q, self_collision=False)
        D = coal_scene_matrix(robot, scene, q)
        assert d == pytest.approx(D.min(), abs=TOL)
        assert D[i, 0] < 0
        c = world.clearance(q)
        assert c.distance == pytest.approx(d, abs=TOL)
        assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-9)
        # p_robot − p_other = d·normal holds in penetration too (so there the normal points
        # from p_robot to p_other: the docstring's "from p_other towards p_robot" is only
        # true when separated)
        assert c.p_robot - c.p_other == pytest.approx(c.distance * c.normal, abs=1e-6)
        # the normal is the direction in which moving the robot (here: the box backwards)
        # makes the distance grow
        eps = 1e-4
        moved = Scene((Box(center - eps * c.normal, (0.02, 0.02, 0.02)),), floor=False)
        d_moved = CollisionWorld(robot, moved).distance(q)
        assert d_moved > d


def test_sign_conventions_when_separated(robot: Robot) -> None:
    rng = np.random.default_rng(61)
    n = 0
    for _ in range(3):
        world = CollisionWorld(robot, test_scene(rng))
        for q in mixed_configs(robot, world, rng, 40, 40):
            c = world.clearance(q)
            if c.distance <= 1e-6:
                continue
            assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-9)
            assert c.p_robot - c.p_other == pytest.approx(c.distance * c.normal, abs=1e-7)
            assert not c.is_self
            assert c.link == robot.bodies[c.body].link
            s = world.self_clearance(q)
            if s is not None and s.distance > 1e-6:
                assert s.p_robot - s.p_other == pytest.approx(s.distance * s.normal, abs=1e-7)
            n += 1
    assert n >= 60


# ----------------------------------------------------------------------------- gradients


def _fd(f: Callable[[np.ndarray], float], q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return np.array([(f(q + h * e) - f(q - h * e)) / (2 * h) for e in np.eye(len(q))])


def _check_gradient_errors(errors: list[float]) -> None:
    """Most gradients match to ~1e-10; a few are limited by GJK's tolerance of 1e-6: witness
    points move within it (warm start, curved cylinders: error ~ sqrt(1e-6)), hence the
    looser bound on the worst case (see test_cylinder_gradient_accuracy)."""
    assert len(errors) >= 20
    assert float(np.median(errors)) < 1e-7
    assert float(np.percentile(errors, 80)) < 1e-5
    assert max(errors) < 2e-3


def test_clearance_gradient_matches_finite_differences(robot: Robot) -> None:
    """grad_q vs central differences (step 1e-6) of the scene distance, where one pair is the
    closest by at least 1e-4. The differenced distance is the tight coal reference: the world's
    own distance carries ~1e-6 of call-history noise, which a 1e-6 step turns into O(1) errors
    (see test_distance_is_a_function_of_q)."""
    rng = np.random.default_rng(71)
    errors = []
    for make in (training_scene, test_scene, training_scene):
        scene = roomy_test_scene(robot, rng, make=make)
        world = CollisionWorld(robot, scene)

        def reference(x: np.ndarray, scene: Scene = scene) -> float:
            return float(coal_scene_matrix(robot, scene, x).min())

        checked_here = 0
        for _ in range(400):
            if checked_here >= 10:
                break
            q = free_config(robot, world, rng)
            D = coal_scene_matrix(robot, scene, q)
            if D.min() < 1e-3 or second_gap(D) < 1e-4:
                continue  # near-tie between two pairs: not differentiable there
            c = world.clearance(q)
            assert c.grad_q is not None and c.grad_q.shape == (robot.n_dof,)
            errors.append(float(np.max(np.abs(c.grad_q - _fd(reference, q)))))
            checked_here += 1
    _check_gradient_errors(errors)


def test_self_clearance_gradient_matches_finite_differences(robot: Robot) -> None:
    rng = np.random.default_rng(81)
    world = CollisionWorld(robot, Scene((), floor=False))
    errors = []
    for q in robot.sample_uniform(rng, 600):
        S = coal_self_distances(robot, q)
        if S.min() < 1e-3 or second_gap(S) < 1e-4:
            continue
        c = world.self_clearance(q)
        assert c is not None and c.grad_q is not None
        fd = _fd(lambda x: float(coal_self_distances(robot, x).min()), q)
        errors.append(float(np.max(np.abs(c.grad_q - fd))))
        if len(errors) >= 25:
            break
    _check_gradient_errors(errors)


# Magician configuration 9.9 mm from one box, the closest pair being the round cylinder of
# link 4: GJK at coal's default tolerance 1e-6 put the witness ~1e-3 off on the curved surface
# (a regression test for the 1e-9 tolerance CollisionWorld now sets).
_CYL_Q = [-0.14599882818819054, 0.2542214603844565, 0.3962577049880404, 2.592523673428526]
_CYL_BOX = Box.from_quat([0.4671594941999323, 0.04845357194189359, 0.5476248801381257],
                         [0.08656679825144795, 0.05933112944205679, 0.17637901096666403],
                         [0.982825586189127, 0.0, 0.0, 0.1845368991069235])


def test_cylinder_gradient_accuracy(magician_robot: Robot) -> None:
    robot = magician_robot
    scene = Scene((_CYL_BOX,), floor=False)
    world = CollisionWorld(robot, scene)
    q = np.array(_CYL_Q)
    c = world.clearance(q)
    assert isinstance(robot.bodies[c.body].shape, coal.Cylinder)
    assert c.distance == pytest.approx(0.009868, abs=1e-5)
    fd = _fd(lambda x: float(coal_scene_matrix(robot, scene, x).min()), q)
    # GJK on a curved surface converges to ~4e-5 in the witness at tolerance 1e-9
    assert c.grad_q == pytest.approx(fd, abs=1e-4)


def test_gradient_flag_and_batched_forms(robot: Robot) -> None:
    rng = np.random.default_rng(91)
    world = CollisionWorld(robot, test_scene(rng))
    Q = robot.sample_uniform(rng, 25)
    batch = world.clearance_batch(Q)
    dist = world.distance_batch(Q)
    hits = world.in_collision_batch(Q, margin=0.02)
    for k, q in enumerate(Q):
        c = world.clearance(q)
        assert world.clearance(q, gradient=False).grad_q is None
        assert batch.distance[k] == pytest.approx(c.distance, abs=TOL)
        assert dist[k] == pytest.approx(c.distance, abs=TOL)
        # witness points move within GJK's tolerance between calls (and are not unique for
        # parallel faces), so the gradients agree only to ~1e-4
        assert batch.grad_q[k] == pytest.approx(c.grad_q, abs=1e-3)
        assert batch.body[k] == c.body and batch.obstacle[k] == c.obstacle
        assert hits[k] == world.in_collision(q, margin=0.02)


# Panda configuration at which a fresh world's self distance alternates between two values
# 9.5e-7 apart on repeated calls (GJK warm-started from the previous call, tolerance 1e-6).
_HISTORY_Q = [2.5060456704784415, 1.5139525773959437, 1.739495906067106, -1.8826914414271032,
              2.0760226700101145, 1.7057833502216488, -2.166182598356821]


def test_distance_is_a_function_of_q() -> None:
    world = CollisionWorld(panda(), Scene((), floor=False))
    q = np.array(_HISTORY_Q)
    values = [world.self_distance(q) for _ in range(4)]
    assert max(values) - min(values) < 1e-9


# Magician, hard problem 217: its link 4 (a cylinder) 4.05 µm inside box 4. With GJK warm-started
# from the pair's previous query, one history in 300 made coal's collision test answer "free"
# (and changed one Table I trial); every query now starts from the default guess.
_PENETRATING_Q = [-1.9541762049428781, 0.9765702725724782, 1.2574050519944056,
                  -1.487579558312714]


def test_collision_verdict_does_not_depend_on_earlier_queries() -> None:
    from cbfinc.experiments.table1_trials import load_table1_problem_set
    from cbfinc.robots import load_robot

    robot = load_robot("magician")
    world = CollisionWorld(robot, load_table1_problem_set("magician", "hard").problems[217].scene)
    q = np.array(_PENETRATING_Q)
    assert world.distance(q) == pytest.approx(-4.05e-6, abs=1e-7)
    rng = np.random.default_rng(0)
    verdicts, distances = set(), set()
    for before in robot.sample_uniform(rng, 300):
        world.in_collision(before)
        world.distance(before)
        verdicts.add(world.in_collision(q))
        distances.add(world.distance(q))
    assert verdicts == {True} and len(distances) == 1


# ----------------------------------------------------------------------------- boolean checks


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_in_collision_agrees_with_distances(robot: Robot, margin: float) -> None:
    rng = np.random.default_rng(102)
    seen = {True: 0, False: 0}
    for _ in range(3):
        world = CollisionWorld(robot, roomy_test_scene(robot, rng))
        for q in mixed_configs(robot, world, rng, 80, 30):
            d, sd = world.distance(q), world.self_distance(q)
            if abs(d - margin) < 1e-6 or abs(sd) < 1e-6:
                continue  # on the boundary (within GJK's tolerance): either answer is right
            expected = d < margin or sd < 0
            assert world.in_collision(q, margin=margin) == expected, q.tolist()
            assert world.in_collision(q, margin=margin, self_collision=False) == (d < margin)
            assert world.in_self_collision(q) == (sd < 0)
            seen[expected] += 1
    assert seen[True] >= 20 and seen[False] >= 20


# Magician configuration where links 1 and 3 overlap by 4.1 mm, and the GJK guess that
# pinocchio had cached for that pair from earlier queries when the miss was found.
_MISS_Q = [1.9253059384791804, 1.0027629798947426, 0.45581798631557674, 2.6458086689683]
_MISS_GUESS = [-1.07194357e-01, 7.10278662e-19, -2.74268611e-03]


def test_in_self_collision_with_stale_gjk_guess(magician_robot: Robot) -> None:
    robot = magician_robot
    world = CollisionWorld(robot, Scene((), floor=False))
    q = np.array(_MISS_Q)
    assert world.self_distance(q) < -4e-3
    m = [tuple(p) for p in robot.self_pairs.tolist()].index((1, 3))
    pid = int(world._self_pair_index[m])
    world._gd.collisionRequests[pid].cached_gjk_guess = np.array(_MISS_GUESS)
    assert world.in_self_collision(q)


# ----------------------------------------------------------------------------- moving boxes


def test_moving_boxes_match_static_snapshots(robot: Robot) -> None:
    rng = np.random.default_rng(111)
    scene = controller_scene(rng, moving=True)
    assert not scene.is_static
    world = CollisionWorld(robot, scene)
    Q = robot.sample_uniform(rng, 12)
    for t in (0.0, 2.5, 7.0, 2.5, 0.0, 13.0, -1.0):
        static = CollisionWorld(robot, scene.at(t))
        for q in Q:
            assert world.distance(q, t) == pytest.approx(static.distance(q), abs=TOL)
            assert world.time == t
            assert world.distance_all_pairs(q, t) == pytest.approx(
                static.distance_all_pairs(q), abs=TOL)
            assert world.clearance(q, t).distance == pytest.approx(static.distance(q), abs=TOL)
            d = static.distance(q)
            if abs(d) > 1e-6:
                assert world.in_collision(q, t, self_collision=False) == (d < 0)
    # a query without t uses the time last set
    world.set_time(7.0)
    static = CollisionWorld(robot, scene.at(7.0))
    assert world.distance(Q[0]) == pytest.approx(static.distance(Q[0]), abs=TOL)


# ----------------------------------------------------------------------------- motion


def _near_obstacle_segments(robot: Robot, world: CollisionWorld, rng: np.random.Generator,
                            n: int, t: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` short segments from free states close to an obstacle: half in random directions,
    half heading (roughly) into the closest obstacle."""
    out = []
    for _ in range(300 * n):
        q0 = robot.sample_uniform(rng)
        c = world.min_distance(q0, t)
        if not 2e-3 < c < 0.08:
            continue
        direction = rng.normal(size=robot.n_dof)
        if len(out) % 2:
            grad = world.clearance(q0, t).grad_q
            if np.linalg.norm(grad) > 1e-6:
                direction = -grad / np.linalg.norm(grad) + 0.3 * direction / robot.n_dof
        q1 = np.clip(q0 + rng.uniform(0.05, 0.4) * direction / np.linalg.norm(direction),
                     robot.lower, robot.upper)
        out.append((q0, q1))
        if len(out) == n:
            break
    return out


def test_certified_never_accepts_what_dense_recheck_rejects(robot: Robot) -> None:
    rng = np.random.default_rng(121)
    accepted = rejected_by_dense = 0
    for _ in range(4):
        world = CollisionWorld(robot, roomy_test_scene(robot, rng))
        validator = MotionValidator(world)
        for q0, q1 in _near_obstacle_segments(robot, world, rng, 25):
            certified = validator.segment_valid(q0, q1)
            dense = dense_recheck(world, np.array([q0, q1]), step=0.002)
            assert not (certified and not dense), (q0.tolist(), q1.tolist())
            accepted += certified
            rejected_by_dense += not dense
    assert accepted >= 10 and rejected_by_dense >= 10  # both outcomes exercised


def test_certified_with_moving_boxes(robot: Robot) -> None:
    rng = np.random.default_rng(131)
    scene = roomy_test_scene(robot, rng,
                             make=lambda g: controller_scene(g, moving=True, speed=0.3))
    world = CollisionWorld(robot, scene)
    validator = MotionValidator(world)
    outcomes = set()
    for q0, q1 in _near_obstacle_segments(robot, world, rng, 15):
        certified = validator.segment_valid(q0, q1, 0.0, 0.5)
        dense = dense_recheck(world, np.array([q0, q1]), np.array([0.0, 0.5]), step=0.002)
        assert not (certified and not dense), (q0.tolist(), q1.tolist())
        outcomes.add(dense)
    assert len(outcomes) == 2


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_discrete_agrees_with_its_definition(robot: Robot, margin: float) -> None:
    rng = np.random.default_rng(141)
    world = CollisionWorld(robot, roomy_test_scene(robot, rng, min_free=0.15))
    settings = MotionCheckSettings(check="discrete", resolution=0.03, margin=margin)
    validator = MotionValidator(world, settings)
    outcomes = set()
    for _ in range(40):
        q0 = free_config(robot, world, rng)
        q1 = np.clip(q0 + rng.uniform(-0.3, 0.3, robot.n_dof), robot.lower, robot.upper)
        dq = q1 - q0
        n = max(1, math.ceil(float(np.linalg.norm(dq)) / 0.03))
        expected = all(not world.in_collision(q0 + (k / n) * dq, margin=margin)
                       for k in range(1, n + 1))
        before = validator.checks
        got = validator.segment_valid(q0, q1)
        assert got == expected
        assert 1 <= validator.checks - before <= n
        if expected:
            assert validator.checks - before == n
        outcomes.add(got)
    assert outcomes == {True, False}



def _body_points_world(robot: Robot, q: np.ndarray) -> np.ndarray:
    H = robot.joint_poses(q)
    return np.vstack([b.points @ H[b.joint][:3, :3].T + H[b.joint][:3, 3] for b in robot.bodies])


def test_reach_bound_holds(robot: Robot) -> None:
    """No body point moves farther than Σ reach_i |Δq_i| along a straight joint motion."""
    rng = np.random.default_rng(151)
    assert robot.reach.shape == (robot.n_dof,) and np.all(robot.reach > 0)
    for k in range(60):
        q0 = robot.sample_uniform(rng)
        q1 = robot.sample_uniform(rng) if k % 2 else np.clip(
            q0 + rng.uniform(-0.2, 0.2, robot.n_dof), robot.lower, robot.upper)
        dq = q1 - q0
        bound = float(robot.reach @ np.abs(dq))
        s = np.linspace(0.0, 1.0, 9)
        P = [_body_points_world(robot, q0 + si * dq) for si in s]
        for i in range(len(s)):
            for j in range(i + 1, len(s)):
                moved = float(np.max(np.linalg.norm(P[j] - P[i], axis=1)))
                assert moved <= bound * (s[j] - s[i]) + 1e-12


_REVOLUTE_PRISMATIC_URDF = """<robot name="rp">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="l1"><collision><geometry><box size="0.05 0.05 0.05"/></geometry></collision></link>
  <link name="l2"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="1.0" velocity="1" effort="1"/></joint>
</robot>"""


def test_reach_bound_with_prismatic_joint_downstream() -> None:
    r = Robot.from_urdf_string(_REVOLUTE_PRISMATIC_URDF)
    q0, q1 = np.array([0.0, 1.0]), np.array([0.5, 1.0])
    moved = float(np.max(np.linalg.norm(_body_points_world(r, q1) - _body_points_world(r, q0),
                                         axis=1)))
    assert moved <= float(r.reach @ np.abs(q1 - q0)) + 1e-12


# ----------------------------------------------------------------------------- floor exemption


def test_floor_exemption(robot: Robot) -> None:
    """Base and first link are never reported against the floor, however low they sit."""
    exempt_links = {robot.bodies[i].link for i in robot.floor_exempt}
    expected_links = {"panda": {"panda_link0", "panda_link1"},
                      "magician": {"magician_base", "magician_link1"}}[robot.name]
    assert exempt_links == expected_links
    world = CollisionWorld(robot, Scene((), floor=True))
    rng = np.random.default_rng(161)
    exempt = set(robot.floor_exempt)
    below_exempt = 0
    for q in robot.sample_uniform(rng, 100):
        c = world.clearance(q)
        assert c.obstacle == FLOOR and c.body not in exempt and c.link not in exempt_links
        low_others = min(lowest_z(robot, q, i) for i in range(len(robot.bodies))
                         if i not in exempt)
        low_exempt = min(lowest_z(robot, q, i) for i in exempt)
        assert world.distance(q) == pytest.approx(low_others, abs=1e-7)
        below_exempt += low_exempt < low_others
        if low_others > 1e-6 and world.self_distance(q) > 1e-6:
            assert not world.in_collision(q)
    # the base sits on the floor: counted, it would be the closest body every time
    assert below_exempt >= 50
    # the same holds in a scene with boxes, whenever the floor is the closest obstacle
    world = CollisionWorld(robot, test_scene(rng))
    for q in robot.sample_uniform(rng, 100):
        c = world.clearance(q)
        if c.obstacle == FLOOR:
            assert c.body not in exempt


def test_shallow_penetration_is_a_collision() -> None:
    """Found by the re-timed Table I (panda-hard-000178, seed 2): the Panda's link 2 50 µm
    inside a box, coal's signed distance -5e-5 m, but coal's boolean test with contacts
    disabled (pinocchio's default request) said "free"; the compiled roll-out, whose GJK
    proves the depth, said "collision". The world's collision requests now ask for contacts,
    and the verdict agrees with the distance."""
    from cbfinc.methods import get_profile
    from cbfinc.robots import load_robot

    robot = load_robot("panda")
    problem = next(p for p in get_profile(robot).problem_set("hard").problems
                   if p.problem_id == "panda-hard-000178")
    world = CollisionWorld(robot, problem.scene)
    q = np.array([-1.3047819377578, 0.08642392086065692, -1.412398014600999,
                  -0.6014886313091568, 1.8789529298910477, 0.8504296947329556,
                  0.11363226922111219])
    assert world.distance(q) < -1e-5
    assert world.in_collision(q)
    assert world.first_collision(q[None, :].copy(), np.zeros(1)) == 0
