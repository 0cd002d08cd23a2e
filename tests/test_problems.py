"""BIT* expert, problem-set files, and problem generation/grading (fast tests)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError, PlanningError
from cbfinc.experiments.grading import GenerationSettings, grade_range
from cbfinc.experiments.problem_candidates import Thresholds, read_checkpoint
from cbfinc.experiments.problem_sets import generate_problem_sets
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.infra.executor import ExecutorSettings
from cbfinc.planning.bitstar import BitStarSettings, solve_bitstar
from cbfinc.planning.problem import (
    Problem,
    ProblemSet,
    load_problem_set,
    save_problem_set,
    shipped_problem_set,
    shipped_problem_set_path,
)
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene, test_scene

SERIAL = ExecutorSettings(workers=1)
Q_A = np.array([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])
Q_B = np.array([1.2, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0])


@pytest.fixture(scope="module")
def one_box(panda_robot):
    """A scene with one box where the hand passes halfway from Q_A to Q_B."""
    q_mid = 0.5 * (Q_A + Q_B)
    hand = panda_robot.link_poses(q_mid)["panda_hand"][:3, 3]
    scene = Scene((Box(hand, [0.06, 0.06, 0.06]),), floor=True)
    return scene, CollisionWorld(panda_robot, scene)


# ------------------------------------------------------------------------------------ BIT*
def test_bitstar_trivial(panda_robot):
    world = CollisionWorld(panda_robot, Scene((), floor=True))
    res = solve_bitstar(panda_robot, world, Q_A, Q_B, BitStarSettings(seed=3))
    assert res.success and res.stop_reason == "solved" and res.dense_valid
    assert res.path.n_dof == 7
    np.testing.assert_allclose(res.path.states[0], Q_A)
    np.testing.assert_array_equal(res.path.states[-1], Q_B)  # exactly the goal
    assert res.goal_distance == 0.0 and res.explored_nodes is None
    assert res.path.length == pytest.approx(1.2, abs=1e-9)  # the straight line
    assert 0 < res.collision_checks < 200


def test_bitstar_one_box_and_determinism(panda_robot, one_box):
    scene, world = one_box
    assert world.in_collision(0.5 * (Q_A + Q_B))
    assert not world.in_collision(Q_A) and not world.in_collision(Q_B)
    settings = BitStarSettings(seed=11, max_checks=20000)
    a = solve_bitstar(panda_robot, world, Q_A, Q_B, settings)
    b = solve_bitstar(panda_robot, world, Q_A, Q_B, settings)
    assert a.success and a.dense_valid
    assert len(a.path) > 2 and a.path.length > 1.2
    assert all(not world.in_collision(q) for q in a.path.states)
    assert dense_recheck(world, a.path.states, step=0.005)
    assert a.collision_checks == b.collision_checks and a.path.equals(b.path)
    # timed at the velocity bounds: the slowest joint of each segment at its bound
    speed = np.abs(np.diff(a.path.states, axis=0)) / np.diff(a.path.times)[:, None]
    np.testing.assert_allclose(np.max(speed / panda_robot.u_max, axis=1), 1.0, rtol=1e-9)


def test_bitstar_budget_stops_cleanly(panda_robot, one_box):
    _, world = one_box
    res = solve_bitstar(panda_robot, world, Q_A, Q_B, BitStarSettings(max_checks=20))
    assert not res.success and res.path is None and res.dense_valid is None
    assert res.stop_reason == "check_budget" and res.collision_checks >= 20
    assert np.isnan(res.goal_distance)


def test_bitstar_rejects_bad_input(panda_robot, one_box):
    _, world = one_box
    with pytest.raises(PlanningError, match="^start: must not be in collision, got distance"):
        solve_bitstar(panda_robot, world, 0.5 * (Q_A + Q_B), Q_B)
    with pytest.raises(PlanningError, match="^goal: must be within the joint limits"):
        solve_bitstar(panda_robot, world, Q_A, Q_B + 10.0)
    with pytest.raises(InvalidInputError, match="start"):
        solve_bitstar(panda_robot, world, Q_A[:3], Q_B)
    with pytest.raises(InvalidInputError, match="max_checks"):
        BitStarSettings(max_checks=0)
    with pytest.raises(InvalidInputError, match="resolution"):
        BitStarSettings(resolution=float("nan"))


# ------------------------------------------------------------------------------ file format
def _small_set(n: int = 3, difficulty: str = "easy") -> ProblemSet:
    rng = np.random.default_rng(0)
    problems = []
    for i in range(n):
        problems.append(Problem(
            robot="panda", scene=test_scene(rng), start=rng.uniform(-1, 1, 7),
            goal=rng.uniform(-1, 1, 7), problem_id=f"panda-{difficulty}-{i:06d}",
            effort=100 + i, difficulty=difficulty, seed=i,
        ))
    return ProblemSet(tuple(problems), {"note": "test"})


def test_problem_set_round_trip(tmp_path):
    ps = _small_set()
    path = save_problem_set(ps, tmp_path / "s.npz")
    back = load_problem_set(path)
    assert len(back) == 3 and back.robot == "panda" and back.difficulty == "easy"
    for a, b in zip(ps, back, strict=True):
        assert a == b  # scenes (quaternions included) round-trip exactly
    assert back.meta["format"] == "cbfinc.problems" and back.meta["version"] == 1
    assert back.meta["note"] == "test"
    assert not list(tmp_path.glob(".*tmp"))  # atomic write left no temporary file


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as d:
        return {k: d[k] for k in d.files}


def _write(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    np.savez_compressed(path, **arrays)
    return path


@pytest.mark.parametrize("mutate, match", [
    (lambda a: a.pop("goal"), "array 'goal': is missing"),
    (lambda a: a.update(start=a["start"][:, :5]), "array 'start'"),
    (lambda a: a.update(goal=a["goal"][:, :5]), "array 'goal'"),
    (lambda a: a.update(box_center=a["box_center"][:2]), "array 'box_center'"),
    (lambda a: a.update(box_quat_wxyz=a["box_quat_wxyz"][..., :3]), "array 'box_quat_wxyz'"),
    (lambda a: a["start"].__setitem__((1, 2), np.nan), "array 'start': holds a non-finite"),
    (lambda a: a["box_half"].__setitem__((0, 0, 0), -1.0), "array 'box_half'"),
    (lambda a: a.update(effort=a["effort"].astype(float)), "array 'effort'"),
    (lambda a: a.update(extra=np.zeros(3)), "array 'extra'"),
    (lambda a: a["box_velocity"].__setitem__((1, 2), [1e10, 0, 0]),
     r"array 'box_velocity': speeds must be <= 10 m/s, got 1e\+10 at index \[1, 2\]"),
    (lambda a: a["box_center"].__setitem__((0, 3, 1), -1e3),
     r"array 'box_center': coordinates must be in \[-100, 100\] m, got -1000 at index"),
    (lambda a: a["box_half"].__setitem__((2, 0, 0), 500.0), "half-extents must be <= 100 m"),
    (lambda a: a.update(meta=np.array("{not json")), "array 'meta'"),
    (lambda a: a.update(meta=np.array(json.dumps({**json.loads(str(a["meta"])),
                                                   "format": "other"}))), "array 'meta': format"),
    (lambda a: a.update(meta=np.array(json.dumps({**json.loads(str(a["meta"])),
                                                   "version": 2}))), "array 'meta': version"),
])
def test_problem_set_validation(tmp_path, mutate, match):
    good = save_problem_set(_small_set(), tmp_path / "good.npz")
    arrays = _arrays(good)
    mutate(arrays)
    bad = _write(tmp_path / "bad.npz", arrays)
    with pytest.raises(FileFormatError, match=match):
        load_problem_set(bad)


def test_problem_set_unreadable(tmp_path):
    with pytest.raises(FileFormatError, match="no such file"):
        load_problem_set(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match="junk.npz"):
        load_problem_set(junk)


def test_problem_validation():
    ps = _small_set(2)
    p = ps[0]
    with pytest.raises(InvalidInputError, match="difficulty"):
        Problem(p.robot, p.scene, p.start, p.goal, "x", 1, "medium", 0)
    with pytest.raises(InvalidInputError, match="goal"):
        Problem(p.robot, p.scene, p.start, p.goal[:3], "x", 1, "easy", 0)
    with pytest.raises(InvalidInputError, match="effort"):
        Problem(p.robot, p.scene, p.start, p.goal, "x", -1, "easy", 0)
    with pytest.raises(InvalidInputError, match="unique"):
        ProblemSet((p, p))
    with pytest.raises(InvalidInputError, match="difficulty"):
        shipped_problem_set("panda", "medium")


# ------------------------------------------------------------------------------- generation
def _tiny(tmp_path: Path, name: str, checkpoint: Path):
    settings = GenerationSettings(
        "magician", max_sample_attempts=50, bitstar=BitStarSettings(max_checks=600))
    out = generate_problem_sets(
        "magician", n_easy=3, n_hard=1, executor=SERIAL, out_dir=tmp_path / name, seed=100,
        thresholds=Thresholds(60, 600), settings=settings, checkpoint=checkpoint,
        figure=tmp_path / name / "fig.png", progress=False,
    )
    return out


def _strip_times(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in ("time_s", "bitstar_time_s")}


def test_generation_deterministic_and_resumable(tmp_path):
    ck_a = tmp_path / "a.jsonl"
    a = _tiny(tmp_path, "a", ck_a)
    assert len(a["easy"]) == 3 and len(a["hard"]) == 1
    assert all(p.effort < 60 for p in a["easy"])
    assert all(60 <= p.effort <= 600 for p in a["hard"])
    assert (tmp_path / "a" / "fig.png").stat().st_size > 0
    meta = a["hard"].meta
    assert meta["effort_thresholds"]["easy_below"] == 60
    assert meta["candidates"]["graded"] >= 4
    files = load_problem_set(tmp_path / "a" / "magician_easy.npz")
    assert [p.problem_id for p in files] == [p.problem_id for p in a["easy"]]

    # an interrupted run: half the records and a torn last line
    lines = ck_a.read_text().splitlines()
    keep = 1 + (len(lines) - 1) // 2
    ck_b = tmp_path / "b.jsonl"
    ck_b.write_text("\n".join(lines[:keep]) + "\n" + lines[keep][: len(lines[keep]) // 2])
    b = _tiny(tmp_path, "b", ck_b)
    for d in ("easy", "hard"):
        assert list(a[d]) == list(b[d])
    raw = [json.loads(x) for x in ck_b.read_text().splitlines()[1:]]
    idx = [r["index"] for r in raw]
    assert len(idx) == len(set(idx))  # nothing graded twice
    rec_a, rec_b = read_checkpoint(ck_a), read_checkpoint(ck_b)
    for i in rec_b:  # re-graded candidates are identical to the first run's
        if i in rec_a:
            assert _strip_times(rec_a[i]) == _strip_times(rec_b[i])

    # a checkpoint from other settings is refused
    with pytest.raises(FileFormatError, match="settings"):
        generate_problem_sets(
            "magician", n_easy=3, n_hard=1, executor=SERIAL, out_dir=tmp_path / "c", seed=100,
            thresholds=Thresholds(60, 600), checkpoint=ck_a, figure="", progress=False,
            settings=GenerationSettings("magician", bitstar=BitStarSettings(max_checks=2000)))


# ------------------------------------------------------------------------------- shipped sets
@pytest.mark.parametrize("robot", ["panda", "magician"])
@pytest.mark.parametrize("difficulty", ["easy", "hard"])
def test_shipped_sets(robot, difficulty):
    if not shipped_problem_set_path(robot, difficulty).is_file():
        pytest.skip(f"no shipped {robot} {difficulty} set yet")
    ps = shipped_problem_set(robot, difficulty)
    assert len(ps) == 1000 and ps.robot == robot and ps.difficulty == difficulty
    th = ps.meta["effort_thresholds"]
    effort = np.array([p.effort for p in ps])
    if difficulty == "easy":
        assert np.all(effort < th["easy_below"])
    else:
        assert np.all((effort >= th["hard_min"]) & (effort <= th["hard_max"]))
    r = load_robot(robot)
    clearance = ps.meta["generator"]["clearance"]
    for i in np.random.default_rng(0).choice(len(ps), 20, replace=False):
        p = ps[int(i)]
        world = CollisionWorld(r, p.scene)
        assert np.linalg.norm(p.start - p.goal) >= ps.meta["generator"]["min_separation"]
        for q in (p.start, p.goal):
            assert r.within_limits(q)
            assert not world.in_collision(q, margin=clearance - 1e-9)


def test_pool_grading_matches_in_process(tmp_path):
    settings = GenerationSettings(
        "magician", max_sample_attempts=50, bitstar=BitStarSettings(max_checks=600))
    one = grade_range(settings, range(6), 7, tmp_path / "one.jsonl", SERIAL, progress=False)
    two = grade_range(settings, range(6), 7, tmp_path / "two.jsonl", ExecutorSettings(workers=2),
                      progress=False)
    assert sorted(one) == sorted(two) == list(range(6))
    for i in range(6):
        assert _strip_times(one[i]) == _strip_times(two[i])


@pytest.fixture(scope="module")
def graded(tmp_path_factory) -> tuple[str, dict]:
    """The checkpoint text and records of a tiny generation (3 easy + 1 hard Magician)."""
    d = tmp_path_factory.mktemp("graded")
    _tiny(d, "sets", d / "ck.jsonl")
    return (d / "ck.jsonl").read_text(), read_checkpoint(d / "ck.jsonl")


@pytest.mark.parametrize("field, value, match", [
    ("index", -1, "index: must be an integer >= 0, got -1"),
    ("index", "3", "index: must be an integer >= 0, got '3'"),
    ("seed", 5, "seed: must be base_seed + index"),
    ("status", "maybe", "status: must be one of solved, unsolved"),
    ("effort", None, "effort: must be an integer >= 0 when status is solved, got None"),
    ("checks", -2, "checks: must be an integer >= 0, got -2"),
    ("time_s", -1.0, "time_s: must be a finite number >= 0 [s], got -1.0"),
    ("start", [0.0, "x"], "start: must be a non-empty list of finite numbers"),
    ("goal", [0.0], "goal: must be 4 joint values like start"),
    ("scene", {"format": "cbfinc.scene"}, "scene."),
])
def test_checkpoint_reader_refuses_a_bad_field(graded, tmp_path, field, value, match):
    text, recs = graded
    solved = [r for r in recs.values() if r["status"] == "solved"]
    assert solved
    bad = dict(solved[0], **{field: value})
    ck = tmp_path / "ck.jsonl"
    ck.write_text(text + json.dumps(bad) + "\n")
    with pytest.raises(FileFormatError) as info:
        read_checkpoint(ck)
    msg = str(info.value)
    assert "\n" not in msg and f"{ck}: line {len(recs) + 2}: " in msg and match in msg
    # a torn last line is an interrupted write: ignored
    ck.write_text(ck.read_text()[:-1])
    assert read_checkpoint(ck) == recs


# ------------------------------------------------------------------------------------- the CLI
def test_cli_generate_reproduces_the_first_shipped_easy_problems(tmp_path, monkeypatch, capsys):
    """`problems generate` (one in-process worker, the robot profile's thresholds and budget)
    writes the shipped easy set's first problems again and prints its one-line summary."""
    monkeypatch.chdir(tmp_path)  # the default checkpoint and effort figure land here
    assert main(["problems", "generate", "--robot", "magician", "--n-easy", "2", "--n-hard", "0",
                 "--workers", "1", "--out", "sets"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (summary["robot"], summary["easy"], summary["hard"]) == ("magician", 2, 0)
    made = load_problem_set(tmp_path / "sets" / "magician_easy.npz")
    assert list(made) == list(shipped_problem_set("magician", "easy"))[:2]
    assert made.meta["command"].startswith("cbfinc ")
    assert not (tmp_path / "sets" / "magician_hard.npz").exists()  # an empty set is not written


def test_cli_generate_for_a_robot_without_thresholds_is_one_cbfinc_error_line(tmp_path,
                                                                              monkeypatch,
                                                                              capsys):
    """The issue's reproducer: `problems generate --robot ur5` printed `error: ...` without the
    `cbfinc:` prefix (the experiment module's own main caught the error)."""
    monkeypatch.chdir(tmp_path)
    assert main(["problems", "generate", "--robot", "ur5", "--out", "sets"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cbfinc: error: --robot: "), err
    assert "ur5" in err[0] and "magician, mbm-panda, panda or a robot folder" in err[0]
    assert list(tmp_path.iterdir()) == []  # refused before anything was written
