"""`cbfinc plan`'s start-up: its SVG pictures (no matplotlib), its one collision world, the
warm-up skipped only on a warm numba cache (cbfinc.warm_stamp), and the console script's exit
(every exit handler run, the output flushed, the status kept, only the teardown skipped)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cbfinc.cli import main

SRC = Path(__file__).resolve().parents[1] / "src"
SVG = "{http://www.w3.org/2000/svg}"


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "CBFINC_KERNELS"}
    return {**env, "PYTHONPATH": str(SRC), **extra}


# ---------------------------------------------------------------------------- SVG pictures
def _points(el: ET.Element) -> np.ndarray:
    return np.array([[float(v) for v in p.split(",")] for p in el.get("points").split()])


def test_the_path_picture_holds_boxes_poses_and_the_tool_tip_trace(magician_robot) -> None:
    from cbfinc.planning.problem import shipped_problem
    from cbfinc.view.svg_figures import path_svg

    pr = shipped_problem("magician", "easy", 0)
    states = np.linspace(pr.start, pr.goal, 40)
    root = ET.fromstring(path_svg(magician_robot, pr.scene, states, title="magician easy:0"))
    assert (root.get("width"), root.get("height")) == ("640", "560")
    boxes = [e for e in root.iter(SVG + "polygon") if e.get("class") == "box"]
    assert len(boxes) == 6 * len(pr.scene.boxes)
    assert {int(e.get("data-box")) for e in boxes} == set(range(len(pr.scene.boxes)))
    poses = [e for e in root.iter(SVG + "polyline") if e.get("class") == "pose"]
    assert len(poses) == 6  # start, four between, goal
    assert poses[0].get("stroke") == "#2ca02c" and poses[-1].get("stroke") == "#d62728"
    tip = next(e for e in root.iter(SVG + "polyline") if e.get("class") == "tool-tip")
    xy = _points(tip)
    assert len(xy) == len(states)
    assert np.all((xy >= 0) & (xy <= [640, 560]))  # inside the picture
    texts = [e.text for e in root.iter(SVG + "text")]
    assert "magician easy:0" in texts and {"x [m]", "y [m]", "z [m]", "tool tip"} <= set(texts)


def test_the_clearance_picture_draws_each_curve_and_the_margin() -> None:
    from cbfinc.view.svg_figures import clearance_svg

    t = np.linspace(0.0, 2.0, 61)
    d = {"a": 0.05 + 0.03 * np.sin(t), "b <&>": 0.01 + 0.0 * t}
    root = ET.fromstring(clearance_svg({"a": t, "b <&>": t[:31]},
                                       {"a": d["a"], "b <&>": d["b <&>"][:31]},
                                       safe_margin=0.02, title="t"))
    assert (root.get("width"), root.get("height")) == ("600", "300")
    curves = {e.get("data-label"): _points(e) for e in root.iter(SVG + "polyline")}
    assert set(curves) == {"a", "b <&>"} and [len(c) for c in curves.values()] == [61, 31]
    assert all(np.all((c >= 0) & (c <= [600, 300])) for c in curves.values())
    assert curves["a"][:, 0].max() > 500  # the time axis spans the plot
    a = curves["a"]
    assert np.all(np.diff(a[:, 0]) > 0)  # time to the right
    # a larger distance is drawn higher (smaller y), in proportion
    slope = np.polyfit(d["a"], a[:, 1], 1)[0]
    assert slope < 0 and np.allclose(a[:, 1], np.polyval(np.polyfit(d["a"], a[:, 1], 1),
                                                          d["a"]), atol=0.02)
    lines = {e.get("class"): float(e.get("y1")) for e in root.iter(SVG + "line")
             if e.get("class") in ("contact", "margin")}
    assert lines["margin"] < lines["contact"]  # 0.02 m above 0 m
    assert "0.02 m margin" in [e.text for e in root.iter(SVG + "text")]


def test_nice_ticks_are_round_and_cover_the_range() -> None:
    from cbfinc.view.svg_figures import nice_ticks

    assert nice_ticks(0.0, 1.2, 4) == pytest.approx([0.0, 0.5, 1.0])
    assert nice_ticks(-0.9, 0.9, 4) == pytest.approx([-0.5, 0.0, 0.5])
    ticks = nice_ticks(-0.0031, 0.1042, 6)
    assert ticks[0] >= -0.0031 and ticks[-1] <= 0.1042 and len(ticks) >= 4


def test_plan_with_its_pictures_and_replay_imports_no_matplotlib(tmp_path) -> None:
    # the pictures were matplotlib PNGs: its import and the two figures took ~0.5 s of every
    # `cbfinc plan`, after the answer but before the exit
    code = ("import json, sys; from cbfinc.cli import main; "
            "main(['plan', '--robot', 'panda', '--problem', 'easy:0', '--planner', "
            f"'rrt-line', '--out-dir', {str(tmp_path / 'o')!r}]); "
            "print(json.dumps(sorted(m for m in ('matplotlib', 'torch', 'toppra') "
            "if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_env(), check=True, timeout=300).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []
    for name in ("path.svg", "clearance.svg", "replay.html"):
        assert (tmp_path / "o" / name).stat().st_size > 0
    ET.parse(tmp_path / "o" / "path.svg")  # complete documents
    ET.parse(tmp_path / "o" / "clearance.svg")


# ---------------------------------------------------------------------------- one world
@pytest.mark.parametrize("planner", ["rrt-line", "rrtc-line"])
def test_a_plan_command_builds_one_collision_world(planner, tmp_path, monkeypatch) -> None:
    # the endpoint checks built a world of their own before the plan's (and the warm-up
    # builds its own, on purpose: none here, it is switched off)
    import cbfinc.warmup as warmup
    from cbfinc.geometry.world import CollisionWorld

    built = []
    init = CollisionWorld.__init__

    def counting(self, *a, **k):
        built.append(self)
        init(self, *a, **k)

    monkeypatch.setattr(CollisionWorld, "__init__", counting)
    monkeypatch.setattr(warmup, "warm_up", lambda *a, **k: 0.0)
    assert main(["plan", "--robot", "magician", "--problem", "easy:0", "--planner", planner,
                 "--out-dir", str(tmp_path / "o")]) == 0
    assert len(built) == 1
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["success"] is True


# ---------------------------------------------------------------------------- warm-up stamp
@pytest.fixture
def stamp_env(tmp_path, monkeypatch):
    """An isolated stamp folder and one fake cached kernel whose cache folder is ``cache``."""
    pytest.importorskip("numba")
    from cbfinc import warm_stamp

    monkeypatch.setenv("CBFINC_CACHE_DIR", str(tmp_path / "stamps"))
    cache = tmp_path / "pycache"
    cache.mkdir()
    (cache / "k.f-1.py311.nbi").write_bytes(b"index")
    (cache / "k.f-1.py311.1.nbc").write_bytes(b"data")
    kernel = SimpleNamespace(overloads={"sig": 1}, stats=SimpleNamespace(cache_path=str(cache)))
    unused = SimpleNamespace(overloads={}, stats=SimpleNamespace(cache_path=str(tmp_path)))
    return warm_stamp, cache, [kernel, unused]


def test_a_stamp_is_fresh_only_while_sources_numba_and_cache_files_are_unchanged(
        stamp_env, monkeypatch) -> None:
    warm_stamp, cache, kernels = stamp_env
    key = warm_stamp.case_key(SimpleNamespace(name="panda"), None, ["rrt"], {}, True)
    assert not warm_stamp.is_fresh(key)  # nothing recorded yet
    assert warm_stamp.record(key, kernels)
    assert warm_stamp.is_fresh(key)
    other = warm_stamp.case_key(SimpleNamespace(name="panda"), None, ["scbf-rrt"], {}, True)
    assert not warm_stamp.is_fresh(other)  # another case is not warmed by this one
    # numba rewrote its index (a new compilation saved): stale until recorded again
    index = cache / "k.f-1.py311.nbi"
    index.write_bytes(b"index, longer")
    assert not warm_stamp.is_fresh(key)
    assert warm_stamp.record(key, kernels) and warm_stamp.is_fresh(key)
    # a cleared cache
    for f in cache.iterdir():
        f.unlink()
    assert not warm_stamp.is_fresh(key)
    index.write_bytes(b"index")
    assert warm_stamp.record(key, kernels) and warm_stamp.is_fresh(key)
    # another version of the sources (an edited kernel or caller) or of numba
    real = warm_stamp.sources_hash()
    monkeypatch.setitem(warm_stamp._SOURCES, str(warm_stamp._PACKAGE), "edited")
    assert not warm_stamp.is_fresh(key)
    monkeypatch.setitem(warm_stamp._SOURCES, str(warm_stamp._PACKAGE), real)
    assert warm_stamp.is_fresh(key)
    import numba

    monkeypatch.setattr(numba, "__version__", "0.0.1")
    assert not warm_stamp.is_fresh(key)


def test_an_unreadable_stamp_is_stale_and_an_unwritable_one_is_skipped(stamp_env) -> None:
    warm_stamp, cache, kernels = stamp_env
    key = warm_stamp.case_key(None, None, ["rrt"], {}, False)
    path = warm_stamp.stamp_path()
    path.parent.mkdir(parents=True)
    path.write_text("{not json")
    assert not warm_stamp.is_fresh(key)
    assert warm_stamp.record(key, kernels) and warm_stamp.is_fresh(key)  # rewritten whole
    path.unlink()
    path.mkdir()  # a folder where the file should be: not written, no error
    assert not warm_stamp.record(key, kernels) and not warm_stamp.is_fresh(key)
    assert not warm_stamp.record(key, [kernels[1]])  # no kernel used: nothing to stamp


_WARM = r"""
import sys
sys.path.insert(0, sys.argv[1])
import numba  # noqa: F401
from cbfinc._numba import cached_njit
import kern
kern.twice = cached_njit(kern.twice)
import cbfinc.warmup as warmup
ran = []
warmup._exercise = lambda *a: ran.append(kern.twice(1.5))
with warmup.CompileWatch(sys.stderr) as watch:  # the caller's watch, as `cbfinc plan` passes it
    warmup.warm_up(None, None, None, None, ["rrt"], skip_when_cached=sys.argv[2] == "skip",
                   watch=watch)
