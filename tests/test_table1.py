"""Table I runner: rows, resume, torn-line repair, summary and report (fast tests)."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cbfinc import cli
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments import table1
from cbfinc.experiments.table1 import (
    ROW_FORMAT,
    Table1Settings,
    Trial,
    order_trials,
    read_rows,
    run_table1,
    summarise,
    write_report,
)
from cbfinc.geometry import CollisionWorld
from cbfinc.infra.executor import ExecutorSettings
from cbfinc.methods import profiles, registry
from cbfinc.planning.problem import Problem, ProblemSet, save_problem_set
from cbfinc.robots import load_robot
from cbfinc.scene import test_scene

SERIAL = ExecutorSettings(workers=1)
POOL = ExecutorSettings(workers=2)


def _safe_q(robot, world, rng):
    for _ in range(100):
        q = robot.sample_uniform(rng)
        if not world.in_collision(q, margin=0.05):
            return q
    return None


@pytest.fixture(scope="module")
def problem_dir(tmp_path_factory) -> Path:
    """A 3-problem Magician easy set (random scenes, safe start and goal)."""
    robot = load_robot("magician")
    problems = []
    seed = 1000
    while len(problems) < 3:  # some random scenes leave the small arm no safe configuration
        seed += 1
        rng = np.random.default_rng(seed)
        scene = test_scene(rng, n_boxes=4)
        world = CollisionWorld(robot, scene)
        start = _safe_q(robot, world, rng)
        goal = None if start is None else _safe_q(robot, world, rng)
        if goal is not None:
            i = len(problems)
            problems.append(Problem("magician", scene, start, goal, f"magician-easy-{i:06d}",
                                    10, "easy", seed))
    d = tmp_path_factory.mktemp("problems")
    save_problem_set(ProblemSet(tuple(problems), {"note": "test"}), d / "magician_easy.npz")
    return d


def _settings(problem_dir: Path, **kw) -> Table1Settings:
    base = dict(robots=("magician",), difficulties=("easy",), methods=("rrt", "rrt-line"),
                seeds=(0,), limit=2, problem_dir=str(problem_dir))
    base.update(kw)
    return Table1Settings(**base)


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def test_run_writes_rows_resumes_and_repairs(problem_dir, tmp_path):
    out = tmp_path / "t1"
    run = run_table1(_settings(problem_dir), out, progress=False, executor=SERIAL)
    assert (run.n_trials, run.n_new, run.n_skipped) == (4, 4, 0)
    rows_path = out / "rows.jsonl"
    lines = _lines(rows_path)
    assert len(lines) == 4
    rows = [json.loads(x) for x in lines]
    keys = [(r["index"], r["method"]) for r in rows]
    assert keys == [(0, "rrt"), (0, "rrt-line"), (1, "rrt"), (1, "rrt-line")]
    for r in rows:
        assert r["format"] == ROW_FORMAT
        assert r["rng_seed"] == [r["seed"], r["index"]]
        assert r["problem_id"] == f"magician-easy-{r['index']:06d}"
        assert r["max_explored"] == 200 and r["validator"] == "discrete"
        assert r["explored_nodes"] >= 1 and r["stop_reason"] in ("solved", "max_explored")
        assert (r["path_duration"] is not None) == r["success"]
        for k in ("tree_size", "planning_time", "online_time", "wall_time",
                  "collision_checks", "git_rev", "problem_hash"):
            assert k in r

    # rerun: nothing new, nothing duplicated
    again = run_table1(_settings(problem_dir), out, progress=False, executor=SERIAL)
    assert (again.n_new, again.n_skipped) == (0, 4)
    assert _lines(rows_path) == lines

    # a torn last line (the write of row 4 cut short) is ignored, then repaired
    rows_path.write_text("\n".join(lines[:3]) + "\n" + lines[3][: len(lines[3]) // 2])
    assert len(read_rows(rows_path)) == 3
    fixed = run_table1(_settings(problem_dir), out, progress=False, executor=SERIAL)
    assert fixed.n_new == 1
    new_lines = _lines(rows_path)
    assert len(new_lines) == 4 and new_lines[:3] == lines[:3]
    redone = json.loads(new_lines[3])
    for k in ("success", "explored_nodes", "tree_size", "collision_checks", "goal_distance"):
        assert redone[k] == rows[3][k], k  # same random stream: the same plan

    # more problems: only the new trials run, in index order
    more = run_table1(_settings(problem_dir, limit=5), out, progress=False, executor=SERIAL)
    assert (more.n_trials, more.n_new) == (6, 2)
    assert [json.loads(x)["index"] for x in _lines(rows_path)[4:]] == [2, 2]


def test_resume_refuses_other_validator_and_corrupt_file(problem_dir, tmp_path):
    out = tmp_path / "t1"
    run_table1(_settings(problem_dir, limit=1, methods=("rrt-line",)), out, progress=False,
               executor=SERIAL)
    with pytest.raises(FileFormatError, match="validator 'discrete'"):
        run_table1(_settings(problem_dir, limit=1, methods=("rrt-line",),
                             validator="certified"), out, progress=False, executor=SERIAL)
    path = out / "rows.jsonl"
    path.write_text("{not json\n" + path.read_text())
    with pytest.raises(FileFormatError, match="line 1: not valid JSON"):
        read_rows(path)


def test_spawn_pool_matches_serial(problem_dir, tmp_path):
    s1 = run_table1(_settings(problem_dir, methods=("rrt-line",), seeds=(0, 1)),
                    tmp_path / "serial", progress=False, executor=SERIAL)
    s2 = run_table1(_settings(problem_dir, methods=("rrt-line",), seeds=(0, 1)),
                    tmp_path / "pool", progress=False, executor=POOL)
    assert s2.n_new == 4

    def key(rows):
        return {table1.trial_key(r): (r["success"], r["explored_nodes"], r["collision_checks"])
                for r in rows}

    assert key(s1.rows) == key(s2.rows)


def test_order_is_interleaved():
    s = Table1Settings(robots=("magician", "panda"), difficulties=("easy", "hard"),
                       methods=("rrt", "scbf-rrt"), seeds=(0, 1))
    trials = order_trials(s, {("magician", "easy"): 2, ("magician", "hard"): 2,
                              ("panda", "easy"): 1, ("panda", "hard"): 2})
    assert len(trials) == 2 * (2 + 2 + 1 + 2) * 2
    assert trials[:3] == [Trial("magician", "easy", 0, "rrt", 0),
                          Trial("magician", "easy", 0, "scbf-rrt", 0),
                          Trial("magician", "hard", 0, "rrt", 0)]
    first = trials[:16]  # problem 0 of every set, both seeds, both methods
    assert {t.index for t in first} == {0} and len(set(first)) == 16
    assert Trial("panda", "easy", 1, "rrt", 0) not in trials


def _row(robot, diff, index, method, seed, success, nodes, pt, ot=0.01):
    return {"format": ROW_FORMAT, "robot": robot, "difficulty": diff, "index": index,
            "problem_id": f"{robot}-{diff}-{index}", "method": method, "seed": seed,
            "success": success, "explored_nodes": nodes, "planning_time": pt,
            "online_time": ot, "wall_time": pt + ot, "path_duration": 2.0 if success else None,
            "validator": "discrete", "max_explored": 200, "git_rev": "abc"}


def test_summarise_hand_made_rows():
    rows = []
    # problem 0: rrt succeeds with seed 0 only (nodes 10 / 200), scbf both (5, 7)
    rows += [_row("magician", "hard", 0, "rrt", 0, True, 10, 1.0),
             _row("magician", "hard", 0, "rrt", 1, False, 200, 3.0),
             _row("magician", "hard", 0, "scbf-rrt", 0, True, 5, 1.0),
             _row("magician", "hard", 0, "scbf-rrt", 1, True, 7, 1.0)]
    # problem 1: both fail everywhere
    rows += [_row("magician", "hard", 1, m, s, False, 200, 2.0)
             for m in ("rrt", "scbf-rrt") for s in (0, 1)]
    # problem 2: incomplete (no scbf seed 1): excluded from every method
    rows += [_row("magician", "hard", 2, "rrt", 0, True, 1, 9.0),
             _row("magician", "hard", 2, "rrt", 1, True, 1, 9.0),
             _row("magician", "hard", 2, "scbf-rrt", 0, True, 1, 9.0)]
    # a duplicate of a row is ignored
    rows.append(_row("magician", "hard", 0, "rrt", 0, False, 999, 99.0))
    s = summarise(rows)
    rrt = s.cell("magician", "hard", "rrt")
    scbf = s.cell("magician", "hard", "scbf-rrt")
    assert (rrt.n_problems, rrt.n_seeds) == (2, 2)
    assert rrt.sr == pytest.approx(25.0)  # (0.5 + 0) / 2
    assert scbf.sr == pytest.approx(50.0)  # (1 + 0) / 2
    assert rrt.explored_nodes == pytest.approx((105 + 200) / 2)
    assert scbf.explored_nodes == pytest.approx((6 + 200) / 2)
    assert rrt.planning_time_100 == pytest.approx(100 * (2.0 + 2.0) / 2)
    assert scbf.planning_time_100 == pytest.approx(100 * (1.0 + 2.0) / 2)
    assert rrt.online_time_100 == pytest.approx(1.0)
    assert rrt.path_duration == pytest.approx(2.0)
    assert (rrt.paper_sr, scbf.paper_explored_nodes) == (68.1, 54.6)
    (cmp_,) = s.comparisons
    assert cmp_.sr_diff == pytest.approx(25.0)
    # every learned steer present is compared with RRT, in registry order
    more = [*rows, *(_row("magician", "hard", i, "ocbf-rrt", s_, i == 0, 50, 1.0)
                     for i in (0, 1) for s_ in (0, 1))]
    comps = summarise(more).comparisons
    assert [(c.candidate, c.baseline) for c in comps] == [("scbf-rrt", "rrt"),
                                                          ("ocbf-rrt", "rrt")]
    assert comps[1].sr_diff == pytest.approx(50.0 - 25.0)
    assert [c.candidate for c in summarise(more, candidates=("ocbf-rrt",)).comparisons] \
        == ["ocbf-rrt"]
    assert cmp_.nodes_change_pct == pytest.approx(100 * (103 / 152.5 - 1))
    assert cmp_.planning_time_ratio == pytest.approx(150 / 200)
    assert cmp_.paper_sr_diff == pytest.approx(16.5)
    assert cmp_.paper_nodes_change_pct == pytest.approx(100 * (54.6 / 81.2 - 1))
    assert cmp_.paper_planning_time_ratio == pytest.approx(45.3 / 43.3)


def test_report_files(tmp_path):
    rows = [_row("panda", d, i, m, 0, (i + (m == "scbf-rrt")) % 2 == 0, 50 + i, 1.0)
            for d in ("easy", "hard") for i in range(3) for m in ("rrt", "scbf-rrt")]
    paths = write_report(rows, tmp_path / "rep")
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == [
        "table1.csv", "table1.md", "table1.png"]
    md = paths["md"].read_text()
    assert "| panda | hard | sCBF-INC-RRT | 3 x 1 |" in md
    assert "(76.1)" in md and "(252.5)" in md and "(278.6)" in md
    assert "scbf-rrt vs rrt" in md
    with open(paths["csv"]) as fh:
        cells = list(csv.DictReader(fh))
    assert len(cells) == 4 and cells[0]["robot"] == "panda"
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(InvalidInputError, match="nothing to report"):
        write_report([], tmp_path / "empty")


@pytest.mark.parametrize("kw, match", [
    ({"robots": ("ur5",)}, "robots: unknown value 'ur5'"),
    ({"methods": ("bitstar",)}, "methods: unknown value 'bitstar'"),
    ({"limit": 0}, "limit: must be None or an integer >= 1"),
    ({"seeds": (-1,)}, "seeds: each must be an integer >= 0"),
    ({"validator": "exact"}, "validator: unknown value"),
])
def test_settings_errors(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        Table1Settings(**kw)


def test_missing_model(problem_dir, tmp_path, monkeypatch):
    # the Magician's profile naming model files that do not exist
    real = profiles.get_profile("magician")
    gone = dataclasses.replace(real, models={k: f"no-models/{Path(v).name}"
                                             for k, v in real.models.items()})
    monkeypatch.setattr(registry, "get_profile",
                        lambda r: gone if r == "magician" else profiles.get_profile(r))
    with pytest.raises(InvalidInputError, match="needs the sCBF model of robot 'magician'"):
        run_table1(_settings(problem_dir, methods=("rrt", "scbf-rrt")), tmp_path / "o",
                   progress=False, executor=SERIAL)


def test_cli(problem_dir, tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["bench", "table1", "--robots", "magician", "--difficulties", "easy", "--methods",
            "rrt-line", "--seeds", "0", "--limit", "1", "--workers", "1", "--problem-dir",
            str(problem_dir), "--out", str(out), "--quiet"]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "1 trials run, 0 already done, of 1" in text and "RRT (line)" in text
    assert (out / "table1.md").is_file()
    assert cli.main(["bench", "table1", "--out", str(out), "--report-only"]) == 0
    capsys.readouterr()
    for bad, msg in ((["--robots", "ur5"], "robots: unknown value 'ur5'"),
                     (["--limit", "0"], "limit: must be None"),
                     (["--seeds", "a,b"], "--seeds: must be integers")):
        assert cli.main(["bench", "table1", *bad, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and msg in err
    assert cli.main(["bench", "table1", "--report-only", "--out", str(tmp_path / "none")]) == 2
    assert "no rows in" in capsys.readouterr().err


# ------------------------------------------------------------------------------ row validation
def _good_row() -> dict:
    r = _row("magician", "easy", 0, "rrt", 0, True, 10, 1.0)
    r.update(version=1, problem_hash="abcd", model_hash=None, rng_seed=[0, 0], tree_size=11,
             collision_checks=300, goal_distance=0.1, stop_reason="solved",
             finished_utc="2026-12-16T15:00:00+00:00")
    return r


@pytest.mark.parametrize("text, match", [
    ('"index": Infinity', "line 2: not valid JSON (Infinity is not allowed)"),
    ('"index": -1', "line 2: index: must be an integer >= 0, got -1"),
    ('"index": 1.5', "line 2: index: must be an integer >= 0, got 1.5"),
    ('"success": "yes"', "line 2: success: must be true or false, got 'yes'"),
    (None, "line 2: success: missing (must be true or false)"),
    ('"robot": 5', "line 2: robot: must be one of magician, mbm-panda, panda, got 5"),
    ('"difficulty": "medium"', "line 2: difficulty: must be one of easy, hard, shelf, shelf-tune, "
     "cage, cage-tune, table, table-tune, wall, wall-tune, pile, pile-tune, got 'medium'"),
    ('"method": "bitstar"', "line 2: method: must be one of rrt, rrt-line, scbf-rrt"),
    ('"planning_time": NaN', "line 2: not valid JSON (NaN is not allowed)"),
    # a number beyond a float's range is refused by the JSON reader itself
    ('"planning_time": 1e400', "line 2: not valid JSON (number 1e400 is out of a float's range)"),
    ('"wall_time": -0.5', "line 2: wall_time: must be a finite number >= 0, got -0.5"),
    ('"explored_nodes": true', "line 2: explored_nodes: must be an integer >= 0, got True"),
    ('"path_duration": null', "line 2: path_duration: must be a value exactly when success"),
    ('"validator": "exact"', "line 2: validator: must be one of discrete, certified"),
    ('"version": 2', "line 2: version: must be the integer 1, got 2"),
    ('"format": "other"', "line 2: format: must be 'cbfinc.table1_row', got 'other'"),
    ('"stop_reason": 1e400', "line 2: not valid JSON (number 1e400 is out of a float's range)"),
    ('"goal_distance": -1', "line 2: goal_distance: must be a finite number >= 0, got -1"),
    ('"rng_seed": [0, true]', "line 2: rng_seed: must be a non-empty list of integers >= 0"),
    ('"tree_size": 0', "line 2: tree_size: must be an integer >= 1, got 0"),
])
def test_read_rows_refuses_a_bad_field(tmp_path, text, match):
    good = _good_row()
    bad = dict(good, index=1)
    if text is None:
        del bad["success"]
        line = json.dumps(bad)
    else:
        key = text.split(":")[0].strip('"')
        bad[key] = "@@"
        line = json.dumps(bad).replace('"@@"', text.split(": ", 1)[1])
    path = tmp_path / "rows.jsonl"
    path.write_text(json.dumps(good) + "\n" + line + "\n")
    with pytest.raises(FileFormatError) as info:
        read_rows(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and match in msg
    # the same line, torn (no newline): an interrupted write, ignored
    path.write_text(json.dumps(good) + "\n" + line)
    assert read_rows(path) == [good]


def test_shipped_rows_reproduce_the_shipped_report(tmp_path):
    data = Path(__file__).parents[1] / "data"
    rows = read_rows(data / "table1_rows.jsonl.gz")
    assert len(rows) == 24000
    paths = write_report(rows, tmp_path)
    assert paths["md"].read_text() == (data / "table1.md").read_text()
    assert paths["csv"].read_text() == (data / "table1.csv").read_text()


@pytest.mark.parametrize(("value", "match"), [
    (None, "seeds: must be integers >= 0, got None"), ([], "must name at least one"),
    ([1, 1], "must not repeat a value"), ([-1], "each must be an integer >= 0"),
    ([True], "each must be an integer >= 0")])
def test_seed_list_refuses_bad_seeds_in_one_wording(value, match):
    from cbfinc._checks import seed_list

    with pytest.raises(InvalidInputError, match=match):
        seed_list(value)


def test_seed_list_and_optional_count_accept_good_values():
    from cbfinc._checks import optional_count, seed_list

    assert seed_list(3) == (3,) and seed_list([0, 2]) == (0, 2)
    assert optional_count(None, "limit") is None and optional_count(5, "limit") == 5
    with pytest.raises(InvalidInputError, match="limit: must be None or an integer >= 1"):
        optional_count(0, "limit")
