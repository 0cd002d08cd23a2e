"""What `cbfinc plan` and `cbfinc demo` write beyond the path: the barrier's read-outs of a
post-processed plan, the compile-time report, and the output lock."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from cbfinc.cli import main


@pytest.fixture(autouse=True)
def _in_scratch_folder(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)


def test_a_post_processed_cbf_plan_keeps_the_barriers_readouts(tmp_path) -> None:
    # the replay and the viewer showed h and |u - u_nom| as "-" (all nan) once the raw path
    # was post-processed: the read-outs belonged to the raw path and were dropped with it
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods.registry import make_controller, make_observation
    from cbfinc.robots import load_robot
    from cbfinc.scene import load_scene
    from cbfinc.view.recording import load_recording

    out = tmp_path / "p"
    assert main(["plan", "--robot", "magician", "--problem", "easy:0", "--planner", "scbf-rrt",
                 "--out-dir", str(out), "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "duration_s" in summary["postprocess"]  # the path was post-processed
    rec = load_recording(out / "view.npz")
    assert np.isfinite(rec.h).all() and np.isfinite(rec.correction).all()
    assert np.all(rec.correction >= 0)
    # h is the barrier's own value at each shown state (evaluated again, not carried over)
    robot = load_robot("magician")
    world = CollisionWorld(robot, load_scene(out / "scene.json"))
    barrier = make_controller("scbf-rrt", robot).barrier
    observe = make_observation("scbf-rrt", world).observe
    for k in (0, len(rec.times) // 2, len(rec.times) - 1):
        h, _ = barrier.value_and_grad(rec.states[k], observe(rec.states[k], rec.times[k]))
        assert rec.h[k] == pytest.approx(h, rel=1e-9, abs=1e-12)
    # the replay page carries them too (null only where nan)
    html = (out / "replay.html").read_text()
    for key in ("h", "correction"):
        shown = re.search(rf'"{key}":\[([^\]]*)\]', html)
        assert shown is not None and "null" not in shown.group(1), key


def test_a_plan_without_a_barrier_still_shows_none(tmp_path) -> None:
    from cbfinc.view.recording import load_recording

    out = tmp_path / "p"
    assert main(["plan", "--robot", "magician", "--problem", "easy:0", "--planner", "rrt-line",
                 "--out-dir", str(out), "--no-figures", "--no-replay"]) == 0
    rec = load_recording(out / "view.npz")
    assert np.isnan(rec.h).all() and np.isnan(rec.correction).all()


# ---------------------------------------------------------------------------- output locks
def _refused(capsys, code: int, folder) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("cbfinc: error: ") and "in use by another run" in err[0]
    assert str(folder) in err[0]


def test_plan_and_demo_refuse_an_output_folder_in_use(tmp_path, capsys) -> None:
    # `plan` into a folder that another live run writes: both used to exit 0, writing at once
    from cbfinc.infra.output_lock import folder_lock

    out = tmp_path / "busy"
    out.mkdir()
    (out / "mine.txt").write_text("the other run's file")
    plan = ["plan", "--robot", "magician", "--problem", "easy:0", "--planner", "rrt-line",
            "--out-dir", str(out), "--no-figures", "--no-replay"]
    with folder_lock(out):  # held by this (live) process, as another run would
        _refused(capsys, main(plan), out)
        _refused(capsys, main(["demo", "--robot", "magician", "--problem", "easy:0",
                               "--out-dir", str(out)]), out)
        assert (out / "mine.txt").read_text() == "the other run's file"
    # free again: the plan runs, replaces the folder and leaves no lock behind
    assert main(plan) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy"]
    assert not (out / "cbfinc.lock").exists() and (out / "summary.json").is_file()


def test_a_failed_plan_leaves_no_folder_the_lock_created(tmp_path, capsys) -> None:
    out = tmp_path / "new"
    # the start in collision is found after the lock is taken (it needs the world)
    assert main(["plan", "--robot", "panda", "--scene", str(_wall(tmp_path)), "--start",
                 "0,0,0,-1.5,0,1.5,0", "--goal", "0,0,0,-1.5,0,1.5,0.5", "--planner",
                 "rrt-line", "--out-dir", str(out)]) == 2
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wall.json"]


def _wall(folder):
    """A scene with a box through the whole workspace around the Panda's base."""
    from cbfinc.scene import Box, Scene, save_scene

    path = folder / "wall.json"
    save_scene(Scene((Box([0.0, 0.0, 0.5], [0.6, 0.6, 0.3]),)), path)
    return path


