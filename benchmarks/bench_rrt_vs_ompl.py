"""Benchmark: our RRT with the straight-line steer against OMPL's RRT, same problems, same run.

Both planners get the same problems, the same validity function (joint limits + exact coal
collision test, scene and self, no margin), the same range, goal bias, goal tolerance, motion
check resolution and time limit:

* ours: ``plan_rrt`` with ``StraightLineSteer(range=R)`` and a discrete ``MotionValidator``
  (states every ``r`` rad, end state first, then in order), ``goal_margin=0`` so that the goal
  test is OMPL's ``GoalState`` with a threshold (ours still makes one extra collision test per
  node inside the goal radius; it is counted in ``collision_checks``), ``max_explored`` large
  so that only the time limit stops a failing run;
* OMPL: ``og.RRT`` on a ``RealVectorStateSpace(7)`` with the joint limits as bounds, a Python
  validity callback, ``setStateValidityCheckingResolution(r / maximum extent)`` (so its
  ``DiscreteMotionValidator`` checks every ``r`` rad too: end state first, then by bisection),
  ``setRange(R)``, ``setGoalBias(g)``, ``setStartAndGoalStates(s, g, tol)``, ``solve(T)``.
  The validity calls are counted in the callback.

Two diagnostic variants run in the same loop (``--no-variants`` skips them):

* ``ours_bisect``: our RRT with OMPL's check order inside an edge (end state, then bisection);
  same states and verdicts, so the same trees, but fewer checks before a colliding edge fails;
* ``ompl_collision_only``: OMPL with a callback that tests collision only, the per-state work
  our validator does (our steer tests the joint limits once per edge; OMPL's states lie inside
  the bounds by construction), so the answers and the trees are OMPL's, only the cost differs.

Each trial (problem, seed) runs every planner, the one going first turning from trial to
trial, so that the machine's load spreads over all of them; all ratios come from the same run.
Every path a planner reports as a success is re-checked densely (``dense_recheck``, 0.005 rad),
outside the timing. The raw cost of one validity call is timed from Python five ways (the
function on a NumPy vector, the OMPL callback on an OMPL state, ``si.isValid`` which goes
Python -> C++ -> Python, ``si.isValid`` with a callback that only reads the state, and with the
collision-only callback), so a reader can see how much of OMPL's time is the Python callback.

Problems: the shipped hard Panda set (``shipped_problem_set("panda", "hard")``) when it is
there, else ``/tmp/pp_panda_hard.npz``; the first ``--problems`` (100) of it.

Run: ``.venv/bin/python benchmarks/bench_rrt_vs_ompl.py`` (options: ``--time-limit`` (5 s),
``--problems`` (100), ``--seeds`` (1), ``--goal-bias`` (0.05, OMPL's default)). Writes
``benchmarks/results/rrt_vs_ompl.csv`` (one row per planner per trial) and prints a Markdown
summary. The git revision recorded is that of the tree the benchmark sits in, "+dirty" when its
planning, geometry or robot code has uncommitted changes; when ``cbfinc`` is imported from
elsewhere (``PYTHONPATH`` pointing at an exported revision), that place is recorded too.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import platform
import subprocess
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

import cbfinc
from cbfinc.geometry import CollisionWorld, MotionCheckSettings, MotionValidator, dense_recheck
from cbfinc.planning import RrtSettings, StraightLineSteer, default_range, plan_rrt
from cbfinc.planning.problem import load_problem_set, shipped_problem_set, shipped_problem_set_path
from cbfinc.robots import load_robot

ROOT = Path(__file__).resolve().parents[1]
CSV_PATH = ROOT / "benchmarks" / "results" / "rrt_vs_ompl.csv"
FALLBACK_SET = Path("/tmp/pp_panda_hard.npz")
SEED = 20240611
RESOLUTION = 0.03  # rad, joint-space spacing of the discrete motion check (both planners)
GOAL_TOLERANCE = 0.2  # rad
DENSE_STEP = 0.005  # rad
FIELDS = ["problem_id", "planner", "seed", "order", "success", "time_s", "collision_checks",
          "tree_size", "path_length", "dense_valid", "git_rev", "load1"]


def git_revision() -> str:
    src = Path(cbfinc.__file__).resolve().parents[1]
    if src != ROOT / "src":
        name = src.parent.name  # an export made with: git archive REV src | tar -x -C cbfinc_REV
        return f"{name[7:]} (exported)" if name.startswith("cbfinc_") else f"cbfinc from {src}"
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "src/cbfinc/planning", "src/cbfinc/geometry",
             "src/cbfinc/robots"],
            cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def load1() -> float:
    return os.getloadavg()[0]


def load_problems():
    if shipped_problem_set_path("panda", "hard").is_file():
        return (shipped_problem_set("panda", "hard"),
                "shipped src/cbfinc/data/problems/panda_hard.npz")
    return load_problem_set(FALLBACK_SET), str(FALLBACK_SET)


def path_length(states: np.ndarray) -> float:
    if len(states) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(states, axis=0), axis=1)))


# ------------------------------------------------------------------------------------ planners
def run_ours(robot, world, problem, seed, args, validator_cls=MotionValidator):
    rng = np.random.default_rng([seed, problem.seed])
    t0 = time.perf_counter()
    validator = validator_cls(world, MotionCheckSettings(check="discrete",
                                                         resolution=args.resolution))
    steer = StraightLineSteer(range=args.range)
    settings = RrtSettings(goal_bias=args.goal_bias, max_explored=10**9,
                           goal_tolerance=args.goal_tolerance, goal_margin=0.0,
                           time_limit=args.time_limit, goal_criterion="region")
    res = plan_rrt(robot, validator, problem.start, problem.goal, steer, settings, rng)
    wall = time.perf_counter() - t0
    states = times = None
    if res.success:
        states, times = res.path.states, res.path.times
    return dict(success=res.success, time_s=wall, collision_checks=res.collision_checks,
                tree_size=res.tree_size, states=states, times=times)


class OmplOrderMotionValidator(MotionValidator):
    """Our discrete validator with OMPL's check order (benchmark-only variant).

    Same states, every ``resolution`` rad with the end state first, but the inner states are
    visited by bisection (middle first, breadth first), as ``ompl::base::DiscreteMotionValidator::
    checkMotion(s1, s2)`` does, instead of from the start. A valid segment costs the same checks;
    an invalid one is usually found sooner. Overrides a private method of MotionValidator.
    """

    def _segment_discrete(self, q0, q1, t0, t1) -> bool:
        dq = q1 - q0
        n = max(1, math.ceil(float(np.linalg.norm(dq)) / self.settings.resolution))
        if not self.state_valid(q1, t1):
            return False
        todo = deque([(1, n - 1)] if n >= 2 else [])
        while todo:
            a, b = todo.popleft()
            mid = (a + b) // 2
            s = mid / n
            if not self.state_valid(q0 + s * dq, t0 + s * (t1 - t0)):
                return False
            if a < mid:
                todo.append((a, mid - 1))
            if b > mid:
                todo.append((mid + 1, b))
        return True


def run_ours_bisect(robot, world, problem, seed, args):
    return run_ours(robot, world, problem, seed, args, validator_cls=OmplOrderMotionValidator)


def run_ompl_collision_only(robot, world, problem, seed, args):
    return run_ompl(robot, world, problem, seed, args, limits=False)


def make_checker(robot, world, limits: bool = True):
    """The validity function, and its OMPL callback (with a call counter).

    ``limits=True``: ``within_limits(q) and not in_collision(q)``, the validity function of the
    comparison. ``limits=False``: ``not in_collision(q)`` only, the per-state work our validator
    does (our steer tests the limits once per edge; every state OMPL's RRT checks lies in the
    bounds by construction, so the answers are the same and only the cost differs).
    """
    n = robot.n_dof

    if limits:
        def valid(q: np.ndarray) -> bool:
            return robot.within_limits(q) and not world.in_collision(q)
    else:
        def valid(q: np.ndarray) -> bool:
            return not world.in_collision(q)

    counter = [0]

    def callback(state) -> bool:
        counter[0] += 1
        return valid(np.array([state[i] for i in range(n)]))

    return valid, callback, counter


def build_ompl_space(robot):
    n = robot.n_dof
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(robot.lower[i]))
        bounds.setHigh(i, float(robot.upper[i]))
    space.setBounds(bounds)
    return space


def run_ompl(robot, world, problem, seed, args, limits=True):
    n = robot.n_dof
    _, callback, counter = make_checker(robot, world, limits)
    t0 = time.perf_counter()
    # seed before anything that owns an RNG is built (the space's sampler, the planner's RNG).
    # OMPL logs an error when seeds were already generated in this process but reseeds anyway.
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int((seed * 1_000_003 + problem.seed) % (2**31 - 1)) + 1)
    ou.setLogLevel(level)
    space = build_ompl_space(robot)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(callback)
    si.setStateValidityCheckingResolution(args.resolution / si.getMaximumExtent())
    si.setup()
    pdef = ob.ProblemDefinition(si)
    s = si.allocState()
    s[0:n] = [float(v) for v in problem.start]
    g = si.allocState()
    g[0:n] = [float(v) for v in problem.goal]
    pdef.setStartAndGoalStates(s, g, args.goal_tolerance)
    planner = og.RRT(si)
    planner.setRange(args.range)
    planner.setGoalBias(args.goal_bias)
    planner.setProblemDefinition(pdef)
    planner.setup()
    planner.solve(args.time_limit)
    wall = time.perf_counter() - t0
    pd = ob.PlannerData(si)
    planner.getPlannerData(pd)
    success = bool(pdef.hasExactSolution())
    states = None
    if success:
        sol = pdef.getSolutionPath()
        states = np.array([[sol.getState(k)[i] for i in range(n)]
                           for k in range(sol.getStateCount())])
    return dict(success=success, time_s=wall, collision_checks=counter[0],
                tree_size=int(pd.numVertices()), states=states, times=None)


# ------------------------------------------------------------------------------ checker timing
def time_checker(robot, problems, per_problem=400, seed=SEED):
    """Median / mean µs of one validity call, five ways, on the same uniform configurations.

    Each way makes its own pass over a problem's configurations (so that none of them gets the
    previous call's warm start on the same configuration), and the order of the passes turns
    from problem to problem.
    """
    rng = np.random.default_rng(seed)
    n = robot.n_dof
    names = ["valid(q) [NumPy q]", "OMPL callback(state) [from Python]",
             "si.isValid(state) [Python->C++->Python]",
             "si.isValid(state), callback that only reads the state (no collision test)",
             "si.isValid(state), collision-only callback (no limit test)"]
    out = {k: [] for k in names}
    for j, problem in enumerate(problems):
        world = CollisionWorld(robot, problem.scene)
        valid, callback, _ = make_checker(robot, world)
        si = ob.SpaceInformation(build_ompl_space(robot))
        si.setStateValidityChecker(callback)
        si.setup()
        si_read = ob.SpaceInformation(build_ompl_space(robot))

        def read_only(state) -> bool:
            return np.array([state[i] for i in range(n)]) is not None

        si_read.setStateValidityChecker(read_only)
        si_read.setup()
        si_coll = ob.SpaceInformation(build_ompl_space(robot))
        si_coll.setStateValidityChecker(make_checker(robot, world, limits=False)[1])
        si_coll.setup()
        qs = rng.uniform(robot.lower, robot.upper, size=(per_problem, n))
        states = []
        for q in qs:
            st = si.allocState()
            st[0:n] = [float(v) for v in q]
            states.append(st)
        ways = [(names[0], valid, list(qs)), (names[1], callback, states),
                (names[2], si.isValid, states), (names[3], si_read.isValid, states),
                (names[4], si_coll.isValid, states)]
        for name, fn, inputs in ways[j % 5:] + ways[: j % 5]:
            for x in inputs[:20]:  # warm-up (the first calls may compile kernels)
                fn(x)
            times = out[name]
            for x in inputs:
                a = time.perf_counter_ns()
                fn(x)
                times.append((time.perf_counter_ns() - a) / 1e3)
    return {k: (float(np.median(v)), float(np.mean(v)), len(v)) for k, v in out.items()}


# ------------------------------------------------------------------------------------ summary
def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


def summarize(rows, planners):
    """Per-planner statistics, and each planner's ratios to OMPL over the same trials."""
    key = {p: {(r["problem_id"], r["seed"]): r for r in rows if r["planner"] == p}
           for p in planners}
    stats = {}
    for p in planners:
        rs = list(key[p].values())
        t = np.array([r["time_s"] for r in rs])
        c = np.array([r["collision_checks"] for r in rs], dtype=float)
        nodes = np.array([r["tree_size"] for r in rs], dtype=float)
        stats[p] = dict(
            n=len(rs), solved=sum(r["success"] for r in rs),
            mean_t=float(t.mean()), median_t=float(np.median(t)),
            mean_c=float(c.mean()), median_c=float(np.median(c)),
            median_nodes=float(np.median(nodes)), checks_per_node=float(c.sum() / nodes.sum()),
            us_per_check=1e6 * float(t.sum() / c.sum()),
            dense_ok=sum(1 for r in rs if r["success"] and r["dense_valid"]),
        )
    ratios = {}
    rng = np.random.default_rng(SEED)
    refs = [r for r in planners if r.startswith("ompl")]
    for p, r_name in [(p, r) for r in refs for p in planners if not p.startswith("ompl")]:
        ref = key[r_name]
        keys = sorted(k for k in key[p] if k in ref)
        both = [k for k in keys if key[p][k]["success"] and ref[k]["success"]]

        def col(d, ks, field):
            return np.array([float(d[k][field]) for k in ks])

        t_p, t_m = col(key[p], keys, "time_s"), col(ref, keys, "time_s")
        idx = rng.integers(0, len(keys), size=(10_000, len(keys)))
        boot = t_p[idx].mean(axis=1) / t_m[idx].mean(axis=1)
        c_p, c_m = col(key[p], keys, "collision_checks"), col(ref, keys, "collision_checks")
        n_p, n_m = col(key[p], keys, "tree_size"), col(ref, keys, "tree_size")
        s_p = np.array([key[p][k]["success"] for k in keys])
        s_m = np.array([ref[k]["success"] for k in keys])
        tb_p, tb_m = col(key[p], both, "time_s"), col(ref, both, "time_s")
        lb_p, lb_m = col(key[p], both, "path_length"), col(ref, both, "path_length")
        ratios[(p, r_name)] = dict(
            n=len(keys), n_both=len(both),
            mean_t=t_p.mean() / t_m.mean(),
            mean_t_ci=(float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))),
            median_t=float(np.median(t_p) / np.median(t_m)),
            mean_t_both=(tb_p.mean(), tb_m.mean(), tb_p.mean() / tb_m.mean()),
            per_check=stats[p]["us_per_check"] / stats[r_name]["us_per_check"],
            checks=c_p.mean() / c_m.mean(),
            checks_geo=float(np.exp(np.mean(np.log(c_p / c_m)))),
            nodes_geo=float(np.exp(np.mean(np.log(n_p / n_m)))),
            per_node=stats[p]["checks_per_node"] / stats[r_name]["checks_per_node"],
            length_both=(lb_p.mean(), lb_m.mean()),
            only_p=int(np.sum(s_p & ~s_m)), only_m=int(np.sum(s_m & ~s_p)),
        )
    return stats, ratios


