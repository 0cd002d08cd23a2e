"""The report of ``cbfinc bench mbm``: per method and family, solved, median and p95 time to
the first solution, path length and duration after post-processing, VAMP's figures beside."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.experiments.mbm import VAMP_REFERENCE, VAMP_REFERENCE_NOTE

#: The family name of the line over every family.
ALL = "all"


@dataclass(frozen=True)
class MbmLine:
    """One (method, family) line of the report.

    Attributes:
        method, family: the method and the family (:data:`ALL`: every family).
        trials, solved: trials run and trials solved (a path that passed the dense re-check).
        median_time, p95_time: of the time to first solution over the solved trials [s]
            (None: none solved).
        median_post_length: median path length after post-processing [rad] (None: none).
        median_post_duration: median duration after post-processing [s] (None: none).
        dense_failures: raw paths that failed the dense re-check (counted unsolved).
    """

    method: str
    family: str
    trials: int
    solved: int
    median_time: float | None
    p95_time: float | None
    median_post_length: float | None
    median_post_duration: float | None
    dense_failures: int


def _stat(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def _line(method: str, family: str, rows: Sequence[Mapping[str, Any]]) -> MbmLine:
    times = [r["time_to_solution"] for r in rows if r["success"]]
    lengths = [r["post_length"] for r in rows if r["post_length"] is not None]
    durations = [r["post_duration"] for r in rows if r["post_duration"] is not None]
    return MbmLine(method, family, len(rows), len(times), _stat(times, 50), _stat(times, 95),
                   _stat(lengths, 50), _stat(durations, 50),
                   sum(r["dense_valid"] is False for r in rows))


def summarise(rows: Sequence[Mapping[str, Any]]) -> list[MbmLine]:
    """One line per method and family (in the rows' order), then one per method over all."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    families = list(dict.fromkeys(r["family"] for r in rows))
    out = []
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        out += [_line(m, f, [r for r in mine if r["family"] == f]) for f in families]
        out.append(_line(m, ALL, mine))
    return out


def _ms(v: float | None) -> str:
    return "–" if v is None else f"{1e3 * v:.1f} ms" if v >= 1e-3 else f"{1e6 * v:.0f} µs"


def _num(v: float | None, unit: str) -> str:
    return "–" if v is None else f"{v:.2f} {unit}"


def format_markdown(lines: Sequence[MbmLine], rows: Sequence[Mapping[str, Any]]) -> str:
    """The Markdown table of ``lines``, VAMP's figures on each family's line."""
    limits = sorted({r["time_limit"] for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    loads = [r["load_avg_1m"] for r in rows]
    head = (f"MBM benchmark: {len({r['problem_id'] for r in rows})} problems, seeds {seeds}, "
            f"time limit {', '.join(f'{t:g}' for t in limits)} s, robot "
            f"{', '.join(sorted({r['robot'] for r in rows}))}; load average "
            f"{min(loads, default=0):.2f}-{max(loads, default=0):.2f}\n\n")
    table = ["| method | family | solved | median time | p95 time | length after (median) "
             "| duration after (median) | VAMP solved | VAMP median | VAMP p95 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for x in lines:
        ref = VAMP_REFERENCE.get(x.family)
        vamp = ("–", "–", "–") if ref is None else (f"{ref[0]}/{ref[1]}", _ms(ref[2]),
                                                    _ms(ref[3]))
        fam = f"**{x.family}**" if x.family == ALL else x.family
        table.append(f"| {x.method} | {fam} | {x.solved}/{x.trials} | {_ms(x.median_time)} | "
                     f"{_ms(x.p95_time)} | {_num(x.median_post_length, 'rad')} | "
                     f"{_num(x.median_post_duration, 's')} | {' | '.join(vamp)} |")
    failures = sum(x.dense_failures for x in lines if x.family == ALL)
    foot = (f"\nTimes: to the first solution, over the solved trials. Dense re-check failures "
            f"(counted unsolved): {failures}. VAMP: {VAMP_REFERENCE_NOTE}.\n")
    return head + "\n".join(table) + "\n" + foot


def write_report(rows: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike
                 ) -> dict[str, Path]:
    """Write ``mbm.md`` and ``mbm.csv`` into ``out_dir``; return their paths."""
    out = Path(out_dir)
    lines = summarise(rows)
    md = files.write_text(out / "mbm.md", format_markdown(lines, rows), name="report")
    csv = out / "mbm.csv"
    files.write_text(csv, files.dataclass_csv(lines, MbmLine), name="report")
    return {"md": md, "csv": csv}