def test_train_refuses_an_output_in_use(tmp_path, capsys) -> None:
    from cbfinc.cbf.collect import CollectSettings, collect_dataset
    from cbfinc.infra.executor import ExecutorSettings
    from cbfinc.infra.output_lock import folder_lock

    data = tmp_path / "d.npz"
    collect_dataset("magician", CollectSettings(n_scenes=2, samples_per_scene=6,
                                                rollouts_per_scene=0), data,
                    executor=ExecutorSettings(workers=1), progress=False)
    out = tmp_path / "shared"
    train = ["train", "--robot", "magician", "--data", str(data), "--epochs", "1", "--quiet"]
    with folder_lock(out):  # e.g. a `plan --out-dir shared` still writing
        # the model into the folder in use, then the logs
        _refused(capsys, main([*train, "--out", str(out / "m.pt"), "--log-dir",
                               str(tmp_path / "logs")]), out)
        _refused(capsys, main([*train, "--out", str(tmp_path / "m.pt"), "--log-dir",
                               str(out)]), out)
    assert not (out / "m.pt").exists() and not (tmp_path / "m.pt").exists()
    assert main([*train, "--out", str(out / "m.pt"), "--log-dir", str(tmp_path / "logs")]) == 0
    assert (out / "m.pt").is_file() and not (out / "cbfinc.lock").exists()


# ---------------------------------------------------------------------------- warm-up
_AFTER_WARM_UP = r"""
import gc, json, sys
import numba
from numba.core.dispatcher import Dispatcher
from cbfinc.cli.plan import _plan, _warm_readouts
from cbfinc.geometry import CollisionWorld
from cbfinc.view.plan_report import finish_plan
from cbfinc.planning.problem import shipped_problem
from cbfinc.robots import load_robot
from cbfinc.warmup import warm_up

robot_name, problem, methods = sys.argv[1], sys.argv[2], sys.argv[3].split(",")
robot = load_robot(robot_name)
pr = shipped_problem(robot.name, *problem.split(":")[:1], int(problem.split(":")[1]))
warm_up(robot, pr.scene, pr.start, pr.goal, methods, seed=0,
        extra=_warm_readouts(methods, robot, pr.start, pr.goal, {}))

def overloads():
    return {o.py_func.__qualname__ + "@" + o.py_func.__module__: len(o.overloads)
            for o in gc.get_objects() if isinstance(o, Dispatcher)}

before = overloads()
world = CollisionWorld(robot, pr.scene)
for m in methods:  # what `cbfinc demo` / `cbfinc plan` run after the warm-up
    summary, traj, res = _plan(m, robot, world, pr.start, pr.goal, seed=0)
    finish_plan(world, traj, summary, res)
after = overloads()
print(json.dumps({k: v for k, v in after.items() if v != before.get(k, 0)}))
"""


@pytest.mark.parametrize(("robot", "problem"), [("magician", "easy:0"), ("panda", "hard:0")])
def test_after_the_warm_up_planning_compiles_and_loads_nothing(robot, problem) -> None:
    # the first planner's time held ~35 s of compilation (and, cached, ~0.5 s of loading):
    # after warm_up no numba kernel gains a specialisation (compiled or loaded from the disk
    # cache) in the timed plans, the post-processing or the read-outs. A fresh process, so that
    # no earlier test has loaded anything.
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    env.pop("CBFINC_KERNELS", None)
    out = subprocess.run([sys.executable, "-c", _AFTER_WARM_UP, robot, problem,
                          "rrt,scbf-rrt"], capture_output=True, text=True, env=env,
                         timeout=1200)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {}