NAMES = {"ours": "ours (plan_rrt + StraightLineSteer)", "ompl": "OMPL og.RRT",
         "ours_bisect": "ours, OMPL's check order (variant)",
         "ompl_collision_only": "OMPL og.RRT, collision-only callback (variant)"}
SHORT = {"ours": "ours", "ompl": "OMPL", "ours_bisect": "ours-bisect",
         "ompl_collision_only": "OMPL-coll"}


def markdown(stats, ratios, checker, meta) -> str:
    n = stats["ompl"]["n"]
    lines = [
        f"Problems: {meta['source']} ({meta['n_problems']} problems x {meta['seeds']} "
        f"seed(s) = {n} trials per planner); T = {meta['T']:g} s; range R = {meta['R']:.4f} "
        f"rad; goal bias {meta['goal_bias']:g}; resolution {meta['r']:g} rad (OMPL: fraction "
        f"{meta['frac']:.6f} of the maximum extent {meta['extent']:.4f} rad); goal tolerance "
        f"{meta['tol']:g} rad.",
        "",
        "| planner | solved | success (95% CI) | mean time / problem [s] | median time / "
        "problem [s] | mean checks / problem | median checks / problem | median tree nodes | "
        "checks / tree node | µs / check | dense re-check passed |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for p, s in stats.items():
        lo, hi = wilson(s["solved"], s["n"])
        lines.append(
            f"| {NAMES[p]} | {s['solved']}/{s['n']} | {s['solved'] / s['n']:.0%} "
            f"({lo:.0%}-{hi:.0%}) | {s['mean_t']:.3f} | {s['median_t']:.3f} | "
            f"{s['mean_c']:.0f} | {s['median_c']:.0f} | {s['median_nodes']:.1f} | "
            f"{s['checks_per_node']:.1f} | {s['us_per_check']:.1f} | "
            f"{s['dense_ok']}/{s['solved']} |")
    lines += ["", "| ratio | " + " | ".join(f"{SHORT[p]} / {SHORT[r]}" for p, r in ratios)
              + " |",
              "|---|" + "---:|" * len(ratios)]

    def row(label, fmt):
        lines.append(f"| {label} | " + " | ".join(fmt(r) for r in ratios.values()) + " |")

    row("**mean time per problem** (paired bootstrap 95% CI)",
        lambda r: f"**{r['mean_t']:.3f}** ({r['mean_t_ci'][0]:.2f}-{r['mean_t_ci'][1]:.2f})")
    row("median time per problem", lambda r: f"{r['median_t']:.3f}")
    row("**mean time per solved problem** (trials both solved: s, s)",
        lambda r: f"**{r['mean_t_both'][2]:.3f}** ({r['n_both']} trials: "
                  f"{r['mean_t_both'][0]:.3f}, {r['mean_t_both'][1]:.3f})")
    row("**time per collision check**", lambda r: f"**{r['per_check']:.3f}**")
    row("mean collision checks per problem", lambda r: f"{r['checks']:.3f}")
    row("collision checks per problem, geometric mean of per-trial ratios",
        lambda r: f"{r['checks_geo']:.3f}")
    row("tree nodes per problem, geometric mean of per-trial ratios",
        lambda r: f"{r['nodes_geo']:.3f}")
    row("collision checks per tree node", lambda r: f"{r['per_node']:.3f}")
    row("trials solved by the numerator only / by the denominator only",
        lambda r: f"{r['only_p']} / {r['only_m']}")
    row("mean path length, trials both solved [rad] (numerator, denominator)",
        lambda r: f"{r['length_both'][0]:.2f}, {r['length_both'][1]:.2f}")
    lines += ["", "| one validity call, timed from Python | median µs | mean µs | n |",
              "|---|---:|---:|---:|"]
    for k, (med, mean, cnt) in checker.items():
        lines.append(f"| {k} | {med:.1f} | {mean:.1f} | {cnt} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time-limit", type=float, default=5.0, help="T per planner per trial [s]")
    ap.add_argument("--problems", type=int, default=100, help="first N problems (0: all)")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per problem")
    ap.add_argument("--goal-bias", type=float, default=0.05, help="0.05: OMPL's default")
    ap.add_argument("--resolution", type=float, default=RESOLUTION)
    ap.add_argument("--goal-tolerance", type=float, default=GOAL_TOLERANCE)
    ap.add_argument("--no-variants", action="store_true",
                    help="skip the two diagnostic variants (ours with OMPL's check order, "
                         "OMPL with a collision-only callback)")
    ap.add_argument("--csv", type=Path, default=CSV_PATH)
    args = ap.parse_args(argv)

    ou.setLogLevel(ou.LOG_WARN)
    robot = load_robot("panda")
    args.range = default_range(robot)
    ps, source = load_problems()
    problems = list(ps)[: args.problems] if args.problems else list(ps)
    extent = float(np.linalg.norm(robot.upper - robot.lower))
    rev = git_revision()
    meta = dict(source=f"{source}, first {len(problems)} of {len(ps)}",
                n_problems=len(problems), seeds=args.seeds, T=args.time_limit,
                R=args.range, goal_bias=args.goal_bias, r=args.resolution,
                frac=args.resolution / extent, extent=extent, tol=args.goal_tolerance)
    planners = [("ours", run_ours), ("ompl", run_ompl)]
    if not args.no_variants:
        planners += [("ours_bisect", run_ours_bisect),
                     ("ompl_collision_only", run_ompl_collision_only)]
    print(f"# git {rev}; Python {platform.python_version()}; {os.cpu_count()} CPUs; "
          f"worst case {len(planners) * len(problems) * args.seeds * args.time_limit:.0f} s "
          "of planning", file=sys.stderr)
    load_start = os.getloadavg()
    t_run = time.perf_counter()

    # sanity: OMPL's maximum extent is the joint box's diagonal, so both check every r rad
    si = ob.SpaceInformation(build_ompl_space(robot))
    assert abs(si.getMaximumExtent() - extent) < 1e-9, (si.getMaximumExtent(), extent)

    checker = time_checker(robot, problems[:6])

    rows = []
    args.csv.parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        trial = 0
        for seed in range(args.seeds):
            for problem in problems:
                world = CollisionWorld(robot, problem.scene)
                k0 = trial % len(planners)  # who goes first turns from trial to trial
                for k, (name, fn) in enumerate(planners[k0:] + planners[:k0]):
                    res = fn(robot, world, problem, SEED + seed, args)
                    dense = ""
                    length = math.nan
                    if res["success"]:
                        length = path_length(res["states"])
                        dense = bool(dense_recheck(world, res["states"], res["times"],
                                                   step=DENSE_STEP))
                    row = dict(problem_id=problem.problem_id, planner=name, seed=SEED + seed,
                               order=k, success=bool(res["success"]),
                               time_s=round(res["time_s"], 6),
                               collision_checks=res["collision_checks"],
                               tree_size=res["tree_size"], path_length=round(length, 6),
                               dense_valid=dense, git_rev=rev, load1=round(load1(), 2))
                    w.writerow(row)
                    rows.append(row)
                f.flush()
                print(f"{trial:3d} {problem.problem_id}: " + "  ".join(
                    f"{r['planner']} {'ok ' if r['success'] else 'FAIL'} {r['time_s']:.2f}s "
                    f"{r['collision_checks']} checks" for r in rows[-len(planners):]),
                    file=sys.stderr)
                trial += 1

    load_end = os.getloadavg()
    stats, ratios = summarize(rows, [p for p, _ in planners])
    print(markdown(stats, ratios, checker, meta))
    print()
    cut = [f"{r['planner']} {r['problem_id']} seed {r['seed']}" for r in rows
           if r["success"] and r["dense_valid"] is False]
    print(f"Paths failing the dense re-check ({DENSE_STEP} rad): {len(cut)}"
          + (f" ({'; '.join(cut)})" if cut else "") + ".")
    print(f"Load average (1/5/15 min): start {'/'.join(f'{x:.2f}' for x in load_start)}, "
          f"end {'/'.join(f'{x:.2f}' for x in load_end)}; mean of the per-row 1-min values "
          f"{np.mean([r['load1'] for r in rows]):.2f}; {os.cpu_count()} CPUs. Run took "
          f"{time.perf_counter() - t_run:.0f} s. Revision: {rev}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
