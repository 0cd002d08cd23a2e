"""Start-up benchmark: wall time of ``cbfinc plan`` on a problem it solves in ~0.02 s.

The command ``cbfinc plan --robot panda --problem easy:0 --planner rrt-line`` is run as a fresh
process (``python -m cbfinc.cli ...``, so the console script's own start-up is included) ``-n``
times after one untimed warm-up run (warm disk cache: numba's kernel cache, the mesh cache, the
OS file cache). Two times are taken per run: until the answer line (the first line on stdout)
is printed, and until the process exits (all files written: trajectory, replay.html, figures);
and the process's CPU time (user + system) until the answer (``/proc/<pid>/stat`` read when the
line arrives) and in all (``getrusage``), which a loaded machine inflates far less than the
wall times.

Compared: the code at git revision ``--baseline`` (extracted with ``git archive`` into a
temporary folder) and the working tree, both with the same interpreter; the working tree also
with ``--no-figures --no-replay``. A second part times the stages inside one process of the
working tree (imports, robot, problem, collision world with numba's cached kernels, plan,
post-processing, clearance, replay, figures), once with the NumPy geometry kernels
(``CBFINC_KERNELS=numpy``, what ``cbfinc plan --planner rrt-line`` selects) and once with
numba's, and reports whether torch, matplotlib and numpy.ma were imported before the answer
(and matplotlib at the end).

The runs of the variants are interleaved (one of each, then again), so that a change of the
shared machine's load falls on all of them; the load average seen is written with the rows.
Children run with bytecode caching on (``PYTHONDONTWRITEBYTECODE`` removed): the untimed first
run of each tree writes its ``.pyc`` files, as an install has them.

Run: ``.venv/bin/python benchmarks/bench_startup.py [--baseline REV] [-n 5]`` (about a minute
on 2 cores). Writes ``benchmarks/results/startup.csv`` (the runs), ``startup_stages.csv`` (the
stages) and ``docs/figures/startup.png`` and prints Markdown tables. ``--warm-up-ab N``
instead times ``--planner rrt`` (numba's kernels) with the warm-up skipped on the warm cache
and forced (``benchmarks/results/startup_warmup.csv``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = ["plan", "--robot", "panda", "--problem", "easy:0", "--planner", "rrt-line"]

_STAGES = r"""
import json, sys, time
t0 = time.perf_counter()
out = {}
def mark(name):
    global t0
    t = time.perf_counter(); out[name] = t - t0; t0 = t
import cbfinc.cli, cbfinc.methods.planner
mark("imports")
from cbfinc.robots import load_robot
robot = load_robot("panda"); mark("robot")
from cbfinc.planning.problem import shipped_problem
pr = shipped_problem("panda", "easy", 0); mark("problem")
from cbfinc.geometry import CollisionWorld
world = CollisionWorld(robot, pr.scene); mark("world (numba cache)")
from cbfinc.methods.planner import plan
res = plan(robot, world, pr.start, pr.goal, method="rrt-line", seed=0); mark("plan")
import numpy as np
from cbfinc.methods.planner import make_validator
from cbfinc.planning.postprocess import postprocess
post = postprocess(robot, make_validator(world, "certified"), res.path,
                   rng=np.random.default_rng(0))
mark("post-processing (shortcut, timing, dense re-check)")
from cbfinc.view.plan_report import finish_plan
outcome = finish_plan(world, post.trajectory, res.summary(), res); mark("clearance")
out["torch imported before the answer"] = "torch" in sys.modules
out["matplotlib imported before the answer"] = "matplotlib" in sys.modules
out["numpy.ma imported before the answer"] = "numpy.ma" in sys.modules
from pathlib import Path
import tempfile
from cbfinc.view.recording import record_plan
from cbfinc.view.replay import write_replay
d = Path(tempfile.mkdtemp())
rec = record_plan(robot, world, outcome.traj30, title="t", clearance=outcome.clearance,
                  path=res.path, tree=res.tree)
write_replay(d / "replay.html", robot, pr.scene, rec); mark("replay.html")
from cbfinc import files
from cbfinc.view.svg_figures import clearance_svg, path_svg
files.write_text(d / "path.svg", path_svg(robot, pr.scene, outcome.traj30.states))
files.write_text(d / "c.svg", clearance_svg(outcome.traj30.times, {"path": outcome.clearance}))
mark("figures (2 SVG)")
out["matplotlib imported at the end"] = "matplotlib" in sys.modules
print(json.dumps(out))
"""


def _env(src: Path, **extra: str) -> dict[str, str]:
    """The children's environment: ``src`` first on the path, and bytecode caching on (an
    installed package has its ``.pyc`` files; without them every run compiles cbfinc's
    sources again, ~0.1 s), so the untimed first run of each tree writes them."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return {**env, "PYTHONPATH": str(src), **extra}


