"""One Table I report from the rows of several runs (``cbfinc bench table1-combine``).

Each method's Table I rows come from the run that made them (``data/table1_*rows.jsonl.gz``),
and every run plans the same shipped problems with the same seeds and random streams, so rows
of different runs pair up by trial (robot, difficulty, problem index, method, seed). This
module reads several rows files, keeps the first row of each trial, restricts them to the
first ``limit`` problems of each set and to the given seeds, and writes the usual report
(:func:`cbfinc.experiments.table1_report.write_report`: only problems where every method x
seed has a row are counted). Model hashes are not compared across files: each file records
the hash of the model its rows were made with, checked when that run was resumed.

Example (the complete Table I of docs/results.md)::

    cbfinc bench table1-combine --limit 400 --seeds 0,1,2 \\
        --rows data/table1_rows.jsonl.gz,data/table1_sil_rows.jsonl.gz,... --out runs/t1_all
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from cbfinc.errors import InvalidInputError
from cbfinc.experiments.table1_report import write_report
from cbfinc.experiments.table1_rows import read_rows, trial_key


def combine_rows(paths: Iterable[str | os.PathLike], *, limit: int | None = None,
                 seeds: Sequence[int] | None = None,
                 methods: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The rows of ``paths`` (validated), the first row of each trial kept, restricted to
    problem indices < ``limit``, ``seeds`` and ``methods`` (None: no restriction).

    Raises:
        FileFormatError: a file that is not a valid rows file.
    """
    seen: set = set()
    out: list[dict[str, Any]] = []
    for path in paths:
        for row in read_rows(path):
            key = trial_key(row)
            if key in seen or (limit is not None and key.index >= limit) \
                    or (seeds is not None and key.seed not in seeds) \
                    or (methods is not None and key.method not in methods):
                continue
            seen.add(key)
            out.append(row)
    return out


def combine_report(paths: Sequence[str | os.PathLike], out_dir: str | os.PathLike, *,
                   limit: int | None = None, seeds: Sequence[int] | None = None,
                   methods: Sequence[str] | None = None, baseline: str = "rrt",
                   ) -> tuple[list[dict[str, Any]], dict[str, Path]]:
    """The combined rows of ``paths`` (:func:`combine_rows`) and their report in ``out_dir``
    (``table1.md``, ``.csv``, ``.png``; each method compared with ``baseline``).

    Returns:
        (the combined rows, the written report's paths by kind).
    Raises:
        InvalidInputError: a file that does not exist, ``limit`` < 1, or no row of ``baseline``.
        FileFormatError: a file that is not a valid rows file.
    """
    missing = [str(x) for x in paths if not Path(x).is_file()]
    if missing:
        raise InvalidInputError(f"--rows: no such file {', '.join(missing)}")
    if limit is not None and limit < 1:
        raise InvalidInputError(f"--limit: must be >= 1, got {limit}")
    rows = combine_rows(paths, limit=limit, seeds=seeds, methods=methods)
    if baseline not in {r["method"] for r in rows}:
        raise InvalidInputError(f"--baseline: no rows of method {baseline!r}")
    return rows, write_report(rows, out_dir, baseline=baseline)
