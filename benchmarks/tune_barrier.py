"""Tuning check of a barrier model: the controller alone and the planner, on tuning sets only.

Run: .venv/bin/python benchmarks/tune_barrier.py --robot magician --model runs/uc/mag_0.02.pt
     [--controller-problems 100] [--plan-problems 100] [--plan-seeds 0,1]

``--model`` is an oCBF checkpoint, or ``scbf`` / ``lqr`` for the references (the shipped sCBF
model; the plain LQR, i.e. RRT when planning). The tuning sets are drawn from seeds disjoint from
every shipped test set (the shipped sets use base seed 0), and must be made first:

    cbfinc problems generate --robot R --n-easy 0 --n-hard 100 --seed 10000000 --out runs/tuning/R
    cbfinc problems controller --robot R --n 100 --seed 10000000 --out runs/tuning/ctrl

Controller: static scenes, full observation, the benchmark's EpisodeProtocol defaults (600
steps, goal within 0.2 rad), start noise from seed [0, i]; prints the goal-reaching rate
(reached with no collision before) and the safe-episode rate. Planner: ``cbfinc.plan`` with the
Table I protocol (discrete validator, region goal criterion, seed [s, i]); prints the success
rate and the mean explored nodes. One JSON line on stdout.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cbfinc import plan
from cbfinc.experiments.controller_bench import EpisodeProtocol, run_episode
from cbfinc.experiments.controller_problems import load_controller_problems
from cbfinc.geometry.world import CollisionWorld
from cbfinc.methods import get_method, load_artefacts, make_controller, make_observation
from cbfinc.planning.problem import load_problem_set
from cbfinc.robots import load_robot

REFERENCES = {"scbf": "scbf-rrt", "lqr": "rrt"}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", required=True)
    p.add_argument("--model", required=True, help="oCBF checkpoint, or scbf / lqr")
    p.add_argument("--controller-problems", type=int, default=100)
    p.add_argument("--plan-problems", type=int, default=100)
    p.add_argument("--plan-seeds", default="0,1")
    p.add_argument("--tuning-dir", default="runs/tuning")
    args = p.parse_args()
    robot = load_robot(args.robot)
    method = REFERENCES.get(args.model, "ocbf-rrt")
    artefacts = (None if args.model in REFERENCES else
                 load_artefacts(get_method(method), robot, {"ocbf_model": args.model}))
    out: dict[str, object] = {"robot": args.robot, "model": args.model}

    t0 = time.perf_counter()
    n = args.controller_problems
    if n:
        problems = load_controller_problems(f"{args.tuning_dir}/ctrl/{args.robot}.npz")
        reached = safe = 0
        for i in range(n):
            pr = problems[i]
            world = CollisionWorld(robot, pr.scene_at("static"))
            obs = None if method == "rrt" else make_observation(method, world)
            controller = make_controller(method, robot, artefacts=artefacts)  # fresh state
            ep = run_episode(world, controller, obs, pr.start, pr.goal, EpisodeProtocol(),
                             np.random.default_rng([0, i]))
            reached += ep.success
            safe += not ep.collided
        out.update(controller_n=n, goal=reached / n, safe_episodes=safe / n,
                   controller_s=round(time.perf_counter() - t0, 1))

    t0 = time.perf_counter()
    n = args.plan_problems
    seeds = [int(s) for s in args.plan_seeds.split(",")]
    if n:
        problems = load_problem_set(f"{args.tuning_dir}/{args.robot}/{args.robot}_hard.npz")
        kw = {} if artefacts is None else {"artefacts": artefacts}
        solved = nodes = 0
        for i in range(n):
            pr = problems[i]
            for s in seeds:
                r = plan(robot, pr.scene, pr.start, pr.goal, method=method, seed=[s, i],
                         validator="discrete", goal_criterion="region", **kw)
                solved += r.success
                nodes += r.explored_nodes
        trials = n * len(seeds)
        out.update(plan_trials=trials, plan_success=solved / trials, plan_nodes=nodes / trials,
                   plan_s=round(time.perf_counter() - t0, 1))
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
