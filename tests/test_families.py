"""Structured scene families: generators, their problem sets and the commands that use them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.family_draw import ToolPoint, line_blocked, sample_in_region
from cbfinc.experiments.family_sets import (
    N_TEST,
    N_TUNE,
    SEED_STRIDE,
    family_budget,
    family_seed,
    family_settings,
)
from cbfinc.experiments.grading import GenerationSettings, grade_candidate
from cbfinc.geometry import CollisionWorld
from cbfinc.planning.problem import (
    SET_NAMES,
    check_set_name,
    shipped_problem,
    shipped_problem_set,
)
from cbfinc.scene.families import FAMILIES, FAMILY_PARAMS, NOT_FITTING, family_scene

PAIRS = [(f, r) for f in FAMILIES for r in FAMILY_PARAMS[f]]
#: The family sets shipped as package data: (family, robot).
SHIPPED = PAIRS


@pytest.fixture(autouse=True)
def _in_scratch_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # default outputs (out/plan, runs/...) stay out of the checkout


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err  # exactly one line, no traceback
    assert err[0].startswith("cbfinc: error: ")
    return err[0]


# ------------------------------------------------------------------------------ generators
@pytest.mark.parametrize(("family", "robot"), PAIRS)
def test_generator_is_deterministic_with_a_fixed_box_count(family, robot) -> None:
    scenes = [family_scene(family, robot, np.random.default_rng(s)) for s in (7, 7, 8)]
    assert scenes[0].scene == scenes[1].scene and scenes[0].params == scenes[1].params
    assert scenes[0].scene != scenes[2].scene
    counts = {len(family_scene(family, robot, np.random.default_rng(s)).scene.boxes)
              for s in range(20)}
    assert len(counts) == 1  # one count per family and robot: a problem file stores one
    for fs in scenes:
        assert fs.scene.floor
        for region in (fs.start_region, fs.goal_region):
            if region is not None:
                assert np.all(region.half > 0)
                rng = np.random.default_rng(0)
                assert all(region.contains(region.sample(rng)) for _ in range(20))


def test_family_names_are_checked_in_one_place() -> None:
    assert SET_NAMES[:2] == ("easy", "hard")
    for f in FAMILIES:
        assert check_set_name(f) == f and check_set_name(f"{f}-tune") == f"{f}-tune"
    with pytest.raises(InvalidInputError, match="must be a problem set"):
        check_set_name("medium")
    with pytest.raises(InvalidInputError, match="unknown family 'shelves'"):
        family_scene("shelves", "panda", np.random.default_rng(0))
    with pytest.raises(InvalidInputError, match="made for panda"):
        family_scene("shelf", "magician", np.random.default_rng(0))
    assert ("shelf", "magician") in NOT_FITTING


def test_seed_ranges_are_disjoint() -> None:
    bases = [family_seed(f, t) for f in FAMILIES for t in (False, True)]
    assert len(set(bases)) == len(bases)
    # each set's candidates [base, base + SEED_STRIDE) overlap neither another set nor the
    # random sets (0 and 10,000,000 + up to 10^6 candidates)
    spans = sorted(bases + [0, 10_000_000])
    assert all(b - a >= SEED_STRIDE for a, b in zip(spans, spans[1:], strict=False))


def test_random_set_settings_keep_their_checkpoint_header() -> None:
    d = GenerationSettings("panda").to_dict()
    assert "family" not in d and "tool_draws" not in d and d["n_boxes"] == 8
    f = family_settings("panda", "wall").to_dict()
    assert f["family"] == "wall" and "n_boxes" not in f
    assert f["bitstar"]["max_checks"] == family_budget("panda") == 24000


def test_region_sampler_reproduces_a_shipped_start(magician_robot) -> None:
    """The seed's generator, after the scene, draws the problem's start: a safe configuration
    with its tool point in the start region."""
    p = shipped_problem("magician", "table", 0)
    rng = np.random.default_rng(p.seed)
    fs = family_scene("table", "magician", rng)
    world = CollisionWorld(magician_robot, fs.scene)
    tool = ToolPoint(magician_robot)
    settings = family_settings("magician", "table")
    q = sample_in_region(magician_robot, world, tool, fs.start_region, rng, settings.clearance,
                         settings.tool_draws, settings.max_sample_attempts)
    np.testing.assert_array_equal(q, p.start)
    assert fs.start_region.contains(tool(q)) and not world.in_collision(q, margin=0.05)


# ------------------------------------------------------------------------- shipped sets
@pytest.mark.parametrize(("family", "robot"), SHIPPED)
def test_shipped_sets_load_with_their_counts_and_disjoint_seeds(family, robot) -> None:
    test, tune = shipped_problem_set(robot, family), shipped_problem_set(robot, f"{family}-tune")
    assert len(test) >= N_TEST and len(tune) >= N_TUNE
    assert test.difficulty == family and tune.difficulty == f"{family}-tune"
    assert test.meta["family"] == family and tune.meta["tuning"] is True
    for ps, tuning in ((test, False), (tune, True)):
        base = family_seed(family, tuning)
        seeds = np.array([p.seed for p in ps])
        assert ps.meta["base_seed"] == base
        assert np.all((seeds >= base) & (seeds < base + SEED_STRIDE))
        assert np.all(np.diff(seeds) > 0)  # the first ones by index
        assert all(p.effort <= family_budget(robot) for p in ps)
    assert not {p.seed for p in test} & {p.seed for p in tune}


@pytest.mark.parametrize(("family", "robot"), SHIPPED)
def test_shipped_problems_meet_the_family_constraints(family, robot, panda_robot,
                                                      magician_robot) -> None:
    """Scenes regenerate from the problem's seed; start and goal are safe at 0.05 m, 0.7 rad
    apart, their tool points in the family's regions; the straight segment is blocked."""
    rb = {"panda": panda_robot, "magician": magician_robot}[robot]
    tool = ToolPoint(rb)
    for i in (0, 1):
        p = shipped_problem(robot, family, i)
        fs = family_scene(family, robot, np.random.default_rng(p.seed))
        assert fs.scene == p.scene
        world = CollisionWorld(rb, p.scene)
        for q, region in ((p.start, fs.start_region), (p.goal, fs.goal_region)):
            assert not world.in_collision(q, margin=0.05)
            assert region is None or region.contains(tool(q))
        assert np.linalg.norm(p.goal - p.start) >= 0.7
        assert line_blocked(world, p.start, p.goal, 0.005)


