"""A small learnability probe of the oCBF-INF sizes: train each for a fixed wall-clock budget.

Run: .venv/bin/python benchmarks/probe_pointnet_sizes.py [--scenes 24] [--val-scenes 2]
     [--budget 200]

Not the training pipeline (that is the observation-agnostic dataset/loss/train path of issue 7,
still to come): a bench-local stand-in to see whether the chosen sizes can learn the barrier at
all within a budget. Data: the sCBF collector's samples of the first ``--scenes`` training scenes
(``cbf/collect.py``: balanced uniform samples + noisy LQR roll-outs, labels SAFE / UNSAFE /
BOUNDARY), and per scene a 1024-point area-weighted box-surface cloud with outward normals (no
floor points); per sample and link, K = 128 points drawn with replacement (as the authors did)
and transformed into the 7 joint frames, with their LOCAL Jacobians (the
``StandInObservation`` of bench_pointnet.py). The last ``--val-scenes`` scenes are the
validation set (unseen scenes). Loss: paper Eq. 2 with the project's defaults (γ 0.1, ε 0.02,
α_h 1, weights 20/20/2, u_max × 0.5), the Lie derivative exact through
``pointnet.lie_derivative``; Adam 5e-4, batch 128, one torch thread. Rates as
``cbf.loss.evaluate_cbf`` defines them. Rows in ``--out`` (default
benchmarks/results/pointnet_probe.csv).
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import time

import numpy as np
import torch
from bench_pointnet import SIZES, StandInObservation

from cbfinc.cbf.collect import CollectSettings, _collect_scene
from cbfinc.cbf.dataset import SAFE, UNSAFE
from cbfinc.cbf.loss import CbfLossSettings
from cbfinc.cbf.pointnet import PointCloudCbfNet, lie_derivative
from cbfinc.robots import load_robot
from cbfinc.scene import training_scene

K = 128
N_CLOUD = 1024


def surface_cloud(scene, rng: np.random.Generator, n: int = N_CLOUD) -> np.ndarray:
    """(n, 6) points and outward normals, uniform over the boxes' total surface area."""
    faces = []  # (box, axis, sign, area)
    for b, box in enumerate(scene.boxes):
        h = np.asarray(box.half_extents)
        for axis in range(3):
            area = 4 * np.prod(np.delete(h, axis))
            faces += [(b, axis, s, area) for s in (-1.0, 1.0)]
    area = np.array([f[3] for f in faces])
    pick = rng.choice(len(faces), n, p=area / area.sum())
    out = np.empty((n, 6))
    for i, f in enumerate(pick):
        b, axis, sign, _ = faces[f]
        box = scene.boxes[b]
        h, R = np.asarray(box.half_extents), np.asarray(box.rotation)
        local = rng.uniform(-h, h)
        local[axis] = sign * h[axis]
        normal = np.zeros(3)
        normal[axis] = sign
        out[i, :3] = np.asarray(box.center) + R @ local
        out[i, 3:] = R @ normal
    return out


