"""The doc tables made from benchmark CSVs and training logs (benchmarks/results/, data/training/,
the slice summaries of docs/figures/): see :data:`.doc_tables.TABLES`."""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from cbfinc import files
from cbfinc.experiments.doc_rows import DATA


# ---------------------------------------------------------------------------------- training
def cbf_rates(runs: Sequence[tuple[str, str]], *, epochs: bool) -> Callable[[Path], str]:
    """The validation satisfaction rates of the best epoch (lowest validation loss) of each
    training log ``data/training/<run>/history.csv``, labelled ``label``; with ``epochs``,
    also the epochs (best) and the summed epoch times."""

    def render(root: Path) -> str:
        head = "| robot | safe | unsafe | descent |" + (
            " epochs (best) | training time (sum of the epochs) |" if epochs else "")
        lines = [head + " paper |", "|---|---:|---:|---:|" + ("---|---:|" if epochs else "")
                 + "---|"]
        for run, label in runs:
            rows = _csv_rows(root / f"{DATA}/training/{run}/history.csv")
            best = min(rows, key=lambda r: float(r["val_total"]))
            rates = " | ".join(f"{100 * float(best[f'val_sat_{k}']):.2f} %"
                               for k in ("safe", "unsafe", "descent"))
            extra = (f" {len(rows)} ({best['epoch']}) | "
                     f"{sum(float(r['seconds']) for r in rows):.0f} s |") if epochs else ""
            lines.append(f"| {label} | {rates} |{extra} {'> 97 %' if epochs else '> 99 %'} |")
        return "\n".join(lines)

    return render


_BARRIERS = {"scbf-rrt": "sCBF-INF", "ocbf-rrt": "oCBF-INF (full cloud)",
             "hcbf-rrt": "hCBF (1 − min α)"}