def test_a_shipped_problem_is_regraded_identically(magician_robot) -> None:
    """The candidate behind a shipped problem, drawn and graded again from its index, is that
    problem (BIT* effort included)."""
    p = shipped_problem("magician", "table", 0)
    base = family_seed("table")
    rec = grade_candidate(magician_robot, family_settings("magician", "table"), p.seed - base,
                          base)
    assert rec["status"] == "solved" and rec["effort"] == p.effort
    np.testing.assert_array_equal(rec["start"], p.start)
    np.testing.assert_array_equal(rec["goal"], p.goal)


def test_missing_family_set_names_its_generator() -> None:
    with pytest.raises(FileFormatError, match="made for panda"):
        shipped_problem_set("magician", "shelf")


# ------------------------------------------------------------------------------------- CLI
def test_cli_lists_and_shows_families(capsys) -> None:
    assert main(["problems", "families"]) == 0
    out = capsys.readouterr().out
    for f in FAMILIES:
        assert out.count(f"{f}: ") >= 1
    assert main(["problems", "show", "--family", "shelf"]) == 0
    out = capsys.readouterr().out
    assert f"{N_TEST} panda shelf problems" in out.splitlines()[0]
    assert "family shelf (test set): base seed 20000000" in out
    assert main(["problems", "show", "--robot", "magician", "--family", "wall", "--tune",
                 "--index", "0"]) == 0
    assert capsys.readouterr().out.startswith("magician-wall-tune-")


