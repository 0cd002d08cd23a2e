"""oCBF-INF network speed: NumPy value + exact Lie derivative at batch 1, torch for reference.

Run: .venv/bin/python benchmarks/bench_pointnet.py [--calls 200]
     [--parts network,control_step,train_step] [--train-threads 1]

Three parts, one CSV (benchmarks/results/pointnet.csv, one row per measurement):

* ``network``: for the Panda (L = n = 7) and the Magician (L = n = 4), our default sizes, a
  wider per-point MLP and the authors', K ∈ {64, 128, 256, 1024} points per link: NumPy
  ``value_and_lie`` (value, ∂h/∂q, ∂h/∂local through the max-pool, wrench × body Jacobian) in
  float64 and float32, against torch (float32, forward + autograd of ∂h/∂q and ∂h/∂local) in the
  same run. Inputs are random points (uniform in ±1 m, unit normals) and random Jacobians;
  weights are a seeded random init.
* ``control_step`` (Panda, default and medium sizes): one oCBF control step with a bench-local
  stand-in observation (pinocchio FK + LOCAL joint Jacobians, K of 1024 fixed world points per
  link, transformed into each joint frame; the real observation lives in geometry/ on another
  branch), then the CBF-QP filter (network + exact Lie derivative + LQR + exact QP).
* ``train_step`` (in ``--parts``; Panda, K ∈ {128, 256}, batch 128, ``--train-threads`` torch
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
import pinocchio as pin  # noqa: E402
import torch  # noqa: E402

from cbfinc.cbf.link_clouds import LinkClouds  # noqa: E402
from cbfinc.cbf.numpy_pointnet import NumpyPointCloudCbf  # noqa: E402
from cbfinc.cbf.pointcloud_barrier import PointCloudCbfBarrier  # noqa: E402
from cbfinc.cbf.pointnet import AUTHORS_SIZES, PointCloudCbfNet, lie_derivative  # noqa: E402
from cbfinc.control import CbfQpFilter, CbfQpSettings, LqrController  # noqa: E402
from cbfinc.robots import load_robot  # noqa: E402

#: "default" = the constructor's defaults; "medium" = a wider per-point MLP; "authors" = FACTS.md.
SIZES = {
    "default": {},
    "medium": {"point_hidden": (32, 64, 128)},
    "authors": AUTHORS_SIZES,
}
ROBOTS = {"panda": 7, "magician": 4}
POINTS = (64, 128, 256, 1024)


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
                cases = [(rng.uniform(-1, 1, n), LinkClouds(random_local(rng, (n, K)),
                                                            rng.standard_normal((n, 6, n))))
                         for _ in range(16)]
                for engine, model in models.items():
                    def call(i, model=model, cases=cases):
                        q, c = cases[i % 16]
                        model.value_and_lie(q, c)
                    rows.append(("network", robot, size_name, K, engine, 1,
                                 *median_us(call, calls), 1))
                tcases = [(torch.tensor(q[None], dtype=torch.float32),
                           torch.tensor(c.local[None], dtype=torch.float32)) for q, c in cases]

                def tcall(i, net=net, tcases=tcases):
                    net.value_and_grads(*tcases[i % 16])
                rows.append(("network", robot, size_name, K, "torch_float32", 1,
                             *median_us(tcall, calls), 1))
                print(rows[-3:], flush=True)


class StandInObservation:
    """K of N fixed world points per joint frame, with the frame's LOCAL (body) Jacobian."""

    def __init__(self, robot, world: np.ndarray, K: int, rng: np.random.Generator) -> None:
        self.model, self.data = robot.model, robot.model.createData()
        self.n = robot.n_dof
        self.world = world
        self.pick = [rng.choice(len(world), K) for _ in range(self.n)]

    def observe(self, q: np.ndarray) -> LinkClouds:
        pin.computeJointJacobians(self.model, self.data, q)  # also runs forward kinematics
        local = np.empty((self.n, len(self.pick[0]), 6))
        jac = np.empty((self.n, 6, self.n))
        for ell in range(self.n):
            M = self.data.oMi[ell + 1]
            R, o = M.rotation, M.translation
            pts = self.world[self.pick[ell]]
            local[ell, :, :3] = (pts[:, :3] - o) @ R
            local[ell, :, 3:] = pts[:, 3:] @ R
            jac[ell] = pin.getJointJacobian(self.model, self.data, ell + 1, pin.LOCAL)
        return LinkClouds(local, jac)


def bench_control_step(calls: int, rows: list) -> None:
    robot = load_robot("panda")
    rng = np.random.default_rng(1)
    world = random_local(rng, (1024,)) * [0.5, 0.5, 0.5, 1, 1, 1] + [0, 0, 0.5, 0, 0, 0]
    qs = robot.sample_uniform(rng, 64)
    goal = robot.sample_uniform(rng)
    for K in (64, 128, 256):
        obs = StandInObservation(robot, world, K, rng)
        rows.append(("observe_standin", "panda", "-", K, "float64", 1,
                     *median_us(lambda i, obs=obs: obs.observe(qs[i % 64]), calls), 1))
        for size_name in ("default", "medium"):
            net = PointCloudCbfNet(7, 7, **SIZES[size_name], q_lower=robot.lower,
                                   q_upper=robot.upper, seed=0)
            sd = {k: v.detach().numpy() for k, v in net.state_dict().items()}
            for dtype in ("float64", "float32"):
                qp = CbfQpFilter(PointCloudCbfBarrier(NumpyPointCloudCbf(sd, dtype=dtype)),
                                 LqrController(robot.u_max), CbfQpSettings())

                def step(i, obs=obs, qp=qp):
                    q = qs[i % 64]
                    qp.step(q, obs.observe(q), goal)
                rows.append(("control_step", "panda", size_name, K, f"numpy_{dtype}", 1,
                             *median_us(step, calls), 1))
                print(rows[-1], flush=True)


def bench_train(rows: list, steps: int, threads: int, batch: int = 128) -> None:
    rng = np.random.default_rng(2)
    n = 7
    q = torch.tensor(rng.uniform(-1, 1, (batch, n)), dtype=torch.float32)
    jac = torch.tensor(rng.standard_normal((batch, n, 6, n)), dtype=torch.float32)
    labels = torch.tensor(rng.integers(0, 2, batch), dtype=torch.bool)
    u_max = torch.full((n,), 0.5 * 2.175)
    for K, (size_name, sizes) in ((K, item) for K in (128, 256) for item in SIZES.items()):
        local = torch.tensor(random_local(rng, (batch, n, K)), dtype=torch.float32)
        net = PointCloudCbfNet(n, n, **sizes, seed=0)
        opt = torch.optim.Adam(net.parameters(), lr=5e-4)

        def train_step(_i, net=net, opt=opt, local=local):
            h, dq, dl = net.value_and_grads(q, local, create_graph=True)
            lie = lie_derivative(local, dq, dl, jac)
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
            kept = [r for r in old[1:] if r[0] not in parts]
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
