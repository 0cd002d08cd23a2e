"""The planner arena's report: success rate against wall-clock budget, per robot and method.

A run (problem x seed) is solved within budget ``b`` when it succeeded with
``time_to_solution <= b``. Only *complete* problems count: those with a row for every method x
seed of their robot, so that every method of a panel faces the same problems. The 95 % band
of a success rate is the Wilson score interval with the number of *problems* as the sample size
(the rate is the mean over problems of each problem's solved fraction over its seeds; seeds of
one problem are not independent samples, so they do not narrow the band). Unlike a bootstrap,
it does not collapse to a point at 0 % or 100 %.

Wall-clock budgets depend on the machine and its load: the report prints the range of the
1-minute load average the rows recorded at their start.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import InvalidInputError

#: The normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054


def wilson(rate: float, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``rate`` observed on ``n`` samples."""
    if n <= 0:
        return 0.0, 1.0
    d = 1 + z * z / n
    centre = (rate + z * z / (2 * n)) / d
    half = z * np.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n)) / d
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


@dataclass(frozen=True)
class CurvePoint:
    """Success within one budget: rate and its 95 % Wilson band (fractions), over
    ``n_runs`` runs of ``n_problems`` problems."""

    robot: str
    method: str
    budget: float
    n_problems: int
    n_runs: int
    n_solved: int
    rate: float
    low: float
    high: float


@dataclass(frozen=True)
class MethodSummary:
    """One method on one robot: solved runs at the largest budget, the median time to the
    first solution over the solved runs and over all runs (unsolved censored at the time
    limit: None when half or more are unsolved), mean CPU time of the solved runs, and the mean
    path length [rad] and duration [s] of the solved runs."""

    robot: str
    method: str
    n_problems: int
    n_runs: int
    n_solved: int
    time_limit: float
    median_time_solved: float | None
    median_time_censored: float | None
    mean_cpu_time_solved: float | None
    mean_path_length: float | None
    mean_path_duration: float | None


@dataclass(frozen=True)
class ArenaSummary:
    points: list[CurvePoint]
    methods: list[MethodSummary]
    budgets: list[float]
    load_range: tuple[float, float]
    validators: list[str]
    difficulties: list[str]


def _ordered_methods(names: Iterable[str]) -> list[str]:
    from cbfinc.methods import METHODS

    names = set(names)
    return [m for m in METHODS if m in names]


