"""Viewer benchmark: how fast ``cbfinc view RUN_DIR`` opens, and the rate it streams a plan at.

The run folder holds a 10 s Panda trajectory: the path of ``cbfinc plan --robot panda
--problem hard:0 --planner scbf-rrt`` (seed 0) retimed to last 10 s and sampled at 30 Hz (300
frames), with that plan's tree and read-outs. Then, with headless Chromium (Debian's
``/usr/bin/chromium``, software WebGL: SwiftShader) already running:

* open time: from starting the ``cbfinc view RUN_DIR --no-browser`` process to the page showing
  the scene (canvas present, the panel's read-outs received over the websocket, and two more
  frames drawn after them), split into
  "server ready" (the process prints its URL: the server starts before the run folder is read,
  so the page can load meanwhile) and "page shown";
* streaming: while the viewer plays the trajectory (it starts playing), for ``--seconds``
  seconds: (a) the websocket frames the page receives (playwright's view of the socket, which
  viser's client opens in a worker), grouped into updates (frames closer than 8 ms together
  are one update: the server sends one pose update per played frame), and (b) the page's
  requestAnimationFrame callbacks (frames the browser drew). Both per second. Then (c) the
  frames a viewer in the benchmark's own process sends per second while a page watches
  (``PlanViewer.frames_sent``), which separates the server's rate from the browser's.

Run: ``.venv/bin/python benchmarks/bench_viewer.py [--runs 3] [--seconds 10]`` (about a
minute). Writes ``benchmarks/results/viewer.csv`` and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import csv
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("CBFINC_CHROMIUM", "/usr/bin/chromium")

_COUNTER = """
(() => {
  window.__bench = {raf: 0};
  const tick = () => { window.__bench.raf++; requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
})();
"""


def make_run_dir(folder: Path, seconds: float = 10.0) -> Path:
    """Write a run folder with a ``seconds``-long Panda trajectory (see the module docstring)."""
    from cbfinc import files
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods.planner import plan
    from cbfinc.planning.problem import shipped_problem
    from cbfinc.planning.trajectory import Trajectory
    from cbfinc.robots import load_robot
    from cbfinc.scene import save_scene
    from cbfinc.view.plan_report import finish_plan
    from cbfinc.view.recording import record_plan, save_recording

    robot = load_robot("panda")
    pr = shipped_problem("panda", "hard", 0)
    world = CollisionWorld(robot, pr.scene)
    res = plan(robot, world, pr.start, pr.goal, method="scbf-rrt", seed=0)
    assert res.path is not None
    p = res.path
    scale = seconds / p.duration
    slow = Trajectory(p.times[0] + (p.times - p.times[0]) * scale, p.states)
    out = finish_plan(world, slow, res.summary(), res)
    traj = slow.resample(1 / 30)
    rec = record_plan(robot, world, traj, title=f"{pr.problem_id}: scbf-rrt, retimed to "
                      f"{seconds:g} s", path=slow, path_h=res.path_h,
                      path_correction=res.path_correction, tree=res.tree)
    folder.mkdir(parents=True, exist_ok=True)
    save_recording(folder / "view.npz", rec)
    save_scene(pr.scene, folder / "scene.json")
    files.write_json(folder / "summary.json", {**out.summary, "robot": "panda"})
    return folder


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(browser, run_dir: Path, seconds: float) -> dict:
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "cbfinc.cli", "view", str(run_dir),
                             "--no-browser", "--port", str(port), "--duration", "120"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert proc.stdout is not None
        while "viewer at" not in proc.stdout.readline():
            if proc.poll() is not None:
                raise RuntimeError("cbfinc view exited")
        t_ready = time.perf_counter() - t0
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.add_init_script(_COUNTER)
        arrivals: list[float] = []  # viser's websocket lives in a worker: watch it from here
        page.on("websocket", lambda ws: ws.on(
            "framereceived", lambda _frame: arrivals.append(time.perf_counter() * 1000)))
        page.goto(f"http://127.0.0.1:{port}")
        page.wait_for_selector("canvas", timeout=60_000)
        page.get_by_text("clearance [mm]").wait_for(timeout=60_000)
        n = page.evaluate("window.__bench.raf")  # and a frame drawn after the panel came
        page.wait_for_function(f"window.__bench.raf > {n + 1}", timeout=60_000)
        t_shown = time.perf_counter() - t0
        page.wait_for_timeout(500)
        ws0, raf0 = len(arrivals), page.evaluate("window.__bench.raf")
        t_a = time.perf_counter() * 1000
        page.wait_for_timeout(seconds * 1000)
        raf1 = page.evaluate("window.__bench.raf")
        t_b = time.perf_counter() * 1000
        stamps = arrivals[ws0:]
        page.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    stamps = np.array(stamps)
    bursts = 1 + int(np.sum(np.diff(stamps) > 8.0)) if len(stamps) else 0
    span = (t_b - t_a) / 1000
    return {"server_ready_s": t_ready, "page_shown_s": t_shown,
            "updates_per_s": bursts / span, "ws_messages_per_s": len(stamps) / span,
            "raf_per_s": (raf1 - raf0) / span}


def server_rate(browser, run_dir: Path, seconds: float) -> float:
    """Frames per second a :class:`PlanViewer` in this process sends while one page watches."""
    from cbfinc.cli.view import _from_run_dir
    from cbfinc.view.viewer import PlanViewer

    robot, scene, rec = _from_run_dir(run_dir)
    viewer = PlanViewer(robot, scene, rec, port=0, autoplay=True)
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(viewer.url)
        page.get_by_text("clearance [mm]").wait_for(timeout=60_000)
        n0, t0 = viewer.frames_sent, time.perf_counter()
        page.wait_for_timeout(seconds * 1000)
        rate = (viewer.frames_sent - n0) / (time.perf_counter() - t0)
        page.close()
    finally:
        viewer.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--csv", default=str(ROOT / "benchmarks" / "results" / "viewer.csv"))
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    run_dir = make_run_dir(Path(tempfile.mkdtemp(prefix="cbfinc-view-")) / "run")
    rows = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader"])
        one_run(browser, run_dir, 2.0)  # warm-up: disk caches (meshes, Python bytecode)
        for _ in range(args.runs):
            rows.append(one_run(browser, run_dir, args.seconds))
            rows[-1]["server_frames_per_s"] = server_rate(browser, run_dir, args.seconds)
            print(rows[-1], file=sys.stderr)
        browser.close()
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"`cbfinc view RUN_DIR`, 10 s Panda trajectory (300 frames), {args.runs} runs, "
          "medians (min-max):\n")
    print("| measure | value |\n|---|---:|")
    for key, label in (("server_ready_s", "process start to server ready [s]"),
                       ("page_shown_s", "process start to scene shown in Chromium [s]"),
                       ("updates_per_s", "pose updates received per second"),
                       ("ws_messages_per_s", "websocket messages per second"),
                       ("server_frames_per_s", "frames the viewer sent per second (in process)"),
                       ("raf_per_s", "frames drawn per second (requestAnimationFrame)")):
        v = [r[key] for r in rows]
        print(f"| {label} | {statistics.median(v):.2f} ({min(v):.2f}-{max(v):.2f}) |")


if __name__ == "__main__":
    main()