def collect(robot, n_scenes: int) -> dict[str, np.ndarray]:
    settings = CollectSettings(n_scenes=n_scenes, samples_per_scene=150, rollouts_per_scene=4,
                               rollout_steps=30)
    parts = []
    for i in range(n_scenes):
        arrays = _collect_scene(robot, i, settings)
        scene = training_scene(np.random.default_rng([settings.seed, i]))  # the same scene
        rng = np.random.default_rng([1, i])
        obs = StandInObservation(robot, surface_cloud(scene, rng), K, rng)
        local, jac = [], []
        for q in arrays["q"]:
            obs.pick = [rng.choice(N_CLOUD, K) for _ in range(robot.n_dof)]
            c = obs.observe(q)
            local.append(c.local)
            jac.append(c.body_jacobians)
        parts.append({"q": arrays["q"], "label": arrays["label"], "scene": arrays["scene_id"],
                      "local": np.array(local, dtype=np.float32),
                      "jac": np.array(jac, dtype=np.float32)})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def terms(net, q, local, jac, u_box, s: CbfLossSettings, create_graph: bool):
    """h (B,) and D = −Σ u_box |dh/dq| + α_h h (B,), dh/dq exact through the link frames."""
    h, dq, dl = net.value_and_grads(q, local, create_graph=create_graph)
    lie = lie_derivative(local, dq, dl, jac)
    descent = s.alpha_h * h - (lie.abs() * u_box).sum(1)
    return h, descent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=24)
    ap.add_argument("--val-scenes", type=int, default=2)
    ap.add_argument("--budget", type=float, default=200.0, help="training seconds per size")
    ap.add_argument("--out", default="benchmarks/results/pointnet_probe.csv")
    args = ap.parse_args()
    torch.set_num_threads(1)
    robot = load_robot("panda")
    t0 = time.perf_counter()
    data = collect(robot, args.scenes)
    print(f"collected {len(data['q'])} samples in {time.perf_counter() - t0:.0f} s", flush=True)
    tensors = {k: torch.as_tensor(v) for k, v in data.items()}
    tensors["q"] = tensors["q"].float()
    val = tensors["scene"] >= args.scenes - args.val_scenes
    split = {name: {k: v[m] for k, v in tensors.items()} for name, m in (("train", ~val),
                                                                        ("val", val))}
    s = CbfLossSettings()
    u_box = torch.as_tensor(robot.u_max * s.u_max_scale, dtype=torch.float32)
    a1, a2, a3 = s.weights
    rows = []
    for size_name in ("default", "medium"):
        net = PointCloudCbfNet(7, 7, **SIZES[size_name], q_lower=robot.lower,
                               q_upper=robot.upper, seed=0)
        opt = torch.optim.Adam(net.parameters(), lr=5e-4)
        tr = split["train"]
        gen = torch.Generator().manual_seed(0)
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < args.budget:
            idx = torch.randint(len(tr["q"]), (128,), generator=gen)
            lab = tr["label"][idx]
            h, descent = terms(net, tr["q"][idx], tr["local"][idx], tr["jac"][idx], u_box, s,
                               True)
            safe, unsafe = lab == SAFE, lab == UNSAFE
            loss = a3 * torch.relu(s.eps + descent).mean()
            if safe.any():
                loss = loss + a1 * torch.relu(s.margin + h[safe]).mean()
            if unsafe.any():
                loss = loss + a2 * torch.relu(s.margin - h[unsafe]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            steps += 1
        for name, part in split.items():
            chunks = [terms(net, part["q"][i:i + 256], part["local"][i:i + 256],
                            part["jac"][i:i + 256], u_box, s, False)
                      for i in range(0, len(part["q"]), 256)]
            h = torch.cat([c[0] for c in chunks]).detach()
            descent = torch.cat([c[1] for c in chunks]).detach()
            safe, unsafe = part["label"] == SAFE, part["label"] == UNSAFE
            rates = {"safe": float((h[safe] <= 0).double().mean()),
                     "unsafe": float((h[unsafe] > 0).double().mean()),
                     "descent": float((descent <= 0).double().mean())}
            rows.append([size_name, name, len(part["q"]), int(safe.sum()), int(unsafe.sum()),
                         steps, f"{args.budget:.0f}", *(f"{rates[k]:.4f}" for k in rates),
                         f"{os.getloadavg()[0]:.2f}"])
            print(rows[-1], flush=True)
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    path = args.out
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sizes", "split", "n", "n_safe", "n_unsafe", "adam_steps", "budget_s",
                    "safe_rate", "unsafe_rate", "descent_rate", "load_avg"])
        w.writerows(rows)
        fh.write(f"# git {rev}, scenes {args.scenes} (last {args.val_scenes} = val), K {K}, "
                 "batch 128\n")
    print(f"rows in {path}")


if __name__ == "__main__":
    main()
