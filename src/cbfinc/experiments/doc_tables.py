"""The tables of numbers in the docs, rebuilt from the shipped rows: ``cbfinc docs tables``.

Every generated table of a Markdown file under ``docs/`` (or ``README.md``) sits between two
markers that name its generator and the files it is made from::

    <!-- table: table1 source=data/table1_rows.jsonl.gz -->
    | robot | ... |
    <!-- end table -->

:func:`update_docs` rewrites every such block from its rows, with the report functions of the
experiments (:mod:`.table1_report`, :mod:`.arena_report`, :mod:`.controller_report`), so a
figure in a table cannot drift from its rows; :func:`check_docs` reports the blocks that differ
(``cbfinc docs tables --check``, run by tests/test_doc_tables.py). A block's ``source=`` must
name exactly the files its generator reads (:data:`TABLES`), so the reader of a doc sees where
each table comes from.
"""

from __future__ import annotations

import csv
import gzip
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.doc_reference import api_reference, cli_reference

#: Where the shipped rows and run logs live, relative to the repository root.
DATA = "data"

_BEGIN = re.compile(r"^<!-- table: (?P<name>[a-z0-9_]+) source=(?P<source>\S+) -->$")
_END = "<!-- end table -->"


@dataclass(frozen=True)
class DocTable:
    """One generated table: its ``name`` (the marker's), the files (or, for the code's own
    references, the source folders) it reads, relative to the repository root, and
    ``render(root) -> Markdown`` (the block's text, without markers)."""

    name: str
    sources: tuple[str, ...]
    render: Callable[[Path], str]


# ---------------------------------------------------------------------------------- reading
def _read_rows(path: Path, module) -> list[dict[str, Any]]:
    """The validated rows of a ``.jsonl.gz`` rows file of ``module``'s format (its
    ``check_row``, ``trial_key`` and ``row_order``)."""
    from cbfinc.experiments.row_files import checked_rows

    try:
        raw = gzip.decompress(files.read_bytes(path, "rows file",
                                               max_bytes=files.MAX_JSONL_BYTES))
    except (OSError, EOFError) as exc:
        raise FileFormatError(f"rows file {path}: not a readable gzip file ({exc})") from None
    lines = [(n, files.loads_json(x, f"rows file {path}: line {n}"))
             for n, x in enumerate(raw.split(b"\n")[:-1], start=1) if x.strip()]
    return checked_rows(lines, f"rows file {path}", module.check_row, module.trial_key,
                        module.row_order)


def _table_lines(markdown: str) -> list[list[str]]:
    """The Markdown tables of a report, each as its lines (a table: consecutive ``|`` lines)."""
    tables: list[list[str]] = []
    current: list[str] = []
    for line in markdown.splitlines() + [""]:
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    return tables


def _fmt(v: float | None, digits: int = 1, signed: bool = False) -> str:
    if v is None or not np.isfinite(v):
        return "–"
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


# ---------------------------------------------------------------------------------- Table I
def _table1_rows(root: Path, sources: Sequence[str], *, limit: int | None = None,
                 seeds: Sequence[int] | None = None, methods: Sequence[str] | None = None,
                 difficulties: Sequence[str] | None = None) -> list[dict[str, Any]]:
    from cbfinc.experiments.table1_combine import combine_rows

    rows = combine_rows([root / s for s in sources], limit=limit, seeds=seeds, methods=methods)
    return [r for r in rows if difficulties is None or r["difficulty"] in difficulties]


def _table1(sources: Sequence[str], *, tables: Sequence[int] = (0, 1), baseline: str = "rrt",
            **select: Any) -> Callable[[Path], str]:
    """A generator of Table I report tables (0: the cells, 1: candidate vs baseline) of the
    rows of ``sources`` (combined as ``table1_combine`` does, restricted by ``select``)."""

    def render(root: Path) -> str:
        from cbfinc.experiments.table1_report import format_markdown, summarise

        rows = _table1_rows(root, sources, **select)
        found = _table_lines(format_markdown(summarise(rows, baseline=baseline)))
        return "\n\n".join("\n".join(found[i]) for i in tables)

    return render


