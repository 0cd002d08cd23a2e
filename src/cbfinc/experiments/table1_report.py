"""Table I report: summaries, paired statistics, Markdown, CSV and the bar plot.

:func:`summarise` averages over seeds, then over problems, as the paper does, over the problems
for which every method x seed finished (a paired comparison); :func:`write_report` writes
``table1.md`` (beside the paper's numbers), ``table1.csv`` and ``table1.png``. Everything here
is computed from rows alone (:mod:`cbfinc.experiments.table1_rows`).

Metrics (paper Sec. V-A): SR = share of trials that found a collision-free path within the
limit [%]; explored nodes = extension attempts, successful or not, averaged over all trials
(a failure counts its whole budget); planning / online time "summed over 100 testing cases"
= the mean per-trial time x 100 [s].
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import InvalidInputError
from cbfinc.experiments.failure_analysis import format_failures
from cbfinc.experiments.table1_rows import Trial, trial_key
from cbfinc.methods import PROFILES, TABLE1_METHODS, get_method
from cbfinc.planning.problem import SET_NAMES

#: The paper's Table I, state-based: (robot, difficulty, method) -> (SR %, explored nodes,
#: planning time summed over 100 cases [s]).
PAPER_TABLE1: dict[tuple[str, str, str], tuple[float, float, float]] = {
    ("magician", "easy", "rrt"): (91.2, 37.4, 42.3),
    ("magician", "easy", "scbf-rrt"): (97.7, 24.1, 45.8),
    ("magician", "hard", "rrt"): (68.1, 81.2, 43.3),
    ("magician", "hard", "scbf-rrt"): (84.6, 54.6, 45.3),
    ("panda", "easy", "rrt"): (85.7, 112.3, 166.0),
    ("panda", "easy", "scbf-rrt"): (92.0, 67.5, 160.5),
    ("panda", "hard", "rrt"): (62.8, 252.5, 278.6),
    ("panda", "hard", "scbf-rrt"): (76.1, 162.5, 345.8),
    ("panda", "easy", "hcbf-rrt"): (39.2, 134.1, 472.6),
    ("panda", "hard", "hcbf-rrt"): (26.3, 160.5, 525.3),
    ("magician", "easy", "sil-rrt"): (89.4, 43.0, 55.2),
    ("magician", "hard", "sil-rrt"): (58.2, 99.6, 80.1),
    ("panda", "easy", "sil-rrt"): (39.1, 324.9, 459.0),
    ("panda", "hard", "sil-rrt"): (25.3, 400.5, 547.2),
    ("magician", "easy", "srl-rrt"): (90.3, 40.4, 51.5),
    ("magician", "hard", "srl-rrt"): (60.8, 94.0, 73.4),
    ("panda", "easy", "srl-rrt"): (83.9, 124.9, 235.9),
    ("panda", "hard", "srl-rrt"): (60.1, 266.7, 395.3),
    ("magician", "easy", "sopt-rrt"): (84.6, 51.2, 65.7),
    ("magician", "hard", "sopt-rrt"): (64.5, 93.2, 70.6),
    ("panda", "easy", "sopt-rrt"): (26.5, 155.3, 902.8),
    ("panda", "hard", "sopt-rrt"): (16.4, 174.9, 942.3),
}



# ---------------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class Table1Cell:
    """One robot x difficulty x method entry (seed means, then problem means).

    Attributes:
        sr: success rate [%]; explored_nodes: mean explored nodes (failures included);
        planning_time_100 / online_time_100: mean per-trial time x 100 [s] (the paper's
        "summed over 100 testing cases"); wall_time_100: the same for the wall time;
        path_duration: mean duration of the solved paths [s] (None: none solved);
        n_problems, n_seeds: what the means cover; paper_*: Table I (None if not in it).
    """

    robot: str
    difficulty: str
    method: str
    n_problems: int
    n_seeds: int
    sr: float
    explored_nodes: float
    planning_time_100: float
    online_time_100: float
    wall_time_100: float
    path_duration: float | None
    paper_sr: float | None
    paper_explored_nodes: float | None
    paper_planning_time_100: float | None


@dataclass(frozen=True)
class Table1Comparison:
    """Candidate vs baseline on one robot x difficulty (the same paired problems).

    Attributes:
        sr_diff: SR(candidate) - SR(baseline) [points]; sr_diff_ci95: normal 95 % interval
            of that difference over the paired per-problem differences;
        nodes_change_pct: 100 (nodes_c / nodes_b - 1) [%];
        planning_time_ratio: planning time candidate / baseline; paper_*: the same from
        Table I (None when the paper has no such pair).
    """

    robot: str
    difficulty: str
    baseline: str
    candidate: str
    n_problems: int
    sr_diff: float
    sr_diff_ci95: tuple[float, float]
    nodes_change_pct: float | None
    planning_time_ratio: float | None
    paper_sr_diff: float | None
    paper_nodes_change_pct: float | None
    paper_planning_time_ratio: float | None


@dataclass(frozen=True)
class Table1Summary:
    """The summarised table: cells, and candidate-vs-baseline comparisons."""

    cells: tuple[Table1Cell, ...]
    comparisons: tuple[Table1Comparison, ...]

    def cell(self, robot: str, difficulty: str, method: str) -> Table1Cell | None:
        """The cell of (robot, difficulty, method), or None."""
        for c in self.cells:
            if (c.robot, c.difficulty, c.method) == (robot, difficulty, method):
                return c
        return None


def _ordered(values: Iterable[str], order: Sequence[str]) -> list[str]:
    vals = set(values)
    return [v for v in order if v in vals] + sorted(vals - set(order))


def _paired_groups(rows: Iterable[Mapping[str, Any]]):
    """Per robot x difficulty (in report order) with a complete problem: (robot, difficulty,
    {trial: row}, methods, seeds, complete problem indices), where a problem is complete when
    every method x seed of the group has its row."""
    groups: dict[tuple[str, str], dict[Trial, Mapping[str, Any]]] = {}
    for row in rows:
        key = trial_key(row)
        groups.setdefault((key.robot, key.difficulty), {}).setdefault(key, row)
    for robot in _ordered({r for r, _ in groups}, tuple(PROFILES)):
        for difficulty in _ordered({d for r, d in groups if r == robot}, SET_NAMES):
            g = groups[(robot, difficulty)]
            methods = _ordered({k.method for k in g}, TABLE1_METHODS)
            seeds = sorted({k.seed for k in g})
            complete = [i for i in sorted({k.index for k in g})
                        if all(Trial(robot, difficulty, i, m, s) in g
                               for m in methods for s in seeds)]
            if complete:
                yield robot, difficulty, g, methods, seeds, complete


def paired_rows(rows: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows :func:`summarise` counts: those of the complete problems of each group."""
    out = []
    for robot, difficulty, g, methods, seeds, complete in _paired_groups(rows):
        out += [g[Trial(robot, difficulty, i, m, s)] for i in complete for m in methods
                for s in seeds]
    return out


