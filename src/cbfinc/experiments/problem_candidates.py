"""Graded problem candidates: the easy / hard thresholds that classify them, the JSONL checkpoint
(``cbfinc.problem_candidates`` v1) and its validating reader, the effort summary and histogram.

The checkpoint's first line is a header (``format``, ``version`` 1, ``base_seed``, the
generation ``settings``); every further line is one graded candidate (see
:func:`cbfinc.experiments.grading.grade_candidate`). :func:`read_checkpoint` checks every
field the selection and the problem files use and refuses a bad complete line with
``<file>: line N: <field>: must be …, got …``; a torn last line (a write cut short) is ignored.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from cbfinc import files
from cbfinc.errors import FileFormatError, InvalidInputError

CHECKPOINT_FORMAT = "cbfinc.problem_candidates"
CHECKPOINT_VERSION = 1
#: ``line_free``: a family candidate whose straight joint-space segment start -> goal is already
#: collision-free (a family problem must need a detour; see :mod:`.family_sets`).
STATUSES = ("solved", "unsolved", "dense_invalid", "no_safe_start", "no_safe_goal", "line_free")
WHAT = "candidate checkpoint"

@dataclass(frozen=True)
class Thresholds:
    """Effort thresholds of the easy / hard split.

    Attributes:
        easy_below: E1; easy = effort < E1.
        hard_max: E2; hard = E1 <= effort <= E2; above E2 the candidate is dropped.
    """

    easy_below: int
    hard_max: int

    def __post_init__(self) -> None:
        for name in ("easy_below", "hard_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise InvalidInputError(f"{name}: must be an integer >= 1, got {v!r}")
        if self.hard_max < self.easy_below:
            raise InvalidInputError(
                f"hard_max: must be >= easy_below ({self.easy_below}), got {self.hard_max}"
            )

    def classify(self, record: dict[str, Any]) -> str:
        """``easy``, ``hard``, ``too_hard`` or the record's failure status."""
        if record["status"] != "solved":
            return record["status"]
        e = record["effort"]
        if e < self.easy_below:
            return "easy"
        return "hard" if e <= self.hard_max else "too_hard"


def checkpoint_header(settings_dict: dict[str, Any], base_seed: int) -> dict[str, Any]:
    """The header line of a checkpoint of these generation settings and base seed."""
    return {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
            "base_seed": int(base_seed), "settings": settings_dict}


def _bad(where: str, name: str, must: str, value: Any) -> FileFormatError:
    return FileFormatError(f"{where}: {name}: must be {must}, got {value!r}")


def _is_int(v: Any, low: int) -> TypeGuard[int]:
    return isinstance(v, int) and not isinstance(v, bool) and v >= low


def _check_config(rec: dict[str, Any], name: str, where: str) -> None:
    v = rec.get(name)
    if not (isinstance(v, list) and v and all(files.finite_number(x) for x in v)):
        raise _bad(where, name, "a non-empty list of finite numbers [rad]", v)


def check_record(rec: Any, where: str, base_seed: int) -> None:
    """Check one decoded candidate record of a checkpoint made with ``base_seed``.

    Raises:
        FileFormatError: ``<where>: <field>: must be …, got …`` for the first bad field.
    """
    from cbfinc.scene import scene_from_dict

    if not isinstance(rec, dict):
        raise _bad(where, "record", "a JSON object", type(rec).__name__)
    if not _is_int(rec.get("index"), 0):
        raise _bad(where, "index", "an integer >= 0", rec.get("index"))
    if rec.get("seed") != base_seed + rec["index"] or isinstance(rec.get("seed"), bool):
        raise _bad(where, "seed", f"base_seed + index = {base_seed + rec['index']}",
                   rec.get("seed"))
    status = rec.get("status")
    if status not in STATUSES:
        raise _bad(where, "status", f"one of {', '.join(STATUSES)}", status)
    if not _is_int(rec.get("checks"), 0):
        raise _bad(where, "checks", "an integer >= 0", rec.get("checks"))
    t = rec.get("time_s")
    if not files.finite_number(t) or t < 0:
        raise _bad(where, "time_s", "a finite number >= 0 [s]", t)
    graded = status in ("solved", "dense_invalid")
    effort = rec.get("effort")
    if graded and not _is_int(effort, 0):
        raise _bad(where, "effort", f"an integer >= 0 when status is {status}", effort)
    if not graded and effort is not None:
        raise _bad(where, "effort", f"null when status is {status}", effort)
    if status != "no_safe_start":
        _check_config(rec, "start", where)
    if status not in ("no_safe_start", "no_safe_goal"):
        _check_config(rec, "goal", where)
        if len(rec["goal"]) != len(rec["start"]):
            raise _bad(where, "goal", f"{len(rec['start'])} joint values like start",
                       rec["goal"])
    # what BIT* reported: null until a candidate is graded, checked once it is set
    if rec.get("waypoints") is not None and not _is_int(rec["waypoints"], 1):
        raise _bad(where, "waypoints", "an integer >= 1 or null", rec["waypoints"])
    for name in ("path_length", "bitstar_time_s"):
        v = rec.get(name)
        if v is not None and (not files.finite_number(v) or v < 0):
            raise _bad(where, name, "a finite number >= 0 or null", v)
    v = rec.get("stopped_by")
    if v is not None and not (isinstance(v, str) and v):
        raise _bad(where, "stopped_by", "a stop reason (a non-empty string) or null", v)
    if status == "solved" or rec.get("scene") is not None:  # required when solved
        if not isinstance(rec.get("scene"), dict):
            raise _bad(where, "scene", "a cbfinc.scene object", rec.get("scene"))
        try:
            scene_from_dict(rec.get("scene"))
        except FileFormatError as exc:
            raise FileFormatError(f"{where}: scene.{exc}") from None


