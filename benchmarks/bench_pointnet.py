"""oCBF-INF speed: the network with its exact Lie derivative, a whole control step, training.

Run: .venv/bin/python benchmarks/bench_pointnet.py [--calls 200]
     [--parts network,control_step,train_step] [--train-threads 1]

Three parts, one CSV (benchmarks/results/pointnet.csv, one row per measurement):

* ``network``: for the Panda (L = n = 7) and the Magician (L = n = 4), our default sizes, a
  wider per-point MLP and the authors', K ∈ {16, 32, 64, 128, 256, 1024} points per link plus
  the floor point: NumPy ``value_and_grads`` (value, ∂h/∂q, ∂h/∂features through the max-pool)
  and the pull-back to the exact dh/dq, in float64 and float32, against torch (float32, forward
  + autograd of ∂h/∂q and ∂h/∂features) in the same run. Inputs are random points (uniform in
  ±1 m, unit normals) and random Jacobians; weights are a seeded random init.
* ``control_step`` (Panda, default sizes, K ∈ {16, 32, 64}): one oCBF control step with the real
  observations (full cloud of 1024 points, nearest-K per link; the two LiDARs, 1024 rays), in a
  hard problem's scene: observe, then the CBF-QP filter (network + exact Lie derivative, LQR,
  exact QP), with each stage's median (``stage_*`` rows, from ``ControlStep.timings``).
* ``train_step`` (in ``--parts``; Panda, K ∈ {16, 32, 128}, batch 128, ``--train-threads`` torch
  threads, min(calls, 10) steps): one Adam step on a loss with the hinge terms and the descent
  term through the exact Lie derivative (double backward).

Medians (and means, minima) over ``--calls`` calls; the 1-minute load average is recorded beside
each row. Rows of the parts not run keep their previous values in the CSV.
"""

from __future__ import annotations

import argparse
import os

# Batch-1 inference is single-threaded in the planner's workers; pin NumPy's BLAS before it
# loads (torch's own thread count is set per part below).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import csv  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf  # noqa: E402
from cbfinc.cbf.pointcloud_barrier import PointCloudCbfBarrier  # noqa: E402
from cbfinc.cbf.pointnet import AUTHORS_SIZES, PointCloudCbfNet, pullback  # noqa: E402
from cbfinc.compiled.obs_kernels import PULLBACK  # noqa: E402
from cbfinc.control import CbfQpFilter, CbfQpSettings, LqrController  # noqa: E402
from cbfinc.robots import load_robot  # noqa: E402

#: "default" = the constructor's defaults; "medium" = a wider per-point MLP; "authors" = FACTS.md.
SIZES = {
    "default": {},
    "medium": {"point_hidden": (32, 64, 128)},
    "authors": AUTHORS_SIZES,
}
ROBOTS = {"panda": 7, "magician": 4}
POINTS = (16, 32, 64, 128, 256, 1024)


def random_local(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    nrm = rng.standard_normal((*shape, 3))
    return np.concatenate((rng.uniform(-1, 1, (*shape, 3)),
                           nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)), axis=-1)


def median_us(fn, calls: int, warmup: int = 5) -> tuple[float, float, float, int, float]:
    """(median, mean, min [µs], calls, 1-minute load average) of ``fn(i)`` after warm-up calls."""
    for i in range(warmup):
        fn(i)
    times = []
    for i in range(calls):
        t0 = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t0)
    return (float(np.median(times) * 1e6), float(np.mean(times) * 1e6),
            float(np.min(times) * 1e6), calls, os.getloadavg()[0])


def bench_network(calls: int, rows: list) -> None:
    rng = np.random.default_rng(0)
    for robot, n in ROBOTS.items():
        for size_name, sizes in SIZES.items():
            net = PointCloudCbfNet(n, n, **sizes, seed=0).eval()
            sd = {k: v.detach().numpy() for k, v in net.state_dict().items()}
            models = {f"numpy_{d}": NumpyPointCloudCbf(sd, dtype=d)
                      for d in ("float64", "float32")}
            for K in POINTS:
                cases = [(rng.uniform(-1, 1, n), random_local(rng, (n, K + 1)),
                          rng.standard_normal((n, 6, n))) for _ in range(16)]
                for engine, model in models.items():
                    def call(i, model=model, cases=cases):
                        q, feats, jac = cases[i % 16]
                        _, dq, dl = model.value_and_grads(q, feats)
                        dq + PULLBACK(feats, dl, jac, True)  # exact dh/dq, floor point last
                    rows.append(("network", robot, size_name, K, engine, 1,
                                 *median_us(call, calls), 1))
                tcases = [(torch.tensor(q[None], dtype=torch.float32),
                           torch.tensor(f[None], dtype=torch.float32)) for q, f, _ in cases]

                def tcall(i, net=net, tcases=tcases):
                    net.value_and_grads(*tcases[i % 16])
                rows.append(("network", robot, size_name, K, "torch_float32", 1,
                             *median_us(tcall, calls), 1))
                print(rows[-3:], flush=True)


