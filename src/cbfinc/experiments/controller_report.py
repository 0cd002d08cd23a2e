"""Controller-only report (Fig. 6): summaries with 95 % intervals, Markdown, CSV, the figure.

Everything is computed from rows alone (:mod:`.controller_bench`). Within one robot x setting
only the problems for which every variant x seed has a row are counted (paired), and each
metric is a mean over those problems of the per-problem mean over seeds:

* goal-reaching rate [%]: the goal reached (‖q − goal‖₂ <= 0.2 rad) with no unsafe state before;
* safety rate per episode [%]: episodes with no unsafe state (the authors' code);
* safety rate per state [%]: the share of the visited simulation states that are safe, per
  episode, then averaged (the paper's text: "the ratio of collision-free states along the
  entire trajectory");
* makespan [control steps, 1/30 s]: the steps to the goal, over the successful episodes only.

95 % intervals: percentile bootstrap over *problems* (2000 resamples, fixed seed, so a report is
reproducible). Seeds of one problem are strongly correlated (they only perturb the start), so
resampling trials as if independent would give intervals that are too narrow. Differences
between two variants are bootstrapped paired (the same resampled problems for both).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import InvalidInputError
from cbfinc.experiments.controller_bench import ControllerTrial, trial_key
from cbfinc.experiments.controller_problems import SCENE_SETTINGS
from cbfinc.experiments.controller_variants import VARIANT_NAMES, get_variant
from cbfinc.infra.row_schema import Field, Rule, read_csv_rows

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
#: (candidate, baseline) pairs compared where both are present.
COMPARISONS: tuple[tuple[str, str], ...] = (
    ("scbf", "lqr"), ("hcbf", "lqr"), ("ocbf-full", "lqr"), ("ocbf-full", "scbf"),
    ("ocbf-lidar", "lqr"), ("ocbf-lidar", "ocbf-lidar-novel"), ("ocbf-lidar-novel", "lqr"),
    ("scbf-vel", "scbf"), ("scbf-safe", "scbf"), ("ocbf-full", "ocbf-full-novel"),
    ("scbf-safe", "scbf-safe-novel"), ("ocbf-lidar-track", "ocbf-lidar-novel"),
    ("ocbf-lidar-track", "ocbf-lidar"), ("ocbf-lidar-exact", "ocbf-lidar-novel"),
    ("scbf-preview", "scbf"),
)
#: What the paper says of Fig. 6 in its text (the figure itself gives no numbers we can read).
PAPER_FIG6_TEXT = (
    "The paper's Fig. 6 is a plot; its text gives no absolute numbers, only that in the static, "
    "fully observed setting oCBF-INC beats the baselines (RL, IL) by about 2 % in goal-reaching "
    "and safety rate on the Magician and by more than 15 % on the Panda, that every controller "
    "drops substantially in the moving, LiDAR setting, and that makespans are comparable."
)

Interval = tuple[float, float]


@dataclass(frozen=True)
class ControllerCell:
    """One robot x setting x variant entry (rates in %, intervals 95 %).

    Attributes:
        n_problems, n_seeds: what the means cover; n_success: successful episodes;
        goal_rate, safety_episode, safety_state: the three rates [%], with ``*_ci``;
        makespan_steps: mean control steps of the successes (None: none), ``makespan_ci``;
        makespan_s: the same in seconds; min_clearance_median: median over episodes of the
        smallest scene distance [m]; online_ms_per_step: mean observation + controller time
        per control step [ms]; active_pct: mean share of steps the filter acted [%].
    """

    robot: str
    setting: str
    variant: str
    n_problems: int
    n_seeds: int
    n_success: int
    goal_rate: float
    goal_rate_ci: Interval
    safety_episode: float
    safety_episode_ci: Interval
    safety_state: float
    safety_state_ci: Interval
    makespan_steps: float | None
    makespan_ci: Interval | None
    makespan_s: float | None
    min_clearance_median: float
    online_ms_per_step: float
    active_pct: float


@dataclass(frozen=True)
class ControllerComparison:
    """Candidate minus baseline on one robot x setting (points), paired over problems."""

    robot: str
    setting: str
    candidate: str
    baseline: str
    n_problems: int
    goal_rate_diff: float
    goal_rate_diff_ci: Interval
    safety_episode_diff: float
    safety_episode_diff_ci: Interval
    safety_state_diff: float
    safety_state_diff_ci: Interval


@dataclass(frozen=True)
class ControllerSummary:
    """The summarised benchmark."""

    cells: tuple[ControllerCell, ...]
    comparisons: tuple[ControllerComparison, ...]

    def cell(self, robot: str, setting: str, variant: str) -> ControllerCell | None:
        """The cell of (robot, setting, variant), or None."""
        for c in self.cells:
            if (c.robot, c.setting, c.variant) == (robot, setting, variant):
                return c
        return None


def _ordered(values: Iterable[str], order: Sequence[str]) -> list[str]:
    vals = set(values)
    return [v for v in order if v in vals] + sorted(vals - set(order))


def _boot_indices(n: int) -> np.ndarray:
    """(B, n) problem indices of the bootstrap resamples (the same for every metric)."""
    return np.random.default_rng(BOOTSTRAP_SEED).integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))


def _mean_ci(per_problem: np.ndarray, idx: np.ndarray, scale: float = 100.0
             ) -> tuple[float, Interval]:
    """Mean of the (P,) per-problem values and its percentile interval, times ``scale``."""
    boot = per_problem[idx].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return scale * float(per_problem.mean()), (scale * float(lo), scale * float(hi))


def summarise(rows: Iterable[Mapping[str, Any]]) -> ControllerSummary:
    """Cells and comparisons of ``rows`` (see the module docstring for the definitions)."""
    groups: dict[tuple[str, str], dict[ControllerTrial, Mapping[str, Any]]] = {}
    for row in rows:
        k = trial_key(row)
        groups.setdefault((k.robot, k.setting), {}).setdefault(k, row)
    cells, comps = [], []
    from cbfinc.robots import ROBOT_NAMES

    for robot in _ordered({r for r, _ in groups}, ROBOT_NAMES):
        for setting in _ordered({s for r, s in groups if r == robot}, SCENE_SETTINGS):
            g = groups[(robot, setting)]
            variants = _ordered({k.variant for k in g}, VARIANT_NAMES)
            seeds = sorted({k.seed for k in g})
            complete = [i for i in sorted({k.index for k in g})
                        if all(ControllerTrial(robot, setting, i, v, s) in g
                               for v in variants for s in seeds)]
            if not complete:
                continue
            idx = _boot_indices(len(complete))
            per: dict[str, dict[str, np.ndarray]] = {}
            for v in variants:
                trial_rows = [[g[ControllerTrial(robot, setting, i, v, s)] for s in seeds]
                              for i in complete]

                def field(name: str, rows_=trial_rows) -> np.ndarray:
                    return np.array([[float(r[name]) for r in rs] for rs in rows_])

                success = field("success")
                episode_safe = 1.0 - field("collided")
                per[v] = {"goal": success.mean(1), "episode": episode_safe.mean(1),
                          "state": field("safe_fraction").mean(1)}
                goal, goal_ci = _mean_ci(per[v]["goal"], idx)
                epi, epi_ci = _mean_ci(per[v]["episode"], idx)
                sta, sta_ci = _mean_ci(per[v]["state"], idx)
                # makespan over successes: a ratio of sums, bootstrapped over problems
                steps = np.array([[r["makespan_steps"] or 0 for r in rs] for rs in trial_rows],
                                 dtype=float)
                num, den = steps.sum(1), success.sum(1)
                n_success = int(den.sum())
                if n_success:
                    bn, bd = num[idx].sum(1), den[idx].sum(1)
                    ratio = bn[bd > 0] / bd[bd > 0]
                    lo, hi = np.percentile(ratio, [2.5, 97.5])
                    makespan: float | None = float(num.sum() / n_success)
                    mk_ci: Interval | None = (float(lo), float(hi))
                else:
                    makespan, mk_ci = None, None
                flat = [r for rs in trial_rows for r in rs]
                control_dt = float(flat[0]["protocol"].get("control_dt", 1 / 30))
                cells.append(ControllerCell(
                    robot=robot, setting=setting, variant=v, n_problems=len(complete),
                    n_seeds=len(seeds), n_success=n_success, goal_rate=goal,
                    goal_rate_ci=goal_ci, safety_episode=epi, safety_episode_ci=epi_ci,
                    safety_state=sta, safety_state_ci=sta_ci, makespan_steps=makespan,
                    makespan_ci=mk_ci,
                    makespan_s=None if makespan is None else makespan * control_dt,
                    min_clearance_median=float(np.median(
                        [np.inf if r["min_clearance"] is None else r["min_clearance"]
                         for r in flat])),
                    online_ms_per_step=1e3 * float(np.mean([r["online_time_per_step"]
                                                            for r in flat])),
                    active_pct=100.0 * float(np.mean([r["active_fraction"] for r in flat])),
                ))
            for cand, base in COMPARISONS:
                if cand in per and base in per:
                    diffs = {m: per[cand][m] - per[base][m] for m in ("goal", "episode", "state")}
                    (gd, gci), (ed, eci), (sd, sci) = (_mean_ci(diffs[m], idx)
                                                       for m in ("goal", "episode", "state"))
                    comps.append(ControllerComparison(
                        robot=robot, setting=setting, candidate=cand, baseline=base,
                        n_problems=len(complete), goal_rate_diff=gd, goal_rate_diff_ci=gci,
                        safety_episode_diff=ed, safety_episode_diff_ci=eci,
                        safety_state_diff=sd, safety_state_diff_ci=sci))
    return ControllerSummary(tuple(cells), tuple(comps))


# ---------------------------------------------------------------------------------- report
def _fmt(v: float | None, digits: int = 1, signed: bool = False) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


def _ci(ci: Interval | None, digits: int = 1, signed: bool = False) -> str:
    if ci is None:
        return ""
    return f" [{_fmt(ci[0], digits, signed)}, {_fmt(ci[1], digits, signed)}]"


def format_markdown(summary: ControllerSummary, rows: Sequence[Mapping[str, Any]] = ()) -> str:
    """The Markdown report: the cells with 95 % intervals, then the paired comparisons."""
    lines = ["# Controller-only evaluation (Fig. 6)", ""]
    if rows:
        revs = sorted({str(r.get("git_rev")) for r in rows})
        protocols = sorted({str(sorted(r["protocol"].items())) for r in rows})
        p = rows[0]["protocol"]
        lines += [
            f"{len(rows)} trial rows; git {', '.join(revs)}; horizon {p['horizon']} control "
            f"steps at {1 / p['control_dt']:.0f} Hz (sim {1 / p['sim_dt']:.0f} Hz); goal "
            f"‖q − goal‖₂ <= {p['goal_tolerance']} rad; unsafe: scene distance < "
            f"{p['collision_margin']} m or self-collision, checked at every sim step; seeds "
            f"perturb the start by U(±{p['start_noise']}) rad per joint, action noise "
            f"{p['action_noise']} u_max; "
            + ("episodes end at the first collision." if p["stop_at_collision"] else
               "episodes go on after a collision (per-state safety).")
            + ("" if len(protocols) == 1 else " WARNING: rows of several protocols."),
            "",
        ]
    lines += [
        "Means over seeds, then over the problems where every variant x seed finished "
        "(paired); [95 % bootstrap interval over problems]. Goal: reached with no collision "
        "before. Safety per episode: no unsafe state in the episode; per state: share of safe "
        "sim states. Makespan: control steps (1/30 s) to the goal, successes only.",
        "",
        "| robot | setting | controller | problems x seeds | goal-reaching % | safety % "
        "(per episode) | safety % (per state) | makespan steps | min clearance median m "
        "| online ms/step | filter active % |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary.cells:
        lines.append(
            f"| {c.robot} | {c.setting} | {get_variant(c.variant).label} | "
            f"{c.n_problems} x {c.n_seeds} | {_fmt(c.goal_rate)}{_ci(c.goal_rate_ci)} | "
            f"{_fmt(c.safety_episode)}{_ci(c.safety_episode_ci)} | "
            f"{_fmt(c.safety_state)}{_ci(c.safety_state_ci)} | "
            f"{_fmt(c.makespan_steps)}{_ci(c.makespan_ci)} | "
            f"{_fmt(c.min_clearance_median, 3)} | {_fmt(c.online_ms_per_step, 3)} | "
            f"{_fmt(c.active_pct)} |")
    if summary.comparisons:
        lines += [
            "", "## Paired differences (candidate − baseline, points)", "",
            "| robot | setting | candidate vs baseline | problems | goal-reaching | safety "
            "(per episode) | safety (per state) |",
            "|---|---|---|---|---|---|---|",
        ]
        for k in summary.comparisons:
            lines.append(
                f"| {k.robot} | {k.setting} | {k.candidate} vs {k.baseline} | {k.n_problems} | "
                f"{_fmt(k.goal_rate_diff, signed=True)}{_ci(k.goal_rate_diff_ci, signed=True)} "
                f"| {_fmt(k.safety_episode_diff, signed=True)}"
                f"{_ci(k.safety_episode_diff_ci, signed=True)} | "
                f"{_fmt(k.safety_state_diff, signed=True)}"
                f"{_ci(k.safety_state_diff_ci, signed=True)} |")
    lines += ["", PAPER_FIG6_TEXT]
    return "\n".join(lines) + "\n"


def format_csv(summary: ControllerSummary) -> str:
    """One CSV line per cell; an interval is two columns ``*_lo``, ``*_hi``."""
    flat = []
    for c in summary.cells:
        d: dict[str, Any] = {}
        for k, v in asdict(c).items():
            if k.endswith("_ci"):
                base = k[:-3]
                d[f"{base}_lo"], d[f"{base}_hi"] = ("", "") if v is None else v
            else:
                d[k] = "" if v is None else v
        flat.append(d)
    buf = io.StringIO()
    if flat:
        w = csv.DictWriter(buf, fieldnames=list(flat[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(flat)
    return buf.getvalue()


def _empty_together(lo: str, hi: str) -> Callable[[Mapping[str, Any]], bool]:
    """A rule's ``holds``: the row's fields ``lo`` and ``hi`` are both empty or both set (a
    function binds the names, which a typed lambda in the loop could not)."""
    return lambda r: (r[lo] is None) == (r[hi] is None)


def _csv_columns() -> tuple[tuple[Field, ...], tuple[Rule, ...]]:
    """The columns :func:`format_csv` writes, as fields (from :class:`ControllerCell`: its
    ``*_ci`` intervals are ``*_lo``, ``*_hi`` pairs, both empty or both numbers)."""
    columns: list[Field] = []
    rules: list[Rule] = []
    for f in fields(ControllerCell):
        kind = str(f.type)
        nullable = "None" in kind
        if f.name.endswith("_ci"):
            lo, hi = f"{f.name[:-3]}_lo", f"{f.name[:-3]}_hi"
            columns += [Field(lo, "float", nullable=nullable), Field(hi, "float",
                                                                     nullable=nullable)]
            rules.append(Rule(hi, f"empty exactly when {lo} is",
                              _empty_together(lo, hi)))
        elif kind == "str":
            columns.append(Field(f.name, "str"))
        elif kind == "int":
            columns.append(Field(f.name, "int", low=0))
        else:
            columns.append(Field(f.name, "float", nullable=nullable))
    return tuple(columns), tuple(rules)


def read_csv_summary(path: str | os.PathLike) -> ControllerSummary:
    """The cells of a :func:`format_csv` file (no comparisons): how the figure of several
    runs' summaries (``data/controller.csv``) is redrawn without their rows.

    Every line is checked like a row (:func:`cbfinc.infra.row_schema.read_csv_rows`): the
    counts integers >= 0, every number finite, an interval's two ends both set or both empty.

    Raises:
        FileFormatError: a file whose columns are not those :func:`format_csv` writes, or a
            bad cell (``controller summary <path>: line N: <column>: must be …, got …``).
    """
    columns, rules = _csv_columns()
    cells = []
    for row in read_csv_rows(path, columns, "controller summary", rules=rules):
        d: dict[str, Any] = {}
        for f in fields(ControllerCell):
            if f.name.endswith("_ci"):
                lo, hi = row[f"{f.name[:-3]}_lo"], row[f"{f.name[:-3]}_hi"]
                d[f.name] = None if lo is None else (lo, hi)
            else:
                d[f.name] = row[f.name]
        cells.append(ControllerCell(**d))
    return ControllerSummary(tuple(cells), ())


def redraw_figure(csv_path: str | os.PathLike, png_path: str | os.PathLike
                  ) -> ControllerSummary:
    """Redraw the figure (:func:`plot_controller`) of a summary CSV (``controller.csv``, which
    may summarise several runs) into ``png_path``; return the summary read.

    Raises:
        InvalidInputError: the CSV holds no cells.
        FileFormatError: the CSV is not a controller summary.
    """
    summary = read_csv_summary(csv_path)
    if not summary.cells:
        raise InvalidInputError(f"--csv: {csv_path} holds no cells")
    files.save_figure(plot_controller(summary), Path(png_path), dpi=110)
    return summary


def plot_controller(summary: ControllerSummary):
    """Grouped bars (robot x setting) per variant with 95 % intervals: the three rates and
    the makespan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys((c.robot, c.setting) for c in summary.cells))
    variants = _ordered({c.variant for c in summary.cells}, VARIANT_NAMES)
    panels = (("goal_rate", "goal_rate_ci", "goal-reaching rate (%)"),
              ("safety_episode", "safety_episode_ci", "safety rate, per episode (%)"),
              ("safety_state", "safety_state_ci", "safety rate, per state (%)"),
              ("makespan_steps", "makespan_ci", "makespan (control steps)"))
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    width = 0.8 / max(1, len(variants))
    x = np.arange(len(groups))
    for ax, (attr, ci_attr, label) in zip(axes, panels, strict=True):
        for j, v in enumerate(variants):
            vals: list[float] = []
            err: list[list[float]] = [[], []]
            for r, s in groups:
                c = summary.cell(r, s, v)
                val = getattr(c, attr) if c is not None else None
                ci = getattr(c, ci_attr) if c is not None else None
                vals.append(np.nan if val is None else val)
                err[0].append(0.0 if val is None or ci is None else max(0.0, val - ci[0]))
                err[1].append(0.0 if val is None or ci is None else max(0.0, ci[1] - val))
            ax.bar(x - 0.4 + width * (j + 0.5), vals, width * 0.9, yerr=err, capsize=3,
                   label=get_variant(v).label, color=f"C{j}")
        ax.set_xticks(x, [f"{r}\n{s}" for r, s in groups])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        if attr != "makespan_steps":
            ax.set_ylim(0, 105)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=max(1, len(labels)), fontsize=9)
    ns = sorted({(c.n_problems, c.n_seeds) for c in summary.cells})
    fig.suptitle("Controller-only evaluation (Fig. 6), 95 % bootstrap intervals; problems x "
                 "seeds: " + ", ".join(f"{a}x{b}" for a, b in ns))
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig


def write_report(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike
                 ) -> dict[str, Path]:
    """Write ``controller.md``, ``controller.csv`` and ``controller.png`` (atomically) into
    ``out_dir``; return the paths by kind (``md``, ``csv``, ``png``).

    Raises:
        InvalidInputError: no problem has every variant x seed finished yet.
    """
    summary = summarise(rows)
    if not summary.cells:
        raise InvalidInputError("rows: must hold a problem with every variant x seed "
                                "finished, got none: nothing to report")
    out = files.ensure_folder(out_dir, "--out")
    paths = {"md": out / "controller.md", "csv": out / "controller.csv",
             "png": out / "controller.png"}
    files.write_text(paths["md"], format_markdown(summary, list(rows)))
    files.write_text(paths["csv"], format_csv(summary))
    files.save_figure(plot_controller(summary), paths["png"], dpi=110)
    return paths