def read_checkpoint(path: str | os.PathLike[str], settings_dict: dict[str, Any] | None = None,
                    base_seed: int | None = None) -> dict[int, dict[str, Any]]:
    """Records of a JSONL checkpoint by index (a torn last line is ignored; duplicates keep the
    first). With ``settings_dict`` and ``base_seed`` the header must match them.

    Raises:
        FileFormatError: not a checkpoint, a bad record, or a checkpoint made with other
            settings or another seed.
    """
    p = Path(path)
    lines = files.read_jsonl(p, WHAT)
    if not lines:
        return {}
    where = f"{WHAT} {p}"
    (n0, header), records_lines = lines[0], lines[1:]
    if not isinstance(header, dict):
        raise _bad(f"{where}: line {n0}", "header", "a JSON object", type(header).__name__)
    files.check_format(header, where=f"{where}: line {n0}", fmt=CHECKPOINT_FORMAT,
                       version=CHECKPOINT_VERSION)
    seed = header.get("base_seed")
    if not _is_int(seed, 0):
        raise _bad(f"{where}: line {n0}", "base_seed", "an integer >= 0", seed)
    if settings_dict is not None and base_seed is not None:
        # through JSON: tuples in the settings are lists in the file
        expected = json.loads(json.dumps(checkpoint_header(settings_dict, base_seed)))
        for key in ("base_seed", "settings"):
            if header.get(key) != expected[key]:
                raise FileFormatError(
                    f"{where}: header field '{key}' differs from this run's "
                    f"({header.get(key)} vs {expected[key]}); use another --checkpoint or the "
                    f"same settings"
                )
    records: dict[int, dict[str, Any]] = {}
    for lineno, rec in records_lines:
        check_record(rec, f"{where}: line {lineno}", seed)
        records.setdefault(rec["index"], rec)
    return records


def effort_summary(records: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Counts by status and quantiles of the effort of solved candidates."""
    recs = list(records)
    counts: dict[str, int] = {}
    for r in recs:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    eff = np.array([r["effort"] for r in recs if r["status"] == "solved"], dtype=float)
    qs = (0.1, 0.25, 0.5, 0.75, 0.9, 0.95)
    out: dict[str, Any] = {"candidates": len(recs), "by_status": counts}
    if len(eff):
        out["effort_quantiles"] = {str(q): float(np.quantile(eff, q)) for q in qs}
        out["effort_min"] = int(eff.min())
        out["effort_max"] = int(eff.max())
    out["mean_time_s"] = float(np.mean([r["time_s"] for r in recs])) if recs else None
    return out


def plot_effort(records: Iterable[dict[str, Any]], easy_below: int, hard_max: int, robot: str,
                path: str | os.PathLike[str], counts: dict[str, int] | None = None) -> Path:
    """Histogram of log10(effort) of the solved candidates with the E1 / E2 cut lines,
    written to ``path`` (PNG) atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eff = np.array([r["effort"] for r in records if r["status"] == "solved"], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(eff):
        lo, hi = np.log10(max(eff.min(), 1.0)), np.log10(eff.max())
        bins = np.linspace(lo, hi + 1e-9, 50)
        ax.hist(np.log10(eff), bins=bins.tolist(), color="0.6", edgecolor="0.3")
    ax.axvline(np.log10(easy_below), color="tab:blue", ls="--", label=f"E1 = {easy_below}")
    ax.axvline(np.log10(hard_max), color="tab:red", ls="--", label=f"E2 = {hard_max}")
    c = counts or {}
    n_easy = c.get("easy", int(np.sum(eff < easy_below)))
    n_hard = c.get("hard", int(np.sum((eff >= easy_below) & (eff <= hard_max))))
    n_too = c.get("too_hard", int(np.sum(eff > hard_max)))
    ax.set_title(f"{robot}: BIT* effort of {len(eff)} solved candidates "
                 f"(easy {n_easy}, hard {n_hard}, above E2 {n_too})", fontsize=10)
    ax.set_xlabel("log10(validity checks to first solution)")
    ax.set_ylabel("candidates")
    ax.legend()
    fig.tight_layout()
    return files.save_figure(fig, path, dpi=110)
