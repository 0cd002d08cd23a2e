"""The compiled sphere-cover-first state check (cbfinc.compiled.sphere_check) against the exact
check, per robot: time per configuration and agreement.

Per robot (panda, magician: the first 3 shipped hard scenes; mbm-panda: one scene per MBM
family), 2,000 uniform configurations per scene:

* ``fast_ns``: :func:`~cbfinc.compiled.sphere_check.check_states_numba` over all of them in
  one call, CPU time (``time.process_time``) per configuration: one configuration checked from
  compiled code, the call's fixed cost spread out;
* ``exact_us``: ``CollisionWorld.in_collision`` one by one, CPU time per configuration;
* ``mismatch``: configurations whose ``FastStateCheck.in_collision_batch`` verdict differs from
  ``in_collision`` (must be 0); ``undecided``: those the kernel handed to coal.

Run: ``nice -n 10 .venv/bin/python benchmarks/bench_fast_check.py`` (about a minute). Prints a
Markdown table and writes ``benchmarks/results/fast_check.csv``.
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

import numpy as np

from cbfinc.compiled import sphere_check as sc
from cbfinc.geometry import CollisionWorld
from cbfinc.geometry.fast_check import FastStateCheck
from cbfinc.methods import get_profile
from cbfinc.robots import load_robot

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
N_CONFIGS = 2_000
SEED = 20261225


def _scenes(name: str) -> list:
    if name == "mbm-panda":
        from cbfinc.experiments.mbm import read_mbm

        return [p.scene for p in list(read_mbm())[::50]]
    return [p.scene for p in get_profile(name).problem_set("hard").problems[:3]]


def _row(name: str, rng: np.random.Generator) -> dict:
    robot = load_robot(name)
    fast, exact_t, mismatch, undecided, hits, total = [], [], 0, 0, 0, 0
    for scene in _scenes(name):
        world = CollisionWorld(robot, scene)
        check = FastStateCheck(world)
        Q = robot.sample_uniform(rng, N_CONFIGS)
        check.verdicts(Q[:2])  # compile or load
        t0 = time.process_time()
        v = check.verdicts(Q)
        fast.append((time.process_time() - t0) / len(Q))
        t0 = time.process_time()
        exact = np.array([world.in_collision(q) for q in Q])
        exact_t.append((time.process_time() - t0) / len(Q))
        mismatch += int(np.count_nonzero(check.in_collision_batch(Q) != exact))
        undecided += int(np.count_nonzero(v == sc.UNDECIDED))
        hits += int(exact.sum())
        total += len(Q)
    return {"robot": name, "configs": total, "colliding": hits,
            "fast_ns": round(1e9 * float(np.median(fast))),
            "exact_us": round(1e6 * float(np.median(exact_t)), 1),
            "mismatch": mismatch, "undecided": undecided,
            "load": "/".join(f"{x:.2f}" for x in os.getloadavg())}


def main() -> None:
    rng = np.random.default_rng(SEED)
    rows = [_row(name, rng) for name in ("panda", "magician", "mbm-panda")]
    RESULTS.mkdir(parents=True, exist_ok=True)
    with (RESULTS / "fast_check.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print("| " + " | ".join(rows[0]) + " |")
    print("|" + "---|" * len(rows[0]))
    for r in rows:
        print("| " + " | ".join(str(v) for v in r.values()) + " |")


if __name__ == "__main__":
    main()
