"""The command line: outputs of `cbfinc plan`, and one clear line for every kind of bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.geometry import CollisionWorld, dense_recheck
from cbfinc.planning import Trajectory
from cbfinc.robots import load_robot
from cbfinc.scene import Box, Scene, save_scene

PANDA_START = "0,-0.6,0,-2.2,0,1.6,0.8"
PANDA_GOAL = "1.2,-0.4,0,-2.0,0,1.6,0.8"


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory) -> Path:
    """One box beside the arm, clear of both the start and the goal."""
    path = tmp_path_factory.mktemp("scene") / "one_box.json"
    save_scene(Scene((Box([0.45, 0.45, 0.9], [0.05, 0.05, 0.05]),)), path)
    return path


@pytest.fixture(autouse=True)
def _in_scratch_folder(tmp_path, monkeypatch) -> None:
    """Commands run in a scratch folder: a default output (out/plan, runs/...) never lands in
    the checkout."""
    monkeypatch.chdir(tmp_path)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err  # exactly one line, no traceback
    assert err[0].startswith("cbfinc: error: ")
    return err[0]


def test_plan_writes_trajectory_picture_and_clearance(scene_file, tmp_path, capsys) -> None:
    out = tmp_path / "plan"
    code = main(["plan", "--robot", "panda", "--scene", str(scene_file), "--start", PANDA_START,
                 "--goal", PANDA_GOAL, "--planner", "rrt-line", "--out-dir", str(out)])
    assert code == 0, capsys.readouterr()
    for name in ("trajectory.csv", "trajectory.json", "path.svg", "clearance.svg",
                 "summary.json"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is True
    traj = Trajectory.from_csv(out / "trajectory.csv")
    robot = load_robot("panda")
    from cbfinc.scene import load_scene

    world = CollisionWorld(robot, load_scene(scene_file))
    assert np.allclose(traj.states[0], [float(x) for x in PANDA_START.split(",")])
    # the plan ends exactly at the goal it was asked for
    np.testing.assert_array_equal(traj.states[-1], [float(x) for x in PANDA_GOAL.split(",")])
    assert summary["goal_criterion"] == "exact" and summary["exact_goal_reached"] is True
    assert summary["goal_distance_rad"] == 0.0 and summary["stop_reason"] == "solved"
    assert dense_recheck(world, traj.states, traj.times, step=0.005)
    # two clearances: the minimum at the written states, and a certified bound between them
    at_states = min(world.distance(q) for q in traj.states)
    assert summary["min_clearance_waypoints_m"] == pytest.approx(at_states, abs=1e-9)
    dense = min(world.distance(q) for q in traj.resample(0.002).states)
    assert dense - 1e-4 - 1e-6 <= summary["min_clearance_lower_bound_m"] <= dense + 1e-9
    line = capsys.readouterr().out.splitlines()[0]
    assert "min clearance >= " in line and "mm at the waypoints" in line


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["plan", "--robot", "ur5", "--problem", "easy:0"], "unknown robot 'ur5'"),
        (["plan", "--robot", "panda", "--problem", "medium:1"], "must be easy:N or hard:N"),
        (["plan", "--robot", "panda", "--problem", "easy:99999"], "out of range"),
        (["plan", "--robot", "panda", "--scene", "/nonexistent.json", "--start", PANDA_START,
          "--goal", PANDA_GOAL], "/nonexistent.json"),
        (["plan", "--robot", "panda", "--problem", "easy:0", "--planner", "magic"],
         "--planner: must be one of rrt, rrt-line, scbf-rrt, scbf-rrt-robust, ocbf-rrt, "
         "ocbf-rrt-lidar, hcbf-rrt, sil-rrt, srl-rrt, sopt-rrt, oil-rrt, oil-rrt-lidar, orl-rrt, "
         "orl-rrt-lidar, rrtc, rrtc-line, scbf-rrtc, ocbf-rrtc, bitstar, ompl-rrtc, rrtc-fast, "
         "got 'magic'"),
        (["plan", "--robot", "panda", "--problem", "easy:0", "--max-nodes", "100001"],
         "--max-nodes: must be an integer in 1..100000, got 100001"),
        (["plan", "--robot", "panda", "--problem", "easy:0", "--max-nodes", "0"],
         "--max-nodes: must be an integer in 1..100000, got 0"),
        (["plan", "--robot", "panda", "--problem", "easy:0", "--time-limit", "0"],
         "--time-limit: must be a number of seconds > 0, got 0.0"),
        (["plan", "--robot", "panda", "--problem", "easy:0", "--time-limit", "nan"],
         "argument --time-limit: must be a finite decimal number, got 'nan'"),
        (["plan", "--robot", "panda", "--problem", "easy:0", "--planner", "scbf-rrt", "--model",
          str(Path(__file__).parents[1] / "src/cbfinc/models/magician_scbf.pt")],
         "trained for robot 'magician', not 'panda'"),
        (["plan", "--robot", "panda", "--problem", "easy:0", "--planner", "scbf-rrt", "--model",
          __file__], "test_cli.py"),
    ],
)
def test_bad_input_gives_one_line(argv, needle, capsys) -> None:
    assert main(argv) == 2
    assert needle in _error_line(capsys)


def test_wrong_dimension_out_of_limits_and_collision(scene_file, capsys, tmp_path) -> None:
    base = ["plan", "--robot", "panda", "--scene", str(scene_file), "--out-dir", str(tmp_path)]
    assert main([*base, "--start", "0,0,0", "--goal", PANDA_GOAL]) == 2
    assert "needs 7 joint values" in _error_line(capsys)
    assert main([*base, "--start", "0,0,0,0,0,0,0", "--goal", PANDA_GOAL]) == 2
    assert "limits" in _error_line(capsys)  # q4 = 0 is above the Panda's -0.0698 limit
    assert main([*base, "--start", "0,-0.6,0,-2.2,0,1.6,0.8", "--goal", "0,1.7,0,-0.1,0,0,0"]
                ) == 2
    assert "in collision" in _error_line(capsys)
    assert main([*base, "--start", "a,b", "--goal", PANDA_GOAL]) == 2
    assert "comma" in _error_line(capsys)
    assert not (tmp_path / "trajectory.csv").exists()  # nothing half-written on failure


def test_unreadable_scene_file(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["plan", "--robot", "panda", "--scene", str(bad), "--start", PANDA_START,
                 "--goal", PANDA_GOAL]) == 2
    assert "bad.json" in _error_line(capsys)


def test_train_refuses_data_of_another_robot(tmp_path, capsys) -> None:
    from cbfinc.cbf.dataset import CbfDataset

    ds = CbfDataset(q=np.zeros((4, 4)), obs=np.full((4, 1), 0.1), obs_grad=np.zeros((4, 4)),
                    label=np.zeros(4, dtype=np.int8), scene_id=np.arange(4),
                    source=np.zeros(4, dtype=np.int8),
                    meta={"robot": "magician", "n_dof": 4, "safe_clearance": 0.05,
                          "fd_step": None, "seed": 0})
    path = ds.save(tmp_path / "m.npz")
    assert main(["train", "--robot", "panda", "--data", str(path), "--out",
                 str(tmp_path / "x.pt")]) == 2
    assert "collected for robot 'magician'" in _error_line(capsys)
    assert not (tmp_path / "x.pt").exists()


def test_seed_outdir_and_ignored_options_give_one_line(scene_file, tmp_path, capsys) -> None:
    base = ["plan", "--robot", "panda", "--scene", str(scene_file), "--start", PANDA_START,
            "--goal", PANDA_GOAL]
    assert main([*base, "--seed", "-1"]) == 2
    assert "--seed" in _error_line(capsys)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    assert main([*base, "--out-dir", str(blocker / "sub")]) == 2
    assert "output folder" in _error_line(capsys)
    assert main([*base, "--planner", "rrt-line", "--model", "x.pt"]) == 2
    assert "--model has no effect" in _error_line(capsys)


def test_a_failed_plan_leaves_no_previous_path_behind(scene_file, tmp_path, capsys) -> None:
    out = tmp_path / "p"
    ok = ["plan", "--robot", "panda", "--scene", str(scene_file), "--start", PANDA_START,
          "--goal", PANDA_GOAL, "--planner", "rrt-line", "--out-dir", str(out)]
    assert main(ok) == 0
    assert (out / "trajectory.csv").exists()
    # one exploration toward a far goal cannot reach it: the plan fails
    far = "-2.5,-0.6,0,-2.2,0,1.6,0.8"
    assert main([*ok[:8], far, *ok[9:], "--max-nodes", "1"]) == 1
    assert not (out / "trajectory.csv").exists() and not (out / "path.svg").exists()
    assert json.loads((out / "summary.json").read_text())["success"] is False
    assert oct((out / "summary.json").stat().st_mode & 0o777) == "0o644"


def test_collect_refuses_shards_of_other_settings(tmp_path, capsys) -> None:
    out = tmp_path / "d.npz"
    base = ["collect", "--robot", "magician", "--out", str(out), "--scenes", "1",
            "--samples-per-scene", "4", "--rollouts-per-scene", "0", "--workers", "1", "--quiet"]
    assert main(base) == 0
    capsys.readouterr()
    assert main([*base[:-1], "--seed", "7", "--quiet"]) == 2
    assert "another collection" in _error_line(capsys)


def test_output_folder_is_replaced_whole(scene_file, tmp_path, capsys, monkeypatch) -> None:
    out = tmp_path / "p"
    ok = ["plan", "--robot", "panda", "--scene", str(scene_file), "--start", PANDA_START,
          "--goal", PANDA_GOAL, "--planner", "rrt-line", "--out-dir", str(out)]
    assert main(ok) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"trajectory.csv", "summary.json"} <= set(before)
    # a failure in the middle of writing (after the CSV, before the JSON and the summary)
    # leaves the previous folder exactly as it was, and no temporary folder behind
    def broken(self, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Trajectory, "to_json", broken)
    assert main([*ok, "--seed", "3"]) == 2
    assert "No space left on device" in _error_line(capsys)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p"]
    monkeypatch.undo()
    # a run that completes replaces the folder, again without leftovers
    assert main([*ok, "--seed", "3", "--time-limit", "30"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p"]
    assert json.loads((out / "summary.json").read_text())["success"] is True


def test_demo_ends_at_the_goal_and_replaces_its_folder(tmp_path, capsys) -> None:
    from cbfinc.planning.problem import shipped_problem_set

    out = tmp_path / "demo"
    out.mkdir()
    (out / "stale.txt").write_text("from an older run")
    assert main(["demo", "--robot", "magician", "--problem", "easy:0", "--out-dir",
                 str(out)]) == 0
    assert not (out / "stale.txt").exists()  # the folder was replaced whole
    assert (out / "comparison.svg").stat().st_size > 0
    assert (out / "clearance.svg").stat().st_size > 0
    goal = shipped_problem_set("magician", "easy")[0].goal
    for method in ("rrt", "scbf-rrt"):
        summary = json.loads((out / method / "summary.json").read_text())
        assert summary["goal_criterion"] == "exact" and summary["success"] is True
        traj = Trajectory.from_csv(out / method / "trajectory.csv")
        np.testing.assert_array_equal(traj.states[-1], goal)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]


# ---------------------------------------------------------------------------- exit codes
def _tiny_dataset(path: Path) -> Path:
    """Magician samples from two scenes: enough for `cbfinc train --epochs 1`."""
    from cbfinc.cbf.collect import CollectSettings, collect_dataset
    from cbfinc.infra.executor import ExecutorSettings

    collect_dataset("magician", CollectSettings(n_scenes=2, samples_per_scene=6,
                                                rollouts_per_scene=0), path,
                    executor=ExecutorSettings(workers=1), progress=False)
    return path


def test_exit_0_success_and_1_not_solved(scene_file, tmp_path, capsys) -> None:
    base = ["plan", "--robot", "panda", "--scene", str(scene_file), "--start", PANDA_START,
            "--planner", "rrt-line", "--out-dir", str(tmp_path)]
    assert main([*base, "--goal", PANDA_GOAL]) == 0
    assert main([*base, "--goal", "-2.5,-0.6,0,-2.2,0,1.6,0.8", "--max-nodes", "1"]) == 1
    assert capsys.readouterr().err == ""


def test_exit_2_bad_input_and_usage_errors_are_one_line(capsys) -> None:
    assert main(["problems", "show", "--index", "-1"]) == 2  # a CbfincError
    assert "--index: must be in 0.." in _error_line(capsys)
    assert main(["plan", "--no-such-option"]) == 2  # argparse's own error, also one line
    assert "unrecognized arguments: --no-such-option" in _error_line(capsys)
    assert main(["collect", "--robot", "panda"]) == 2
    assert "required: --out" in _error_line(capsys)
    assert main(["--help"]) == 0


def _boom(args) -> int:
    raise RuntimeError("a bug\nwith a second line")


def test_exit_3_internal_error_one_line_traceback_only_with_debug(monkeypatch, capsys) -> None:
    import cbfinc.cli as cli

    monkeypatch.setattr(cli.problems, "_cmd_problems_show", _boom)
    assert main(["problems", "show"]) == 3
    err = capsys.readouterr().err.splitlines()
    assert err == ["cbfinc: internal error: RuntimeError: a bug "
                   "(run with --debug for the traceback)"]
    assert main(["--debug", "problems", "show"]) == 3
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "in _boom" in err
    assert err.splitlines()[-1].startswith("cbfinc: internal error: RuntimeError: a bug")


def test_exit_130_interrupted(monkeypatch, capsys) -> None:
    import cbfinc.cli as cli

    def interrupted(args) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.problems, "_cmd_problems_show", interrupted)
    assert main(["problems", "show"]) == 130
    assert capsys.readouterr().err == "cbfinc: interrupted\n"


def test_console_script_exits_with_the_codes(tmp_path) -> None:
    import os
    import subprocess
    import sys

    # this checkout's cbfinc, whatever the cwd
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}

    def run(*argv: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "cbfinc.cli", *argv], capture_output=True,
                              text=True, cwd=tmp_path, timeout=120, env=env)

    ok = run("problems", "show", "--robot", "magician", "--index", "0")
    assert ok.returncode == 0 and ok.stderr == "", ok.stderr
    bad = run("problems", "show", "--index", "x")
    assert bad.returncode == 2
    assert bad.stderr.startswith("cbfinc: error: argument --index:")
    assert bad.stderr.count("\n") == 1


# ---------------------------------------------------------------------------- arguments
@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--robot", "panda", "--data", "d.npz", "--out", ""],
        ["train", "--robot", "panda", "--data", "d.npz", "--log-dir", ""],
        ["train", "--robot", "panda", "--data", ""],
        ["collect", "--robot", "panda", "--out", ""],
        ["plan", "--problem", "easy:0", "--out-dir", ""],
        ["plan", "--scene", "", "--start", "0", "--goal", "0"],
        ["plan", "--problem", "easy:0", "--planner", "scbf-rrt", "--model", ""],
        ["demo", "--out-dir", " "],
        ["problems", "show", "--index", "0", "--scene-out", ""],
        ["problems", "show", "--file", ""],
        ["problems", "grade", "--robot", "panda", "--scene", "", "--start", "0", "--goal", "0"],
        ["problems", "generate", "--robot", "panda", "--out", ""],
        ["bench", "table1", "--report-only", "--out", ""],
        ["bench", "table1", "--problem-dir", ""],
    ],
)
def test_an_empty_path_is_an_error_not_the_default(argv, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert "must be a non-empty path" in _error_line(capsys)
    assert list(tmp_path.iterdir()) == []  # nothing written anywhere


def _package_models() -> dict[str, bytes]:
    models = Path(__file__).parents[1] / "src/cbfinc/models"
    return {p.name: p.read_bytes() for p in sorted(models.iterdir())}


def test_train_without_out_writes_under_runs_not_into_the_package(tmp_path, monkeypatch,
                                                                  capsys) -> None:
    data = _tiny_dataset(tmp_path / "d.npz")
    before = _package_models()
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--robot", "magician", "--data", str(data), "--epochs", "1", "--threads",
            "1", "--quiet"]
    assert main(argv) == 0, capsys.readouterr().err
    assert (tmp_path / "runs/train/magician/magician_scbf.pt").stat().st_size > 0
    assert _package_models() == before
    # the empty --out that once overwrote the shipped model
    assert main([*argv, "--out", ""]) == 2
    assert "--out: must be a non-empty path" in _error_line(capsys)
    assert _package_models() == before


def test_train_refuses_an_output_that_is_not_a_file_before_training(tmp_path, capsys) -> None:
    data = _tiny_dataset(tmp_path / "d.npz")
    folder = tmp_path / "a_folder"
    folder.mkdir()
    assert main(["train", "--robot", "magician", "--data", str(data), "--epochs", "1",
                 "--out", str(folder), "--log-dir", str(tmp_path / "logs"), "--quiet"]) == 2
    assert "--out: must be a regular file or a new path" in _error_line(capsys)
    assert folder.is_dir() and not any(folder.iterdir())


@pytest.mark.parametrize(
    "problem",
    ["hard:²", "hard:٣", "hard:" + "9" * 5000, "hard:1234567890", "easy:-1", "easy:1e3",
     "easy: 1", "easy:0 ", "", "easy", ":0", "HARD:0"],
)
def test_problem_ids_take_ascii_digits_only(problem, capsys) -> None:
    assert main(["plan", "--problem", problem]) == 2
    line = _error_line(capsys)
    assert "--problem: must be easy:N or hard:N" in line
    assert len(line) < 300  # a 5000-digit id is not echoed whole


@pytest.mark.parametrize(
    ("option", "value", "needle"),
    [
        ("--seed", "٣", "at most 18 ASCII digits"),
        ("--seed", "1_000", "at most 18 ASCII digits"),
        ("--seed", "1.5", "at most 18 ASCII digits"),
        ("--seed", "9" * 5000, "at most 18 ASCII digits"),
        ("--seed", str(2**64), "at most 18 ASCII digits"),
        ("--seed", "", "at most 18 ASCII digits"),
        ("--seed", "-1", "--seed: must be an integer in [0, 2147483646]"),
        ("--seed", "2147483647", "--seed: must be an integer in [0, 2147483646]"),
        ("--max-nodes", "nan", "at most 18 ASCII digits"),
    ],
)
def test_integer_options_give_one_line(option, value, needle, scene_file, capsys) -> None:
    argv = ["plan", "--robot", "panda", "--scene", str(scene_file), "--start", PANDA_START,
            "--goal", PANDA_GOAL, option, value]
    assert main(argv) == 2
    line = _error_line(capsys)
    assert needle in line
    assert len(line) < 300


@pytest.mark.parametrize("value", ["nan", "NaN", "inf", "-Infinity", "1e999", "0x1p3", "1_0",
                                   "٣", "", " 1"])
def test_float_options_refuse_non_finite_and_non_ascii(value, tmp_path, capsys) -> None:
    argv = ["collect", "--robot", "magician", "--out", str(tmp_path / "d.npz"),
            f"--action-noise={value}"]
    assert main(argv) == 2
    assert "--action-noise: must be a finite decimal number" in _error_line(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["0", "-1", "257", "99999999999"])
def test_worker_and_thread_counts_are_bounded(value, tmp_path, capsys) -> None:
    assert main(["collect", "--robot", "magician", "--out", str(tmp_path / "d.npz"),
                 "--workers", value]) == 2
    assert "--workers: must be an integer in [1, 256]" in _error_line(capsys)
    assert main(["train", "--robot", "magician", "--data", "d.npz", "--threads", value]) == 2
    assert "--threads: must be an integer in [1, 256]" in _error_line(capsys)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["train", "--robot", "magician", "--data", "d.npz", "--lr", "-1"], "lr"),
        (["train", "--robot", "magician", "--data", "d.npz", "--epochs", "0"], "epochs"),
        (["collect", "--robot", "magician", "--out", "d.npz", "--scenes", "0"], "n_scenes"),
        (["collect", "--robot", "magician", "--out", "d.npz", "--action-noise", "-1"],
         "action_noise"),
        (["collect", "--robot", "magician", "--out", "d.npz", "--fd-step", "0"], "fd_step"),
    ],
)
def test_settings_errors_reach_the_user_as_one_line(argv, needle, tmp_path, monkeypatch,
                                                     capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert needle in _error_line(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["1,nan,0,0", "1,inf,0,0", "1,1e999,0,0", "1,,0,0",
                                   "1,٣,0,0", "1,0x1,0,0", ",".join(["0"] * 100)])
def test_joint_values_are_finite_ascii_numbers(value, scene_file, capsys) -> None:
    assert main(["problems", "grade", "--robot", "magician", "--scene", str(scene_file),
                 "--start", value, "--goal", "0,0.3,0.2,0"]) == 2
    line = _error_line(capsys)
    assert "--start: must be" in line and len(line) < 300
