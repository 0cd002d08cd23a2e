"""Why the exact velocity term does not help sCBF-INC: what the filter does before a collision.

Run: PYTHONPATH=src python benchmarks/diagnose_velocity_term.py [--problems 0:30]
     [--dir runs/controller_tune2] [--robots magician,panda] [--variants scbf,scbf-vel]

On the moving scenes of a controller *tuning* set (``cbfinc problems controller --seed 2``),
sCBF-INC without (``scbf``) and with (``scbf-vel``) the exact term ∂h/∂d·ḋ is rolled out from
each problem's own start (the bench's episode, 600 control steps). Every control step logs
h, the filter's command u, the clearance d, its gradient ∂d/∂q, the closest box's approach
rate ḋ_box = −n·v and ∂h/∂d. For each episode that hits a box, over the last second (30
control steps) before its first unsafe state it prints:

- ``h>=0``: share of steps where the barrier already flags the state (h >= 0);
- ``via d``: median share of the filter's push on h, dh/dq·u = ∂h/∂q·u + ∂h/∂d·(∂d/∂q·u),
  that goes through the clearance (the rest moves h through its direct q-dependence, which
  changes no distance);
- ``arm ḋ`` / ``box ḋ``: mean rate at which the arm's command and the box change d [mm/s];
- ``pred/real``: the predicted change of h over the control period, (dh/dq·u + L_f h)·Δt,
  against the realised h_{k+1} − h_k (sums over the window);
- ``switches``: changes of the closest obstacle in the window;
and then counts of the first unsafe states by kind (self-collision, floor, a box).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cbfinc.experiments.controller_episode import EpisodeProtocol, run_episode, trial_controller
from cbfinc.experiments.controller_problems import load_shipped_controller_problems
from cbfinc.experiments.controller_variants import get_variant
from cbfinc.geometry.world import CollisionWorld
from cbfinc.robots import load_robot

WINDOW = 30  # control steps before the first unsafe state (1 s)


def _episode(robot, problem, variant_name: str, protocol: EpisodeProtocol):
    """(episode, per-step log, world) of one roll-out with the filter's calls logged."""
    variant = get_variant(variant_name)
    world = CollisionWorld(robot, problem.scene_at("moving"))
    controller, observation = trial_controller(variant.method, robot, world,
                                               filter_tweak=variant.filter_tweak)
    sf = controller.filter
    model = sf.barrier.model
    n = robot.n_dof
    e0, zeros = np.eye(n)[0], np.zeros(n)
    log: list[dict] = []
    call = sf.filter

    def logged(q, u_nom, obs, t):
        u, rec = call(q, u_nom, obs, t)
        c = world.clearance(q, t)
        _, g = model.value_and_grad(q, c.distance, c.grad_q)
        dh_dd = model.value_and_grad(q, c.distance, e0)[1][0] \
            - model.value_and_grad(q, c.distance, zeros)[1][0]
        box = -1 if c.obstacle < 0 or c.is_self else c.obstacle
        d_box = 0.0 if box < 0 else -float(c.normal @ world.scene.obstacles[box].velocity)
        log.append(dict(q=np.array(q), u=u.copy(), t=t, h=rec.h, lie_f=rec.lie_f, push=float(g @ u),
                        push_d=dh_dd * float(c.grad_q @ u), arm=float(c.grad_q @ u),
                        box_rate=d_box, obstacle=c.obstacle))
        return u, rec

    sf.filter = logged
    ep = run_episode(world, controller, observation, problem.start, problem.goal, protocol)
    return ep, log, world


def _window_stats(log: list[dict], first_sim: int, substeps: int) -> dict[str, float]:
    last = min((first_sim - 1) // substeps, len(log) - 1)
    win = log[max(0, last - WINDOW + 1): last + 1]
    h = np.array([r["h"] for r in win])
    push = np.array([r["push"] for r in win])
    push_d = np.array([r["push_d"] for r in win])
    down = push < 0
    share = float(np.median(push_d[down] / push[down])) if down.any() else float("nan")
    pred = sum((r["push"] + r["lie_f"]) / 30.0 for r in win[:-1])
    real = float(h[-1] - h[0])
    obst = [r["obstacle"] for r in win]
    return {"h>=0": float(np.mean(h >= 0)), "via d": share,
            "arm": 1e3 * float(np.mean([r["arm"] for r in win])),
            "box": 1e3 * float(np.mean([r["box_rate"] for r in win])),
            "pred": pred, "real": real,
            "switches": float(sum(a != b for a, b in zip(obst, obst[1:], strict=False)))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", default="0:30", help="first:last (exclusive) indices")
    ap.add_argument("--dir", default="runs/controller_tune2")
    ap.add_argument("--robots", default="magician,panda")
    ap.add_argument("--variants", default="scbf,scbf-vel")
    args = ap.parse_args()
    lo, hi = (int(x) for x in args.problems.split(":"))
    protocol = EpisodeProtocol()
    substeps = protocol.sim.substeps
    for robot_name in args.robots.split(","):
        robot = load_robot(robot_name)
        ps = load_shipped_controller_problems(robot_name, Path(args.dir))
        for variant in args.variants.split(","):
            kinds = {"self": 0, "floor": 0, "box": 0}
            rows = []
            for i in range(lo, hi):
                ep, log, world = _episode(robot, ps.problems[i], variant, protocol)
                if not ep.collided:
                    continue
                k = ep.first_collision_step
                q, t = _state_at(log, k, robot, protocol)
                if world.in_self_collision(q):
                    kinds["self"] += 1
                    continue
                if world.clearance(q, t).obstacle < 0:
                    kinds["floor"] += 1
                    continue
                kinds["box"] += 1
                rows.append((i, _window_stats(log, k, substeps)))
            print(f"\n{robot_name} {variant}: first unsafe states {kinds}")
            print("problem  h>=0  via d  arm ḋ mm/s  box ḋ mm/s  pred Δh  real Δh  switches")
            for i, s in rows:
                print(f"{i:7d}  {s['h>=0']:4.2f}  {s['via d']:5.2f}  {s['arm']:+10.1f}  "
                      f"{s['box']:+10.1f}  {s['pred']:+7.3f}  {s['real']:+7.3f}  "
                      f"{s['switches']:8.0f}")
            if rows:
                keys = ("h>=0", "via d", "arm", "box", "pred", "real", "switches")
                med = {key: float(np.nanmedian([s[key] for _, s in rows])) for key in keys}
                print("median   " + "  ".join(f"{key} {v:+.3f}" for key, v in med.items()))


def _state_at(log: list[dict], sim_step: int, robot, protocol: EpisodeProtocol
              ) -> tuple[np.ndarray, float]:
    """The state (q, t) of sim step ``sim_step``, re-rolled from the logged commands (q̇ = u
    held over each control period, the joint stops clipping, as the episode)."""
    from cbfinc.control.rollout import ZohRollout

    sim = protocol.sim
    substeps = sim.substeps
    steps = (sim_step + substeps - 1) // substeps
    rollout = ZohRollout(log[0]["q"], sim, steps * substeps,
                         limits=(robot.lower, robot.upper), at_limit="clip")
    for r in log[:steps]:
        rollout.hold(r["u"])
    return rollout.states[sim_step], float(rollout.times[sim_step])


if __name__ == "__main__":
    main()
