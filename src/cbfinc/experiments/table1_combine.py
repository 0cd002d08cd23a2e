"""One Table I report from the rows of several runs: ``python -m …table1_combine``.

Each method's Table I rows come from the run that made them (``data/table1_*rows.jsonl.gz``),
and every run plans the same shipped problems with the same seeds and random streams, so rows
of different runs pair up by trial (robot, difficulty, problem index, method, seed). This
module reads several rows files, keeps the first row of each trial, restricts them to the
first ``limit`` problems of each set and to the given seeds, and writes the usual report
(:func:`cbfinc.experiments.table1_report.write_report`: only problems where every method x
seed has a row are counted). Model hashes are not compared across files: each file records
the hash of the model its rows were made with, checked when that run was resumed.

Example (the complete Table I of docs/results.md)::

    python -m cbfinc.experiments.table1_combine --limit 400 --seeds 0,1,2 \\
        --rows data/table1_rows.jsonl.gz,data/table1_sil_rows.jsonl.gz,... --out runs/t1_all
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from cbfinc.errors import CbfincError, InvalidInputError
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


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring); exit code 2 with one line on bad input."""
    p = argparse.ArgumentParser(prog="python -m cbfinc.experiments.table1_combine",
                                description=__doc__.splitlines()[0])
    p.add_argument("--rows", required=True, help="comma-separated rows files (.jsonl[.gz])")
    p.add_argument("--limit", type=int, default=None, help="first N problems of each set")
    p.add_argument("--seeds", default=None, help="comma-separated seeds (default: all)")
    p.add_argument("--methods", default=None, help="comma-separated methods (default: all)")
    p.add_argument("--baseline", default="rrt", help="the method the others are compared with "
                   "(default rrt)")
    p.add_argument("--out", required=True, help="folder of table1.md/.csv/.png")
    args = p.parse_args(argv)
    try:
        paths = [Path(x) for x in args.rows.split(",") if x]
        missing = [str(x) for x in paths if not x.is_file()]
        if missing:
            raise InvalidInputError(f"--rows: no such file {', '.join(missing)}")
        if args.limit is not None and args.limit < 1:
            raise InvalidInputError(f"--limit: must be >= 1, got {args.limit}")
        try:
            seeds = None if args.seeds is None else [int(s) for s in args.seeds.split(",")]
        except ValueError:
            raise InvalidInputError(f"--seeds: must be integers, got {args.seeds!r}") from None
        methods = None if args.methods is None else args.methods.split(",")
        rows = combine_rows(paths, limit=args.limit, seeds=seeds, methods=methods)
        if args.baseline not in {r["method"] for r in rows}:
            raise InvalidInputError(f"--baseline: no rows of method {args.baseline!r}")
        written = write_report(rows, args.out, baseline=args.baseline)
    except CbfincError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(rows)} rows; report: {', '.join(str(v) for v in written.values())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