def test_the_compile_watch_counts_a_compilation_and_says_so() -> None:
    import io

    from numba import njit

    from cbfinc.warmup import MESSAGE, CompileWatch

    @njit  # no disk cache: compiled in this process on its first call
    def twice(x):
        return 2.0 * x

    stream = io.StringIO()
    with CompileWatch(stream) as watch:
        assert twice(1.5) == 3.0
        assert watch.compiled == 1 and watch.seconds > 0
        twice(2.5)  # compiled already: nothing more
        assert watch.compiled == 1
    assert stream.getvalue() == MESSAGE + "\n"
    twice(1)  # an int64 specialisation, compiled after the watch ended: not counted
    assert watch.compiled == 1


def test_the_start_up_command_imports_no_toppra_scipy_or_matplotlib(tmp_path) -> None:
    # `cbfinc plan --robot panda --problem easy:0 --planner rrt-line`, post-processed (the
    # default): its path shortcuts to one straight segment, which needs no spline; toppra
    # (with scipy.interpolate and matplotlib) cost ~0.6 s of its start-up
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = ("import json, sys; from cbfinc.cli import main; "
            "main(['plan', '--robot', 'panda', '--problem', 'easy:0', '--planner', "
            f"'rrt-line', '--out-dir', {str(tmp_path / 'o')!r}, '--no-figures', "
            "'--no-replay']); "
            "print(json.dumps(sorted(m for m in ('toppra', 'scipy.interpolate', 'matplotlib',"
            " 'numba', 'torch') if m in sys.modules)))")
    env = {k: v for k, v in os.environ.items() if k != "CBFINC_KERNELS"}
    env["PYTHONPATH"] = str(Path(__file__).parents[1] / "src")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True, timeout=300).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []
    post = json.loads((tmp_path / "o" / "summary.json").read_text())["postprocess"]
    assert post["timing"] == "rest-to-rest" and post["waypoints"] == 2


def test_the_warm_up_writes_to_the_stderr_of_the_moment(monkeypatch) -> None:
    # a default bound at import kept the sys.stderr of that moment: once a test's capture had
    # replaced and closed it, a warm-up that compiled something raised "I/O operation on
    # closed file" (exit 3 in the full test run)
    import io
    import sys

    import cbfinc.warmup as warmup

    seen = []

    class _Watch:
        def __init__(self, stream):
            seen.append(stream)
            self.announced, self.seconds = False, 0.0

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    now = io.StringIO()
    monkeypatch.setattr(sys, "stderr", now)
    monkeypatch.setattr(warmup, "CompileWatch", _Watch)
    monkeypatch.setattr(warmup, "_exercise", lambda *a: None)
    pytest.importorskip("numba")  # the warm-up does nothing without it
    warmup.warm_up(None, None, None, None, [])
    assert seen == [now]


@pytest.mark.parametrize("start, message", [("0,0,0", "needs 4 joint values"),
                                            ("9,0,0,0", "limits")])
def test_a_bad_start_is_refused_before_the_warm_up(monkeypatch, capsys, start, message) -> None:
    # on a fresh install the warm-up printed "compiling the numba kernels" before the one-line
    # error of a bad start (the planner's own check came after it)
    import cbfinc.warmup as warmup

    calls = []
    monkeypatch.setattr(warmup, "warm_up", lambda *a, **k: calls.append(a))
    from cbfinc.methods import get_profile
    from cbfinc.scene import save_scene

    problem = get_profile("magician").problem_set("easy")[0]
    save_scene(problem.scene, "scene.json")
    goal = ",".join(f"{v:.6f}" for v in problem.goal)
    assert main(["plan", "--robot", "magician", "--scene", "scene.json", "--start", start,
                 "--goal", goal, "--planner", "rrt-line"]) == 2
    err = capsys.readouterr().err
    assert calls == [] and err.count("\n") == 1 and message in err, err
