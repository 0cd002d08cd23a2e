"""What the long runs share: the executor options of every command that runs on the executor
(``collect``, ``problems generate``, ``bench``, ``il demos``), the comma lists and the
rows-then-report flow of ``bench table1``, ``bench arena`` and ``bench controller``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from cbfinc.cli._args import _MAX_WORKERS, _int_arg, _int_list, _nonempty_arg, _path_arg
from cbfinc.errors import InvalidInputError

if TYPE_CHECKING:
    from cbfinc.infra.resumable import RowsFile


def _add_executor_args(sp: argparse.ArgumentParser) -> None:
    """--executor, --address and --workers of the commands that run on the executor."""
    sp.add_argument("--executor", default="local", choices=("local", "ray"),
                    help="local: a process pool on this machine (default); ray: Ray actors "
                         "(needs pip install 'cbfinc[ray]')")
    sp.add_argument("--address", default=None, type=_nonempty_arg,
                    help="Ray cluster to join (with --executor ray; default: start a local one)")
    sp.add_argument("--workers", type=_int_arg(1, _MAX_WORKERS), default=2,
                    help="worker processes or Ray actors (default 2; local 1: in this process)")


def _bench_parser(bsub: argparse._SubParsersAction, name: str, help: str, *,
                  robots: str, func: Callable[[argparse.Namespace], int]
                  ) -> argparse.ArgumentParser:
    """The parser of ``bench NAME`` (``table1``, ``arena``, ``controller``), running ``func``,
    with the first option they share: ``--robots``, a comma list (default ``robots``)."""
    sp = bsub.add_parser(name, help=help)
    sp.add_argument("--robots", default=robots, help="comma-separated robot names")
    sp.set_defaults(func=func)
    return sp


def _add_seeds_arg(sp: argparse.ArgumentParser,
                   help: str = "comma-separated planner seeds") -> None:
    """``--seeds`` of a bench command: a comma list, default 0,1,2."""
    sp.add_argument("--seeds", default="0,1,2", help=help)


def _add_limit_arg(sp: argparse.ArgumentParser, of: str, default: str = "all") -> None:
    """``--limit`` N of a bench command: only the first N problems ``of`` each set (its range
    is checked by the settings it goes to)."""
    sp.add_argument("--limit", type=_int_arg(), default=None,
                    help=f"only the first N problems of {of} (default: {default})")


def _add_bench_run_args(sp: argparse.ArgumentParser, *, out: str,
                        out_help: str = "folder of rows.jsonl and the report",
                        problem_sets: str | None = None) -> None:
    """The options that close ``bench table1``, ``arena`` and ``controller``: the executor's,
    ``--problem-dir`` (only where ``problem_sets`` names the files such a folder holds),
    ``--out`` (default ``out``), ``--report-only`` and ``--quiet``."""
    _add_executor_args(sp)
    if problem_sets is not None:
        sp.add_argument("--problem-dir", default=None, type=_path_arg,
                        help=f"folder of {problem_sets} (default: the shipped ones)")
    sp.add_argument("--out", default=out, type=_path_arg, help=out_help)
    sp.add_argument("--report-only", action="store_true",
                    help="only rebuild the report from OUT/rows.jsonl")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")


def _trials_done(run: Any) -> str:
    """The start of the line a bench prints after its run: trials run, skipped, of how many."""
    return f"{run.n_new} trials run, {run.n_skipped} already done, of {run.n_trials} "


def _executor_settings(args: argparse.Namespace):
    from cbfinc.infra.executor import ExecutorSettings

    return ExecutorSettings(backend=args.executor, workers=args.workers, address=args.address)


def _names(text: str) -> tuple[str, ...]:
    """A comma list (``"rrt, scbf-rrt"``) as its non-blank items, stripped."""
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _ints(text: str, what: str) -> tuple[int, ...]:
    """A comma list of seeds (``"0,1,2"``); ``what`` names the option in the error."""
    return _int_list(text, what)


def _bench(args: argparse.Namespace, run: Callable[[Path], list[dict[str, Any]]],
           rows_file: RowsFile, no_rows: str, report: ModuleType) -> int:
    """What the ``bench`` commands share: the rows (with ``--report-only``
    read from the output folder, else ``run(out)``, which runs the missing trials, prints what
    it did and returns every row), then the report, printed and written to the folder.

    Args:
        args: the parsed command line (``out``, ``report_only``).
        run: runs the benchmark into the output folder and returns its rows.
        rows_file: the benchmark's rows file (its name and reader).
        no_rows: the ``--report-only`` error when the file holds no rows; ``{}`` is its path.
        report: the benchmark's report module (``summarise``, ``format_markdown``,
            ``write_report``: its paths by kind, of which ``md``, ``csv`` and, where written,
            ``png`` are printed).
    Returns:
        The exit status, 0.
    """
    import time

    out = Path(args.out)
    t0 = time.perf_counter()
    if args.report_only:
        path = out / rows_file.name
        rows = rows_file.read(path)
        if not rows:
            raise InvalidInputError(no_rows.format(path))
    else:
        rows = run(out)
    paths = report.write_report(rows, out)
    print(report.format_markdown(report.summarise(rows), rows), end="")
    shown = ", ".join(str(paths[kind]) for kind in ("md", "csv", "png") if kind in paths)
    print(f"report: {shown} ({time.perf_counter() - t0:.1f} s)")
    return 0
