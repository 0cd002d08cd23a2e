"""How often finishing a plan at the exact goal needs more search than reaching the goal region.

Run: PYTHONPATH=src .venv/bin/python benchmarks/measure_goal_join.py [--n 100] [--workers 2]

Plans the first N shipped hard problems of each robot with rrt, rrt-line and scbf-rrt as
``cbfinc plan`` does (``cbfinc.plan``: exact goal criterion, certified validator, the authors'
exploration limits, seed 0). Per plan it records whether a node reached the paper's goal region
(``region_reached``: the run under the paper's criterion would have succeeded, since the two
runs are identical up to that node) and how many goal-region nodes tried a join to the exact goal
(``join_attempts``). A solved plan with ``join_attempts > 1`` had its first join blocked and
needed more search. Writes one CSV row per plan to benchmarks/results/goal_join.csv and prints
a Markdown table.
"""

from __future__ import annotations

import argparse
import csv
import functools
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from cbfinc.methods import PROFILES, TABLE1_METHODS

ROBOTS = tuple(PROFILES)
OUT = Path(__file__).resolve().parent / "results" / "goal_join.csv"


@functools.cache
def _artefacts(robot_name: str, method: str) -> dict:
    from cbfinc.methods import get_method, load_artefacts
    from cbfinc.robots import load_robot

    # once per worker process, not per plan
    return load_artefacts(get_method(method), load_robot(robot_name))


def _plan(job: tuple[str, str, int]) -> dict:
    from cbfinc import plan
    from cbfinc.planning.problem import shipped_problem_set
    from cbfinc.robots import load_robot

    robot_name, method, index = job
    robot = load_robot(robot_name)
    p = shipped_problem_set(robot_name, "hard")[index]
    res = plan(robot, p.scene, p.start, p.goal, method=method, seed=0,
               artefacts=_artefacts(robot_name, method))
    return {"robot": robot_name, "method": method, "problem_id": p.problem_id,
            "success": res.success, "region_reached": res.region_reached,
            "join_attempts": res.join_attempts, "explored_nodes": res.explored_nodes,
            "stop_reason": res.stop_reason, "goal_distance": res.goal_distance,
            "wall_time": round(res.wall_time, 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="hard problems per robot")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    jobs = [(r, m, i) for r in ROBOTS for m in TABLE1_METHODS for i in range(args.n)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        rows = list(ex.map(_plan, jobs, chunksize=4))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with open(OUT, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"{len(rows)} plans in {time.perf_counter() - t0:.0f} s; rows in {OUT}\n")
    print("| robot | planner | plans | region reached (paper's SR) | solved at the exact goal "
          "| solved with join_attempts > 1 (share of solved) | region reached, every join "
          "blocked |")
    print("|---|---|---|---|---|---|---|")
    for r in ROBOTS:
        for m in TABLE1_METHODS:
            sel = [x for x in rows if x["robot"] == r and x["method"] == m]
            solved = [x for x in sel if x["success"]]
            more = [x for x in solved if x["join_attempts"] > 1]
            region = sum(x["region_reached"] for x in sel)
            blocked = sum(x["region_reached"] and not x["success"] for x in sel)
            share = f"{100 * len(more) / len(solved):.1f} %" if solved else "-"
            print(f"| {r} | {m} | {len(sel)} | {region} | {len(solved)} | {len(more)} "
                  f"({share}) | {blocked} |")


if __name__ == "__main__":
    main()
