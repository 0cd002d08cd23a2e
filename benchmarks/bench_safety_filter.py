"""One ``cbfinc.SafetyFilter`` call from Python: the Panda with the two arm LiDARs.

Run: .venv/bin/python benchmarks/bench_safety_filter.py [--problems 3] [--repeats 3]
     [--out data/safety_filter_bench.csv]

States: the closed-loop states of the LQR through the point-cloud filter on moving-box problems
of a controller *tuning* set (``ControllerProblemSettings(base_seed=1)``, not the shipped test
set), 200 control steps each; each state is then timed ``--repeats`` times per stage, every
stage in the same pass so that load swings hit all of them alike:

* ``lqr_step``: the bare nominal, ``LqrController.step`` (the reference of the ratio);
* ``lidar_scan``: simulating the scan (1024 rays cast from the two sensors, padded) and wrapping
  it as a :class:`~cbfinc.methods.safety_filter.CloudObservation`: what a real sensor gives;
* ``filter``: ``SafetyFilter.filter(q, u_nom, scan, t)`` on that scan: the link frames, each
  link's 16 nearest points and the floor point, the PointNet with its exact gradient, the QP;
* ``scan_and_filter``: the two together, the "observation included" figure of the target
  (≤ 2 ms per call, ≥ 500 Hz);
* ``state_filter``: the state barrier on the scene for comparison (exact clearance + MLP + QP,
  one compiled kernel).

Writes one CSV row per stage (wall median, p90, mean and the thread's CPU-time median and p90 in µs:
on a shared machine the wall p90 holds the waits for a core; calls; the ratio of the wall
median to ``lqr_step``'s; git revision; load average) and prints them.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import time
from pathlib import Path

import numpy as np

import cbfinc
from cbfinc.control import LqrController
from cbfinc.experiments.controller_problems import ControllerProblemSettings, draw_problem
from cbfinc.geometry import CollisionWorld
from cbfinc.robots import load_robot

STAGES = ("lqr_step", "lidar_scan", "filter", "scan_and_filter", "state_filter")


def _states(robot, sf, sensor, lqr, problem, steps: int) -> list[tuple[np.ndarray, float]]:
    """(q, t) along the filtered LQR roll-out of ``problem`` (moving boxes)."""
    q, dt, out = np.array(problem.start), 1.0 / 30.0, []
    for k in range(steps):
        t = k * dt
        out.append((q.copy(), t))
        u, _ = sf.filter(q, lqr.command(q, problem.goal), sensor.observe(q, t), t)
        q = np.clip(q + dt * u, robot.lower, robot.upper)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="data/safety_filter_bench.csv")
    args = ap.parse_args()

    robot = load_robot("panda")
    sf = cbfinc.SafetyFilter(robot, "pointcloud")
    sf_state = cbfinc.SafetyFilter(robot, "state")
    lqr = LqrController(robot.u_max)
    times: dict[str, list[float]] = {s: [] for s in STAGES}
    cpu: dict[str, list[float]] = {s: [] for s in STAGES}
    clock, cpu_clock = time.perf_counter, time.thread_time
    for i in range(args.problems):
        problem = draw_problem(robot, ControllerProblemSettings("panda", base_seed=1), i)
        scene = problem.scene_at("moving")
        world = CollisionWorld(robot, scene)
        sensor = sf.sensor(world, "lidar")
        sf.reset()
        states = _states(robot, sf, sensor, lqr, problem, args.steps)
        goal = problem.goal
        sf_state.filter(states[0][0], lqr.command(states[0][0], goal), scene, 0.0)  # warm
        for _ in range(args.repeats):
            sf.reset()
            for q, t in states:
                c0, p0 = clock(), cpu_clock()
                u_nom = lqr.step(q, None, goal, t).u
                c1, p1 = clock(), cpu_clock()
                scan = sensor.observe(q, t)
                c2, p2 = clock(), cpu_clock()
                sf.filter(q, u_nom, scan, t)
                c3, p3 = clock(), cpu_clock()
                sf_state.filter(q, u_nom, scene, t)
                c4, p4 = clock(), cpu_clock()
                for stage, dt, dp in zip(
                        STAGES, (c1 - c0, c2 - c1, c3 - c2, c3 - c1, c4 - c3),
                        (p1 - p0, p2 - p1, p3 - p2, p3 - p1, p4 - p3), strict=True):
                    times[stage].append(dt)
                    cpu[stage].append(dp)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    load = os.getloadavg()[0]
    ref = float(np.median(times["lqr_step"]))
    rows = []
    for stage in STAGES:
        a = np.array(times[stage]) * 1e6
        rows.append({"stage": stage, "median_us": round(float(np.median(a)), 1),
                     "p90_us": round(float(np.percentile(a, 90)), 1),
                     "mean_us": round(float(a.mean()), 1),
                     "cpu_median_us": round(float(np.median(cpu[stage])) * 1e6, 1),
                     "cpu_p90_us": round(float(np.percentile(cpu[stage], 90)) * 1e6, 1),
                     "calls": len(a),
                     "ratio_to_lqr": round(float(np.median(a)) / (ref * 1e6), 1),
                     "robot": "panda", "git_rev": rev, "load_avg": round(load, 2)})
        print(f"{stage:16s} median {rows[-1]['median_us']:8.1f} µs  p90 "
              f"{rows[-1]['p90_us']:8.1f} µs  ×{rows[-1]['ratio_to_lqr']} LQR")
    hz = 1e6 / rows[STAGES.index("scan_and_filter")]["median_us"]
    print(f"scan + filter: {hz:.0f} Hz (median); load average {load:.2f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"rows in {out}")


if __name__ == "__main__":
    main()
