"""Online time of one sCBF-INC control step: observation + network + Lie derivative + QP.

Run: .venv/bin/python benchmarks/bench_control_step.py [--robot panda] [--n 3000]

Configurations are the collision-free uniform samples of shipped-style test scenes; each step is
what the planner's inner loop does at 30 Hz: observe d(q) and ∂d/∂q (exact geometry), evaluate
h and dh/dq (NumPy MLP + chain rule), solve the CBF-QP exactly. With numba the filter step is
one compiled kernel (compiled/cbf_qp_kernel.py); the "network" stage still times the NumPy MLP,
its reference. The whole roll-out step (motion check included) is
benchmarks/bench_rollout_step.py. Prints medians in µs and writes
one CSV row per stage to benchmarks/results/control_step.csv. Reference in the same run: the
torch forward + autograd of the same network at batch 1.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import time

import numpy as np

from cbfinc.geometry import CollisionWorld
from cbfinc.methods import get_method, get_profile, make_controller
from cbfinc.robots import load_robot
from cbfinc.scene import test_scene


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--method", default="scbf-rrt", help="a method whose controller observes")
    ap.add_argument("--n", type=int, default=3000)
    args = ap.parse_args()
    from cbfinc.cbf.checkpoint import load_checkpoint

    robot = load_robot(args.robot)
    method = get_method(args.method)
    # the torch form of the same checkpoint is the reference below
    loaded = load_checkpoint(get_profile(robot).model_path("scbf_model"),
                             expected_robot=robot.name)
    # the planner's own controller (its α, its barrier), built by the registry
    qp = make_controller(method.name, robot, artefacts={"scbf_model": loaded.numpy_model})
    barrier = qp.barrier
    rng = np.random.default_rng(0)
    cases = []
    while len(cases) < args.n:
        world = CollisionWorld(robot, test_scene(rng))
        obs = method.observation(world)
        for q in robot.sample_uniform(rng, 200):
            if not world.in_collision(q):
                cases.append((obs, q, robot.sample_uniform(rng)))
    cases = cases[: args.n]
    stages: dict[str, list[float]] = {"observe": [], "network": [], "filter_step": [],
                                      "total": [], "torch_network": []}
    import torch

    torch.set_num_threads(1)
    net = loaded.torch_model
    observations = []
    for o, q, goal in cases:
        t0 = time.perf_counter()
        c = o.observe(q)
        t1 = time.perf_counter()
        barrier.value_and_grad(q, c)
        t2 = time.perf_counter()
        qp.step(q, c, goal)
        t3 = time.perf_counter()
        stages["observe"].append(t1 - t0)
        stages["network"].append(t2 - t1)
        stages["filter_step"].append(t3 - t2)  # network + Lie derivative + LQR + QP
        stages["total"].append((t1 - t0) + (t3 - t2))
        observations.append((q, c))
    # the torch reference in its own pass: interleaved, its allocations evict the caches of the
    # NumPy path and would inflate every other stage
    for q, c in observations:
        qt = torch.tensor(q[None], requires_grad=True)
        dt = torch.tensor([[c.distance]], requires_grad=True)
        t4 = time.perf_counter()
        h = net(qt.float(), dt.float())
        torch.autograd.grad(h.sum(), (qt, dt))
        stages["torch_network"].append(time.perf_counter() - t4)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    os.makedirs("benchmarks/results", exist_ok=True)
    path = "benchmarks/results/control_step.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["robot", "stage", "median_us", "mean_us", "n", "git", "load_avg"])
        for k, v in stages.items():
            w.writerow([robot.name, k, f"{np.median(v) * 1e6:.1f}", f"{np.mean(v) * 1e6:.1f}",
                        len(v), rev, f"{os.getloadavg()[0]:.2f}"])
    print(f"| stage ({robot.name}) | median µs | mean µs |\n|---|---:|---:|")
    for k, v in stages.items():
        print(f"| {k} | {np.median(v) * 1e6:.1f} | {np.mean(v) * 1e6:.1f} |")
    print(f"load average {os.getloadavg()[0]:.2f}; rows in {path}")


if __name__ == "__main__":
    main()
