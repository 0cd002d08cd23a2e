"""Cost of the point-cloud observations per configuration, stage by stage.

Run: .venv/bin/python benchmarks/bench_observation.py [--robots panda magician] [--n 1000] [--k 256]

Scenes are the shipped hard problems (8 boxes + floor); per scene, collision-free uniform
configurations, ``--n`` in total. Per configuration every stage is timed on its own
(``time.perf_counter``), the stages interleaved so that load changes hit all of them alike:

* LiDAR (1024 rays, 1 m): ``frames`` (kinematics + the 7 link Jacobians), ``cast`` (the numba
  kernel: rays to the world, all of them against 8 boxes + floor), ``pad``
  (fixed-size cloud), ``transform`` (every link's view of all 1024 slots + the floor point),
  ``nearest`` (selection of the K nearest slots per link), and whole ``observe`` calls with every
  slot per link and with the K nearest; ``cast_numpy`` (the NumPy fallback) on every 10th
  configuration, as a reference;
* full cloud (1024 points): ``observe`` with every point per link, and with the K nearest;
* derivative: ``pullback`` (∂h/∂q from an (L, 1025, 6) gradient, the network's need) and the
  dense ``feature_jacobian`` (L, 1025, 6, n) for comparison.

Prints a Markdown table of medians and means in µs per robot (with the load average) and writes one
row per robot and stage to benchmarks/results/observation.csv.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import time
from collections import defaultdict

import numpy as np

from cbfinc.compiled import obs_kernels as kern
from cbfinc.geometry import (
    CollisionWorld,
    FullCloudObservation,
    LidarObservation,
    LinkCloudSettings,
)
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.robots import load_robot


def _configs(robot, problems, n, rng):
    """(scene, q) pairs: collision-free uniform samples, spread over the problems' scenes."""
    per_scene = max(1, -(-n // len(problems)))
    out = []
    for p in problems:
        world = CollisionWorld(robot, p.scene)
        got = 0
        while got < per_scene:
            q = robot.sample_uniform(rng)
            if not world.in_collision(q):
                out.append((p.scene, q))
                got += 1
        if len(out) >= n:
            break
    return out[:n]


def _timed(stages, name, f, *args):
    t0 = time.perf_counter()
    out = f(*args)
    stages[name].append(time.perf_counter() - t0)
    return out


def run(robot, n: int, k: int, n_scenes: int) -> dict[str, list[float]]:
    """Per-stage timings [s] of ``n`` configurations of ``robot`` (module docstring)."""
    problems = list(shipped_problem_set(robot.name, "hard"))[:n_scenes]
    rng = np.random.default_rng(0)
    cases = _configs(robot, problems, n, rng)
    nearest = LinkCloudSettings(selection="nearest", points_per_link=k)
    L = robot.n_dof
    obs_by_scene = {}
    stages: dict[str, list[float]] = defaultdict(list)
    for i, (scene, q) in enumerate(cases):
        if id(scene) not in obs_by_scene:
            obs_by_scene[id(scene)] = (
                LidarObservation(robot, scene), LidarObservation(robot, scene,
                                                                 link_settings=nearest),
                FullCloudObservation(robot, scene, seed=0),
                FullCloudObservation(robot, scene, seed=0, link_settings=nearest))
            for o in obs_by_scene[id(scene)]:
                o.observe(q)  # compile or load the kernels outside the timings
        lidar, lidar_k, full, full_k = obs_by_scene[id(scene)]
        links = lidar.links
        R, o, _ = _timed(stages, "lidar: frames", links.frames, q)
        sensors = lidar.sensor_joints
        origins = o[[j - 1 for j in sensors]]
        args_cast = (origins, R[[j - 1 for j in sensors]], lidar._starts, lidar._local_dirs,
                     lidar._box_rot, lidar._box_c0, lidar._box_half, scene.floor,
                     lidar.settings.max_range)
        t, nrm, ob, dirs = _timed(stages, f"lidar: cast (1024 rays, {len(scene)} boxes + floor)",
                                  kern.CAST, *args_cast)
        if i % 10 == 0:
            _timed(stages, "lidar: cast, NumPy fallback (every 10th)", kern.cast_numpy,
                   *args_cast)
        _timed(stages, "lidar: pad", kern.PAD, origins, lidar._starts, dirs, t, nrm, ob,
               lidar.settings.max_range)
        cloud = lidar._cast(R, o, 0.0)
        _timed(stages, f"lidar: transform ({L} x 1025 points)", links.transform, R, o, cloud,
               None)
        _timed(stages, f"lidar: nearest selection (K = {k})", lidar_k.links.select, R, o,
               cloud)
        _timed(stages, "lidar: observe, all slots per link", lidar.observe, q)
        _timed(stages, f"lidar: observe, {k} nearest per link", lidar_k.observe, q)
        lc = _timed(stages, "full: observe, all 1024 points per link", full.observe, q)
        _timed(stages, f"full: observe, {k} nearest per link", full_k.observe, q)
        g = rng.normal(size=lc.features.shape)
        _timed(stages, f"derivative: pullback dh/dq ({L} x 1025 x 6)", lc.pullback, g)
        if i % 10 == 0:
            _timed(stages, "derivative: dense feature_jacobian (every 10th)",
                   lc.feature_jacobian)
    return stages


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", nargs="+", default=["panda", "magician"])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--k", type=int, default=256, help="points per link of the 'nearest' rows")
    ap.add_argument("--scenes", type=int, default=50)
    args = ap.parse_args()
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    os.makedirs("benchmarks/results", exist_ok=True)
    path = "benchmarks/results/observation.csv"
    rows = []
    for name in args.robots:
        robot = load_robot(name)
        stages = run(robot, args.n, args.k, args.scenes)
        load = os.getloadavg()
        n_cfg = max(len(v) for v in stages.values())
        print(f"\n| stage ({robot.name}, {n_cfg} configurations) | median µs | mean µs | n |")
        print("|---|---:|---:|---:|")
        for key, v in stages.items():
            med, mean = np.median(v) * 1e6, np.mean(v) * 1e6
            print(f"| {key} | {med:.1f} | {mean:.1f} | {len(v)} |")
            rows.append([robot.name, key, f"{med:.1f}", f"{mean:.1f}", len(v), rev,
                         f"{load[0]:.2f}"])
        cast = [v for key, v in stages.items() if key.startswith("lidar: cast (")][0]
        ratio = np.median(stages["lidar: cast, NumPy fallback (every 10th)"]) / np.median(cast)
        print(f"\nNumPy cast / numba cast (medians, same run): {ratio:.1f}x; load average "
              f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["robot", "stage", "median_us", "mean_us", "n", "git", "load_avg"])
        w.writerows(rows)
    print(f"git {rev}; rows in {path}")


if __name__ == "__main__":
    main()
