"""The viewer's inputs, the ROS 2 trajectory export, replay.html, and both pages in Chromium.

The browser tests drive Debian's ``chromium`` (``/usr/bin/chromium``, installed by .ci/run
where apt is available) with the ``playwright`` package (its own browsers are never
downloaded); they are skipped, saying why, when either is missing. With
``CBFINC_SCREENSHOT_DIR`` set, the viewer test saves its screenshot there (the README's
pictures are made that way: ``CBFINC_SCREENSHOT_DIR=docs/figures pytest tests/test_view.py``
writes viewer.png and replay.png).
"""

from __future__ import annotations

import gzip
import io
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.geometry import CollisionWorld
from cbfinc.methods.planner import plan
from cbfinc.planning.joint_trajectory import (
    joint_trajectory_message,
    read_joint_trajectory,
    write_joint_trajectory,
)
from cbfinc.planning.problem import shipped_problem
from cbfinc.planning.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("CBFINC_CHROMIUM", "/usr/bin/chromium")


@pytest.fixture(scope="module")
def magician_plan(tmp_path_factory):
    """A magician easy:0 rrt-line run folder written by ``cbfinc plan``."""
    out = tmp_path_factory.mktemp("run") / "magician"
    code = main(["plan", "--robot", "magician", "--problem", "easy:0", "--planner", "rrt-line",
                 "--out-dir", str(out), "--no-figures"])
    assert code == 0
    return out


# ------------------------------------------------------------------ the export
def _urdf_moving_joints(xml: str) -> list[str]:
    return [j.get("name") for j in ET.fromstring(xml).iter("joint")
            if j.get("type") not in ("fixed", None)]


def test_joint_trajectory_round_trips_the_planned_knots(magician_plan, magician_robot) -> None:
    traj = Trajectory.from_json(magician_plan / "trajectory.json")
    names, back = read_joint_trajectory(magician_plan / "joint_trajectory.json")
    assert names == list(magician_robot.joint_names)
    assert names == _urdf_moving_joints(magician_robot.urdf_xml)
    np.testing.assert_array_equal(back.states, traj.states)       # positions exactly
    np.testing.assert_allclose(back.times, traj.times - traj.times[0], atol=1e-9)


def test_joint_trajectory_message_shape(panda_robot, tmp_path) -> None:
    t = np.array([0.0, 0.5, 0.5, 1.5])  # a repeated time stamp is dropped
    q = np.array([[0.0] * 7, [0.5] * 7, [0.5] * 7, [0.5] * 6 + [1.5]])
    msg = joint_trajectory_message(Trajectory(t, q), panda_robot.joint_names)
    # the Panda's seven arm joints (the locked fingers are not in the configuration)
    assert msg["joint_names"] == [f"panda_joint{i}" for i in range(1, 8)]
    assert len(msg["points"]) == 3
    p = msg["points"]
    assert p[0]["velocities"] == [0.0] * 7 and p[-1]["velocities"] == [0.0] * 7
    # the mean of the adjacent segments' velocities: 1 rad/s, then 0 / 1 rad/s
    np.testing.assert_allclose(p[1]["velocities"], [0.5] * 6 + [1.0])
    assert p[2]["time_from_start"] == {"sec": 1, "nanosec": 500_000_000}
    assert set(p[1]) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
    slow = joint_trajectory_message(Trajectory(t, q), panda_robot.joint_names, time_scale=2.0)
    assert slow["points"][2]["time_from_start"] == {"sec": 3, "nanosec": 0}
    np.testing.assert_allclose(slow["points"][1]["velocities"], [0.25] * 6 + [0.5])
    assert slow["points"][1]["positions"] == p[1]["positions"]
    path = tmp_path / "jt.json"
    write_joint_trajectory(path, Trajectory(t, q), panda_robot.joint_names)
    assert json.loads(path.read_text())["header"]["frame_id"] == ""


# ------------------------------------------------------------------ plan folder and recording
def test_plan_folder_holds_replay_scene_and_recording(magician_plan) -> None:
    from cbfinc.view.recording import load_recording

    names = {p.name for p in magician_plan.iterdir()}
    assert {"replay.html", "view.npz", "scene.json", "joint_trajectory.json",
            "summary.json"} <= names
    assert "path.svg" not in names  # --no-figures
    rec = load_recording(magician_plan / "view.npz")
    assert rec.robot == "magician" and len(rec.times) == len(rec.clearance) > 1
    assert np.all(np.isnan(rec.h))  # a straight-line steer has no barrier
    assert len(rec.tree_states) == len(rec.tree_parent) >= 2
    page = (magician_plan / "replay.html").read_text()
    # self-contained: no script, style or mesh fetched from anywhere
    assert "<script src" not in page and "http://" not in page and "https://" not in page
    assert "import " not in page.split("cbfinc-data")[0]


