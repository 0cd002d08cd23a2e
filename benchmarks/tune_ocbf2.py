"""Tuning check of point-cloud barrier variants: CBF conditions, gradient agreement, planning.

Run (tuning sets only; both drawn from seed 10,000,000, apart from every shipped test set, whose
base seed is 0, and from the training collection's seed 7):

    cbfinc collect --robot magician --scenes 20 --scene-family mixed --seed 10000000 \
        --out runs/tuning/magician_cbf_tune.npz --workers 1
    cbfinc problems generate --robot magician --n-easy 0 --n-hard 50 --seed 10000000 \
        --out runs/tuning/magician
    python benchmarks/tune_ocbf2.py --robot magician --data runs/tuning/magician_cbf_tune.npz \
        --model ref=src/cbfinc/models/magician_ocbf.pt --model new=runs/.../x.pt \
        --plan-problems 50 --rows data/tuning/ocbf2_magician_rows.jsonl

For every ``LABEL=CHECKPOINT`` (an oCBF-INF file, or ``scbf`` for the shipped state barrier):

* the satisfaction rates of the three CBF conditions on the tuning samples, against the paper's
  labels (safe: h ≤ 0 on safe samples, unsafe: h > 0 on unsafe ones, descent as in training);
* near the obstacles (samples with 0 ≤ d < 5 cm), the cosine between dh/dq and −∂d/∂q (the
  exact distance's descent direction): median and the fraction above 0.5;
* plans of the hard tuning problems with ``ocbf-rrt`` (``scbf-rrt``) on that model, seed
  [``--seed``, i],
  the Table I protocol (discrete validator, region goal): success, explored nodes, wall time and
  how the extensions ended. ``--rrt`` adds the plain RRT for reference.

One JSON line per model on stdout, and one row per plan in ``--rows``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time

import numpy as np
import torch

from cbfinc import plan
from cbfinc.cbf.checkpoint import load_checkpoint
from cbfinc.cbf.dataset import CbfDataset
from cbfinc.cbf.loss import barrier_and_lie, evaluate_cbf
from cbfinc.files import JsonlAppender
from cbfinc.methods import get_method, load_artefacts
from cbfinc.methods.profiles import get_profile
from cbfinc.planning.extensions import END_CAUSES
from cbfinc.planning.problem import load_problem_set
from cbfinc.robots import load_robot

BAND = 0.05  # [m] "near the obstacles": the paper's r_thres


def barrier_checks(loaded, data: CbfDataset, robot) -> dict[str, float]:
    """Rates of the three conditions and the gradient agreement on ``data``."""
    batch = loaded.inputs.batch(data, robot)
    net = loaded.torch_model
    _, rates = evaluate_cbf(net, batch, robot.u_max)
    hs, gs = [], []
    for start in range(0, len(batch), 8192):
        index = torch.arange(start, min(start + 8192, len(batch)))
        h, g = barrier_and_lie(net, batch.take(index), "exact", create_graph=False)
        hs.append(h)
        gs.append(g)
    g = torch.cat(gs).numpy().astype(np.float64)
    d = data.obs[:, 0].astype(np.float64)
    dg = -data.obs_grad.astype(np.float64)
    near = (d >= 0) & (d < BAND) & (np.linalg.norm(dg, axis=1) > 1e-6)
    cos = (g[near] * dg[near]).sum(1) / (np.linalg.norm(g[near], axis=1)
                                         * np.linalg.norm(dg[near], axis=1) + 1e-12)
    return {"safe": rates["safe"], "unsafe": rates["unsafe"], "descent": rates["descent"],
            "near_n": int(near.sum()), "cos_median": float(np.median(cos)),
            "cos_gt_0.5": float((cos > 0.5).mean())}


def plan_checks(method: str, artefacts, robot, problems, n: int, label: str,
                rows: JsonlAppender | None, seed: int = 0) -> dict[str, float]:
    """Success, nodes, wall time and extension ends over the first ``n`` problems, problem i
    planned with the stream [seed, i]."""
    solved = nodes = 0
    wall = 0.0
    ends = dict.fromkeys(END_CAUSES, 0)
    kw = {} if artefacts is None else {"artefacts": artefacts}
    for i in range(n):
        pr = problems[i]
        t0 = time.perf_counter()
        r = plan(robot, pr.scene, pr.start, pr.goal, method=method, seed=[seed, i],
                 validator="discrete", goal_criterion="region", **kw)
        dt = time.perf_counter() - t0
        solved += r.success
        nodes += r.explored_nodes
        wall += dt
        counts = r.extensions.counts if r.extensions is not None else {}
        for c in END_CAUSES:
            ends[c] += counts.get(c, 0)
        if rows is not None:
            rows.append({"model": label, "method": method, "problem": i, "seed": [seed, i],
                         "success": bool(r.success), "explored_nodes": int(r.explored_nodes),
                         "wall_s": round(dt, 4), "extensions": dict(counts)})
    total = max(sum(ends.values()), 1)
    out = {"plan_n": n, "plan_success": solved / n, "plan_nodes": nodes / n,
           "plan_wall_s": wall / n}
    out.update({f"ext_{c}": ends[c] / total for c in END_CAUSES})
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", required=True)
    p.add_argument("--data", required=True, help="tuning dataset from `cbfinc collect`")
    p.add_argument("--model", action="append", default=[], help="LABEL=CHECKPOINT or LABEL=scbf")
    p.add_argument("--plan-problems", type=int, default=50)
    p.add_argument("--seed", type=int, default=0, help="plan problem i with the stream [SEED, i]")
    p.add_argument("--no-checks", action="store_true", help="plan only (no barrier checks)")
    p.add_argument("--tuning-dir", default="runs/tuning")
    p.add_argument("--rrt", action="store_true", help="also plan with the plain RRT")
    p.add_argument("--rows", default=None, help="JSONL file of one row per plan")
    args = p.parse_args()
    torch.set_num_threads(1)
    robot = load_robot(args.robot)
    data = CbfDataset.load(args.data)
    problems = load_problem_set(f"{args.tuning_dir}/{args.robot}/{args.robot}_hard.npz")
    with contextlib.ExitStack() as stack:
        rows = stack.enter_context(JsonlAppender(args.rows)) if args.rows else None
        run_all(args, robot, data, problems, rows)


def run_all(args: argparse.Namespace, robot, data: CbfDataset, problems,
            rows: JsonlAppender | None) -> None:
    """One JSON line per ``--model`` (and RRT with ``--rrt``)."""
    entries = [tuple(m.split("=", 1)) for m in args.model]
    if args.rrt:
        entries.append(("rrt", "rrt"))
    for label, path in entries:
        out: dict[str, object] = {"robot": args.robot, "model": label, "file": path}
        t0 = time.perf_counter()
        if path == "rrt":
            method, artefacts = "rrt", None
        elif path == "scbf":
            method = "scbf-rrt"
            file = get_profile(robot).model_path("scbf_model")
            loaded = load_checkpoint(file, expected_robot=robot.name, robot=robot)
            if not args.no_checks:
                out.update(barrier_checks(loaded, data, robot))
            artefacts = load_artefacts(get_method(method), robot, {"scbf_model": str(file)})
        else:
            method = "ocbf-rrt"
            loaded = load_checkpoint(path, expected_robot=robot.name, robot=robot)
            if not args.no_checks:
                out.update(barrier_checks(loaded, data, robot))
            artefacts = load_artefacts(get_method(method), robot, {"ocbf_model": path})
        out["checks_s"] = round(time.perf_counter() - t0, 1)
        if args.plan_problems:
            out.update(plan_checks(method, artefacts, robot, problems, args.plan_problems, label,
                                   rows, args.seed), seed=args.seed)
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
