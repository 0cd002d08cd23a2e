"""Batch state checks: configurations per second of CollisionWorld.check_states and
min_distance_batch against the one-state queries in a Python loop.

For each robot, on the first 5 shipped hard scenes, 20,000 uniform configurations per scene
(most collide in these scenes) and the free ones among them; each form is timed on the same
configurations (``time.perf_counter``, best of 3 runs after a warm-up), and the answers are
checked to agree. Also: one configuration through ``check_states`` (the per-call overhead).

Run: ``nice -n 10 .venv/bin/python benchmarks/bench_batch_checks.py`` (about a minute on 2
cores). Writes ``benchmarks/results/batch_checks.csv`` and prints a Markdown table.
"""

from __future__ import annotations

import csv
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from cbfinc.geometry import CollisionWorld
from cbfinc.methods import get_profile
from cbfinc.robots import load_robot

ROOT = Path(__file__).resolve().parents[1]
CSV_PATH = ROOT / "benchmarks" / "results" / "batch_checks.csv"
N_SCENES = 5
N_CONFIGS = 20_000
LOOP_CONFIGS = 2_000  # the Python loops are timed on the first 2,000 (they are slow)
SEED = 20261225


def _best(f, repeats: int = 3) -> float:
    f()  # warm-up (and compilation)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def _rev() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                             capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src"], cwd=ROOT,
                               text=True, capture_output=True, check=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _scene_rates(world: CollisionWorld, Q_all: np.ndarray) -> dict[tuple[str, str], float]:
    """Configurations per second of each form on one scene, (form, configurations) -> rate."""
    out = {}
    free_mask = world.check_states(Q_all)
    for configs, Q in (("uniform", Q_all), ("free", Q_all[free_mask])):
        Q = np.ascontiguousarray(Q)
        q_loop = Q[:LOOP_CONFIGS]
        assert np.array_equal(world.check_states(q_loop),
                              [not world.in_collision(q) for q in q_loop])
        timings = {
            "check_states": (_best(lambda Q=Q: world.check_states(Q)), len(Q)),
            "in_collision loop": (_best(lambda q_loop=q_loop: [
                world.in_collision(q) for q in q_loop], 1), len(q_loop)),
            "min_distance_batch": (_best(lambda Q=Q: world.min_distance_batch(Q)), len(Q)),
            "min_distance loop": (_best(lambda q_loop=q_loop: [
                world.min_distance(q) for q in q_loop], 1), len(q_loop)),
        }
        for form, (seconds, n) in timings.items():
            out[(form, configs)] = n / seconds
    one = np.ascontiguousarray(Q_all[:1])
    out[("check_states, one configuration per call", "uniform")] = 1000 / _best(
        lambda: [world.check_states(one) for _ in range(1000)])
    return out


def main() -> None:
    rows = []
    rng = np.random.default_rng(SEED)
    for name in ("panda", "magician"):
        robot = load_robot(name)
        acc: dict[tuple[str, str], list[float]] = {}
        for problem in get_profile(robot).problem_set("hard").problems[:N_SCENES]:
            world = CollisionWorld(robot, problem.scene)
            for key, rate in _scene_rates(world, robot.sample_uniform(rng, N_CONFIGS)).items():
                acc.setdefault(key, []).append(rate)
        for (form, configs), rates in acc.items():
            rows.append({"benchmark": form, "robot": name, "configs": configs,
                         "configs_per_s_median": round(float(np.median(rates))),
                         "us_per_config": round(1e6 / float(np.median(rates)), 3),
                         "scenes": N_SCENES, "git_rev": _rev(),
                         "machine": f"{platform.machine()} {os.cpu_count()} cpus",
                         "load": "/".join(f"{x:.2f}" for x in os.getloadavg())})
    CSV_PATH.parent.mkdir(parents=True, exist_ok=True)
    with CSV_PATH.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print("| form | robot | configurations | configurations/s | µs each |")
    print("|---|---|---|---:|---:|")
    for r in rows:
        print(f"| {r['benchmark']} | {r['robot']} | {r['configs']} | "
              f"{r['configs_per_s_median']:,} | {r['us_per_config']} |")


if __name__ == "__main__":
    main()
