"""Timing and slack statistics of the hand-crafted CBF (hCBF) baseline on the Panda (a script).

Run: ``.venv/bin/python benchmarks/bench_hcbf.py [--problems 20] [--steps 150]``

Measures (median and mean over calls, after a warm-up that compiles the numba kernels):

* ``pair``: one link-box α with its gradient: the exact scaling kernel plus the product of the
  pair's 6-vector with the (precomputed) joint Jacobian, as :class:`EllipsoidScalings` forms it;
* ``all_pairs``: every link ellipsoid against every box and the floor at one configuration,
  kinematics and Jacobians included (:meth:`EllipsoidScalings.evaluate`);
* ``step``: one :meth:`HandCraftedCbfController.step` (all pairs, pair selection, the QP);
* ``qp``: the QP part of that step;
* ``slack_share``: the share of control steps whose QP needed slack (largest r_i > 1e-9: the
  constraints could not all be met), over roll-outs q ← q + u/30 from the first ``--problems``
  shipped Panda hard problems' starts toward their goals, ``--steps`` control steps each;
  ``start_slack_share``: the share of those problems whose very first step needed slack.

Writes benchmarks/results/hcbf.csv (one row per quantity, with the git revision and load).
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from cbfinc.compiled.ellipsoid_scaling import box_scaling
from cbfinc.control import HandCraftedCbf, HandCraftedCbfController, LqrController
from cbfinc.planning.problem import shipped_problem_set
from cbfinc.robots import load_robot

OUT = Path(__file__).parent / "results" / "hcbf.csv"
SLACK_TOL = 1e-9


def _timeit(fn, reps: int) -> np.ndarray:
    """(reps,) wall-clock seconds of ``fn()``."""
    out = np.empty(reps)
    for i in range(reps):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=20)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--reps", type=int, default=3000)
    args = ap.parse_args()

    robot = load_robot("panda")
    problems = list(shipped_problem_set("panda", "hard"))[: args.problems]
    p0 = problems[0]
    cbf = HandCraftedCbf(robot, p0.scene)
    sc = cbf.scalings
    rows: list[tuple[str, float, float, str, int]] = []

    # one pair: the hand's ellipsoid against the first box, at the start configuration
    q = p0.start.copy()
    ev = sc.evaluate(q, p0.scene)
    e = len(sc.ellipsoids) - 1
    ell = sc.ellipsoids[e]
    H = robot.joint_poses(q)[ell.joint]
    Aw = H[:3, :3] @ ell.A @ H[:3, :3].T
    cw = H[:3, :3] @ ell.center + H[:3, 3]
    box = p0.scene.boxes[0]
    R, b, h = (np.ascontiguousarray(a) for a in (box.rotation, box.center, box.half_extents))
    pin.computeJointJacobians(robot.model, sc._data, q)
    J = pin.getJointJacobian(robot.model, sc._data, ell.joint, pin.LOCAL_WORLD_ALIGNED)
    x, w = np.empty(3), np.empty(3)

    def pair() -> np.ndarray:
        a = box_scaling(Aw, cw, R, b, h, x, w)
        six = np.concatenate([w, np.cross(x - H[:3, 3], w)])
        return -(six @ J) / a

    pair()
    assert np.allclose(pair(), ev.grad[e, 0])  # the same number the evaluator forms
    t = _timeit(pair, args.reps)
    rows.append(("pair", np.median(t) * 1e6, t.mean() * 1e6, "us", args.reps))
    t = _timeit(lambda: sc.evaluate(q, p0.scene), args.reps)
    rows.append(("all_pairs", np.median(t) * 1e6, t.mean() * 1e6, "us", args.reps))

    steps, qps, slacked, start_slacked = [], [], 0, 0
    for p in problems:
        ctrl = HandCraftedCbfController(HandCraftedCbf(robot, p.scene),
                                        LqrController(robot.u_max))
        q = p.start.copy()
        for k in range(args.steps):
            t0 = time.perf_counter()
            st = ctrl.step(q, None, p.goal)
            steps.append(time.perf_counter() - t0)
            qps.append(st.timings["qp"])
            used = st.slack > SLACK_TOL
            slacked += used
            start_slacked += used and k == 0
            q = q + st.u / 30.0
    steps_a, qps_a = np.array(steps), np.array(qps)
    rows.append(("step", np.median(steps_a) * 1e6, steps_a.mean() * 1e6, "us", len(steps)))
    rows.append(("qp", np.median(qps_a) * 1e6, qps_a.mean() * 1e6, "us", len(qps)))
    share = slacked / len(steps)
    rows.append(("slack_share", share, share, "fraction", len(steps)))
    share0 = start_slacked / len(problems)
    rows.append(("start_slack_share", share0, share0, "fraction", len(problems)))

    git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True, cwd=Path(__file__).parent).stdout.strip()
    load = os.getloadavg()[0]
    OUT.parent.mkdir(exist_ok=True)
    with OUT.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["robot", "quantity", "median", "mean", "unit", "n", "git", "load_avg"])
        for name, med, mean, unit, n in rows:
            wr.writerow(["panda", name, f"{med:.4g}", f"{mean:.4g}", unit, n, git, f"{load:.2f}"])
    for name, med, mean, unit, n in rows:
        print(f"{name:18s} median {med:10.4g} mean {mean:10.4g} {unit:8s} n={n}")
    print(f"load average {load:.2f}")


if __name__ == "__main__":
    main()
