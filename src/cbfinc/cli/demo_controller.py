"""``cbfinc demo --controller``: the safety filter at work among moving boxes, as a replay.

No planner: the nominal LQR drives the arm from a start straight toward a goal while the boxes
move, once alone and once through :class:`cbfinc.SafetyFilter` (the shipped state barrier).
The problem is one of a controller *tuning* set (``ControllerProblemSettings(base_seed=1)``;
the shipped Fig. 6 test set is ``base_seed=0``), chosen per robot among the first 40 as one
where the bare LQR runs into a moving box and the filtered one does not (a showcase: on most
problems the two differ less, see docs/results.md). Written into the output folder:
``replay.html`` (the filtered run, with h and |u − u_nom| per frame), ``lqr_replay.html`` (the
bare LQR) and ``summary.json``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

#: Demo horizon [control steps] (10 s at 30 Hz) and goal tolerance [rad] (the bench's).
HORIZON, GOAL_TOLERANCE = 300, 0.2


def roll_out(robot, world, scene, start, goal, safety_filter=None) -> dict[str, Any]:
    """The LQR toward ``goal`` at 30 Hz, through ``safety_filter`` when given: frames of the
    states, times, clearance, h and correction (nan without a filter), and the episode's
    numbers (reached, collided: a scene distance below 0 at a frame, min clearance)."""
    from cbfinc.control import LqrController

    lqr = LqrController(robot.u_max)
    dt = 1.0 / 30.0
    q, t = np.array(start, dtype=float), 0.0
    states, times = [q.copy()], [0.0]
    clearance, h, corr = [world.distance(q, 0.0)], [math.nan], [math.nan]
    active = steps = 0
    while steps < HORIZON and float(np.linalg.norm(q - goal)) > GOAL_TOLERANCE:
        u = lqr.command(q, goal)
        if safety_filter is not None:
            u, rec = safety_filter.filter(q, u, scene, t)
            active += rec.active
        q = np.clip(q + dt * u, robot.lower, robot.upper)
        t += dt
        steps += 1
        states.append(q.copy())
        times.append(t)
        clearance.append(world.distance(q, t))
        h.append(rec.h if safety_filter is not None else math.nan)
        corr.append(rec.correction if safety_filter is not None else math.nan)
    c = np.array(clearance)
    return {"states": np.array(states), "times": np.array(times), "clearance": c,
            "h": np.array(h), "correction": np.array(corr),
            "numbers": {"reached": bool(np.linalg.norm(q - goal) <= GOAL_TOLERANCE),
                        "collided": bool(np.any(c < 0.0)), "steps": steps,
                        "min_clearance_m": round(float(c.min()), 4),
                        "active_fraction": round(active / steps, 3) if steps else 0.0}}


def run_demo_controller(args: argparse.Namespace, out: Path) -> int:
    """The body of ``cbfinc demo --controller`` once ``out`` is locked."""
    import cbfinc
    from cbfinc import files
    from cbfinc.experiments.controller_problems import ControllerProblemSettings, draw_problem
    from cbfinc.geometry import CollisionWorld
    from cbfinc.robots import load_robot
    from cbfinc.robots.robot_profile import profile_of
    from cbfinc.view.recording import Recording
    from cbfinc.view.replay import write_replay

    robot = load_robot(args.robot)
    # the tuning-set problem the demo shows (index into base seed 1's set): the profile's
    profile = profile_of(robot)
    index = 0 if profile is None else profile.demo_problem
    problem = draw_problem(robot, ControllerProblemSettings(robot.name, base_seed=1), index)
    scene = problem.scene_at("moving")
    world = CollisionWorld(robot, scene)
    sf = cbfinc.SafetyFilter(robot, "state")
    summary: dict[str, Any] = {"robot": robot.name, "problem": f"tuning (base seed 1) #{index}",
                               "barrier": "state", "alpha": sf.settings.alpha}
    with files.replaced_folder(out) as tmp:
        for name, page, filt in (("lqr", "lqr_replay.html", None),
                                 ("filtered", "replay.html", sf)):
            run = roll_out(robot, world, scene, problem.start, problem.goal, filt)
            summary[name] = run["numbers"]
            label = "LQR through the safety filter" if filt else "LQR alone"
            rec = Recording(robot=robot.name, title=f"{robot.name}, moving boxes: {label}",
                            times=run["times"], states=run["states"],
                            clearance=run["clearance"], h=run["h"],
                            correction=run["correction"],
                            tree_states=np.zeros((0, robot.n_dof)),
                            tree_parent=np.zeros(0, dtype=np.int64), goal=problem.goal)
            write_replay(tmp / page, robot, scene, rec)
            n = run["numbers"]
            print(f"{label:32s} {'collided' if n['collided'] else 'safe':8s} "
                  f"{'reached' if n['reached'] else 'not reached':11s} min clearance "
                  f"{n['min_clearance_m'] * 100:5.1f} cm, {n['steps']} steps")
        files.write_json(tmp / "summary.json", summary, name="summary")
    print(f"outputs in {out}/ (replay.html: the filter; lqr_replay.html: the LQR alone)")
    return 0