def _cpu_so_far(pid: int) -> float:
    """CPU seconds (user + system) the running process ``pid`` has used so far, from
    ``/proc/<pid>/stat`` (nan where there is no /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def _run(src: Path, extra: list[str], out_dir: Path) -> tuple[float, float, float, float]:
    """(seconds to the first stdout line, seconds to exit, CPU seconds (user + system) of the
    whole process, CPU seconds until the first line was read) of one ``cbfinc plan``
    process. The CPU times depend far less on the shared machine's load than the wall times
    do (a process waiting for a core spends none)."""
    import resource

    env = _env(src)
    cmd = [sys.executable, "-m", "cbfinc.cli", *COMMAND, "--out-dir", str(out_dir), *extra]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    assert p.stdout is not None
    first = p.stdout.readline()
    t_answer = time.perf_counter() - t0
    cpu_answer = _cpu_so_far(p.pid)  # the child is still writing its files
    rest, err = p.communicate()
    t_exit = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the runs are sequential: this child's
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if p.returncode != 0 or "solved" not in first:
        raise RuntimeError(f"{cmd} failed ({p.returncode}): {first}{rest}{err}")
    return t_answer, t_exit, cpu, cpu_answer


def warm_up_ab(n: int, csv_path: str) -> None:
    """``cbfinc plan --planner rrt`` (numba's kernels, cache warm) with the warm-up skipped
    (its stamp fresh) and forced (the stamp file removed before the run), ``n`` runs each,
    interleaved, in a stamp folder of its own; writes one row per variant to ``csv_path``."""
    import shutil

    stamps = Path(tempfile.mkdtemp(prefix="cbfinc-stamps-"))
    out = stamps / "out"
    env = _env(ROOT / "src", CBFINC_CACHE_DIR=str(stamps))
    cmd = [sys.executable, "-m", "cbfinc.cli", *COMMAND[:-1], "rrt", "--out-dir", str(out)]
    # the meshes of replay.html are cached in the same folder: copied in once, kept
    sys.path.insert(0, str(ROOT / "src"))  # this tree's cbfinc
    from cbfinc.files import cache_dir

    for mesh in cache_dir().glob("meshes-*.npz"):
        shutil.copy(mesh, stamps / mesh.name)

    def one() -> tuple[float, float, float, float]:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                             text=True)
        assert p.stdout is not None
        first = p.stdout.readline()
        t_answer = time.perf_counter() - t0
        rest, err = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f"{cmd} failed ({p.returncode}): {first}{rest}{err}")
        s = json.loads((out / "summary.json").read_text())
        return (t_answer, time.perf_counter() - t0, s["planning_time"],
                s.get("kernel_load_time_s", 0.0))

    one()  # compiles what is missing, writes the stamp
    runs: dict[str, list] = {"warm-up skipped (stamp fresh)": [], "warm-up forced": []}
    loads = []
    for _ in range(n):
        runs["warm-up skipped (stamp fresh)"].append(one())
        (stamps / "numba-warm-up.json").unlink()
        runs["warm-up forced"].append(one())
        loads.append(os.getloadavg()[0])
    rows = []
    for name, r in runs.items():
        med = [statistics.median(x[i] for x in r) for i in range(4)]
        rows.append({"variant": name, "runs": n, "answer_median_s": med[0],
                     "exit_median_s": med[1], "planning_time_median_s": med[2],
                     "kernel_load_median_s": med[3], "load_min": min(loads),
                     "load_max": max(loads)})
        print(f"{name}: answer {med[0]:.2f} s, exit {med[1]:.2f} s, planning {med[2]:.2f} s "
              f"(of which loading {med[3]:.2f} s)", file=sys.stderr)
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"load average {min(loads):.1f}-{max(loads):.1f}", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", default=None, help="git revision to compare (e.g. main)")
    ap.add_argument("-n", type=int, default=5, help="timed runs per variant")
    ap.add_argument("--csv", default=str(ROOT / "benchmarks" / "results" / "startup.csv"))
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "startup.png"))
    ap.add_argument("--warm-up-ab", type=int, default=0, metavar="N",
                    help="instead: N runs each of `--planner rrt` with the warm-up skipped and "
                         "forced (writes benchmarks/results/startup_warmup.csv)")
    args = ap.parse_args()
    if args.warm_up_ab:
        warm_up_ab(args.warm_up_ab, str(ROOT / "benchmarks" / "results" / "startup_warmup.csv"))
        return

    tmp = Path(tempfile.mkdtemp(prefix="cbfinc-startup-"))
    variants: list[tuple[str, Path, list[str]]] = []
    if args.baseline:
        base = tmp / "base"
        base.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline, "src"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        variants.append((f"before ({args.baseline})", base / "src", []))
        variants.append((f"before ({args.baseline}), --no-figures --no-replay", base / "src",
                         ["--no-figures", "--no-replay"]))
    variants.append(("after", ROOT / "src", []))
    variants.append(("after, --no-figures --no-replay", ROOT / "src",
                     ["--no-figures", "--no-replay"]))

    for _, src, extra in variants:
        _run(src, extra, tmp / "out")  # warm-up: disk caches, .pyc files
    # the variants' runs interleaved, so that a change of the machine's load is shared by all
    runs: dict[str, list[tuple[float, ...]]] = {name: [] for name, _, _ in variants}
    loads = []
    for _ in range(args.n):
        for name, src, extra in variants:
            runs[name].append(_run(src, extra, tmp / "out"))
        loads.append(os.getloadavg()[0])
    rows = []
    for name, _, _ in variants:
        ans, ext, cpu, cpu_ans = ([r[i] for r in runs[name]] for i in range(4))
        rows.append({"variant": name, "runs": args.n,
                     "answer_median_s": statistics.median(ans), "answer_max_s": max(ans),
                     "exit_median_s": statistics.median(ext), "exit_max_s": max(ext),
                     "cpu_median_s": statistics.median(cpu),
                     "answer_cpu_median_s": statistics.median(cpu_ans),
                     "load_min": min(loads), "load_max": max(loads)})
        print(f"{name}: answer {statistics.median(ans):.2f} s, exit {statistics.median(ext):.2f} s"
              f", CPU {statistics.median(cpu):.2f} s", file=sys.stderr)
    print(f"load average (1 min) during the runs: {min(loads):.1f}-{max(loads):.1f} on "
          f"{os.cpu_count()} cores", file=sys.stderr)

    stages = {}
    for kernels in ("numpy", "numba"):
        env = _env(ROOT / "src", CBFINC_KERNELS=kernels)
        stages[kernels] = json.loads(subprocess.run(
            [sys.executable, "-c", _STAGES], env=env, check=True, capture_output=True,
            text=True).stdout.strip().splitlines()[-1])

    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    stages_csv = Path(args.csv).with_name(Path(args.csv).stem + "_stages.csv")
    with open(stages_csv, "w", newline="") as f:  # docs/performance.md's stage table
        w = csv.writer(f)
        w.writerow(["stage", "numpy_kernels", "numba_kernels"])
        for k, v in stages["numpy"].items():
            w.writerow([k, v, stages["numba"][k]])

    print(f"`cbfinc {' '.join(COMMAND)}`, {args.n} runs after a warm-up, medians (max), "
          f"load average {min(loads):.1f}-{max(loads):.1f}:\n")
    print("| variant | answer printed [s] | process exit [s] | CPU to the answer [s] | CPU [s] |"
          "\n|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['variant']} | {r['answer_median_s']:.2f} ({r['answer_max_s']:.2f}) | "
              f"{r['exit_median_s']:.2f} ({r['exit_max_s']:.2f}) | "
              f"{r['answer_cpu_median_s']:.2f} | {r['cpu_median_s']:.2f} |")
    print("\nStages in one process (working tree), with the NumPy kernels (what `cbfinc plan "
          "--planner rrt-line` uses) and with numba's:\n\n"
          "| stage | NumPy kernels [s] | numba kernels [s] |\n|---|---:|---:|")
    for k, v in stages["numpy"].items():
        w = stages["numba"][k]
        print(f"| {k} | {v:.3f} | {w:.3f} |" if isinstance(v, float)
              else f"| {k} | {v} | {w} |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 2.6))
    y = range(len(rows))
    ax.barh([i + 0.2 for i in y], [r["exit_median_s"] for r in rows], height=0.4,
            color="tab:gray", label="process exit (all files written)")
    ax.barh([i - 0.2 for i in y], [r["answer_median_s"] for r in rows], height=0.4,
            color="tab:blue", label="answer printed")
    ax.axvline(0.5, color="tab:blue", ls="--", lw=1, label="0.5 s answer target")
    ax.axvline(1.0, color="tab:red", ls="--", lw=1, label="1.0 s exit target")
    ax.set_yticks(list(y), [r["variant"] for r in rows])
    ax.invert_yaxis()
    ax.set_xlabel("wall time [s] (median)")
    ax.set_title(f"cbfinc {' '.join(COMMAND)}\n(load average {min(loads):.1f}-"
                 f"{max(loads):.1f} on {os.cpu_count()} cores; targets for a quiet machine)",
                 fontsize=8)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=120)


if __name__ == "__main__":
    main()
