"""``cbfinc bench controller`` (Fig. 6): problem sets, the episode, the resumable run, the
report and the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cbfinc import cli
from cbfinc.control import LqrController
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments import controller_variants as cv
from cbfinc.experiments.controller_bench import (
    ControllerBenchSettings,
    EpisodeProtocol,
    read_rows,
    run_controller_bench,
    run_episode,
)
from cbfinc.experiments.controller_problems import (
    ControllerProblemSettings,
    draw_problem,
    generate_controller_problems,
    load_controller_problems,
    load_shipped_controller_problems,
    save_controller_problems,
)
from cbfinc.experiments.controller_report import summarise, write_report
from cbfinc.geometry.world import CollisionWorld
from cbfinc.infra.executor import ExecutorSettings
from cbfinc.scene import Box, Scene, controller_scene

SERIAL = ExecutorSettings(workers=1)


# ------------------------------------------------------------------------------ problem sets
@pytest.mark.parametrize("robot_name", ["magician", "panda"])
def test_shipped_set_is_the_documented_draw(robot_name, request):
    """The shipped set holds exactly what the generator draws, and every problem is valid."""
    robot = request.getfixturevalue(f"{robot_name}_robot")
    shipped = load_shipped_controller_problems(robot_name)
    assert len(shipped) == 1000 and shipped.robot == robot_name
    settings = ControllerProblemSettings(robot_name)
    for i in (0, 1, 2):
        p, q = draw_problem(robot, settings, i), shipped[i]
        assert np.array_equal(p.start, q.start) and np.array_equal(p.goal, q.goal)
        assert p.scene.boxes == q.scene.boxes and p.scene_draws == q.scene_draws
    for p in shipped.problems[:25]:
        world = CollisionWorld(robot, p.scene)
        for q in (p.start, p.goal):
            assert not world.in_collision(q, 0.0, margin=0.05)  # clearance >= 0.05, no self
            assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
        assert np.linalg.norm(p.goal - p.start) >= 0.7
        assert len(p.scene.boxes) == 6 and p.scene.is_static


def test_moving_variant_is_controller_scene_moving(magician_robot):
    settings = ControllerProblemSettings("magician")
    ps = load_shipped_controller_problems("magician")
    i = next(k for k in range(50) if ps[k].scene_draws == 1)  # the first scene was kept
    drawn = controller_scene(np.random.default_rng([0, i]), moving=True)
    moving = ps[i].scene_at("moving")
    assert moving.boxes == drawn.boxes and not moving.is_static
    assert np.array_equal(moving.at(0.0).centers, ps[i].scene.centers)
    assert np.allclose(moving.at(10.0).centers - ps[i].scene.centers,
                       [[0.3, 0, 0], [0, 0.3, 0], [0, 0, 0.3]] * 2)
    assert np.allclose(moving.velocities, [[0.03, 0, 0], [0, 0.03, 0], [0, 0, 0.03]] * 2)
    assert draw_problem(magician_robot, settings, i).scene.boxes == ps[i].scene.boxes


def test_problem_file_round_trip_and_errors(tmp_path):
    ps = generate_controller_problems(ControllerProblemSettings("magician", base_seed=7), 3)
    path = save_controller_problems(ps, tmp_path / "magician.npz")
    back = load_controller_problems(path)
    assert back.robot == "magician" and len(back) == 3
    assert all(np.array_equal(a.goal, b.goal) and a.scene.boxes == b.scene.boxes
               for a, b in zip(ps.problems, back.problems, strict=True))
    assert back.meta["generator"]["base_seed"] == 7 and back.meta["speed"] == 0.03
    arrays = dict(np.load(path))
    arrays["goal"] = arrays["goal"][:2]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(FileFormatError, match="array 'goal'"):
        load_controller_problems(tmp_path / "bad.npz")
    (tmp_path / "panda.npz").write_bytes(path.read_bytes())
    with pytest.raises(FileFormatError, match="holds magician problems, expected panda"):
        load_shipped_controller_problems("panda", tmp_path)


# ------------------------------------------------------------------------------ the episode
def test_lqr_episode_matches_a_hand_integration(magician_robot):
    """No obstacle: the episode is what a reference integration gives (u from the LQR every
    1/30 s, held over 4 sim steps of 1/120 s): the goal at the first control step within
    0.2 rad, and the first self-collision at the first self-colliding sim state."""
    robot = magician_robot
    world = CollisionWorld(robot, Scene((), floor=False))
    lqr = LqrController(robot.u_max)
    kinds = set()
    for p in load_shipped_controller_problems("magician").problems[:6]:
        ep = run_episode(world, lqr, None, p.start, p.goal, EpisodeProtocol())
        q, k, states = p.start.copy(), 0, [p.start.copy()]
        while np.linalg.norm(q - p.goal) > 0.2:
            u = lqr.command(q, p.goal)
            for i in range(1, 5):
                states.append(np.clip(q + (i / 120) * u, robot.lower, robot.upper))
            q, k = states[-1], k + 1
        hits = [j for j, s in enumerate(states) if world.in_self_collision(s)]
        assert ep.reached and ep.steps == k and ep.final_goal_distance <= 0.2
        assert ep.sim_steps == 4 * k and ep.n_states == 4 * k + 1
        assert ep.first_collision_step == (hits[0] if hits else None)
        assert ep.n_unsafe == len(hits) and ep.success == (not hits)
        assert ep.safe_fraction == pytest.approx(1 - len(hits) / (4 * k + 1))
        assert ep.min_clearance == np.inf  # no obstacle, no floor
        kinds.add(bool(hits))
    assert kinds == {True, False}  # both cases were exercised


def test_collisions_counted_per_state(magician_robot):
    robot = magician_robot
    ps = load_shipped_controller_problems("magician")
    lqr = LqrController(robot.u_max)
    # a problem where the plain LQR runs into a box
    for p in ps.problems[:20]:
        world = CollisionWorld(robot, p.scene)
        go_on = run_episode(world, lqr, None, p.start, p.goal, EpisodeProtocol())
        if go_on.collided:
            break
    else:
        pytest.fail("the LQR collided on none of the first 20 Magician problems")
    assert not go_on.success and go_on.first_collision_step >= 1 and go_on.n_unsafe >= 1
    stop = run_episode(world, lqr, None, p.start, p.goal,
                       EpisodeProtocol(stop_at_collision=True))
    assert stop.first_collision_step == go_on.first_collision_step
    assert stop.n_states == stop.first_collision_step + 1 and stop.n_unsafe == 1
    assert stop.safe_fraction == pytest.approx(1 - 1 / stop.n_states)
    assert go_on.n_states >= stop.n_states and go_on.n_unsafe >= stop.n_unsafe
    # a box over the whole robot: unsafe from the start
    world = CollisionWorld(robot, Scene((Box.from_quat((0, 0, 0.5), (1.0, 1.0, 1.0)),)))
    ep = run_episode(world, lqr, None, p.start, p.goal, EpisodeProtocol(stop_at_collision=True))
    assert ep.first_collision_step == 0 and ep.steps == 0 and ep.n_states == 1
    assert ep.safe_fraction == 0.0 and not ep.success


# ------------------------------------------------------------------------------ variants
def test_variants_and_their_settings():
    assert {"ocbf-full", "ocbf-lidar", "ocbf-lidar-novel"} <= set(cv.VARIANT_NAMES)
    assert cv.default_variants(["magician"]) == ("lqr", "scbf", "scbf-vel", "scbf-preview",
                                                 "scbf-safe",
                                                 "scbf-safe-novel", "ocbf-full",
                                                 "ocbf-full-novel", "ocbf-lidar",
                                                 "ocbf-lidar-track", "ocbf-lidar-exact",
                                                 "ocbf-lidar-novel", "sil", "srl", "sopt",
                                                 "oil", "oil-lidar", "orl", "orl-lidar")
    assert "hcbf" in cv.default_variants(["panda"])
    with pytest.raises(InvalidInputError, match="methods: hcbf must be used with robot panda"):
        cv.check_variants(["hcbf"], ["magician"])
    novel, full = cv.get_variant("ocbf-lidar-novel").settings(), cv.get_variant(
        "ocbf-full").settings()
    assert (novel.observation, novel.velocity_term) == ("lidar", False)
    assert (full.observation, full.velocity_term) == ("full", True)


# ------------------------------------------------------------------------------ the run
def _settings(**kw) -> ControllerBenchSettings:
    base = dict(robots=("magician",), scenes=("static",), variants=("lqr", "scbf"),
                seeds=(0,), limit=2)
    base.update(kw)
    return ControllerBenchSettings(**base)


def test_run_rows_resume_and_report(tmp_path):
    out = tmp_path / "run"
    first = run_controller_bench(_settings(limit=1), out, progress=False, executor=SERIAL)
    assert (first.n_trials, first.n_new) == (2, 2)
    run = run_controller_bench(_settings(scenes=("static", "moving")), out, progress=False,
                               executor=SERIAL)
    assert (run.n_trials, run.n_skipped, run.n_new) == (8, 2, 6)
    rows = read_rows(out / "rows.jsonl")
    assert len(rows) == 8 and rows == run.rows
    for r in rows:
        assert r["steps"] <= 600 and 0.0 <= r["safe_fraction"] <= 1.0
        assert r["n_states"] == r["sim_steps"] + 1 and r["start_offset"] <= 0.02
        if r["success"]:
            assert r["makespan"] == pytest.approx(r["makespan_steps"] / 30)
            assert r["final_goal_distance"] <= 0.2
        assert (r["online_time_per_step"] > 0) == (r["steps"] > 0)
        assert (r["model_hash"] is None) == (r["variant"] == "lqr")
    scbf = [r for r in rows if r["variant"] == "scbf"]
    assert all(r["steps"] == 0 or r["active_fraction"] >= 0 for r in scbf)
    # the seed perturbs the start, the same in both settings (paired)
    assert len({r["start_offset"] for r in rows if r["index"] == 0}) == 1
    # a torn last line (a write cut short) is ignored and the rerun adds nothing
    with open(out / "rows.jsonl", "a") as fh:
        fh.write('{"format": "cbfinc.contr')
    again = run_controller_bench(_settings(scenes=("static", "moving")), out, progress=False,
                                 executor=SERIAL)
    assert again.n_new == 0 and len(again.rows) == 8
    with pytest.raises(FileFormatError, match="used protocol .*use another --out"):
        run_controller_bench(_settings(protocol=EpisodeProtocol(horizon=300)), out,
                             progress=False, executor=SERIAL)
    paths = write_report(rows, out)
    md = paths["md"].read_text()
    assert "| magician | moving | sCBF-INC | 2 x 1 |" in md and "scbf vs lqr" in md
    assert paths["csv"].read_text().startswith("robot,setting,variant,n_problems")
    assert paths["png"].stat().st_size > 1000


def _row(index, variant, seed, success, collided, safe, steps):
    return {"robot": "panda", "setting": "static", "index": index, "variant": variant,
            "seed": seed, "success": success, "collided": collided, "safe_fraction": safe,
            "makespan_steps": steps if success else None, "min_clearance": 0.1,
            "online_time_per_step": 1e-4, "active_fraction": 0.5,
            "protocol": {"control_dt": 1 / 30}}


def test_summary_definitions():
    rows = [_row(0, "lqr", 0, True, False, 1.0, 100), _row(0, "lqr", 1, False, True, 0.5, 0),
            _row(1, "lqr", 0, False, True, 0.0, 0), _row(1, "lqr", 1, False, True, 0.25, 0),
            _row(2, "lqr", 0, True, False, 1.0, 50)]  # problem 2 lacks seed 1: left out
    c = summarise(rows).cell("panda", "static", "lqr")
    assert (c.n_problems, c.n_seeds, c.n_success) == (2, 2, 1)
    assert c.goal_rate == pytest.approx(25.0) and c.safety_episode == pytest.approx(25.0)
    assert c.safety_state == pytest.approx(100 * (0.75 + 0.125) / 2)
    assert c.makespan_steps == 100 and c.makespan_s == pytest.approx(100 / 30)
    assert c.goal_rate_ci[0] <= c.goal_rate <= c.goal_rate_ci[1]
    # no problem with every variant x seed: nothing to report
    with pytest.raises(InvalidInputError, match="nothing to report"):
        write_report([rows[0], _row(0, "scbf", 1, True, False, 1.0, 90)], "unused")


# ------------------------------------------------------------------------------ CLI
def test_cli(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["bench", "controller", "--robots", "magician", "--settings", "moving", "--methods",
            "lqr", "--seeds", "0,1", "--limit", "2", "--workers", "1", "--out", str(out),
            "--quiet"]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "4 trials run, 0 already done, of 4" in text and "LQR (no filter)" in text
    assert (out / "controller.md").is_file() and (out / "controller.png").is_file()
    assert cli.main(["bench", "controller", "--out", str(out), "--report-only"]) == 0
    capsys.readouterr()
    before = (out / "rows.jsonl").read_bytes()
    for bad, msg in ((["--robots", "ur5"], "robots: must be one of"),
                     (["--settings", "windy"], "settings: must be one of static, moving, got "
                                               "'windy'"),
                     (["--methods", "lqr,nope"], "methods: must be one of lqr"),
                     (["--methods", "hcbf", "--robots", "magician"], "must be used with robot"),
                     (["--methods", "ocbf-lidar-novel", "--settings", "static"],
                      "ocbf-lidar-novel"),
                     (["--limit", "0"], "limit: must be None"),
                     (["--horizon", "0"], "horizon: must be"),
                     (["--goal-tolerance", "-1"], "goal_tolerance: must be"),
                     (["--seeds", "a,b"], "--seeds: must be integers")):
        assert cli.main(["bench", "controller", *bad, "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and msg in err, err
    assert (out / "rows.jsonl").read_bytes() == before  # nothing half-written
    assert cli.main(["bench", "controller", "--report-only", "--out", str(tmp_path / "no")]) == 2
    assert "--report-only: must find rows" in capsys.readouterr().err
    lines = (out / "rows.jsonl").read_text().splitlines()
    assert [(json.loads(x)["index"], json.loads(x)["seed"]) for x in lines] == [
        (0, 0), (0, 1), (1, 0), (1, 1)]  # sorted by trial: problem first



def test_cli_problems_controller_writes_the_library_set(tmp_path, capsys):
    out = tmp_path / "sets"
    assert cli.main(["problems", "controller", "--robot", "magician", "--n", "2", "--seed", "7",
                     "--out", str(out), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    ps = load_controller_problems(out / "magician.npz")
    assert summary["problems"] == len(ps) == 2 and summary["path"] == str(out / "magician.npz")
    assert ps.meta["command"].startswith("cbfinc ")  # the process's argv (here pytest's)
    ref = generate_controller_problems(ControllerProblemSettings("magician", base_seed=7), 2,
                                       progress=False)
    for a, b in zip(ps.problems, ref.problems, strict=True):
        assert np.array_equal(a.start, b.start) and np.array_equal(a.goal, b.goal)
    assert cli.main(["problems", "controller", "--robot", "ur5", "--n", "1",
                     "--out", str(tmp_path / "no")]) == 2
    assert capsys.readouterr().err.startswith("cbfinc: error: ")
    assert not (tmp_path / "no").exists()

def test_csv_summary_round_trips_and_redraws(tmp_path, capsys):
    from cbfinc.experiments.controller_report import format_csv, read_csv_summary

    shipped = Path(__file__).resolve().parents[1] / "data" / "controller.csv"
    summary = read_csv_summary(shipped)
    assert summary.cells and format_csv(summary) == shipped.read_text()
    assert cli.main(["bench", "fig6", "--csv", str(shipped), "--png",
                     str(tmp_path / "f.png")]) == 0
    assert f"{len(summary.cells)} cells; figure: " in capsys.readouterr().out
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.csv"
    bad.write_text("robot,setting\npanda,static\n")
    assert cli.main(["bench", "fig6", "--csv", str(bad), "--png", str(tmp_path / "g.png")]) == 2
    assert capsys.readouterr().err.startswith("cbfinc: error: ")
    assert not (tmp_path / "g.png").exists()
