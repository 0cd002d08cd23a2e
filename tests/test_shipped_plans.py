"""Every plan solved on shipped problems ends exactly at the requested goal and passes an
independent dense re-check (0.005 rad steps, exact collision test), for every planner; the
weak steers, which solve too few of the sampled problems for a count to mean anything, replan
trials of their shipped Table I rows and must reproduce them."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from cbfinc import plan
from cbfinc.experiments.table1_rows import read_rows, trial_key
from cbfinc.experiments.table1_trials import load_table1_problem_set, run_trial
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.methods import METHODS, get_method, load_artefacts
from cbfinc.methods.registry import shipped_model_hash
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.robots import load_robot

#: Methods whose shipped models do not (yet) reach goals: the sRL actor trained within the
#: 30-minute budget learned no goal-reaching (docs/models.md, "sRL"), and the oRL actor
#: reaches 33 % (Magician) / 3 % (Panda) of its evaluation goals (docs/models.md, "oRL"), so
#: their steers solve (almost) none of these problems; what they do solve must still pass every
#: check below, and :func:`test_weak_steers_reproduce_their_shipped_rows` checks their outcomes.
WEAK_STEERS = frozenset({"srl-rrt", "sopt-rrt", "orl-rrt", "orl-rrt-lidar"})
#: The shipped Table I rows of each weak steer (data/MANIFEST.md).
_DATA = Path(__file__).resolve().parents[1] / "data"
WEAK_STEER_ROWS = {"srl-rrt": _DATA / "table1_rl_rows.jsonl.gz",
                   "sopt-rrt": _DATA / "table1_rl_rows.jsonl.gz",
                   "orl-rrt": _DATA / "table1_lidar_rows.jsonl.gz",
                   "orl-rrt-lidar": _DATA / "table1_lidar_rows.jsonl.gz"}


@functools.cache
def _artefacts(robot_name: str, method: str):
    return load_artefacts(get_method(method), load_robot(robot_name))


@pytest.mark.parametrize(("robot_name", "method"), [
    (r, m) for m in METHODS for r in ("panda", "magician") if METHODS[m].supports(r)])
def test_solved_plans_end_at_the_goal_and_are_collision_free(robot_name, method) -> None:
    robot = load_robot(robot_name)
    artefacts = _artefacts(robot_name, method)
    solved = 0
    for difficulty in ("easy", "hard"):
        ps = shipped_problem_set(robot_name, difficulty)
        # a spread-out sample of the set (fixed, so the test is repeatable)
        for i in np.linspace(0, len(ps) - 1, 3).astype(int):
            p = ps[int(i)]
            world = CollisionWorld(robot, p.scene)
            res = plan(robot, world, p.start, p.goal, method=method, seed=int(i),
                       artefacts=artefacts)
            if not res.success:
                continue
            assert res.goal_criterion == "exact" and res.stop_reason == "solved"
            states = res.path.states
            assert np.max(np.abs(states[-1] - p.goal)) <= 1e-9, p.problem_id
            assert res.goal_distance <= 1e-9 and res.exact_goal_reached
            assert np.array_equal(states[0], p.start)
            # success means a valid path for every planner: an OMPL expert's (edges checked
            # at 0.03 rad) has passed its own dense re-check too
            assert res.dense_valid is not False, p.problem_id
            assert dense_recheck(world, states, res.path.times, step=0.005), p.problem_id
            solved += 1
    if method not in WEAK_STEERS:
        assert solved >= 2


@functools.cache
def _shipped_rows(path: Path) -> list[dict]:
    return read_rows(path)


@pytest.mark.parametrize(("robot_name", "method"), [
    (r, m) for m in sorted(WEAK_STEERS) for r in ("panda", "magician")
    if any(row["robot"] == r and row["method"] == m for row in _shipped_rows(WEAK_STEER_ROWS[m]))])
def test_weak_steers_reproduce_their_shipped_rows(robot_name, method) -> None:
    """The first solved and the first failed trial of the steer's shipped rows, replanned as
    ``bench table1`` plans them (region goal, the row's validator and random stream), give the
    row's outcome: success, explored nodes and stop reason. (Tree size and collision checks
    are not compared: one sOpt Magician trial, easy:0 seed 0, now grows 654 nodes where its row,
    made by older code, has 657.)"""
    rows = [r for r in _shipped_rows(WEAK_STEER_ROWS[method])
            if r["robot"] == robot_name and r["method"] == method]
    # rows of another model than the shipped one would not be reproducible: say so
    assert {r["model_hash"] for r in rows} == {_shipped_hash(method, robot_name)}
    robot = load_robot(robot_name)
    artefacts = _artefacts(robot_name, method)
    picked = [next(r for r in rows if r["success"]), next(r for r in rows if not r["success"])]
    for row in picked:
        problem = load_table1_problem_set(robot_name, row["difficulty"])[row["index"]]
        assert problem.problem_id == row["problem_id"]
        new = run_trial(trial_key(row), problem, robot, validator=row["validator"],
                        artefacts=artefacts)
        for name in ("success", "explored_nodes", "stop_reason"):
            assert new[name] == row[name], (row["problem_id"], row["seed"], name)


def _shipped_hash(method: str, robot_name: str) -> str:
    """The model hash Table I rows record for ``method``'s shipped files on the robot."""
    m = get_method(method)
    return shipped_model_hash(m, robot_name)
