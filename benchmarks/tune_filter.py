"""Choose the safer filter's settings (``scbf-safe``) on controller tuning problems.

Run: .venv/bin/python benchmarks/tune_filter.py [--problems 20:40] [--dir runs/controller_tune]

The tuning problems are a controller set drawn with base seed 1 (the shipped Fig. 6 test set
is base seed 0): ``cbfinc problems controller --robot R --seed 1 --n 40 --out DIR``, made here
when DIR lacks them. Each configuration of :class:`cbfinc.SafetyFilterSettings` below is rolled
out over the LQR (``cbfinc bench controller``'s episode, 600 control steps, from the
problem's own start: no start noise) on problems ``--problems`` of both robots, static and
moving, and printed: safe episodes, goal-reaching (reached with no collision before) and
per-state safety, in %, and the episodes that hit a box (the rest of the unsafe ones are
self-collisions). The choice made from its output is ``SAFE_MARGIN``, ``SAFE_GAMMA`` of
:mod:`cbfinc.experiments.controller_variants` (docs/results.md, "A safer filter").
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from cbfinc.experiments.controller_episode import EpisodeProtocol, run_episode, trial_controller
from cbfinc.experiments.controller_problems import load_shipped_controller_problems
from cbfinc.geometry.world import CollisionWorld
from cbfinc.methods import get_method, load_artefacts
from cbfinc.robots import load_robot

#: name -> the changes to the method's filter settings (None: sCBF-INC as shipped).
CONFIGS = {
    "ref": None,
    "vel": {"velocity_term": True},
    "m2g5": {"velocity_term": True, "distance_margin": 0.02, "distance_gamma": 0.5},
    "m2g10": {"velocity_term": True, "distance_margin": 0.02, "distance_gamma": 1.0},
    "m5g5": {"velocity_term": True, "distance_margin": 0.05, "distance_gamma": 0.5},
    "m5g5L": {"velocity_term": True, "distance_margin": 0.05, "distance_gamma": 0.5,
              "lookahead": True},
    "m2g10L": {"velocity_term": True, "distance_margin": 0.02, "distance_gamma": 1.0,
               "lookahead": True},
    "m5g5L1": {"velocity_term": True, "distance_margin": 0.05, "distance_gamma": 0.5,
               "lookahead": True, "lookahead_margin": 0.01},
    # the velocity preview τ [s] (docs/results.md, "The velocity term, measured")
    "pv05": {"velocity_term": True, "velocity_preview": 0.5},
    "pv1": {"velocity_term": True, "velocity_preview": 1.0},
    "pv2": {"velocity_term": True, "velocity_preview": 2.0},
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", default="20:40", help="first:last (exclusive) indices")
    ap.add_argument("--dir", default="runs/controller_tune")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--settings", default="static,moving", help="scene settings to run")
    args = ap.parse_args()
    lo, hi = (int(x) for x in args.problems.split(":"))
    names = args.configs.split(",")
    folder = Path(args.dir)
    protocol = EpisodeProtocol()
    for robot_name in ("panda", "magician"):
        if not (folder / f"{robot_name}.npz").is_file():
            subprocess.run([sys.executable, "-m", "cbfinc.cli", "problems", "controller",
                            "--robot", robot_name, "--seed", "1", "--n", str(hi), "--out",
                            str(folder)], check=True)
        robot = load_robot(robot_name)
        problems = load_shipped_controller_problems(robot_name, folder)
        artefacts = load_artefacts(get_method("scbf-rrt"), robot)
        for setting in args.settings.split(","):
            results: dict[str, list[tuple[float, ...]]] = {k: [] for k in names}
            for i in range(lo, hi):
                p = problems[i]
                world = CollisionWorld(robot, p.scene_at(setting))
                for k in names:
                    change = CONFIGS[k]
                    tweak = None if change is None else (lambda s, c=change: replace(s, **c))
                    c, o = trial_controller("scbf-rrt", robot, world, artefacts=artefacts,
                                            filter_tweak=tweak)
                    ep = run_episode(world, c, o, p.start, p.goal, protocol)
                    results[k].append((ep.collided, ep.success, ep.safe_fraction,
                                       ep.min_clearance < 0))
            for k, v in results.items():
                a = np.array(v, dtype=float)
                print(f"{robot_name:8s} {setting:6s} {k:7s} safe episodes "
                      f"{100 * (1 - a[:, 0].mean()):5.1f} %  goal {100 * a[:, 1].mean():5.1f} %"
                      f"  per-state {100 * a[:, 2].mean():5.1f} %  box hits {int(a[:, 3].sum())}"
                      f" / {len(a)}", flush=True)


if __name__ == "__main__":
    main()