def test_plan_result_records_h_and_correction(magician_robot) -> None:
    pr = shipped_problem("magician", "easy", 0)
    world = CollisionWorld(magician_robot, pr.scene)
    res = plan(magician_robot, world, pr.start, pr.goal, method="scbf-rrt", seed=0)
    assert res.success and res.path_h is not None
    assert res.path_h.shape == res.path_correction.shape == (len(res.path),)
    assert np.isfinite(res.path_h).any() and np.nanmin(res.path_correction) >= 0
    line = plan(magician_robot, world, pr.start, pr.goal, method="rrt-line", seed=0)
    assert line.path_h is None and line.tree is not None


def test_view_sources_problem_and_table1_row(magician_robot, tmp_path) -> None:
    from cbfinc.cli.view import resolve_view

    parser_args = dict(run_dir=None, robot="magician", problem="easy:0", planner=None, seed=0,
                       row=None)
    import argparse

    _, _, still = resolve_view(argparse.Namespace(**parser_args))
    assert len(still.times) == 2  # start and goal
    # the first Table I row: magician easy index 0, rrt, seed 0; planned again the same way
    with gzip.open(ROOT / "data" / "table1_rows.jsonl.gz", "rt") as f:
        row = json.loads(f.readline())
    rows = tmp_path / "rows.jsonl"
    rows.write_text(json.dumps(row) + "\n")
    args = argparse.Namespace(**{**parser_args, "problem": None, "row": f"{rows}:1"})
    robot, scene, rec = resolve_view(args)
    assert robot.name == row["robot"] and len(rec.times) > 2
    assert f"{row['explored_nodes']} explored" in rec.title


def test_view_refuses_two_sources_and_a_bad_row(capsys, tmp_path) -> None:
    assert main(["view", str(tmp_path), "--problem", "easy:0", "--no-browser"]) == 2
    assert main(["view", "--row", "nofile.jsonl:0", "--no-browser"]) == 2
    assert main(["view", str(tmp_path), "--no-browser"]) == 2   # no summary.json
    err = capsys.readouterr().err
    assert err.count("cbfinc: error:") == 3


def test_straight_line_plan_imports_no_torch_numba_or_matplotlib(tmp_path) -> None:
    # without post-processing: toppra, which it imports, brings matplotlib and scipy with it
    code = ("import sys; from cbfinc.cli import main; "
            "main(['plan', '--robot', 'magician', '--problem', 'easy:0', '--planner', "
            f"'rrt-line', '--out-dir', {str(tmp_path / 'o')!r}, '--no-figures', "
            "'--no-replay', '--no-postprocess']); "
            "print(sorted(m for m in ('torch', 'numba', 'matplotlib', 'scipy.spatial') "
            "if m in sys.modules))")
    env = {k: v for k, v in os.environ.items() if k != "CBFINC_KERNELS"}
    env["PYTHONPATH"] = str(ROOT / "src")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


# ------------------------------------------------------------------ in a real browser
def _playwright():
    if not (os.path.isfile(CHROMIUM) or shutil.which(CHROMIUM)):
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium; .ci/run does)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright package is not installed (pip install -e '.[test]')")
    return sync_playwright


@pytest.fixture(scope="module")
def browser():
    sync_playwright = _playwright()
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader"])
        yield b
        b.close()


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def _not_blank(img: np.ndarray) -> bool:
    colours = np.unique(img.reshape(-1, 3).astype(np.uint8), axis=0)
    return img.std() > 5.0 and len(colours) > 50


