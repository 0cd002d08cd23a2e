"""The planner arena (``cbfinc bench arena``): CLI run, resume, report, row checks (fast)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cbfinc import cli
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.arena import ArenaSettings, parse_budgets, read_rows
from cbfinc.experiments.arena_report import summarise

METHODS = ("rrtc-line", "ompl-rrtc")


@pytest.fixture(scope="module")
def arena_run(tmp_path_factory) -> tuple[Path, str, str]:
    """A 2-problem x 2-method x 1-seed run on the Magician's hard set, through the CLI."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("arena") / "run"
    argv = ["bench", "arena", "--robots", "magician", "--methods", ",".join(METHODS),
            "--seeds", "0", "--limit", "2", "--budgets", "0.01:0.5:3", "--workers", "1",
            "--out", str(out), "--quiet"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(argv) == 0
    first = buf.getvalue()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(argv) == 0  # resume: nothing left to run
    return out, first, buf.getvalue()


def test_cli_run_and_resume(arena_run):
    out, first, second = arena_run
    assert "4 trials run, 0 already done, of 4" in first
    assert "0 trials run, 4 already done, of 4" in second
    rows = read_rows(out / "rows.jsonl")
    assert len(rows) == 4 and {r["method"] for r in rows} == set(METHODS)
    for r in rows:
        assert r["time_limit"] == 0.5 and len(r["budgets"]) == 3
        assert r["load_avg_1m"] >= 0 and r["cpu_time"] >= 0
        if r["success"]:
            assert r["time_to_solution"] == r["wall_time"] and r["path_length"] > 0
    lines = (out / "rows.jsonl").read_text().splitlines()
    assert lines == [json.dumps(r, separators=(",", ":")) for r in rows]  # stored sorted


def test_report_matches_rows(arena_run):
    out, first, _ = arena_run
    for name in ("arena.md", "arena.csv", "arena_summary.csv", "arena.png"):
        assert (out / name).is_file()
    rows = read_rows(out / "rows.jsonl")
    with open(out / "arena.csv") as fh:
        curve = list(csv.DictReader(fh))
    assert len(curve) == len(METHODS) * 3
    for m in METHODS:
        mine = [r for r in rows if r["method"] == m]
        pts = [c for c in curve if c["method"] == m]
        rates = [float(c["rate"]) for c in pts]
        assert rates == sorted(rates)  # success can only grow with the budget
        assert float(pts[-1]["budget"]) == pytest.approx(0.5)
        assert rates[-1] == pytest.approx(np.mean([r["success"] for r in mine]))
        for c in pts:
            assert float(c["low"]) <= float(c["rate"]) <= float(c["high"])
            b = float(c["budget"])
            assert int(c["n_solved"]) == sum(r["success"] and r["time_to_solution"] <= b
                                             for r in mine)
    s = summarise(rows)
    for cell in s.methods:
        solved = [r["time_to_solution"] for r in rows
                  if r["method"] == cell.method and r["success"]]
        assert cell.n_solved == len(solved)
        if solved:
            assert cell.median_time_solved == pytest.approx(float(np.median(solved)))
    assert "load average" in (out / "arena.md").read_text()
    assert "Planner arena" in first


def test_report_only_and_resume_refusal(arena_run, tmp_path, capsys):
    out, _, _ = arena_run
    assert cli.main(["bench", "arena", "--out", str(out), "--report-only"]) == 0
    capsys.readouterr()
    # other budgets into the same folder: refused (the rows ran under another time limit)
    assert cli.main(["bench", "arena", "--robots", "magician", "--methods", "rrtc-line",
                     "--seeds", "0", "--limit", "1", "--budgets", "0.01:1:3", "--workers",
                     "1", "--out", str(out), "--quiet"]) == 2
    assert "ran with budgets" in capsys.readouterr().err


def test_row_validation_refuses_a_bad_row(arena_run, tmp_path):
    out, _, _ = arena_run
    good = read_rows(out / "rows.jsonl")[0]
    for field, value, match in (("success", 1, "success: must be true or false"),
                                ("method", "nope", "method: must be one of"),
                                ("time_to_solution", -1.0, "time_to_solution: must be"),
                                ("budgets", [1.0, 0.5], "budgets: must be"),
                                ("version", 2, "version: must be the integer 1")):
        bad = dict(good, **{field: value})
        p = tmp_path / "rows.jsonl"
        p.write_text(json.dumps(bad) + "\n")
        with pytest.raises(FileFormatError, match=match):
            read_rows(p)
    # a solved row without its time to solution
    p.write_text(json.dumps(dict(good, success=True, time_to_solution=None, dense_valid=None))
                 + "\n")
    with pytest.raises(FileFormatError, match="time_to_solution"):
        read_rows(p)
    # a solved row whose path failed the dense re-check
    solved = dict(good, success=True, time_to_solution=0.1, path_length=1.0,
                  path_duration=1.0, dense_valid=False)
    p.write_text(json.dumps(solved) + "\n")
    with pytest.raises(FileFormatError, match="success: must be false when dense_valid"):
        read_rows(p)


@pytest.mark.parametrize("argv, msg", [
    (["--robots", "ur5"], "robots: unknown value 'ur5'"),
    (["--methods", "rrt,nope"], "methods: unknown value 'nope'"),
    (["--budgets", "5:1:3"], "--budgets: must be"),
    (["--budgets", "0.1:1:1"], "--budgets: must be"),
    (["--budgets", "1,0.5"], "--budgets: must be"),
    (["--seeds", "a"], "--seeds: must be integers"),
    (["--limit", "0"], "limit: must be"),
    (["--set", "nope"], "difficulty: unknown value"),
])
def test_bad_arguments_exit_2(argv, msg, tmp_path, capsys):
    assert cli.main(["bench", "arena", *argv, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and msg in err


def test_budgets_and_settings():
    b = parse_budgets("0.05:20:12")
    assert len(b) == 12 and b[0] == pytest.approx(0.05) and b[-1] == pytest.approx(20)
    assert np.allclose(np.diff(np.log(b)), np.log(400) / 11)
    assert parse_budgets("0.1,1,10") == (0.1, 1.0, 10.0)
    assert ArenaSettings(budgets=b).time_limit == b[-1]
    with pytest.raises(InvalidInputError, match="seeds"):
        ArenaSettings(seeds=(-1,))


def test_wilson_interval():
    from cbfinc.experiments.arena_report import wilson

    lo, hi = wilson(1.0, 8)
    assert hi == 1.0 and 0.6 < lo < 0.7  # 8/8: about 67.6 % to 100 %
    lo, hi = wilson(0.5, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)


def test_cli_default_methods_are_the_arena_defaults():
    from cbfinc.cli.app import build_parser
    from cbfinc.experiments.arena import ARENA_DEFAULT_METHODS
    from cbfinc.methods import ARENA_METHODS, METHODS

    # one list, from the registry's records: the CLI asks the registry, as the arena does
    assert ARENA_DEFAULT_METHODS == ARENA_METHODS == tuple(
        n for n, m in METHODS.items() if m.in_arena)
    args = build_parser().parse_args(["bench", "arena", "--out", "x"])
    assert args.methods == ",".join(ARENA_METHODS)


def test_ompl_rrtconnect_is_seeded_and_ends_at_the_goal(magician_robot):
    import cbfinc
    from cbfinc.planning.problem import shipped_problem_set

    p = shipped_problem_set("magician", "hard")[1]
    a, b = (cbfinc.plan(magician_robot, p.scene, p.start, p.goal, method="ompl-rrtc", seed=4,
                        time_limit=5.0) for _ in range(2))
    assert a.success and a.collision_checks == b.collision_checks
    np.testing.assert_array_equal(a.path.states, b.path.states)
    np.testing.assert_allclose(a.path.states[-1], p.goal, atol=1e-12)
    with pytest.raises(InvalidInputError, match="max_explored: must be None for ompl-rrtc"):
        cbfinc.plan(magician_robot, p.scene, p.start, p.goal, method="ompl-rrtc",
                    max_explored=10)
