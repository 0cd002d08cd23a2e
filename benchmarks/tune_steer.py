"""Compare variants of the learned steer (stall test, fallback) on a tuning problem set.

Each variant is a name and a JSON object of :class:`cbfinc.methods.scbf.CbfSteerSettings`
fields (the CBF-QP settings stay the shipped ones); ``rrt`` and ``rrt-line`` are the vanilla
references. Every (variant, problem, seed) is planned with the Table I protocol (the robot
profile's node limit, the discrete validator, the goal region criterion, the random stream
``default_rng([seed, index])``) and appended to ``OUT`` as one JSON line; a rerun skips what
``OUT`` already holds. The summary printed at the end gives per variant: success rate, mean
explored nodes, mean wall time, and the mean simulated steps per extension by how it ended.

Use tuning sets only (problems from seeds disjoint from every test set)::

    python benchmarks/tune_steer.py --problems runs/tuning/panda_hard.npz --limit 50 \\
        --seeds 0 --variants 'base={}' 'stall={"stall_window": 12}' --out runs/tune.jsonl
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from collections import defaultdict

import numpy as np

VANILLA = ("rrt", "rrt-line", "rrt-scale")


def _settings(spec: dict):
    from cbfinc.methods.scbf import CbfSteerSettings

    return CbfSteerSettings(**spec)


def _run(job: tuple) -> dict:
    """Plan one (problem, seed) with one variant: ``rrt`` / ``rrt-line`` / ``rrt-scale`` (the
    LQR, straight-line, direction-keeping LQR steers) or any other name (the sCBF steer with the
    spec's CbfSteerSettings fields); the spec's ``retire`` is RrtSettings.goal_retire_after."""
    problems_path, index, seed, name, spec = job
    import numpy as np

    from cbfinc.control import LqrController
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods import make_steer
    from cbfinc.methods.planner import make_validator
    from cbfinc.planning import ControllerSteer, RrtSettings, plan_rrt
    from cbfinc.planning.problem import load_problem_set
    from cbfinc.robots import load_robot

    p = load_problem_set(problems_path)[index]
    spec = dict(spec)
    retire = spec.pop("retire", None)
    robot = load_robot(p.robot)
    world = CollisionWorld(robot, p.scene)
    t0 = time.perf_counter()
    base = name.split("+")[0]  # "rrt+r2": the rrt steer with the spec's planner settings
    if base == "rrt-scale":
        steer = ControllerSteer(LqrController(robot.u_max, saturation="scale"))
    elif base in VANILLA:
        steer = make_steer(base, robot, world)
    else:
        steer = make_steer("scbf-rrt", robot, world, settings=_settings(spec))
    res = plan_rrt(robot, make_validator(world, "discrete"), p.start, p.goal, steer,
                   RrtSettings.for_robot(robot, goal_criterion="region",
                                         goal_retire_after=retire),
                   np.random.default_rng([seed, index]))
    return {"variant": name, "spec": spec, "index": index, "seed": seed,
            "problem_id": p.problem_id, "success": bool(res.success),
            "explored_nodes": int(res.explored_nodes), "wall_time": time.perf_counter() - t0,
            "goal_distance": float(res.goal_distance),
            "extensions": res.extensions.to_dict()}


def summarise(rows: list[dict]) -> str:
    from cbfinc.planning.extensions import END_CAUSES

    by = defaultdict(list)
    for r in rows:
        by[r["variant"]].append(r)
    head = ("variant | n | success % | nodes | wall s | steps/ext: "
            + " ".join(END_CAUSES) + " | failed-ext steps")
    lines = [head]
    for name, rs in by.items():
        n = len(rs)
        cnt = {c: sum(r["extensions"]["counts"][c] for r in rs) for c in END_CAUSES}
        stp = {c: sum(r["extensions"]["steps"][c] for r in rs) for c in END_CAUSES}
        per = " ".join(f"{stp[c] / cnt[c]:.0f}({cnt[c]})" if cnt[c] else "-" for c in END_CAUSES)
        fc = ("stalled", "stuck", "collided", "blocked")
        nf = sum(cnt[c] for c in fc)
        sf = sum(stp[c] for c in fc)
        lines.append(f"{name} | {n} | {100 * np.mean([r['success'] for r in rs]):.1f} | "
                     f"{np.mean([r['explored_nodes'] for r in rs]):.1f} | "
                     f"{np.mean([r['wall_time'] for r in rs]):.2f} | {per} | "
                     f"{sf / max(nf, 1):.1f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problems", required=True, help="a problem-set .npz (a tuning set)")
    ap.add_argument("--limit", type=int, default=50)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--variants", nargs="+", required=True, help="NAME=JSON or rrt / rrt-line")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    from cbfinc.planning.problem import load_problem_set

    n = min(a.limit, len(load_problem_set(a.problems)))
    variants = []
    for v in a.variants:
        name, _, spec = v.partition("=")
        variants.append((name, json.loads(spec) if spec else {}))
        if name.split("+")[0] not in VANILLA:  # fail early on a bad field
            _settings({k: v for k, v in variants[-1][1].items() if k != "retire"})
    done = set()
    if os.path.exists(a.out):
        with open(a.out) as f:
            for line in f:
                if line.endswith("\n"):
                    r = json.loads(line)
                    done.add((r["variant"], r["index"], r["seed"]))
    seeds = [int(s) for s in a.seeds.split(",")]
    jobs = [(a.problems, i, s, name, spec) for i in range(n) for s in seeds
            for name, spec in variants if (name, i, s) not in done]
    print(f"{len(jobs)} plans to run ({len(done)} already in {a.out})", file=sys.stderr)
    with open(a.out, "a") as f:
        if a.workers > 1:
            with mp.get_context("spawn").Pool(a.workers) as pool:
                for r in pool.imap_unordered(_run, jobs):
                    f.write(json.dumps(r) + "\n")
                    f.flush()
        else:
            for j in jobs:
                f.write(json.dumps(_run(j)) + "\n")
                f.flush()
    with open(a.out) as f:
        rows = [json.loads(x) for x in f if x.endswith("\n")]
    names = {name for name, _ in variants}
    print(summarise([r for r in rows if r["variant"] in names and r["index"] < n
                     and r["seed"] in seeds]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
