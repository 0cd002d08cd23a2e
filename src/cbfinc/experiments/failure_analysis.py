"""Why a planning run failed, from its Table I row: the failure analysis of the reports.

A failed row (``success`` false) is given one reason, tested in this order:

* ``near goal`` - the tree came within 2 × r_goal of the goal but no node entered the goal
  region (a goal slot the steer cannot enter, or a goal region the filter keeps out of);
* ``root-bound`` - at least half of the extension attempts grew from the root: the tree hardly
  left the start;
* ``stalled`` - at least half of the attempts ended stalled or stuck (roll-outs that stop, or
  move without getting closer, against obstacle arrangements);
* ``cut`` - at least half of the attempts were cut by a collision or blocked at once;
* ``exploring`` - none of the above: the budget went on ordinary exploration that did not find
  the goal in time.

Rows written before the extension statistics existed (no ``extensions``) can only be told
``near goal`` or ``unknown``.

:func:`extension_costs` gives the mean simulation steps per extension by how it ended, per method:
what a stall test or a fallback should cut.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from cbfinc.planning.extensions import END_CAUSES, FAILED_CAUSES

#: The reasons of :func:`failure_reason`, in report order.
REASONS = ("near goal", "root-bound", "stalled", "cut", "exploring", "unknown")
#: r_goal of Table I [rad] (RrtSettings.goal_tolerance).
GOAL_TOLERANCE = 0.2


def failure_reason(row: Mapping[str, Any], goal_tolerance: float = GOAL_TOLERANCE) -> str:
    """One of :data:`REASONS` for a failed row (see the module docstring)."""
    gd = row.get("goal_distance")
    if gd is not None and float(gd) <= 2.0 * goal_tolerance:
        return "near goal"
    ext = row.get("extensions")
    if not ext:
        return "unknown"
    counts = ext["counts"]
    attempts = max(1, sum(counts.values()))
    if ext["from_root"] >= 0.5 * attempts:
        return "root-bound"
    if counts["stalled"] + counts["stuck"] >= 0.5 * attempts:
        return "stalled"
    if counts["collided"] + counts["blocked"] >= 0.5 * attempts:
        return "cut"
    return "exploring"


def failure_counts(rows: Iterable[Mapping[str, Any]]
                   ) -> dict[tuple[str, str, str], dict[str, int]]:
    """{(robot, difficulty, method): {reason: failed runs}} over the failed rows."""
    out: dict[tuple[str, str, str], dict[str, int]] = {}
    for r in rows:
        # a group without a failure still gets its (zero) line
        c = out.setdefault((str(r["robot"]), str(r["difficulty"]), str(r["method"])),
                           dict.fromkeys(REASONS, 0))
        if not r["success"]:
            c[failure_reason(r)] += 1
    return out


def extension_costs(rows: Iterable[Mapping[str, Any]]
                    ) -> dict[tuple[str, str, str], dict[str, Any]]:
    """Per (robot, difficulty, method), over rows with extension statistics: ``attempts``,
    ``steps`` (mean simulated steps per attempt), ``failed_share`` (share of attempts that
    ended stalled, stuck, collided or blocked), ``failed_steps`` (mean steps per failed attempt)
    and ``by_cause`` ({cause: (attempts, mean steps)})."""
    acc: dict[tuple[str, str, str], dict[str, list[int]]] = defaultdict(
        lambda: {c: [0, 0] for c in END_CAUSES})
    for r in rows:
        ext = r.get("extensions")
        if not ext:
            continue
        a = acc[(str(r["robot"]), str(r["difficulty"]), str(r["method"]))]
        for c in END_CAUSES:
            a[c][0] += ext["counts"][c]
            a[c][1] += ext["steps"][c]
    out = {}
    for key, a in acc.items():
        n = sum(v[0] for v in a.values())
        nf = sum(a[c][0] for c in FAILED_CAUSES)
        sf = sum(a[c][1] for c in FAILED_CAUSES)
        out[key] = {
            "attempts": n,
            "steps": sum(v[1] for v in a.values()) / n if n else float("nan"),
            "failed_share": nf / n if n else float("nan"),
            "failed_steps": sf / nf if nf else float("nan"),
            "by_cause": {c: (v[0], v[1] / v[0] if v[0] else float("nan"))
                         for c, v in a.items()},
        }
    return out


def format_failures(rows: Sequence[Mapping[str, Any]], label=lambda m: m) -> list[str]:
    """Markdown lines of the failure analysis and the extension costs (empty without rows)."""
    counts = failure_counts(rows)
    if not counts:
        return []
    lines = ["", "## Why the failed runs failed", "",
             "Reasons (src/cbfinc/experiments/failure_analysis.py): near goal = within "
             "2 x r_goal but never in the goal region; root-bound = half of the attempts from "
             "the root; stalled = half of the attempts stalled or stuck; cut = half cut by a "
             "collision or blocked at once; exploring = none of these.", "",
             "| robot | difficulty | method | failed runs | " + " | ".join(REASONS) + " |",
             "|---|---|---|---|" + "---|" * len(REASONS)]
    for (robot, diff, method), c in sorted(counts.items()):
        lines.append(f"| {robot} | {diff} | {label(method)} | {sum(c.values())} | "
                     + " | ".join(str(c[r]) for r in REASONS) + " |")
    costs = extension_costs(rows)
    if costs:
        lines += ["", "## What the extensions cost", "",
                  "Mean simulated steps per extension attempt, per attempt that failed "
                  "(stalled, stuck, collided, blocked), and the share of failed attempts.", "",
                  "| robot | difficulty | method | attempts | steps / attempt | failed share % "
                  "| steps / failed attempt |", "|---|---|---|---|---|---|---|"]
        for (robot, diff, method), c in sorted(costs.items()):
            lines.append(f"| {robot} | {diff} | {label(method)} | {c['attempts']} | "
                         f"{c['steps']:.1f} | {100 * c['failed_share']:.1f} | "
                         f"{c['failed_steps']:.1f} |")
    return lines
