"""Cost of one roll-out control step, as the planner pays it: learned (sCBF-INC), LQR (RRT) and
the learned point-cloud steer (oCBF-INC, full observation; ``--steers``).

Run: .venv/bin/python benchmarks/bench_rollout_step.py [--robot panda] [--before robust]
[--validator discrete|certified] [--steers learned,lqr,ocbf] [--index-points 16384]

One control step = observation + barrier + QP (learned) or LQR + integration of the held
command + the motion check of its sim steps, with the validator Table I uses (discrete, 0.03
rad; ``--validator certified``: ``cbfinc plan``'s default) + the roll-out's goal / stuck /
stall tests: everything ``ControllerSteer.extend`` does,
measured around whole extensions and divided by the control steps they took (so the
per-extension set-up is included). Extensions: from a collision-free uniform sample toward a
uniform sample (a random-sample extension, 4 segments), ``--tasks`` per scene in the first
``--scenes`` shipped hard problems of the robot, the same tasks for both steers.

``--before REV`` also measures git revision REV (extracted with ``git archive`` into a
temporary folder) in the same run: the two code trees run in alternating subprocesses,
``--rounds`` times each, so that both see the same machine load. Each subprocess also returns
a digest of every edge (states, flags), so the run checks that both trees produce the same
edges. Prints medians in µs (wall: ``perf_counter``; CPU: ``process_time``, less sensitive to
other jobs on a shared machine) and writes benchmarks/results/rollout_step.csv. Steer
``ocbf`` (the point-cloud steer, compiled roll-out loop: ``compiled_rollout=True``) and
``ocbf-python`` (the same step by step, ``ocbf-rrt``'s default) run in the same subprocesses as
the others, on the same tasks; with
``--index-points N`` the run also times building the grid index of an N-point full cloud of
each scene (median of 20 builds, ms).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


class _Counting:
    """A controller that counts its steps: the control-step count of a tree whose steer has no
    ``control_steps`` counter (a wrapper keeps a steer off the compiled roll-out loop, so it
    is used only where that loop does not exist)."""

    def __init__(self, inner) -> None:
        self.inner, self.calls = inner, 0

    def step(self, q, obs, q_goal, t=0.0):
        self.calls += 1
        return self.inner.step(q, obs, q_goal, t)


def _ocbf_steer(robot, world, art, compiled: bool):
    """The oCBF steer, its control steps in the compiled roll-out loop or (``ocbf-rrt``'s
    default) step by step."""
    from cbfinc.methods import make_steer
    from cbfinc.methods.ocbf import OcbfSteerSettings

    return make_steer("ocbf-rrt", robot, world, artefacts=art,
                      settings=OcbfSteerSettings(compiled_rollout=compiled))


def index_build_ms(robot_name: str, scenes: int, n_points: int) -> float:
    """Median time [ms] to build the grid index of an ``n_points`` full cloud, over the first
    ``scenes`` shipped hard scenes (20 builds each, after one untimed)."""
    from cbfinc.compiled.cloud_index import build_grid
    from cbfinc.geometry import FullCloudObservation
    from cbfinc.methods import get_profile
    from cbfinc.robots import load_robot

    robot = load_robot(robot_name)
    times = []
    for problem in get_profile(robot).problem_set("hard").problems[:scenes]:
        cloud = FullCloudObservation(robot, problem.scene, n_points=n_points).cloud()
        cand = np.flatnonzero(cloud.valid)
        build_grid(cloud.points, cand)
        for _ in range(20):
            t0 = time.perf_counter()
            build_grid(cloud.points, cand)
            times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def measure(robot_name: str, scenes: int, tasks: int, method: str = "discrete",
            steers: tuple[str, ...] = ("learned", "lqr")) -> dict:
    """In this process's code tree: per-extension wall and CPU time per control step."""
    from cbfinc.control import LqrController
    from cbfinc.geometry import CollisionWorld
    from cbfinc.methods import get_method, get_profile, load_artefacts, make_steer
    from cbfinc.methods.planner import make_validator
    from cbfinc.planning import ControllerSteer
    from cbfinc.robots import load_robot

    robot = load_robot(robot_name)
    art = load_artefacts(get_method("scbf-rrt"), robot, {})
    ocbf_art = load_artefacts(get_method("ocbf-rrt"), robot, {}) if any(
        k.startswith("ocbf") for k in steers) else None
    problems = get_profile(robot).problem_set("hard").problems[:scenes]
    out: dict = {}
    for kind in steers:
        wall, cpu, steps = [], [], []
        digest, rounded = hashlib.sha1(), hashlib.sha1()
        for index, problem in enumerate(problems):
            world = CollisionWorld(robot, problem.scene)
            validator = make_validator(world, method, 0.03)  # discrete: Table I's
            counter = None
            if kind.startswith("ocbf"):
                steer = _ocbf_steer(robot, world, ocbf_art, kind == "ocbf")
            elif kind == "learned":
                learned = make_steer("scbf-rrt", robot, world, artefacts=art)
                controller, observe = learned.controller, learned.observe
            else:
                controller, observe = LqrController(robot.u_max), None
            if not kind.startswith("ocbf"):
                steer = ControllerSteer(controller, observe=observe)
            if not hasattr(steer, "control_steps"):
                counter = _Counting(controller)  # a tree from before the counter
                steer = ControllerSteer(counter, observe=observe)
            count = (lambda c=counter: c.calls) if counter is not None \
                else (lambda s=steer: s.control_steps)
            rng = np.random.default_rng([index, 7])
            starts = [q for q in robot.sample_uniform(rng, 4 * tasks)
                      if not world.in_collision(q)][:tasks]
            targets = robot.sample_uniform(rng, len(starts))
            steer.extend(starts[0], 0.0, targets[0], validator, rng)  # warm-up, not timed
            for q0, target in zip(starts, targets, strict=True):
                calls = count()
                c0, w0 = time.process_time(), time.perf_counter()
                edge = steer.extend(q0, 0.0, target, validator, rng)
                w1, c1 = time.perf_counter(), time.process_time()
                n = count() - calls
                wall.append((w1 - w0) / n)
                cpu.append((c1 - c0) / n)
                steps.append(n)
                flags = bytes([edge.collided, edge.reached, edge.stuck, n % 256])
                digest.update(edge.states.tobytes() + flags)
                rounded.update(np.round(edge.states, 9).tobytes() + flags)
        out[kind] = {"wall": wall, "cpu": cpu, "steps": steps, "digest": digest.hexdigest(),
                     "rounded": rounded.hexdigest()}
    return out