def summarise(rows: Iterable[Mapping[str, Any]], *, baseline: str = "rrt",
              candidates: Sequence[str] | None = None) -> Table1Summary:
    """Per robot x difficulty x method means, as the paper averages (seeds, then problems).

    Within a robot x difficulty, the methods and seeds are those its rows hold, and only the
    problems for which every method x seed has a row are included, so every method is
    compared on the same problems. Each of ``candidates`` (default: every method of the rows
    but ``baseline``, in registry order) is compared with ``baseline`` where both are present.
    """
    cells, comps = [], []
    for robot, difficulty, g, methods, seeds, complete in _paired_groups(rows):
        by_method: dict[str, dict[str, np.ndarray]] = {}
        for m in methods:
            pp = {k: np.array([np.mean([float(g[Trial(robot, difficulty, i, m, s)][k])
                                        for s in seeds]) for i in complete])
                  for k in ("success", "explored_nodes", "planning_time", "online_time",
                            "wall_time")}
            by_method[m] = pp
            durations = [g[Trial(robot, difficulty, i, m, s)]["path_duration"]
                         for i in complete for s in seeds]
            durations = [d for d in durations if d is not None]
            paper = PAPER_TABLE1.get((robot, difficulty, m))
            cells.append(Table1Cell(
                robot=robot, difficulty=difficulty, method=m, n_problems=len(complete),
                n_seeds=len(seeds), sr=100.0 * float(pp["success"].mean()),
                explored_nodes=float(pp["explored_nodes"].mean()),
                planning_time_100=100.0 * float(pp["planning_time"].mean()),
                online_time_100=100.0 * float(pp["online_time"].mean()),
                wall_time_100=100.0 * float(pp["wall_time"].mean()),
                path_duration=float(np.mean(durations)) if durations else None,
                paper_sr=paper[0] if paper else None,
                paper_explored_nodes=paper[1] if paper else None,
                paper_planning_time_100=paper[2] if paper else None,
            ))
        for candidate in (methods if candidates is None else candidates):
            if baseline not in by_method or candidate not in by_method \
                    or baseline == candidate:
                continue
            b, c = by_method[baseline], by_method[candidate]
            d = 100.0 * (c["success"] - b["success"])
            half = 1.96 * float(d.std(ddof=1)) / math.sqrt(len(d)) if len(d) > 1 \
                else math.inf
            pb = PAPER_TABLE1.get((robot, difficulty, baseline))
            pc = PAPER_TABLE1.get((robot, difficulty, candidate))
            comps.append(Table1Comparison(
                robot=robot, difficulty=difficulty, baseline=baseline, candidate=candidate,
                n_problems=len(complete), sr_diff=float(d.mean()),
                sr_diff_ci95=(float(d.mean()) - half, float(d.mean()) + half),
                nodes_change_pct=_change_pct(c["explored_nodes"].mean(),
                                             b["explored_nodes"].mean()),
                planning_time_ratio=_ratio(c["planning_time"].mean(),
                                           b["planning_time"].mean()),
                paper_sr_diff=round(pc[0] - pb[0], 6) if pb and pc else None,
                paper_nodes_change_pct=_change_pct(pc[1], pb[1]) if pb and pc else None,
                paper_planning_time_ratio=_ratio(pc[2], pb[2]) if pb and pc else None,
            ))
    return Table1Summary(tuple(cells), tuple(comps))