def complete_groups(rows: Iterable[Mapping[str, Any]]):
    """Per robot: (robot, methods, seeds, complete problem indices,
    {(index, method, seed): row})."""
    groups: dict[str, dict[tuple[int, str, int], Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(r["robot"], {}).setdefault((r["index"], r["method"], r["seed"]), r)
    for robot in sorted(groups):
        g = groups[robot]
        methods = _ordered_methods({k[1] for k in g})
        seeds = sorted({k[2] for k in g})
        complete = [i for i in sorted({k[0] for k in g})
                    if all((i, m, s) in g for m in methods for s in seeds)]
        if complete:
            yield robot, methods, seeds, complete, g


def _times(g, complete, method, seeds) -> np.ndarray:
    """(problems, seeds) times to the first solution, inf where unsolved."""
    t = np.full((len(complete), len(seeds)), np.inf)
    for a, i in enumerate(complete):
        for b, s in enumerate(seeds):
            row = g[(i, method, s)]
            if row["success"]:
                t[a, b] = row["time_to_solution"]
    return t


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def summarise(rows: Iterable[Mapping[str, Any]]) -> ArenaSummary:
    """Curves and per-method numbers of the complete problems of ``rows``."""
    rows = list(rows)
    budgets = sorted({float(b) for r in rows for b in r["budgets"]})
    points, methods = [], []
    for robot, ms, seeds, complete, g in complete_groups(rows):
        n_p = len(complete)
        for m in ms:
            t = _times(g, complete, m, seeds)
            for b in budgets:
                rate = float((t <= b).mean(axis=1).mean())
                points.append(CurvePoint(robot, m, b, n_p, t.size, int((t <= b).sum()), rate,
                                         *wilson(rate, n_p)))
            runs = [g[(i, m, s)] for i in complete for s in seeds]
            solved = [r for r in runs if r["success"]]
            limit = max(r["time_limit"] for r in runs)
            flat = np.sort(t.ravel())
            censored = float(np.median(flat)) if np.isfinite(np.median(flat)) else None
            methods.append(MethodSummary(
                robot, m, n_p, len(runs), len(solved), limit,
                float(np.median([r["time_to_solution"] for r in solved])) if solved else None,
                censored, _mean([r["cpu_time"] for r in solved]),
                _mean([r["path_length"] for r in solved]),
                _mean([r["path_duration"] for r in solved])))
    loads = [float(r["load_avg_1m"]) for r in rows] or [0.0]
    return ArenaSummary(points, methods, budgets, (min(loads), max(loads)),
                        sorted({r["validator"] for r in rows}),
                        sorted({r["difficulty"] for r in rows}))


def _f(v: float | None, digits: int = 3, none: str = "—") -> str:
    return none if v is None else f"{v:.{digits}g}"


def format_markdown(summary: ArenaSummary, rows: Sequence[Mapping[str, Any]] = ()) -> str:
    """The report as Markdown: per robot, a table of every method."""
    from cbfinc.methods import get_method

    lo, hi = summary.load_range
    lines = ["# Planner arena", "",
             f"Problem set(s): {', '.join(summary.difficulties)}; RRT validator: "
             f"{', '.join(summary.validators)}; budgets [s]: "
             + ", ".join(f"{b:.3g}" for b in summary.budgets) + ".",
             f"Wall-clock budgets depend on the machine and its load: the 1-minute load average "
             f"at the runs' start was {lo:.2f} to {hi:.2f}.", ""]
    for robot in dict.fromkeys(m.robot for m in summary.methods):
        cells = [m for m in summary.methods if m.robot == robot]
        c0 = cells[0]
        lines += [f"## {robot} ({c0.n_problems} problems x {c0.n_runs // c0.n_problems} "
                  f"seeds)", "",
                  f"| method | solved by {c0.time_limit:.3g} s | 95 % band | median time to "
                  "solution, solved [s] | median, unsolved censored [s] | mean CPU, solved [s] "
                  "| mean path length [rad] | mean duration [s] |",
                  "|---|---|---|---|---|---|---|---|"]
        for c in cells:
            p = next(x for x in reversed(summary.points)
                     if x.robot == robot and x.method == c.method)
            lines.append(
                f"| {get_method(c.method).label} (`{c.method}`) | {c.n_solved}/{c.n_runs} "
                f"({100 * c.n_solved / c.n_runs:.0f} %) | {100 * p.low:.0f}–{100 * p.high:.0f} % "
                f"| {_f(c.median_time_solved)} | "
                f"{_f(c.median_time_censored, none=f'> {c.time_limit:.3g}')} | "
                f"{_f(c.mean_cpu_time_solved)} | {_f(c.mean_path_length)} | "
                f"{_f(c.mean_path_duration)} |")
        lines.append("")
    return "\n".join(lines)


def format_csv(summary: ArenaSummary) -> str:
    """The curves: one line per robot x method x budget."""
    return files.dataclass_csv(summary.points, CurvePoint)


def format_summary_csv(summary: ArenaSummary) -> str:
    """The per-method numbers: one line per robot x method."""
    return files.dataclass_csv(summary.methods, MethodSummary)


def plot_arena(summary: ArenaSummary):
    """Success rate against budget (log x), one panel per robot, a line and band per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cbfinc.methods import get_method

    robots = list(dict.fromkeys(m.robot for m in summary.methods))
    all_methods = _ordered_methods({m.method for m in summary.methods})
    colors = {m: f"C{j % 10}" for j, m in enumerate(all_methods)}
    styles = {m: "--" if j >= 10 else "-" for j, m in enumerate(all_methods)}
    fig, axes = plt.subplots(1, len(robots), figsize=(5.6 * len(robots), 4.4), squeeze=False)
    for ax, robot in zip(axes[0], robots, strict=True):
        for m in all_methods:
            pts = [p for p in summary.points if p.robot == robot and p.method == m]
            if not pts:
                continue
            x = [p.budget for p in pts]
            ax.plot(x, [100 * p.rate for p in pts], styles[m], color=colors[m], marker=".",
                    label=get_method(m).label + f" ({m})")
            ax.fill_between(x, [100 * p.low for p in pts], [100 * p.high for p in pts],
                            color=colors[m], alpha=0.12, linewidth=0)
        cell = next(c for c in summary.methods if c.robot == robot)
        ax.set_xscale("log")
        ax.set_ylim(-2, 102)
        ax.set_xlabel("wall-clock budget per problem [s]")
        ax.set_ylabel("solved within budget [%]")
        ax.set_title(f"{robot}: {cell.n_problems} problems x {cell.n_runs // cell.n_problems} "
                     "seeds")
        ax.grid(alpha=0.3, which="both")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(5, len(labels)), fontsize=8)
    lo, hi = summary.load_range
    fig.suptitle(f"Planner arena: success vs time budget (95 % Wilson bands over problems; "
                 f"load avg {lo:.1f}–{hi:.1f})", fontsize=10)
    fig.tight_layout(rect=(0, 0.06 + 0.035 * ((len(labels) - 1) // 5), 1, 1))
    return fig


def write_report(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike
                 ) -> dict[str, Path]:
    """Write ``arena.md``, ``arena.csv`` (curves), ``arena_summary.csv`` and ``arena.png``
    (atomically) into ``out_dir``; returns the paths by kind (``md``, ``csv``,
    ``summary_csv``, ``png``).

    Raises:
        InvalidInputError: no problem has every method x seed finished yet.
    """
    summary = summarise(rows)
    if not summary.methods:
        raise InvalidInputError("no problem has a row for every method x seed yet: "
                                "nothing to report")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / "arena.md", "csv": out / "arena.csv",
             "summary_csv": out / "arena_summary.csv", "png": out / "arena.png"}
    files.write_text(paths["md"], format_markdown(summary, list(rows)))
    files.write_text(paths["csv"], format_csv(summary))
    files.write_text(paths["summary_csv"], format_summary_csv(summary))
    files.save_figure(plot_arena(summary), paths["png"], dpi=110)
    return paths