print("exercised" if ran else "skipped", watch.compiled, watch.load_seconds > 0)
"""


def test_the_warm_up_is_skipped_on_a_warm_cache_and_runs_again_on_a_cleared_one(
        tmp_path) -> None:
    # each run a fresh process, as `cbfinc plan` is: the first compiles (progress line), the
    # second finds the stamp fresh and skips, the third finds numba's cache cleared
    pytest.importorskip("numba")
    from cbfinc.warmup import MESSAGE

    (tmp_path / "kern.py").write_text("def twice(x):\n    return 2.0 * x\n")
    env = _env(CBFINC_CACHE_DIR=str(tmp_path / "stamps"))

    def run(mode: str = "skip") -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", _WARM, str(tmp_path), mode], env=env,
                              capture_output=True, text=True, timeout=600)

    first = run()
    assert first.returncode == 0, first.stderr[-2000:]
    assert first.stdout.split()[:2] == ["exercised", "1"]  # (saving it holds the lock too)
    assert first.stderr.splitlines()[0] == MESSAGE
    assert "kernels compiled in" in first.stderr
    second = run()
    assert (second.stdout.split(), second.stderr) == (["skipped", "0", "False"], "")
    # a caller that compares planners' times (demo, bench table1) warms up whatever the cache:
    # the kernel is loaded from numba's cache, not compiled, and the watch times the loading
    forced = run("always")
    assert (forced.stdout.split(), forced.stderr) == (["exercised", "0", "True"], "")
    for f in (tmp_path / "__pycache__").glob("kern.*.nb*"):
        f.unlink()
    third = run()
    assert third.stdout.split()[:2] == ["exercised", "1"] and MESSAGE in third.stderr


# ---------------------------------------------------------------------------- exit
_EXIT = r"""
import atexit, sys, threading, time
from pathlib import Path
import cbfinc.cli.app as app
out = Path(sys.argv[1])