def _ratio(a: float, b: float) -> float | None:
    return float(a) / float(b) if b > 0 else None


def _change_pct(a: float, b: float) -> float | None:
    r = _ratio(a, b)
    return None if r is None else 100.0 * (r - 1.0)


# ---------------------------------------------------------------------------------- report
def _fmt(v: float | None, digits: int = 1, signed: bool = False) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


def format_markdown(summary: Table1Summary, rows: Sequence[Mapping[str, Any]] = ()) -> str:
    """The Markdown report: our numbers beside the paper's Table I, then the comparisons."""
    lines = ["# Table I (state-based): our run vs the paper", ""]
    if rows:
        revs = sorted({str(r.get("git_rev")) for r in rows})
        validators = sorted({str(r.get("validator")) for r in rows})
        limits = sorted({f"{r['robot']} {r.get('max_explored')}" for r in rows})
        lines += [f"{len(rows)} trial rows; validator {', '.join(validators)}; exploration "
                  f"limit {', '.join(limits)}; git {', '.join(revs)}.", ""]
    lines += [
        "Means over seeds, then over problems; only problems where every method x seed "
        "finished are counted (paired). Explored nodes: extension attempts, failures count "
        "their whole budget. Times: mean per-trial time x 100 (the paper's \"summed over 100 "
        "testing cases\"), machine-dependent. Paper values in parentheses. Success is the "
        "paper's test: a node within 0.2 rad of the goal and safe at 2 cm (`cbfinc plan` "
        "finishes at the exact goal instead).",
        "",
        "| robot | difficulty | method | problems x seeds | SR % (paper) | explored nodes "
        "(paper) | planning s / 100 (paper) | online s / 100 | mean path duration s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary.cells:
        lines.append(
            f"| {c.robot} | {c.difficulty} | {get_method(c.method).label} | "
            f"{c.n_problems} x {c.n_seeds} | {_fmt(c.sr)} ({_fmt(c.paper_sr)}) | "
            f"{_fmt(c.explored_nodes)} ({_fmt(c.paper_explored_nodes)}) | "
            f"{_fmt(c.planning_time_100)} ({_fmt(c.paper_planning_time_100)}) | "
            f"{_fmt(c.online_time_100)} | {_fmt(c.path_duration, 2)} |"
        )
    if summary.comparisons:
        lines += [
            "",
            "## Candidate vs baseline (same problems)",
            "",
            "| robot | difficulty | candidate vs baseline | problems | SR diff points "
            "(paper) | 95 % CI | explored-nodes change % (paper) | planning-time ratio "
            "(paper) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for k in summary.comparisons:
            lo, hi = k.sr_diff_ci95
            lines.append(
                f"| {k.robot} | {k.difficulty} | {k.candidate} vs {k.baseline} | "
                f"{k.n_problems} | {_fmt(k.sr_diff, signed=True)} "
                f"({_fmt(k.paper_sr_diff, signed=True)}) | "
                f"[{_fmt(lo, signed=True)}, {_fmt(hi, signed=True)}] | "
                f"{_fmt(k.nodes_change_pct, signed=True)} "
                f"({_fmt(k.paper_nodes_change_pct, signed=True)}) | "
                f"{_fmt(k.planning_time_ratio, 2)} ({_fmt(k.paper_planning_time_ratio, 2)}) |"
            )
    lines += format_failures(paired_rows(rows), label=lambda m: get_method(m).label)
    return "\n".join(lines) + "\n"


def format_csv(summary: Table1Summary) -> str:
    """One CSV line per cell (the :class:`Table1Cell` fields)."""
    return files.dataclass_csv(summary.cells, Table1Cell)


def plot_table1(summary: Table1Summary):
    """Grouped bars of SR and explored nodes per robot/difficulty and method (paper: marks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys((c.robot, c.difficulty) for c in summary.cells))
    methods = _ordered({c.method for c in summary.cells}, TABLE1_METHODS)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(groups))
    for ax, attr, paper_attr, label in (
        (axes[0], "sr", "paper_sr", "success rate (%)"),
        (axes[1], "explored_nodes", "paper_explored_nodes", "mean explored nodes"),
    ):
        for j, m in enumerate(methods):
            vals, paper = [], []
            for r, d in groups:
                c = summary.cell(r, d, m)
                vals.append(getattr(c, attr) if c else np.nan)
                paper.append(getattr(c, paper_attr) if c and getattr(c, paper_attr) is not None
                             else np.nan)
            xs = x - 0.4 + width * (j + 0.5)
            ax.bar(xs, vals, width * 0.9, label=f"{get_method(m).label} (ours)",
                   color=f"C{j}")
            if not np.all(np.isnan(paper)):
                ax.plot(xs, paper, "k_", markersize=18, markeredgewidth=2.5,
                        label="paper" if j == 0 else None)
        ax.set_xticks(x, [f"{r}\n{d}" for r, d in groups])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylim(0, 105)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9)
    ns = sorted({(c.n_problems, c.n_seeds) for c in summary.cells})
    fig.suptitle("Table I: ours (bars) vs paper (black marks); problems x seeds: "
                 + ", ".join(f"{a}x{b}" for a, b in ns))
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def write_report(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike, *,
                 baseline: str = "rrt") -> dict[str, Path]:
    """Write ``table1.md``, ``table1.csv`` and ``table1.png`` (atomically) into ``out_dir``,
    every other method compared with ``baseline``.

    Returns the paths by kind (``md``, ``csv``, ``png``).

    Raises:
        InvalidInputError: no problem has every method x seed finished yet.
    """
    summary = summarise(rows, baseline=baseline)
    if not summary.cells:
        raise InvalidInputError(
            "no problem has a row for every method x seed yet: nothing to report"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / "table1.md", "csv": out / "table1.csv", "png": out / "table1.png"}
    files.write_text(paths["md"], format_markdown(summary, list(rows)))
    files.write_text(paths["csv"], format_csv(summary))
    files.save_figure(plot_table1(summary), paths["png"], dpi=110)
    return paths