def _run_tree(src: Path, args) -> dict:
    """:func:`measure` in a subprocess on the code tree ``src``."""
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [sys.executable, __file__, "--child", "--robot", args.robot, "--scenes",
           str(args.scenes), "--tasks", str(args.tasks), "--validator", args.validator,
           "--steers", ",".join(args.steers)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--tasks", type=int, default=30, help="extensions per scene")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--validator", choices=("discrete", "certified"), default="discrete")
    ap.add_argument("--before", default=None, help="git revision to measure as 'before'")
    ap.add_argument("--steers", type=lambda v: tuple(v.split(",")), default=("learned", "lqr"),
                    help="of learned, lqr, ocbf, ocbf-python (default learned,lqr)")
    ap.add_argument("--index-points", type=int, default=0,
                    help="also time the grid index build of a full cloud of this many points")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.robot, args.scenes, args.tasks, args.validator,
                                 args.steers)))
        return
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True, cwd=ROOT).stdout.strip()
    trees = {"after": ROOT / "src"}
    tmp = None
    if args.before:
        tmp = tempfile.TemporaryDirectory()
        archive = subprocess.run(["git", "archive", args.before, "src"], cwd=ROOT,
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp.name], input=archive, check=True)
        trees = {"before": Path(tmp.name) / "src", **trees}
    kinds = args.steers
    results: dict = {name: {k: [] for k in kinds} for name in trees}
    loads, digests = [], {}
    c_start, w_start = time.process_time(), time.perf_counter()
    for _ in range(args.rounds):
        for name, src in trees.items():
            loads.append(os.getloadavg()[0])
            r = _run_tree(src, args)
            for kind in kinds:
                results[name][kind].append(r[kind])
                digests.setdefault(("bitwise", kind), set()).add(r[kind]["digest"])
                digests.setdefault(("1e-9", kind), set()).add(r[kind]["rounded"])
    rows = []
    print(f"| {args.robot}, {args.validator} | tree | steer | median wall µs/step | "
          f"median CPU µs/step | control steps | mean steps/extension |\n"
          f"|---|---|---|---:|---:|---:|---:|")
    for name in trees:
        for kind in kinds:
            runs = results[name][kind]
            wall = np.concatenate([r["wall"] for r in runs]) * 1e6
            cpu = np.concatenate([r["cpu"] for r in runs]) * 1e6
            steps = np.concatenate([r["steps"] for r in runs])
            round_medians = [float(np.median(r["cpu"]) * 1e6) for r in runs]
            rows.append([args.robot, name, kind, f"{np.median(wall):.1f}", f"{np.median(cpu):.1f}",
                         int(steps.sum()), f"{steps.mean():.2f}",
                         " ".join(f"{m:.1f}" for m in round_medians)])
            print(f"| | {name} | {kind} | {np.median(wall):.1f} | {np.median(cpu):.1f} | "
                  f"{int(steps.sum())} | {steps.mean():.2f} |")
    # per steer: "bitwise", "1e-9" (states rounded to 1e-9 rad, flags and step counts equal)
    # or "no": whether every tree and round produced the same edges
    same = {kind: "bitwise" if len(digests[("bitwise", kind)]) == 1 else
            "1e-9" if len(digests[("1e-9", kind)]) == 1 else "no" for kind in kinds}
    load = f"{min(loads):.2f}-{max(loads):.2f}"
    if args.index_points:
        build = index_build_ms(args.robot, args.scenes, args.index_points)
        print(f"grid index of a {args.index_points}-point full cloud: median build "
              f"{build:.3f} ms")
        rows.append([args.robot, "after", f"index-build-{args.index_points}",
                     f"{build * 1e3:.1f}", "", 0, "", ""])
        same[f"index-build-{args.index_points}"] = ""
    print(f"edges identical across trees and rounds: {same}; 1-minute load average {load}; "
          f"{time.perf_counter() - w_start:.0f} s wall, this process "
          f"{time.process_time() - c_start:.1f} s CPU")
    os.makedirs(ROOT / "benchmarks/results", exist_ok=True)
    # one file of rows, a run's rows replacing the earlier ones of its robot and validator
    path = ROOT / "benchmarks/results/rollout_step.csv"
    header = ["robot", "validator", "tree", "steer", "median_wall_us", "median_cpu_us", "steps",
              "steps_per_extension", "round_median_cpu_us", "git", "before", "load_avg",
              "edges_identical"]
    kept = []
    if path.exists():
        with open(path, newline="") as fh:
            old = list(csv.DictReader(fh))
        kept = [[r.get(h, "discrete" if h == "validator" else "") for h in header] for r in old
                if (r["robot"], r.get("validator", "discrete")) != (args.robot, args.validator)]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(kept)
        for row in rows:
            w.writerow([row[0], args.validator, *row[1:], rev, args.before or "", load,
                        same[row[2]]])
    print(f"rows in {path}")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