def test_cli_plans_a_family_problem(tmp_path, capsys) -> None:
    out = tmp_path / "plan"
    code = main(["plan", "--robot", "magician", "--problem", "table:0", "--planner", "rrt",
                 "--max-nodes", "20", "--no-figures", "--no-replay", "--out-dir", str(out)])
    assert code in (0, 1)  # solved or not within 20 explorations: both a clean answer
    summary = json.loads((out / "summary.json").read_text())
    assert summary["problem"].startswith("magician-table-")


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["plan", "--robot", "panda", "--problem", "shelves:0"],
         "must be easy:N or hard:N, or FAMILY:N or FAMILY-tune:N with FAMILY one of shelf"),
        (["plan", "--robot", "magician", "--problem", "shelf:0"], "made for panda"),
        (["plan", "--robot", "panda", "--problem", "wall-tune:99999"], "out of range"),
        (["problems", "show", "--family", "bogus"], "--family: unknown family 'bogus'"),
        (["problems", "show", "--difficulty", "bogus"], "--difficulty: must be a problem set"),
        (["problems", "show", "--tune"], "--tune goes with --family"),
        (["problems", "generate", "--robot", "panda", "--family", "bogus"],
         "--family: unknown family 'bogus'"),
        (["bench", "table1", "--difficulties", "easy,shelff"],
         "difficulties: unknown value 'shelff'"),
    ],
)
def test_bad_family_input_gives_one_line(argv, needle, capsys) -> None:
    assert main(argv) == 2
    assert needle in _error_line(capsys)


def test_bench_table1_runs_a_family(tmp_path, capsys) -> None:
    out = tmp_path / "t1"
    assert main(["bench", "table1", "--robots", "magician", "--difficulties", "table",
                 "--methods", "rrt", "--seeds", "0", "--limit", "1", "--workers", "1",
                 "--out", str(out), "--quiet"]) == 0
    rows = [json.loads(x) for x in (out / "rows.jsonl").read_text().splitlines() if x.strip()]
    trials = [r for r in rows if "method" in r]
    assert len(trials) == 1 and trials[0]["difficulty"] == "table"
    assert "| magician | table | RRT |" in (out / "table1.md").read_text()


def test_cli_generate_reproduces_the_first_shipped_problems(tmp_path, capsys) -> None:
    """`problems generate --family` (one in-process worker) writes the shipped set's first
    problems again: same seeds, scenes, endpoints and effort."""
    out = tmp_path / "sets"
    assert main(["problems", "generate", "--robot", "magician", "--family", "table", "--n", "2",
                 "--workers", "1", "--out", str(out)]) == 0
    from cbfinc.planning.problem import load_problem_set

    made = load_problem_set(out / "magician_table.npz")
    shipped = shipped_problem_set("magician", "table")
    assert len(made) == 2
    for a, b in zip(made, shipped, strict=False):
        assert a == b
    assert made.meta["candidates"]["graded"] <= shipped.meta["candidates"]["graded"]


def test_cli_problems_report_prints_the_family_table(tmp_path, capsys):
    from cbfinc.experiments.family_sets import family_report

    shipped = Path(__file__).resolve().parents[1] / "src" / "cbfinc" / "data" / "problems"
    assert main(["problems", "report", "--dir", str(shipped)]) == 0
    out = capsys.readouterr().out
    assert out == family_report(shipped) and "| panda | shelf |" in out
    assert main(["problems", "report", "--figure", str(tmp_path / "f.png")]) == 2
    assert "--figure: goes with --robot" in capsys.readouterr().err
    assert main(["problems", "report", "--dir", str(tmp_path)]) == 2  # no set: no empty table
    assert "--dir: holds no family set" in capsys.readouterr().err
    assert main(["problems", "report", "--dir", str(tmp_path / "nope")]) == 2
    assert "--dir: must be a folder" in capsys.readouterr().err