class Teardown:  # freed only by the interpreter's module teardown
    def __del__(self):
        (out / "teardown").write_text("ran")

keep = Teardown()

def command():
    atexit.register(lambda: (out / "atexit").write_text("ran"))
    def late():
        time.sleep(0.3)
        (out / "thread").write_text("ran")
    threading.Thread(target=late).start()
    sys.stdout.write("the answer, no newline")
    sys.stderr.write("a warning, no newline")
    return int(sys.argv[2])

app.main = command
app.console_main()
"""


@pytest.mark.parametrize("status", [0, 1, 3])
def test_the_console_script_flushes_runs_every_handler_and_keeps_the_status(
        status, tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-c", _EXIT, str(tmp_path), str(status)],
                          capture_output=True, text=True, env=_env(PYTHONUNBUFFERED=""),
                          timeout=120)
    assert proc.returncode == status
    assert (proc.stdout, proc.stderr) == ("the answer, no newline", "a warning, no newline")
    assert (tmp_path / "atexit").read_text() == "ran"  # registered while the command ran
    assert (tmp_path / "thread").read_text() == "ran"  # a thread still running is waited for
    assert not (tmp_path / "teardown").exists()  # only the teardown is skipped


def test_the_console_script_registers_its_exit_first() -> None:
    # handlers registered before it would run after it, that is never: importing the CLI
    # registers none (atexit's count, in a fresh process)
    code = ("import atexit, cbfinc.cli, cbfinc.cli.app; print(atexit._ncallbacks())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_env(), check=True, timeout=120).stdout
    assert out.split() == ["0"]


def test_the_path_clearance_keeps_each_states_distance(magician_robot) -> None:
    # `cbfinc plan` queried every written state's distance a second time for its files
    from cbfinc.geometry import CollisionWorld, path_clearance
    from cbfinc.planning.problem import shipped_problem

    pr = shipped_problem("magician", "easy", 0)
    world = CollisionWorld(magician_robot, pr.scene)
    states, times = np.linspace(pr.start, pr.goal, 12), np.linspace(0.0, 1.0, 12)
    clear = path_clearance(world, states, times)
    expected = [world.distance(q, t) for q, t in zip(states, times, strict=True)]
    np.testing.assert_array_equal(clear.state_distances, expected)
    assert clear.at_states == min(expected)


def test_the_console_script_prints_no_ompl_leak_report(tmp_path) -> None:
    # a normal interpreter exit after BIT* (OMPL's nanobind bindings) prints a long
    # "nanobind: leaked ..." report to stderr; the console script ends before it
    pytest.importorskip("ompl")
    proc = subprocess.run([sys.executable, "-m", "cbfinc.cli", "plan", "--robot", "magician",
                           "--problem", "easy:0", "--planner", "bitstar", "--out-dir",
                           str(tmp_path / "o"), "--no-figures", "--no-replay"],
                          capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("bitstar") and "leaked" not in proc.stderr


def test_a_command_imports_only_its_own_module() -> None:
    # every command module (and what it imports: the experiments of `bench`, ...) was imported
    # and registered before `cbfinc plan` parsed its arguments
    code = ("import json, sys; import cbfinc.cli.app as app; "
            "p = app.build_parser(['plan', '--problem', 'easy:0']); "
            "print(json.dumps(sorted(m for m in ('cbfinc.cli.bench', 'cbfinc.cli.train', "
            "'cbfinc.cli.view', 'cbfinc.experiments.controller_variants') if m in sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_env(), check=True, timeout=120).stdout
    assert json.loads(out.strip().splitlines()[-1]) == []


@pytest.mark.parametrize("argv", [None, [], ["--help"], ["plna"], ["docs", "tables"],
                                  ["--debug"]])
def test_without_a_command_of_its_own_the_parser_has_every_command(argv) -> None:
    from cbfinc.cli.app import COMMANDS, build_parser

    sub = next(a for a in build_parser(argv)._actions if a.dest == "command")
    assert list(sub.choices) == [n for _, names in COMMANDS for n in names]


def test_the_parser_of_one_command_parses_as_the_whole_one() -> None:
    from cbfinc.cli.app import build_parser

    argv = ["--debug", "plan", "--robot", "magician", "--problem", "easy:0", "--seed", "3"]
    one, every = build_parser(argv).parse_args(argv), build_parser().parse_args(argv)
    assert {k: v for k, v in vars(one).items() if k != "cbfinc_parser"} == \
        {k: v for k, v in vars(every).items() if k != "cbfinc_parser"}
