"""The doc tables made from benchmark rows: Table I, the arena, the families, the controllers.

Each function returns a ``render(root) -> Markdown`` (or is one) for :data:`.doc_tables.TABLES`;
they compute with the experiments' own report code (:mod:`.table1_report`,
:mod:`.arena_report`, :mod:`.controller_report`, :mod:`.failure_analysis`), so a doc's table is
what the benchmark's report would print for the same rows.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc.errors import FileFormatError
from cbfinc.robots.robot_profile import SHIPPED_ROBOTS


def _robot_order(robot: str) -> int:
    """Sort key of the docs' robots: the shipped robots first, the Panda leading."""
    return SHIPPED_ROBOTS.index(robot) if robot in SHIPPED_ROBOTS else len(SHIPPED_ROBOTS)


#: Where the shipped rows and run logs live, relative to the repository root.
DATA = "data"


def rows_file(name: str) -> str:
    """The shipped Table I rows file ``name`` (``table1_sil`` ...), relative to the root."""
    return f"{DATA}/{name}_rows.jsonl.gz"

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


def _cell(summary: Any, robot: str, difficulty: str, method: str) -> Any:
    """The Table I cell of (robot, difficulty, method) that a table needs from ``summary``."""
    c = summary.cell(robot, difficulty, method)
    if c is None:
        raise FileFormatError(f"rows: no {method} rows for {robot} {difficulty}")
    return c


def _mean(values: Sequence[float | None]) -> float | None:
    """The mean, or None (shown as –) if a value is missing."""
    present = [v for v in values if v is not None]
    return float(np.mean(present)) if len(present) == len(values) else None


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


def table1_tables(sources: Sequence[str], *, tables: Sequence[int] = (0, 1), baseline: str = "rrt",
            **select: Any) -> Callable[[Path], str]:
    """A generator of Table I report tables (0: the cells, 1: candidate vs baseline) of the
    rows of ``sources`` (combined as ``table1_combine`` does, restricted by ``select``)."""

    def render(root: Path) -> str:
        from cbfinc.experiments.table1_report import format_markdown, summarise

        rows = _table1_rows(root, sources, **select)
        found = _table_lines(format_markdown(summarise(rows, baseline=baseline)))
        return "\n\n".join("\n".join(found[i]) for i in tables)

    return render


def table1_targets(root: Path) -> str:
    """Table I's hard sets against the issue's targets: SR gain, node saving, time ratio."""
    from cbfinc.experiments.table1_report import summarise

    comps = {k.robot: k for k in summarise(_table1_rows(root, [rows_file("table1")])).comparisons
             if k.difficulty == "hard" and k.candidate == "scbf-rrt"}
    robots = ("magician", "panda")

    def met(value: float | None, ok: Callable[[float], bool]) -> str:
        return "met" if value is not None and ok(value) else "**missed**"

    sr, nodes, time = [], [], []
    for r in robots:
        k = comps[r]
        lo, hi = k.sr_diff_ci95
        sr.append(f"**{_fmt(k.sr_diff, signed=True)}** (95 % CI {_fmt(lo, signed=True)} … "
                  f"{_fmt(hi, signed=True)}): {met(lo, lambda v: v >= 10.0)}")
        nodes.append(f"**{_fmt(k.nodes_change_pct, signed=True)} %**: "
                     f"{met(k.nodes_change_pct, lambda v: v <= -25.0)}")
        time.append(f"**{_fmt(k.planning_time_ratio, 2)}×**: "
                    f"{met(k.planning_time_ratio, lambda v: v <= 1.2)}")
    return "\n".join(["| target | Magician | Panda |", "|---|---|---|",
                      "| SR ≥ RRT's + 10 points | " + " | ".join(sr) + " |",
                      "| explored nodes ≥ 25 % fewer | " + " | ".join(nodes) + " |",
                      "| planning time ≤ 1.2× RRT's (same run) | " + " | ".join(time) + " |"])


def oil_pilot(root: Path) -> str:
    """The oIL pilot of docs/models.md: seed 0, the first 100 (Magician) / 50 (Panda) problems
    of each set, success % of RRT, sIL and oIL, and oIL − RRT [95 % CI]."""
    from cbfinc.experiments.table1_report import summarise

    sources = [rows_file("table1"), rows_file("table1_sil"), rows_file("table1_oil")]
    methods = ("rrt", "sil-rrt", "oil-rrt")
    lines = ["| robot | difficulty | problems | RRT | sIL-steer | oIL-steer | oIL − RRT, 95 % CI |",
             "|---|---|---|---|---|---|---|"]
    for robot, limit in (("magician", 100), ("panda", 50)):
        rows = [r for r in _table1_rows(root, sources, limit=limit, seeds=[0], methods=methods)
                if r["robot"] == robot]
        s = summarise(rows, candidates=["oil-rrt"])
        for k in s.comparisons:
            sr = [_cell(s, robot, k.difficulty, m).sr for m in methods]
            lo, hi = k.sr_diff_ci95
            lines.append(f"| {robot} | {k.difficulty} | {k.n_problems} | "
                         + " | ".join(_fmt(v) for v in sr)
                         + f" | {_fmt(k.sr_diff, signed=True)} [{_fmt(lo, signed=True)}, "
                         f"{_fmt(hi, signed=True)}] |")
    return "\n".join(lines)