def _table1_targets(root: Path) -> str:
    """Table I's hard sets against the issue's targets: SR gain, node saving, time ratio."""
    from cbfinc.experiments.table1_report import summarise

    comps = {k.robot: k for k in summarise(_table1_rows(root, [_t1("table1")])).comparisons
             if k.difficulty == "hard" and k.candidate == "scbf-rrt"}
    robots = ("magician", "panda")

    def met(ok: bool) -> str:
        return "met" if ok else "**missed**"

    sr, nodes, time = [], [], []
    for r in robots:
        k = comps[r]
        lo, hi = k.sr_diff_ci95
        sr.append(f"**{_fmt(k.sr_diff, signed=True)}** (95 % CI {_fmt(lo, signed=True)} … "
                  f"{_fmt(hi, signed=True)}): {met(lo >= 10.0)}")
        nodes.append(f"**{_fmt(k.nodes_change_pct, signed=True)} %**: "
                     f"{met(k.nodes_change_pct <= -25.0)}")
        time.append(f"**{k.planning_time_ratio:.2f}×**: {met(k.planning_time_ratio <= 1.2)}")
    return "\n".join(["| target | Magician | Panda |", "|---|---|---|",
                      "| SR ≥ RRT's + 10 points | " + " | ".join(sr) + " |",
                      "| explored nodes ≥ 25 % fewer | " + " | ".join(nodes) + " |",
                      "| planning time ≤ 1.2× RRT's (same run) | " + " | ".join(time) + " |"])


