"""The dense re-check's one-pass sphere bounds (cbfinc.geometry.motion.dense_recheck,
CollisionWorld.bounds_undecided) give the state-by-state verdicts, and Trajectory.resample's
sorted union is np.union1d's (without importing numpy.ma)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from cbfinc.geometry import CollisionWorld
from cbfinc.geometry.motion import dense_recheck
from cbfinc.planning.problem import shipped_problem
from cbfinc.planning.trajectory import Trajectory, _sorted_union
from cbfinc.robots import Robot


def _state_by_state(world: CollisionWorld, states: np.ndarray, step: float) -> bool:
    """The re-check as it was written before the one-pass bounds: every state through
    in_collision, in order."""
    if world.in_collision(states[0], 0.0):
        return False
    for k in range(1, len(states)):
        dq = states[k] - states[k - 1]
        n = max(1, math.ceil(float(np.linalg.norm(dq)) / step))
        for j in range(1, n + 1):
            if world.in_collision(states[k - 1] + (j / n) * dq, 0.0):
                return False
    return True


@pytest.mark.parametrize("diff,index", [("easy", 0), ("hard", 0)])
def test_bounds_undecided_is_the_per_state_hit_test(robot: Robot, diff: str, index: int
                                                    ) -> None:
    world = CollisionWorld(robot, shipped_problem(robot.name, diff, index).scene)
    rng = np.random.default_rng(3)
    pr = shipped_problem(robot.name, diff, index)
    Q = np.concatenate([rng.uniform(robot.lower, robot.upper, size=(200, robot.n_dof)),
                        np.linspace(pr.start, pr.goal, 50)])
    flags = world.bounds_undecided(Q)
    hits = np.array([world.in_collision(q) for q in Q])
    assert hits.any() and not hits.all()
    if robot.name == "panda":  # (the Magician's bounds leave every state to coal)
        assert (~flags).any()
    assert not np.any(hits & ~flags)  # a state proved free by the bounds is free
    # and the flag is exactly "in_collision would ask coal" (some bound below 0)
    for q, flag in zip(Q, flags, strict=True):
        P = world._place(q, None, False, geometry=False)
        _, n_all = world._k_hit(P, world._body_f, world._body_joint, world._box_f,
                                world._scene_pid, 0.0, world._self_ab, world._self_rsum,
                                world._self_pid, True, world._hit_pid)
        assert (n_all > 0) == bool(flag)


def test_dense_recheck_verdicts_equal_the_state_by_state_loop(robot: Robot) -> None:
    pr = shipped_problem(robot.name, "hard", 0)
    world = CollisionWorld(robot, pr.scene)
    rng = np.random.default_rng(5)
    verdicts = []
    for trial in range(16):
        pts = rng.uniform(robot.lower, robot.upper, size=(int(rng.integers(2, 5)),
                                                          robot.n_dof))
        pts[0] = pr.start
        if trial % 4 == 0:
            pts = np.stack([pr.start, pr.goal])
        step = 0.005 if trial % 2 else 0.02
        got = dense_recheck(world, pts, step=step)
        assert got == _state_by_state(world, pts, step)
        verdicts.append(got)
    assert not all(verdicts)  # colliding paths were among them


def test_sorted_union_is_union1d() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        a = np.sort(np.round(rng.random(int(rng.integers(1, 30))) * 5, int(rng.integers(0, 3))))
        b = np.round(rng.random(int(rng.integers(0, 10))) * 5, int(rng.integers(0, 3)))
        assert _sorted_union(a, b).tobytes() == np.union1d(a, b).tobytes()


def test_resample_with_corners_does_not_import_numpy_ma() -> None:
    code = ("import sys, numpy as np\n"
            "from cbfinc.planning.trajectory import Trajectory\n"
            "t = Trajectory(np.array([0.0, 0.5, 1.3]), np.array([[0.0], [1.0], [0.2]]))\n"
            "r = t.resample(1 / 30, keep_corners=True)\n"
            "assert 0.5 in r.times.tolist() and len(set(r.times.tolist())) == len(r.times)\n"
            "print('numpy.ma' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"
    t = Trajectory(np.array([0.0, 0.5, 1.3]), np.array([[0.0], [1.0], [0.2]]))
    assert t.resample(1 / 30, keep_corners=True).times[0] == 0.0