def table1_retimed(root: Path) -> str:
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


def families(root: Path) -> str:
    """The families table: success of the four planners, the paired differences of the two
    learned steers to RRT [95 % CI] and their change in explored nodes, and per-robot means."""
    from cbfinc.experiments.table1_report import summarise

    s = summarise(_table1_rows(root, [f"{DATA}/table1_families_rows.jsonl.gz"]))
    comp = {(k.robot, k.difficulty, k.candidate): k for k in s.comparisons}
    lines = ["| robot | family | problems x seeds | RRT | RRT (line) | sCBF-INC-RRT | robust | "
             "sCBF vs RRT | sCBF nodes | robust vs RRT | robust nodes |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for robot in sorted(dict.fromkeys(c.robot for c in s.cells), key=_robot_order):
        fams = list(dict.fromkeys(c.difficulty for c in s.cells if c.robot == robot))
        sr = {m: [_cell(s, robot, f, m).sr for f in fams] for m in _FAMILY_METHODS}
        diffs = {m: [comp[(robot, f, m)] for f in fams] for m in ("scbf-rrt", "scbf-rrt-robust")}
        for j, f in enumerate(fams):
            c0 = _cell(s, robot, f, "rrt")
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
                 f"**{_fmt(_mean([k.nodes_change_pct for k in diffs[m]]), signed=True)}"
                 " %**" for m in ("scbf-rrt", "scbf-rrt-robust")]
        lines.append(f"| **{robot}** | **mean** | | "
                     + " | ".join(_fmt(float(np.mean(sr[m]))) for m in _FAMILY_METHODS)
                     + " | " + " | ".join(means) + " |")
    return "\n".join(lines)


def families_ocbf(root: Path) -> str:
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
                     f"{_fmt(_mean([k.nodes_change_pct for k in ks]), signed=True)} % |")
    return "\n".join(lines)


def families_failures(root: Path) -> str:
    """Failed runs per reason on the families, for RRT / sCBF-INC-RRT / robust."""
    from cbfinc.experiments.failure_analysis import failure_counts
    from cbfinc.experiments.table1_report import paired_rows

    counts = failure_counts(paired_rows(
        _table1_rows(root, [f"{DATA}/table1_families_rows.jsonl.gz"])))
    methods = ("rrt", "scbf-rrt", "scbf-rrt-robust")
    lines = ["| robot | family | failed | near goal | cut | exploring |",
             "|---|---|---|---|---|---|"]
    groups = dict.fromkeys((r, d) for r, d, _ in counts)
    for robot, fam in sorted(groups,
                             key=lambda k: (_robot_order(k[0]), _FAMILY_ORDER.index(k[1]))):
        cs = [counts[(robot, fam, m)] for m in methods]
        cols = [" / ".join(str(sum(c.values())) for c in cs)]
        cols += [" / ".join(str(c[reason]) for c in cs) for reason in ("near goal", "cut",
                                                                        "exploring")]
        lines.append(f"| {robot} | {fam} | " + " | ".join(cols) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- arena
def arena_rows(root: Path, name: str) -> list[dict[str, Any]]:
    """The rows of the shipped arena ``name`` (``arena_100``, ``arena_small``)."""
    from cbfinc.experiments import arena

    return arena.read_rows(root / f"{DATA}/arena/{name}_rows.jsonl.gz")


#: The learned RRT variants whose budget cells are bold where they are at or above RRT's.
_LEARNED_RRT = ("scbf-rrt", "scbf-rrt-robust", "ocbf-rrt")


def arena_budgets(name: str) -> Callable[[Path], str]:
    """Problems solved within each budget (of the complete problems), per robot and method."""

    def render(root: Path) -> str:
        from cbfinc.experiments.arena_report import summarise
        from cbfinc.methods import get_method

        s = summarise(arena_rows(root, name))
        solved = {(p.robot, p.method, p.budget): p.n_solved for p in s.points}
        lines = ["| robot | method | " + " | ".join(f"{b:.2g} s" for b in s.budgets) + " |",
                 "|---|---|" + "---:|" * len(s.budgets)]
        robots = sorted({m.robot for m in s.methods}, key=_robot_order)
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


def arena_summary(name: str) -> Callable[[Path], str]:
    """The arena report's per-robot tables (solved, band, median times, CPU, path)."""

    def render(root: Path) -> str:
        from cbfinc.experiments.arena_report import format_markdown, summarise

        text = format_markdown(summarise(arena_rows(root, name)))
        body = text[text.index("\n## "):].strip("\n")
        return body.replace("## ", "### ")

    return render


# ---------------------------------------------------------------------------------- controller
def controller_cells(root: Path) -> str:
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

    fresh = summarise(controller_bench.read_rows(
        root / f"{DATA}/controller_rows.jsonl.gz"))
    by_key = {(c.robot, c.setting, c.variant): c for c in fresh.cells}
    cells = [by_key.get((c.robot, c.setting, c.variant), c)
             for c in read_csv_summary(root / f"{DATA}/controller.csv").cells]
    text = format_markdown(ControllerSummary(tuple(cells), ()))
    return "\n".join(_table_lines(text)[0])