def bench_control_step(calls: int, rows: list) -> None:
    """One Panda oCBF control step with the real observations, stage by stage (milliseconds).

    Scene and configurations: the first hard Panda problem's scene (8 boxes + floor), random
    collision-free configurations; the default network sizes with random seeded weights (the
    cost does not depend on the weights' values)."""
    from cbfinc.cbf.inputs import CloudInputs
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.methods import get_profile

    robot = load_robot("panda")
    problem = get_profile("panda").problem_set("hard")[0]
    world = CollisionWorld(robot, problem.scene)
    rng = np.random.default_rng(1)
    qs = [q for q in robot.sample_uniform(rng, 400) if world.distance(q) > 0.0][:64]
    goal = problem.goal
    for K in (16, 32, 64):
        inputs = CloudInputs(points_per_link=K)
        net = inputs.network(7, robot.lower, robot.upper, 7)
        sd = {k: v.detach().numpy() for k, v in net.state_dict().items()}
        for kind in ("full", "lidar"):
            obs = inputs.observation(robot, world, kind=kind)
            rows.append((f"observe_{kind}", "panda", "default", K, "float64", 1,
                         *median_us(lambda i, obs=obs: obs.observe(qs[i % len(qs)]), calls), 1))
            for dtype in ("float64", "float32"):
                qp = CbfQpFilter(PointCloudCbfBarrier(NumpyPointCloudCbf(sd, dtype=dtype)),
                                 LqrController(robot.u_max), CbfQpSettings())
                stages: dict[str, list[float]] = {"barrier": [], "nominal": [], "qp": []}

                def step(i, obs=obs, qp=qp, stages=stages):
                    q = qs[i % len(qs)]
                    out = qp.step(q, obs.observe(q), goal)
                    for key in stages:
                        stages[key].append(out.timings[key])
                rows.append((f"control_step_{kind}", "panda", "default", K, f"numpy_{dtype}", 1,
                             *median_us(step, calls), 1))
                for key, values in stages.items():
                    med = float(np.median(values[5:]) * 1e6)
                    rows.append((f"stage_{key}_{kind}", "panda", "default", K, f"numpy_{dtype}",
                                 1, med, float(np.mean(values[5:]) * 1e6),
                                 float(np.min(values[5:]) * 1e6), len(values) - 5,
                                 os.getloadavg()[0], 1))
                print(rows[-4:], flush=True)


def bench_train(rows: list, steps: int, threads: int, batch: int = 128) -> None:
    rng = np.random.default_rng(2)
    n = 7
    q = torch.tensor(rng.uniform(-1, 1, (batch, n)), dtype=torch.float32)
    jac = torch.tensor(rng.standard_normal((batch, n, 6, n)), dtype=torch.float32)
    labels = torch.tensor(rng.integers(0, 2, batch), dtype=torch.bool)
    u_max = torch.full((n,), 0.5 * 2.175)
    for K, (size_name, sizes) in ((K, item) for K in (16, 32, 128) for item in SIZES.items()):
        local = torch.tensor(random_local(rng, (batch, n, K + 1)), dtype=torch.float32)
        net = PointCloudCbfNet(n, n, **sizes, seed=0)
        opt = torch.optim.Adam(net.parameters(), lr=5e-4)

        def train_step(_i, net=net, opt=opt, local=local):
            h, dq, dl = net.value_and_grads(q, local, create_graph=True)
            lie = dq + pullback(local, dl, jac, floor_slot=True)
            loss = (20 * torch.relu(0.1 + h[labels]).mean() + 20 * torch.relu(0.1 - h[~labels])
                    .mean() + 2 * torch.relu(0.0 - (lie.abs() * u_max).sum(1) + h).mean())
            opt.zero_grad()
            loss.backward()
            opt.step()
        rows.append(("train_step", "panda", size_name, K, "torch_float32", batch,
                     *median_us(train_step, steps, warmup=2), threads))
        print(rows[-1], flush=True)


PARTS = {"network": bench_network, "control_step": bench_control_step, "train_step": bench_train}
HEADER = ["bench", "robot", "sizes", "K", "engine", "batch", "median_us", "mean_us", "min_us",
          "calls", "threads", "git", "load_avg"]


def part_of(bench: str) -> str:
    """The part that writes rows named ``bench`` (the control step writes several kinds)."""
    return bench if bench in ("network", "train_step") else "control_step"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=200, help="timed calls per row (train: steps)")
    ap.add_argument("--parts", default="network,control_step",
                    help=f"comma-separated subset of {','.join(PARTS)}")
    ap.add_argument("--train-threads", type=int, default=1)
    args = ap.parse_args()
    parts = args.parts.split(",")
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        ap.error(f"unknown parts {unknown}; choose from {', '.join(PARTS)}")
    rows: list = []
    for part in parts:
        torch.set_num_threads(args.train_threads if part == "train_step" else 1)
        if part == "train_step":
            bench_train(rows, min(args.calls, 10), args.train_threads)
        else:
            PARTS[part](args.calls, rows)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    os.makedirs("benchmarks/results", exist_ok=True)
    path = "benchmarks/results/pointnet.csv"
    kept = []  # rows of the parts not rerun this time stay in the file
    if os.path.exists(path):
        with open(path, newline="") as fh:
            old = list(csv.reader(fh))
        if old and old[0] == HEADER:
            kept = [r for r in old[1:] if part_of(r[0]) not in parts]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(HEADER)
        w.writerows(kept)
        for r in rows:
            w.writerow([*r[:6], *(f"{x:.1f}" for x in r[6:9]), r[9], r[11], rev,
                        f"{r[10]:.2f}"])
    print(f"rows in {path}; load average {os.getloadavg()}")


if __name__ == "__main__":
    main()