def test_replay_animates_the_arm_in_chromium(browser, tmp_path) -> None:
    out = tmp_path / "panda"
    assert main(["plan", "--robot", "panda", "--problem", "easy:0", "--planner", "rrt-line",
                 "--out-dir", str(out), "--no-figures"]) == 0
    page_file = out / "replay.html"
    assert page_file.stat().st_size < 5_000_000
    page = browser.new_page(viewport={"width": 900, "height": 650})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.route("**/*", lambda route: route.abort() if not route.request.url.startswith(
        "file:") else route.continue_())  # prove it: no network at all
    page.goto(page_file.as_uri())
    page.wait_for_function("window.__replay && window.__replay.frames > 5", timeout=30_000)
    duration = page.evaluate("window.__replay.duration")
    assert duration > 0.5
    canvas = page.locator("#cbfinc-canvas")
    shots = []
    for t in (0.0, duration):
        page.evaluate(f"window.__replay.setTime({t})")
        n = page.evaluate("window.__replay.frames")
        page.wait_for_function(f"window.__replay.frames > {n + 2}")
        shots.append(_pixels(canvas.screenshot()))
    assert not errors, errors
    target = os.environ.get("CBFINC_SCREENSHOT_DIR")
    if target:
        page.evaluate(f"window.__replay.setTime({duration / 2})")
        page.wait_for_timeout(500)
        page.screenshot(path=str(Path(target) / "replay.png"))
    assert all(_not_blank(s) for s in shots)
    moved = np.abs(shots[0] - shots[1]).max(axis=2) > 30
    assert moved.mean() > 0.002, "the arm did not move between the two times"
    page.close()


def test_viewer_shows_the_plan_in_chromium(browser, panda_robot) -> None:
    pytest.importorskip("viser")
    from cbfinc.view.recording import record_plan
    from cbfinc.view.viewer import PlanViewer

    pr = shipped_problem("panda", "hard", 0)
    world = CollisionWorld(panda_robot, pr.scene)
    res = plan(panda_robot, world, pr.start, pr.goal, method="scbf-rrt", seed=0)
    traj = res.path.resample(1 / 30, keep_corners=True)
    rec = record_plan(panda_robot, world, traj, title=f"{pr.problem_id}: scbf-rrt, seed 0",
                      path=res.path, path_h=res.path_h, path_correction=res.path_correction,
                      tree=res.tree)
    assert np.isfinite(rec.h).any()  # the read-outs have values to show
    viewer = PlanViewer(panda_robot, pr.scene, rec, port=0, autoplay=False)
    try:
        page = browser.new_page(viewport={"width": 1200, "height": 760})
        page.goto(viewer.url)
        page.wait_for_selector("canvas", timeout=30_000)
        page.get_by_text("clearance [mm]").wait_for(timeout=30_000)
        page.wait_for_timeout(1500)
        viewer._show_tree.value = True  # the overlay, as the checkbox sets it
        shots = []
        for t in (0.0, rec.duration):
            viewer.set_time(t)
            page.wait_for_timeout(1200)
            shots.append(_pixels(page.locator("canvas").first.screenshot()))
        assert all(_not_blank(s) for s in shots)
        assert (np.abs(shots[0] - shots[1]).max(axis=2) > 30).mean() > 0.001
        assert viewer.frames_sent >= 2
        target = os.environ.get("CBFINC_SCREENSHOT_DIR")
        if target:
            viewer.set_time(rec.duration * 0.45)
            close = page.locator("button.mantine-Notification-closeButton")
            if close.count():  # viser's "software WebGL" notice: not part of the picture
                close.first.click()
            page.wait_for_timeout(1500)
            page.screenshot(path=str(Path(target) / "viewer.png"))
        page.close()
    finally:
        viewer.close()


def test_viewer_moves_a_moving_box_and_marks_missing_readouts(magician_robot) -> None:
    pytest.importorskip("viser")
    from cbfinc.scene import Box, Scene
    from cbfinc.view.recording import record_still
    from cbfinc.view.replay import replay_data
    from cbfinc.view.viewer import PlanViewer

    box = Box(center=[0.6, 0.6, 0.3], half_extents=[0.05, 0.05, 0.05], velocity=[0.0, -0.1, 0.0])
    scene = Scene((box,))
    world = CollisionWorld(magician_robot, scene)
    pr = shipped_problem("magician", "easy", 0)
    rec = record_still(magician_robot, world, [pr.start, pr.goal], title="moving box")
    assert replay_data(magician_robot, scene, rec)["boxes"][0]["vel"] == [0.0, -0.1, 0.0]
    viewer = PlanViewer(magician_robot, scene, rec, port=0, autoplay=False)
    try:
        viewer.set_time(1.0)
        np.testing.assert_allclose(viewer._boxes[0].position, [0.6, 0.5, 0.3])
        assert viewer._h.value == "–" and viewer._corr.value == "–"
        assert viewer._clear.value != "–"
    finally:
        viewer.close()