def slice_agreement(root: Path) -> str:
    """The agreement of sign(h) with the truth labels of the shipped barrier slices
    (``docs/figures/slices_<robot>.json``): UNSAFE cells called unsafe, SAFE cells called safe,
    and UNSAFE cells called safe as a share of all cells."""
    lines = ["| slice | barrier | unsafe → h ≥ 0 | safe → h < 0 | false safe (of all cells) |",
             "|---|---|---:|---:|---:|"]
    for robot in ("panda", "magician"):
        path = root / f"docs/figures/slices_{robot}.json"
        s = files.loads_json(files.read_bytes(path, "slices summary", max_bytes=2**20),
                             f"slices summary {path}")
        cells = s["resolution"][0] * s["resolution"][1]
        where = f"{robot.capitalize()} {s['scene'].split()[0]}, joints " \
                f"{','.join(str(j) for j in s['joints'])}"
        for method, m in s["methods"].items():
            c = m["confusion"]
            unsafe = c["unsafe"]["pred_safe"] + c["unsafe"]["pred_unsafe"]
            safe = c["safe"]["pred_safe"] + c["safe"]["pred_unsafe"]
            lines.append(f"| {where} | {_BARRIERS.get(method, m['label'])} | "
                         f"{100 * c['unsafe']['pred_unsafe'] / unsafe:.2f} % | "
                         f"{100 * c['safe']['pred_safe'] / safe:.2f} % | "
                         f"{100 * c['unsafe']['pred_safe'] / cells:.2f} % |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- benchmarks
_STAGES = {
    "observe": "observation: exact clearance d, ∂d/∂q",
    "network": "network h and dh/dq (NumPy, chain rule; the compiled kernel's reference)",
    "filter_step": "filter step: one compiled kernel (network + Lie derivative + LQR + exact QP)",
    "total": "**one control step (observation + filter step)**",
    "torch_network": "reference: the same network in torch (forward + autograd, batch 1)",
}


def control_step(root: Path) -> str:
    """benchmarks/results/control_step.csv as the stage table (medians and means, µs)."""
    rows = _csv_rows(root / "benchmarks/results/control_step.csv")
    n = {r["n"] for r in rows}
    lines = [f"| stage ({', '.join(sorted({r['robot'] for r in rows}))}, "
             f"{', '.join(sorted(n))} steps) | median µs | mean µs |", "|---|---:|---:|"]
    for r in rows:
        label = _STAGES.get(r["stage"], r["stage"])
        med, mean = r["median_us"], r["mean_us"]
        if r["stage"] == "total":
            med, mean = f"**{med}**", f"**{mean}**"
        lines.append(f"| {label} | {med} | {mean} |")
    return "\n".join(lines)


def startup(root: Path) -> str:
    """benchmarks/results/startup.csv: median (max) seconds to the answer and to the exit, and
    the median CPU seconds of the process (rows that have it)."""
    rows = _csv_rows(root / "benchmarks/results/startup.csv")
    cpu = all(r.get("cpu_median_s") and r.get("answer_cpu_median_s") for r in rows)
    lines = ["| variant | runs | answer printed [s] | process exit [s] |"
             + (" CPU to the answer [s] | CPU in all [s] |" if cpu else ""),
             "|---|---:|---:|---:|" + ("---:|---:|" if cpu else "")]
    for r in rows:
        variant = r["variant"].replace("--no-figures --no-replay", "`--no-figures --no-replay`")
        lines.append(f"| {variant} | {r['runs']} | {float(r['answer_median_s']):.2f} "
                     f"({float(r['answer_max_s']):.2f}) | {float(r['exit_median_s']):.2f} "
                     f"({float(r['exit_max_s']):.2f}) |"
                     + (f" {float(r['answer_cpu_median_s']):.2f} | "
                        f"{float(r['cpu_median_s']):.2f} |" if cpu else ""))
    return "\n".join(lines)



def startup_stages(root: Path) -> str:
    """benchmarks/results/startup_stages.csv: seconds of each stage of ``cbfinc plan`` inside
    one process, with the NumPy kernels and with numba's (and what was imported by then)."""
    rows = _csv_rows(root / "benchmarks/results/startup_stages.csv")
    lines = ["| stage | NumPy kernels | numba kernels |", "|---|---:|---:|"]
    for r in rows:
        a, b = r["numpy_kernels"], r["numba_kernels"]
        if a in ("True", "False"):  # an import check, not a time
            a, b = ("yes" if v == "True" else "no" for v in (a, b))
        else:
            a, b = f"{float(a):.3f}", f"{float(b):.3f}"
        lines.append(f"| {r['stage']} | {a} | {b} |")
    return "\n".join(lines)

def rollout_step(root: Path) -> str:
    """benchmarks/results/rollout_step.csv: median wall µs per control step, before and after,
    per robot x steer x validator, and the speed-up."""
    rows = _csv_rows(root / "benchmarks/results/rollout_step.csv")
    us = {(r["robot"], r["steer"], r["validator"], r["tree"]): float(r["median_wall_us"])
          for r in rows}
    before, after = rows[0]["before"], rows[0]["git"]
    lines = [f"| per control step, wall µs | before ({before}) | after ({after}) | speed-up |",
             "|---|---:|---:|---:|"]
    for validator in dict.fromkeys(r["validator"] for r in rows):
        for robot in dict.fromkeys(r["robot"] for r in rows):
            for steer in dict.fromkeys(r["steer"] for r in rows):
                b, a = (us[(robot, steer, validator, k)] for k in ("before", "after"))
                name = "LQR" if steer == "lqr" else steer
                lines.append(f"| {robot.capitalize()}, {name}, {validator} | {b:.1f} | "
                             f"**{a:.1f}** | {b / a:.{2 if b / a < 2 else 1}f}× |")
    return "\n".join(lines)


def _csv_rows(path: Path) -> list[dict[str, str]]:
    text = files.read_bytes(path, "benchmark rows", max_bytes=2**22).decode()
    return list(csv.DictReader(text.splitlines()))


def goal_join(root: Path) -> str:
    """benchmarks/results/goal_join.csv: how often the exact-goal join was blocked."""
    return _goal_join_table(_csv_rows(root / "benchmarks/results/goal_join.csv"))


def _goal_join_table(rows: Sequence[Mapping[str, str]]) -> str:
    def flag(r: Mapping[str, str], name: str) -> bool:
        return r[name].strip().lower() in ("1", "true", "yes")

    groups: dict[tuple[str, str], list[Mapping[str, str]]] = {}
    for r in rows:
        groups.setdefault((r["robot"], r["method"]), []).append(r)
    lines = ["| robot | planner | plans | reached the goal region (the paper's success) | "
             "finished at the exact goal | finished, but the first join was blocked (share of "
             "finished) | reached the region, every join blocked until the limit |",
             "|---|---|---|---|---|---|---|"]
    for (robot, planner), rs in sorted(groups.items()):
        region = sum(flag(r, "region_reached") for r in rs)
        done = [r for r in rs if flag(r, "success")]
        blocked = sum(int(r["join_attempts"]) > 1 for r in done)
        share = 100.0 * blocked / len(done) if done else 0.0
        lines.append(f"| {robot} | {planner} | {len(rs)} | {region} | {len(done)} | "
                     f"{blocked} ({share:.1f} %) | {region - len(done)} |")
    return "\n".join(lines)


#: benchmarks/results/observation.csv's stages (the robot's dimensions in brackets
#: normalised), in the doc's order, with the doc's labels.
_OBSERVATION_STAGES = (
    ("lidar: frames", "link frames: kinematics + L LOCAL Jacobians"),
    ("lidar: cast (1024 rays, 8 boxes + floor)",
     "LiDAR cast: 1024 rays (rotated into the world) × 8 boxes + floor"),
    ("lidar: pad", "LiDAR padding to 1024 slots"),
    ("lidar: transform", "per-link transform, all slots (L × 1025 points with the floor point)"),
    ("lidar: nearest selection (K = 256)", "\"nearest\" selection, K = 256 per link"),
    ("lidar: observe, all slots per link",
     "**LiDAR `observe`** (frames + cast + pad + transform), all slots"),
    ("lidar: observe, 256 nearest per link", "LiDAR `observe`, 256 nearest per link"),
    ("full: observe, all 1024 points per link",
     "**full cloud `observe`** (frames + transform), 1024 points, all per link"),
    ("full: observe, 256 nearest per link", "full cloud `observe`, 256 nearest per link"),
    ("derivative: pullback dh/dq", "`pullback`: ∂h/∂q from the (L, 1025, 6) feature gradient"),
    ("derivative: dense feature_jacobian (every 10th)",
     "dense `feature_jacobian` (L, 1025, 6, n), for reference"),
    ("lidar: cast, NumPy fallback (every 10th)",
     "LiDAR cast, NumPy fallback (every 10th configuration)"),
)


def observation_stages(root: Path) -> str:
    """benchmarks/results/observation.csv: the median µs of each stage, per robot."""
    rows = _csv_rows(root / "benchmarks/results/observation.csv")
    robots = list(dict.fromkeys(r["robot"] for r in rows))

    def stage(text: str) -> str:  # "lidar: transform (7 x 1025 points)" -> "lidar: transform"
        for key, _ in _OBSERVATION_STAGES:
            if text == key or text.startswith(key + " ("):
                return key
        return text

    med = {(r["robot"], stage(r["stage"])): r["median_us"] for r in rows}
    lines = ["| stage | " + " | ".join(r.capitalize() for r in robots) + " |",
             "|---|" + "---:|" * len(robots)]
    for key, label in _OBSERVATION_STAGES:
        lines.append(f"| {label} | " + " | ".join(med.get((r, key), "–") for r in robots) + " |")
    return "\n".join(lines)


#: hcbf.csv's quantities: (label, target in µs or None).
_HCBF = {"pair": ("one link–box α + ∂α/∂q (exact kernel + 6-vector × joint Jacobian)", 50.0),
         "all_pairs": ("all 6 ellipsoids × (8 boxes + floor), kinematics + Jacobians included",
                       None),
         "step": ("one hCBF control step (all pairs, selection, DAQP QP)", 2000.0),
         "qp": ("the QP part of the step", None)}


def hcbf_costs(root: Path) -> str:
    """benchmarks/results/hcbf.csv: the hCBF's costs [µs] against their targets."""
    def us(v: float) -> str:
        return f"{v:.1f} µs" if v < 100 else f"{v:.0f} µs"

    def limit(v: float) -> str:
        return f"{v / 1000:g} ms" if v >= 1000 else f"{v:g} µs"

    lines = ["| quantity | median | mean | target |", "|---|---|---|---|"]
    for r in _csv_rows(root / "benchmarks/results/hcbf.csv"):
        if r["quantity"] not in _HCBF or r["unit"] != "us":
            continue
        label, target = _HCBF[r["quantity"]]
        med = float(r["median"])
        goal = "" if target is None else \
            f"≤ {limit(target)}: {'met' if med <= target else 'missed'}"
        lines.append(f"| {label} | {us(med)} | {us(float(r['mean']))} | {goal} |")
    return "\n".join(lines)


#: viewer.csv's columns: (label, unit).
_VIEWER = (
    ("server_ready_s", "process start to server ready (URL printed; the server starts before "
                       "the folder is read)", " s"),
    ("page_shown_s", "process start to scene shown in Chromium (canvas, panel received, 2 "
                     "frames drawn after it)", " s"),
    ("server_frames_per_s", "frames the viewer sends per second while playing (in process, "
                            "`PlanViewer.frames_sent`)", ""),
    ("ws_messages_per_s", "websocket messages the page receives per second while playing", ""),
    ("raf_per_s", "frames Chromium draws per second (`requestAnimationFrame`)", ""),
)


def viewer_costs(root: Path) -> str:
    """benchmarks/results/viewer.csv: median (min–max) over its runs of each measure."""
    import statistics

    rows = _csv_rows(root / "benchmarks/results/viewer.csv")
    lines = ["| measure | value |", "|---|---:|"]
    for column, label, unit in _VIEWER:
        v = [float(r[column]) for r in rows]
        digits = 2 if unit else 1
        lines.append(f"| {label} | {statistics.median(v):.{digits}f}{unit} "
                     f"({min(v):.{digits}f}–{max(v):.{digits}f}) |")
    return "\n".join(lines)


#: geometry.csv's benchmark names and the doc's labels (others are shown as they are).
_GEOMETRY_LABELS = {
    "clearance": "clearance (witness + gradient)",
    "min_distance": "min_distance (scene + self)",
    "distance_all_pairs": "distance_all_pairs (Python reference)",
    "pin.computeDistances (scene pairs, C++)": "pin.computeDistances, scene pairs (C++)",
    "pin.computeDistances (scene+self pairs, C++)":
        "pin.computeDistances, scene + self pairs (C++)",
    "pin.computeCollisions (scene+self, stop at first, C++)":
        "pin.computeCollisions, scene + self, stop at first (C++)",
    "distance [gjk_tolerance 1e-9]": "distance, GJK tolerance 1e-9 (settings change)",
    "clearance [gjk_tolerance 1e-9]": "clearance, GJK tolerance 1e-9 (settings change)",
    "in_collision [no GJK warm start]": "in_collision, no GJK warm start (settings change)",
    "pybullet getClosestPoints (all link/box pairs)":
        "pybullet getClosestPoints, all link/box pairs",
}


def _calls(text: str) -> str:
    if not text:
        return "-"
    v = float(text)
    return f"{v:.0f}" if v == int(v) and v >= 10 else f"{v:.2f}"


def geometry_queries(robot: str) -> Callable[[Path], str]:
    """benchmarks/results/geometry.csv, one robot: each query's median, mean and CPU median
    [µs] over collision-free ("free") and uniform configurations, and its coal calls."""

    def render(root: Path) -> str:
        rows = [r for r in _csv_rows(root / "benchmarks/results/geometry.csv")
                if r["robot"] == robot]
        by = {(r["benchmark"], r["configs"]): r for r in rows}
        sets = list(dict.fromkeys(r["configs"] for r in rows))
        lines = ["| benchmark | " + " | ".join(f"{s}: {q}" for s in sets for q in (
            "median µs", "mean µs", "CPU median µs")) + f" | n ({'/'.join(sets)}) | coal "
            f"calls/query ({'/'.join(sets)}) |", "|---|" + "---:|" * (3 * len(sets) + 2)]
        for name in dict.fromkeys(r["benchmark"] for r in rows):
            rs = [by[(name, s)] for s in sets]
            label = _GEOMETRY_LABELS.get(name, name.replace(" (per config; median over "
                                                                "scenes)", " (per config)"))
            nums = " | ".join(f"{float(r[k]):.1f}" for r in rs
                              for k in ("median_us", "mean_us", "cpu_median_us"))
            calls = [_calls(r["coal_calls_per_query"]) for r in rs]
            lines.append(f"| {label} | {nums} | {'/'.join(r['n'] for r in rs)} | "
                         + ("-" if "-" in calls else "/".join(calls)) + " |")
        return "\n".join(lines)

    return render


_FAMILIES = ("shelf", "cage", "table", "wall", "pile")
_DROPS = ("line_free", "no_safe_start", "no_safe_goal", "unsolved", "dense_invalid", "too_hard")


def family_sets(root: Path) -> str:
    """The shipped family problem sets (src/cbfinc/data/problems): size, the graded candidates
    and why they were dropped, the BIT* effort of the kept problems, the share at or above the
    robot's random hard threshold E1, generation wall time and file size."""
    import numpy as np

    from cbfinc.planning.problem import load_problem_set

    folder = root / "src/cbfinc/data/problems"
    lines = ["| robot | set | problems | candidates | " + " | ".join(_DROPS)
             + " | effort min / p10 / median / p90 / max | % >= E1 | generation wall s | file kB |",
             "|---|---|---|---|" + "---|" * len(_DROPS) + "---|---|---|---|"]
    for robot in ("panda", "magician"):
        e1 = load_problem_set(folder / f"{robot}_hard.npz").meta["effort_thresholds"]["hard_min"]
        for family in _FAMILIES:
            for name in (family, f"{family}-tune"):
                path = folder / f"{robot}_{name}.npz"
                if not path.is_file():
                    continue
                ps = load_problem_set(path)
                c = ps.meta["candidates"]
                e = np.array([p.effort for p in ps.problems], dtype=float)
                q = " / ".join(f"{v:.0f}" for v in (e.min(), *np.percentile(e, [10, 50, 90]),
                                                     e.max()))
                lines.append(
                    f"| {robot} | {name} | {len(ps.problems)} | {c['graded']} | "
                    + " | ".join(str(c.get(k, 0)) for k in _DROPS)
                    + f" | {q} | {100 * float((e >= e1).mean()):.0f} | "
                    f"{ps.meta['wall_time_s']:.0f} | {path.stat().st_size / 1000:.0f} |")
    return "\n".join(lines)


def random_sets(root: Path) -> str:
    """The shipped random easy/hard sets: the graded candidates of each robot's generation
    (from the hard set's record), then each set's effort range and file size."""
    import numpy as np

    from cbfinc.planning.problem import load_problem_set

    folder = root / "src/cbfinc/data/problems"
    lines = ["| robot | candidates graded | easy (kept) | hard (kept) | above E2 | unsolved | "
             "dense-invalid | no safe start | no safe goal | wall time |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    sizes = ["| set | effort min / median / max | file size |", "|---|---|---:|"]
    for robot in ("panda", "magician"):
        sets = {d: load_problem_set(folder / f"{robot}_{d}.npz") for d in ("easy", "hard")}
        m = sets["hard"].meta
        c = m["candidates"]
        lines.append(f"| {robot} | {c['graded']} | {c['easy']} ({len(sets['easy'].problems)}) | "
                     f"{c['hard']} ({len(sets['hard'].problems)}) | {c['too_hard']} | "
                     f"{c['unsolved']} | {c['dense_invalid']} | {c['no_safe_start']} | "
                     f"{c['no_safe_goal']} | {m['wall_time_s']:.0f} s |")
        for d, ps in sets.items():
            e = np.array([p.effort for p in ps.problems])
            size = (folder / f"{robot}_{d}.npz").stat().st_size / 1000
            sizes.append(f"| {robot} {d} | {e.min():.0f} / {np.median(e):.0f} / {e.max():.0f} | "
                         f"{size:.0f} kB |")
    return "\n".join(lines + [""] + sizes)