def _retimed(root: Path) -> str:
    """The re-timed Table I trials: totals per robot x set x method, then the time ratios."""
    from cbfinc.experiments.table1_report import summarise

    rows = _table1_rows(root, [f"{DATA}/table1_retimed_rows.jsonl.gz"])
    summary = summarise(rows)
    lines = ["| robot | set | method | trials | success | explored | planning s / 100 | "
             "online s / 100 | wall s / 100 |", "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for c in summary.cells:
        rs = [r for r in rows if (r["robot"], r["difficulty"], r["method"])
              == (c.robot, c.difficulty, c.method)]
        lines.append(
            f"| {c.robot} | {c.difficulty} | {c.method} | {len(rs)} | "
            f"{sum(bool(r['success']) for r in rs)} | "
            f"{sum(int(r['explored_nodes']) for r in rs)} | {_fmt(c.planning_time_100)} | "
            f"{_fmt(c.online_time_100)} | {_fmt(c.wall_time_100)} |")
    lines += ["", "| robot | set | sCBF-INC-RRT / RRT: planning time | total wall time |",
              "|---|---|---:|---:|"]
    for c in summary.cells:
        if c.method != "scbf-rrt":
            continue
        b = summary.cell(c.robot, c.difficulty, "rrt")
        if b is not None:
            lines.append(f"| {c.robot} | {c.difficulty} | "
                         f"{c.planning_time_100 / b.planning_time_100:.2f} | "
                         f"{c.wall_time_100 / b.wall_time_100:.2f} |")
    return "\n".join(lines)


_FAMILY_METHODS = ("rrt", "rrt-line", "scbf-rrt", "scbf-rrt-robust")
_FAMILY_ORDER = ("shelf", "cage", "table", "wall", "pile")


def _families(root: Path) -> str:
    """The families table: success of the four planners, the paired differences of the two
    learned steers to RRT [95 % CI] and their change in explored nodes, and per-robot means."""
    from cbfinc.experiments.table1_report import summarise

    s = summarise(_table1_rows(root, [f"{DATA}/table1_families_rows.jsonl.gz"]))
    comp = {(k.robot, k.difficulty, k.candidate): k for k in s.comparisons}
    lines = ["| robot | family | problems x seeds | RRT | RRT (line) | sCBF-INC-RRT | robust | "
             "sCBF vs RRT | sCBF nodes | robust vs RRT | robust nodes |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for robot in sorted(dict.fromkeys(c.robot for c in s.cells), key=lambda r: r != "panda"):
        fams = list(dict.fromkeys(c.difficulty for c in s.cells if c.robot == robot))
        sr = {m: [s.cell(robot, f, m).sr for f in fams] for m in _FAMILY_METHODS}
        diffs = {m: [comp[(robot, f, m)] for f in fams] for m in ("scbf-rrt", "scbf-rrt-robust")}
        for j, f in enumerate(fams):
            c0 = s.cell(robot, f, "rrt")
            cells = []
            for m in ("scbf-rrt", "scbf-rrt-robust"):
                k = diffs[m][j]
                lo, hi = k.sr_diff_ci95
                cells += [f"{_fmt(k.sr_diff, signed=True)} [{_fmt(lo, signed=True)}, "
                          f"{_fmt(hi, signed=True)}]", f"{_fmt(k.nodes_change_pct, signed=True)} %"]
            lines.append(f"| {robot} | {f} | {c0.n_problems} x {c0.n_seeds} | "
                         + " | ".join(_fmt(sr[m][j]) for m in _FAMILY_METHODS) + " | "
                         + " | ".join(cells) + " |")
        means = [f"**{_fmt(float(np.mean([k.sr_diff for k in diffs[m]])), signed=True)}** | "
                 f"**{_fmt(float(np.mean([k.nodes_change_pct for k in diffs[m]])), signed=True)}"
                 " %**" for m in ("scbf-rrt", "scbf-rrt-robust")]
        lines.append(f"| **{robot}** | **mean** | | "
                     + " | ".join(_fmt(float(np.mean(sr[m]))) for m in _FAMILY_METHODS)
                     + " | " + " | ".join(means) + " |")
    return "\n".join(lines)


def _families_ocbf(root: Path) -> str:
    """oCBF-INC-RRT vs RRT per family (seed 0; the Panda's first 60 problems): points [95 %
    CI], explored-nodes change, and the means."""
    from cbfinc.experiments.table1_report import summarise

    fams = _FAMILY_ORDER
    lines = ["| robot | problems x seeds | " + " | ".join(fams) + " | mean |",
             "|---|---|" + "---|" * (len(fams) + 1)]
    for robot, limit in (("panda", 60), ("magician", None)):
        rows = [r for r in _table1_rows(
            root, [f"{DATA}/table1_families_rows.jsonl.gz",
                   f"{DATA}/table1_families_ocbf_rows.jsonl.gz"],
            limit=limit, seeds=[0], methods=["rrt", "ocbf-rrt"]) if r["robot"] == robot]
        s = summarise(rows)
        comp = {k.difficulty: k for k in s.comparisons}
        cells = []
        for f in fams:
            k = comp.get(f)
            cells.append("–" if k is None else
                         f"{_fmt(k.sr_diff, signed=True)} [{_fmt(k.sr_diff_ci95[0], signed=True)}"
                         f", {_fmt(k.sr_diff_ci95[1], signed=True)}], "
                         f"{_fmt(k.nodes_change_pct, signed=True)} %")
        ks = list(comp.values())
        n = ks[0].n_problems
        lines.append(f"| {robot} | {n} x 1 | " + " | ".join(cells) + " | "
                     f"{_fmt(float(np.mean([k.sr_diff for k in ks])), signed=True)}, "
                     f"{_fmt(float(np.mean([k.nodes_change_pct for k in ks])), signed=True)} % |")
    return "\n".join(lines)


def _families_failures(root: Path) -> str:
    """Failed runs per reason on the families, for RRT / sCBF-INC-RRT / robust."""
    from cbfinc.experiments.failure_analysis import failure_counts
    from cbfinc.experiments.table1_report import paired_rows

    counts = failure_counts(paired_rows(
        _table1_rows(root, [f"{DATA}/table1_families_rows.jsonl.gz"])))
    methods = ("rrt", "scbf-rrt", "scbf-rrt-robust")
    lines = ["| robot | family | failed | near goal | cut | exploring |",
             "|---|---|---|---|---|---|"]
    groups = dict.fromkeys((r, d) for r, d, _ in counts)
    for robot, fam in sorted(groups, key=lambda k: (k[0] != "panda", _FAMILY_ORDER.index(k[1]))):
        cs = [counts[(robot, fam, m)] for m in methods]
        cols = [" / ".join(str(sum(c.values())) for c in cs)]
        cols += [" / ".join(str(c[reason]) for c in cs) for reason in ("near goal", "cut",
                                                                        "exploring")]
        lines.append(f"| {robot} | {fam} | " + " | ".join(cols) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- arena
def _arena_rows(root: Path, name: str) -> list[dict[str, Any]]:
    from cbfinc.experiments import arena

    return _read_rows(root / f"{DATA}/arena/{name}_rows.jsonl.gz", arena)


#: The learned RRT variants whose budget cells are bold where they are at or above RRT's.
_LEARNED_RRT = ("scbf-rrt", "scbf-rrt-robust", "ocbf-rrt")


def _arena_budgets(name: str) -> Callable[[Path], str]:
    """Problems solved within each budget (of the complete problems), per robot and method."""

    def render(root: Path) -> str:
        from cbfinc.experiments.arena_report import summarise
        from cbfinc.methods import get_method

        s = summarise(_arena_rows(root, name))
        solved = {(p.robot, p.method, p.budget): p.n_solved for p in s.points}
        lines = ["| robot | method | " + " | ".join(f"{b:.2g} s" for b in s.budgets) + " |",
                 "|---|---|" + "---:|" * len(s.budgets)]
        robots = sorted({m.robot for m in s.methods}, key=lambda r: r != "panda")
        for robot in robots:
            for m in (c.method for c in s.methods if c.robot == robot):
                cells = []
                for b in s.budgets:
                    n = solved[(robot, m, b)]
                    bold = m in _LEARNED_RRT and n >= solved.get((robot, "rrt", b), n + 1)
                    cells.append(f"**{n}**" if bold else str(n))
                lines.append(f"| {robot} | {get_method(m).label} (`{m}`) | "
                             + " | ".join(cells) + " |")
        return "\n".join(lines)

    return render


def _arena_summary(name: str) -> Callable[[Path], str]:
    """The arena report's per-robot tables (solved, band, median times, CPU, path)."""

    def render(root: Path) -> str:
        from cbfinc.experiments.arena_report import format_markdown, summarise

        text = format_markdown(summarise(_arena_rows(root, name)))
        body = text[text.index("\n## "):].strip("\n")
        return body.replace("## ", "### ")

    return render


# ---------------------------------------------------------------------------------- controller
def _controller(root: Path) -> str:
    """The controller-only cells: computed from the shipped rows for the variants they hold,
    read from ``controller.csv`` (the summaries of the earlier runs, whose rows are not
    shipped) for the others."""
    from cbfinc.experiments import controller_bench
    from cbfinc.experiments.controller_report import (
        ControllerSummary,
        format_markdown,
        read_csv_summary,
        summarise,
    )

    fresh = summarise(_read_rows(root / f"{DATA}/controller_rows.jsonl.gz", controller_bench))
    by_key = {(c.robot, c.setting, c.variant): c for c in fresh.cells}
    cells = [by_key.get((c.robot, c.setting, c.variant), c)
             for c in read_csv_summary(root / f"{DATA}/controller.csv").cells]
    text = format_markdown(ControllerSummary(tuple(cells), ()))
    return "\n".join(_table_lines(text)[0])


# ---------------------------------------------------------------------------------- training
def _cbf_rates(runs: Sequence[tuple[str, str]], *, epochs: bool) -> Callable[[Path], str]:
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


def _slices(root: Path) -> str:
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


def _control_step(root: Path) -> str:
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


def _startup(root: Path) -> str:
    """benchmarks/results/startup.csv: median (max) seconds to the answer and to the exit."""
    rows = _csv_rows(root / "benchmarks/results/startup.csv")
    lines = ["| variant | runs | answer printed [s] | process exit [s] |", "|---|---:|---:|---:|"]
    for r in rows:
        variant = r["variant"].replace("--no-figures --no-replay", "`--no-figures --no-replay`")
        lines.append(f"| {variant} | {r['runs']} | {float(r['answer_median_s']):.2f} "
                     f"({float(r['answer_max_s']):.2f}) | {float(r['exit_median_s']):.2f} "
                     f"({float(r['exit_max_s']):.2f}) |")
    return "\n".join(lines)


def _rollout_step(root: Path) -> str:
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


def _goal_join(root: Path) -> str:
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


# ---------------------------------------------------------------------------------- registry
def _t1(name: str) -> str:
    return f"{DATA}/{name}_rows.jsonl.gz"


_LIDAR_SOURCES = (_t1("table1_ocbf"), _t1("table1_oil"), _t1("table1_lidar"))
_LIDAR_METHODS = ("rrt", "ocbf-rrt", "ocbf-rrt-lidar", "oil-rrt", "oil-rrt-lidar", "orl-rrt",
                  "orl-rrt-lidar")
_COMPLETE = (_t1("table1_rl"), _t1("table1"), _t1("table1_sil"), _t1("table1_hcbf"))


def _tables() -> dict[str, DocTable]:
    t = [
        DocTable("table1", (_t1("table1"),), _table1((_t1("table1"),))),
        DocTable("table1_targets", (_t1("table1"),), _table1_targets),
        DocTable("table1_complete", _COMPLETE,
                 _table1(_COMPLETE, limit=400, seeds=(0, 1, 2))),
        DocTable("table1_retimed", (_t1("table1_retimed"),), _retimed),
        DocTable("arena_100_budgets", (f"{DATA}/arena/arena_100_rows.jsonl.gz",),
                 _arena_budgets("arena_100")),
        DocTable("arena_100_summary", (f"{DATA}/arena/arena_100_rows.jsonl.gz",),
                 _arena_summary("arena_100")),
        DocTable("arena_small_summary", (f"{DATA}/arena/arena_small_rows.jsonl.gz",),
                 _arena_summary("arena_small")),
        DocTable("families", (_t1("table1_families"),), _families),
        DocTable("families_ocbf", (_t1("table1_families"), _t1("table1_families_ocbf")),
                 _families_ocbf),
        DocTable("families_failures", (_t1("table1_families"),), _families_failures),
        DocTable("controller", (f"{DATA}/controller_rows.jsonl.gz", f"{DATA}/controller.csv"),
                 _controller),
        DocTable("table1_ocbf", (_t1("table1_ocbf"),), _table1((_t1("table1_ocbf"),))),
        DocTable("table1_hcbf", (_t1("table1_hcbf"),), _table1((_t1("table1_hcbf"),))),
        DocTable("table1_sil", (_t1("table1"), _t1("table1_sil")),
                 _table1((_t1("table1"), _t1("table1_sil")), methods=("rrt", "sil-rrt"))),
        DocTable("table1_oil", (_t1("table1"), _t1("table1_oil")),
                 _table1((_t1("table1"), _t1("table1_oil")), limit=400,
                         methods=("rrt", "oil-rrt"))),
        DocTable("table1_lidar", _LIDAR_SOURCES,
                 _table1(_LIDAR_SOURCES, limit=200, seeds=(0, 1, 2), methods=_LIDAR_METHODS,
                         difficulties=("hard",))),
        DocTable("table1_lidar_vs_ocbf", _LIDAR_SOURCES,
                 _table1(_LIDAR_SOURCES, tables=(1,), baseline="ocbf-rrt", limit=200,
                         seeds=(0, 1, 2), methods=_LIDAR_METHODS[1:],
                         difficulties=("hard",))),
        DocTable("scbf_rates", tuple(f"{DATA}/training/{r}/history.csv"
                                     for r in ("panda", "magician")),
                 _cbf_rates((("panda", "Panda"), ("magician", "Magician")), epochs=False)),
        DocTable("ocbf_rates", tuple(f"{DATA}/training/{r}/history.csv"
                                     for r in ("panda_ocbf", "magician_ocbf")),
                 _cbf_rates((("panda_ocbf", "Panda"),
                             ("magician_ocbf", "Magician (2 cm unsafe band, shipped)")),
                            epochs=True)),
        DocTable("slices", ("docs/figures/slices_panda.json", "docs/figures/slices_magician.json"),
                 _slices),
        DocTable("control_step", ("benchmarks/results/control_step.csv",), _control_step),
        DocTable("goal_join", ("benchmarks/results/goal_join.csv",), _goal_join),
        DocTable("startup", ("benchmarks/results/startup.csv",), _startup),
        DocTable("rollout_step", ("benchmarks/results/rollout_step.csv",), _rollout_step),
        DocTable("api_reference", ("src/cbfinc",), api_reference),
        DocTable("cli_reference", ("src/cbfinc/cli",), cli_reference),
    ]
    return {x.name: x for x in t}


#: Every generator, by the name its markers use.
TABLES: dict[str, DocTable] = _tables()


# ---------------------------------------------------------------------------------- the docs
def doc_files(root: Path) -> list[Path]:
    """The Markdown files whose tables are checked: README.md and everything under docs/."""
    return [p for p in [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
            if p.is_file()]


def _blocks(text: str, where: str) -> list[tuple[int, int, str, str]]:
    """(first line, end-marker line, name, source) of each generated block of ``text``."""
    lines = text.split("\n")
    out, i = [], 0
    while i < len(lines):
        m = _BEGIN.match(lines[i])
        if lines[i].startswith("<!-- table:") and m is None:
            raise FileFormatError(f"{where}: line {i + 1}: a table marker must read "
                                  "'<!-- table: NAME source=A,B -->'")
        if m:
            try:
                j = lines.index(_END, i + 1)
            except ValueError:
                raise FileFormatError(f"{where}: line {i + 1}: table {m['name']!r} has no "
                                      f"'{_END}'") from None
            out.append((i, j, m["name"], m["source"]))
            i = j
        i += 1
    return out


def rebuild(text: str, root: Path, where: str = "doc",
            cache: dict[str, str] | None = None) -> str:
    """``text`` with every generated block rewritten from its rows.

    Raises:
        InvalidInputError: a block naming an unknown generator, or sources other than its
            generator's.
    """
    cache = {} if cache is None else cache
    lines = text.split("\n")
    for first, end, name, source in reversed(_blocks(text, where)):
        table = TABLES.get(name)
        if table is None:
            raise InvalidInputError(f"{where}: line {first + 1}: unknown table {name!r} "
                                    f"(known: {', '.join(TABLES)})")
        if tuple(source.split(",")) != table.sources:
            raise InvalidInputError(f"{where}: line {first + 1}: table {name!r}: source must "
                                    f"be {','.join(table.sources)}, got {source}")
        if name not in cache:
            cache[name] = table.render(root)
        lines[first + 1:end] = cache[name].split("\n")
    return "\n".join(lines)


def marker(name: str) -> str:
    """The begin marker of the table ``name`` (what to paste into a doc)."""
    return f"<!-- table: {name} source={','.join(TABLES[name].sources)} -->"


def check_docs(root: str | Path = ".") -> list[str]:
    """The docs whose generated tables differ from their rows: one line per file ("" none)."""
    root = Path(root)
    cache: dict[str, str] = {}
    drift = []
    for p in doc_files(root):
        text = p.read_text(encoding="utf-8")
        if rebuild(text, root, str(p.relative_to(root)), cache) != text:
            drift.append(f"{p.relative_to(root)}: a generated table differs from its rows")
    return drift


def update_docs(root: str | Path = ".") -> list[Path]:
    """Rewrite the generated tables of every doc in place; returns the files changed."""
    root = Path(root)
    cache: dict[str, str] = {}
    changed = []
    for p in doc_files(root):
        text = p.read_text(encoding="utf-8")
        new = rebuild(text, root, str(p.relative_to(root)), cache)
        if new != text:
            files.write_text(p, new)
            changed.append(p)
    return changed


def used_tables(root: str | Path = ".") -> set[str]:
    """The generator names that some doc uses."""
    root = Path(root)
    return {b[2] for p in doc_files(root)
            for b in _blocks(p.read_text(encoding="utf-8"), str(p))}
