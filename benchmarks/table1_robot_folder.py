"""Table I protocol on a robot folder's own problem set (``cbfinc robot train`` made it).

Every trial is :func:`cbfinc.experiments.table1_trials.run_trial` (the paper's region goal
test, the discrete validator, the random stream ``[seed, index]`` shared by the methods), so a
row is a Table I row. Trials run seed by seed (all problems of seed 0, then seed 1, ...), each
problem with every method in turn, so that a run stopped early still compares the methods on
the same trials. Rows are appended to ``--out`` (JSON lines) as they finish; a rerun skips the
trials already there.

    PYTHONPATH=src nice -n 10 python benchmarks/table1_robot_folder.py examples/robots/ur5 \\
        --methods rrt,scbf-rrt --seeds 0,1,2 --out data/robots/ur5_table1_hard_rows.jsonl
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import time
from pathlib import Path


def _done(path: Path) -> set[tuple]:
    """The (index, method, seed) of the rows in ``path`` (a cut-off last line is ignored)."""
    done = set()
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue
            done.add((r["index"], r["method"], r["seed"]))
    return done


def summary(path: Path) -> str:
    """A markdown report: success rate per method and seed on the trials every method ran,
    the mean over seeds, the paired difference [points] and the problems one solved and the
    other did not, and the median planning time of the successes [s]."""
    import statistics

    text = (gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz"
            else path.read_text())
    rows = [json.loads(line) for line in text.splitlines() if line.strip()]
    by: dict[tuple[str, int], dict[int, dict]] = {}
    for r in rows:
        by.setdefault((r["method"], r["seed"]), {})[r["index"]] = r
    methods = list(dict.fromkeys(r["method"] for r in rows))
    seeds = sorted({s for _, s in by})
    lines = ["| seed | problems | " + " | ".join(f"{m} success" for m in methods) + " |",
             "|---:|---:|" + "---:|" * len(methods)]
    rates: dict[str, list[float]] = {m: [] for m in methods}
    only: dict[str, int] = {m: 0 for m in methods}
    n_trials = 0
    for s in seeds:
        common = sorted(set.intersection(*(set(by.get((m, s), {})) for m in methods)))
        n_trials += len(common)
        for m in methods:
            rates[m].append(100 * sum(by[(m, s)][i]["success"] for i in common)
                            / max(1, len(common)))
        if len(methods) == 2:
            a, b = methods
            for i in common:
                sa, sb = by[(a, s)][i]["success"], by[(b, s)][i]["success"]
                only[a] += sa and not sb
                only[b] += sb and not sa
        lines.append(f"| {s} | {len(common)} | "
                     + " | ".join(f"{rates[m][-1]:.1f} %" for m in methods) + " |")
    lines.append("| mean | | " + " | ".join(
        f"{statistics.mean(rates[m]):.1f} %" for m in methods) + " |")
    out = "\n".join(lines)
    if len(methods) == 2:
        a, b = methods
        diff = [y - x for x, y in zip(rates[a], rates[b], strict=True)]
        out += (f"\n\n{b} - {a}: {statistics.mean(diff):+.1f} points (per seed "
                f"{', '.join(f'{d:+.1f}' for d in diff)}); of the {n_trials} paired trials, "
                f"{only[b]} solved by {b} only, {only[a]} by {a} only.")
    times = {m: [r["planning_time"] for (mm, _), d in by.items() if mm == m
                 for r in d.values() if r["success"]] for m in methods}
    out += "\n\nMedian planning time of the successes: " + ", ".join(
        f"{m} {statistics.median(t):.3f} s" for m, t in times.items() if t) + "."
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder")
    ap.add_argument("--difficulty", default="hard")
    ap.add_argument("--methods", default="rrt,scbf-rrt")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--limit", type=int, default=None, help="first N problems only")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--max-minutes", type=float, default=None,
                    help="stop starting trials after this many minutes")
    ap.add_argument("--report", action="store_true", help="only print the report of --out")
    args = ap.parse_args(argv)
    if args.report:
        print(summary(args.out))
        return 0

    from cbfinc.experiments.table1_rows import Trial
    from cbfinc.experiments.table1_trials import problem_hash, run_trial
    from cbfinc.infra.provenance import files_hash
    from cbfinc.methods import get_method, load_artefacts
    from cbfinc.methods.profiles import get_profile
    from cbfinc.robots import load_robot
    from cbfinc.warmup import warm_up

    robot = load_robot(args.folder)
    prof = get_profile(robot)
    problems = prof.problem_set(args.difficulty)
    n = len(problems) if args.limit is None else min(args.limit, len(problems))
    methods = args.methods.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    arts = {m: load_artefacts(get_method(m), robot) for m in methods}
    hashes = {m: files_hash(prof.model_path(a.name) for a in get_method(m).artefacts)
              if get_method(m).artefacts else None for m in methods}
    p0 = problems[0]
    warm_up(robot, p0.scene, p0.start, p0.goal, methods, stream=None)
    done = _done(args.out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with args.out.open("a") as fh:
        for seed in seeds:
            for i in range(n):
                for m in methods:
                    if (i, m, seed) in done:
                        continue
                    if args.max_minutes is not None and \
                            time.perf_counter() - t0 > 60 * args.max_minutes:
                        print(summary(args.out))
                        return 0
                    trial = Trial(robot.name, args.difficulty, i, m, seed)
                    row = run_trial(trial, problems[i], robot, artefacts=arts[m],
                                    model_hash=hashes[m],
                                    problem_digest=problem_hash(problems[i]))
                    fh.write(json.dumps(row) + "\n")
                    fh.flush()
            print(f"seed {seed} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    print(summary(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
