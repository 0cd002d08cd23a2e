"""RRT-Connect vs RRT on the shipped hard problems, and what post-processing does to the paths.

Run (one process; nice it on a shared machine):

    nice -n 5 .venv/bin/python benchmarks/bench_connect.py plan --robot panda --n 100
    nice -n 5 .venv/bin/python benchmarks/bench_connect.py post --robot panda
    .venv/bin/python benchmarks/bench_connect.py report

``plan``: every method (default rrt, scbf-rrt, rrtc, scbf-rrtc) on the first ``n`` problems of
``{robot}_hard.npz``, seed 0, to the exact goal, with a 5 s wall-clock limit and no node limit
(10^6); one JSON line per plan with the raw path in runs/connect_bench/{robot}_plans.jsonl
(appended, resumable: plans already there are skipped). ``cpu_s`` is the process time of the
query, a fairer measure than the wall time on a loaded machine (the 5 s limit itself is wall
time, so a loaded machine can only lower the success rate).

``post``: every solved path through :func:`cbfinc.planning.postprocess.postprocess` (default
settings, seed 0), the result checked by :func:`cbfinc.geometry.dense_recheck` and for its
limits; one line per path in runs/connect_bench/{robot}_post.jsonl.

``rerun``: the failed plans of some methods again without a wall-clock limit (up to
``--max-explored`` explorations, default 3000), recording the process time at the end, in
runs/connect_bench/{robot}_rerun.jsonl: the search is the same as in ``plan`` up to its limit
(deterministic per seed), so a rerun solved within 5 s of process time would have been solved
within 5 s on an unloaded core. The report counts it as "solved within 5 s CPU".

``report``: the tables of docs/results.md from the files.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

OUT = Path("runs/connect_bench")
METHODS = ("rrt", "scbf-rrt", "rrtc", "scbf-rrtc")


def _done(path: Path, key_fields: tuple[str, ...]) -> set[tuple]:
    if not path.exists():
        return set()
    return {tuple(json.loads(line)[k] for k in key_fields)
            for line in path.read_text().splitlines() if line.strip()}


def cmd_plan(args: argparse.Namespace) -> None:
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods import get_method, load_artefacts
    from cbfinc.methods.planner import plan
    from cbfinc.planning.problem import shipped_problem
    from cbfinc.robots import load_robot

    robot = load_robot(args.robot)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{args.robot}_plans.jsonl"
    done = _done(path, ("method", "problem"))
    artefacts = {m: load_artefacts(get_method(m), robot) for m in args.methods}
    with path.open("a") as f:
        for i in range(args.n):
            pr = shipped_problem(args.robot, "hard", i)
            world = CollisionWorld(robot, pr.scene)
            for m in args.methods:
                if (m, i) in done:
                    continue
                c0 = time.process_time()
                res = plan(robot, world, pr.start, pr.goal, method=m, seed=0,
                           time_limit=args.time_limit, max_explored=1_000_000,
                           artefacts=artefacts[m])
                cpu = time.process_time() - c0
                row = {"robot": args.robot, "method": m, "problem": i,
                       "success": bool(res.success), "wall_s": res.wall_time, "cpu_s": cpu,
                       "explored": res.explored_nodes, "stop_reason": res.stop_reason}
                if res.path is not None:
                    row["times"] = res.path.times.tolist()
                    row["states"] = res.path.states.tolist()
                f.write(json.dumps(row) + "\n")
                f.flush()
                print(f"{args.robot} hard:{i} {m:10s} {'ok' if res.success else 'FAIL'} "
                      f"{res.wall_time:.2f} s", flush=True)


def cmd_rerun(args: argparse.Namespace) -> None:
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods import get_method, load_artefacts
    from cbfinc.methods.planner import plan
    from cbfinc.planning.problem import shipped_problem
    from cbfinc.robots import load_robot

    robot = load_robot(args.robot)
    src = OUT / f"{args.robot}_plans.jsonl"
    path = OUT / f"{args.robot}_rerun.jsonl"
    done = _done(path, ("method", "problem"))
    rows = [json.loads(line) for line in src.read_text().splitlines() if line.strip()]
    failed = [r for r in rows if not r["success"] and r["method"] in args.methods
              and (r["method"], r["problem"]) not in done]
    artefacts = {m: load_artefacts(get_method(m), robot) for m in args.methods}
    with path.open("a") as f:
        for r in failed:
            pr = shipped_problem(args.robot, "hard", r["problem"])
            world = CollisionWorld(robot, pr.scene)
            c0 = time.process_time()
            res = plan(robot, world, pr.start, pr.goal, method=r["method"], seed=0,
                       max_explored=args.max_explored, artefacts=artefacts[r["method"]])
            cpu = time.process_time() - c0
            f.write(json.dumps({"robot": args.robot, "method": r["method"],
                                "problem": r["problem"], "success": bool(res.success),
                                "wall_s": res.wall_time, "cpu_s": cpu,
                                "explored": res.explored_nodes,
                                "stop_reason": res.stop_reason}) + "\n")
            f.flush()
            print(f"{args.robot} hard:{r['problem']} {r['method']:10s} "
                  f"{'ok' if res.success else 'FAIL'} wall {res.wall_time:.2f} s, "
                  f"cpu {cpu:.2f} s", flush=True)


def cmd_post(args: argparse.Namespace) -> None:
    from cbfinc.geometry import CollisionWorld, dense_recheck
    from cbfinc.geometry.motion import MotionValidator
    from cbfinc.planning import Trajectory
    from cbfinc.planning.postprocess import postprocess
    from cbfinc.planning.problem import shipped_problem
    from cbfinc.robots import load_robot

    robot = load_robot(args.robot)
    src = OUT / f"{args.robot}_plans.jsonl"
    path = OUT / f"{args.robot}_post.jsonl"
    done = _done(path, ("method", "problem"))
    rows = [json.loads(line) for line in src.read_text().splitlines() if line.strip()]
    with path.open("a") as f:
        for r in rows:
            if not r["success"] or (r["method"], r["problem"]) in done:
                continue
            pr = shipped_problem(args.robot, "hard", r["problem"])
            world = CollisionWorld(robot, pr.scene)
            raw = Trajectory(r["times"], r["states"])
            c0 = time.process_time()
            out = postprocess(robot, MotionValidator(world), raw, rng=np.random.default_rng(0))
            cpu = time.process_time() - c0
            traj = out.trajectory
            dense = bool(dense_recheck(world, traj.states, traj.times))
            v = np.abs(np.diff(traj.states, axis=0)) / np.diff(traj.times)[:, None]
            row = {"robot": args.robot, "method": r["method"], "problem": r["problem"],
                   "cpu_s": cpu, "dense_valid": dense,
                   "max_velocity_ratio": float(np.max(v / robot.u_max)),
                   **out.summary()}
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(f"{args.robot} hard:{r['problem']} {r['method']:10s} duration "
                  f"{out.raw_duration:.2f} -> {out.duration:.2f} s, dense {dense}", flush=True)


def cmd_report(args: argparse.Namespace) -> None:
    for robot in ("panda", "magician"):
        src = OUT / f"{robot}_plans.jsonl"
        if not src.exists():
            continue
        rows = [json.loads(line) for line in src.read_text().splitlines() if line.strip()]
        rerun_file = OUT / f"{robot}_rerun.jsonl"
        reruns = {} if not rerun_file.exists() else {
            (r["method"], r["problem"]): r for r in map(json.loads, rerun_file.read_text(
            ).splitlines())}
        print(f"\n{robot}: success within {args.time_limit:g} s (wall), seed 0")
        print("| method | problems | solved in 5 s wall | SR | mean wall s | mean cpu s | "
              "solved in 5 s CPU (reruns) |")
        print("|---|---|---|---|---|---|---|")
        for m in METHODS:
            g = [r for r in rows if r["method"] == m]
            if not g:
                continue
            ok = [r for r in g if r["success"]]
            rr = [reruns[(m, r["problem"])] for r in g if (m, r["problem"]) in reruns]
            cpu_ok = len(ok) + sum(r["success"] and r["cpu_s"] <= 5.0 for r in rr)
            cpu_col = (f"{cpu_ok} ({100 * cpu_ok / len(g):.1f} %; {len(rr)} reruns)" if rr
                       else "-")
            print(f"| {m} | {len(g)} | {len(ok)} | {100 * len(ok) / len(g):.1f} % | "
                  f"{np.mean([r['wall_s'] for r in g]):.2f} | "
                  f"{np.mean([r['cpu_s'] for r in g]):.2f} | {cpu_col} |")
        post = OUT / f"{robot}_post.jsonl"
        if not post.exists():
            continue
        prow = [json.loads(line) for line in post.read_text().splitlines() if line.strip()]
        print(f"\n{robot}: post-processing of the solved paths (means)")
        print("| method | paths | length rad before | after | change | duration s before | "
              "shortcut at velocity bounds only | after | change | dense re-check | "
              "rest-to-rest | mean cpu s |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for m in METHODS:
            g = [r for r in prow if r["method"] == m]
            if not g:
                continue
            lb = np.mean([r["raw_length_rad"] for r in g])
            la = np.mean([r["length_rad"] for r in g])
            db = np.mean([r["raw_duration_s"] for r in g])
            da = np.mean([r["duration_s"] for r in g])
            ds = np.mean([r["shortcut_duration_s"] for r in g])
            dense = sum(r["dense_valid"] for r in g)
            fallback = sum(r["timing"] == "rest-to-rest" for r in g)
            print(f"| {m} | {len(g)} | {lb:.2f} | {la:.2f} | {100 * (la / lb - 1):+.1f} % | "
                  f"{db:.2f} | {ds:.2f} | {da:.2f} | {100 * (da / db - 1):+.1f} % | "
                  f"{dense}/{len(g)} | {fallback} | "
                  f"{np.mean([r['cpu_s'] for r in g]):.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("plan")
    p.add_argument("--robot", default="panda")
    p.add_argument("--n", type=int, default=100)
    p.add_argument("--time-limit", type=float, default=5.0)
    p.add_argument("--methods", type=lambda s: s.split(","), default=list(METHODS))
    p.set_defaults(func=cmd_plan)
    rr = sub.add_parser("rerun")
    rr.add_argument("--robot", default="panda")
    rr.add_argument("--max-explored", type=int, default=3000)
    rr.add_argument("--methods", type=lambda s: s.split(","), default=["rrtc", "scbf-rrtc"])
    rr.set_defaults(func=cmd_rerun)
    q = sub.add_parser("post")
    q.add_argument("--robot", default="panda")
    q.set_defaults(func=cmd_post)
    r = sub.add_parser("report")
    r.add_argument("--time-limit", type=float, default=5.0)
    r.set_defaults(func=cmd_report)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
