"""Run a benchmark's trials resumably into a sorted JSONL rows file.

What Table I (:mod:`cbfinc.experiments.table1_trials`) and the controller-only benchmark
(:mod:`cbfinc.experiments.controller_bench`) share: the trials run on the executor
(:func:`cbfinc.infra.executor.run_job`: a local spawn pool or Ray) and each finished
trial is appended at once as one fsynced JSON line of ``<out>/rows.jsonl``
(:class:`cbfinc.files.JsonlAppender`). A rerun skips the trials the file already holds and
cuts a torn last line, so an interrupted run resumes without losing or duplicating a row. At
the end the file is rewritten sorted by trial (atomically: a kill there leaves the complete
unsorted log), so it depends neither on the backend nor the workers nor the completion order.
The folder is locked (``<out>/cbfinc.lock``, :func:`.output_lock.folder_lock`) while a run
writes there.

Each benchmark brings what is its own: the trial key and its order, the row reader and
validator (:class:`RowsFile`), the job (:class:`~cbfinc.infra.executor.Job`), and the
check that the rows already in the file were made by the same protocol, problems and models.
On the worker side, :class:`WorkerCache` keeps what a worker loads once for all its trials and
:func:`trial_errors` names the trial in an error it raises.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence, Sized
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from cbfinc import files
from cbfinc.errors import CbfincError, FileFormatError
from cbfinc.infra.executor import ExecutorSettings, Job, run_job
from cbfinc.infra.output_lock import folder_lock

#: How the rows file is named in messages.
ROWS_WHAT = "rows file"

K = TypeVar("K")  # a benchmark's trial (a hashable NamedTuple)
T = TypeVar("T")


@dataclass(frozen=True)
class RowsFile(Generic[K]):
    """A benchmark's rows file: its name in the output folder, its reader and its trial key.

    Attributes:
        name: the file name in the output folder (``"rows.jsonl"``).
        read: ``read(path)``: the validated rows of the file (a missing file has none, a torn
            last line is ignored); raises FileFormatError for a bad complete line.
        key: the trial (``K``) a validated row belongs to.
        order: the sort key of a trial (the order in which the trials run).
    """

    name: str
    read: Callable[[Path], list[dict[str, Any]]]
    key: Callable[[Mapping[str, Any]], K]
    order: Callable[[K], Any]


@dataclass(frozen=True)
class ResumableRun:
    """What a resumable run did.

    Attributes:
        rows: every row of the rows file after the run (old and new), sorted by trial.
        n_trials: the trials of the run; n_skipped: of those, already in the file;
        n_new: rows added now; wall_time: [s]; path: the rows file;
        set_sizes: problems used per problem set (by set name).
    """

    rows: list[dict[str, Any]]
    n_trials: int
    n_skipped: int
    n_new: int
    wall_time: float
    path: Path
    set_sizes: dict[str, int] = field(default_factory=dict)


RunT = TypeVar("RunT", bound=ResumableRun)


def rows_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """``rows`` as JSONL text: one strict, compact JSON object per line (as the appender
    writes them)."""
    return "".join(json.dumps(r, allow_nan=False, separators=(",", ":")) + "\n" for r in rows)


def check_model_hash(row: Mapping[str, Any], now: str | None, what: str, hint: str) -> None:
    """Refuse a stored row made with another trained model than this run's (``now``: the
    model's hash in this run, None when the method uses none).

    Raises:
        FileFormatError: the row's ``model_hash`` differs from ``now``.
    """
    if now is not None and row.get("model_hash") != now:
        raise FileFormatError(f"{what} used another model (hash {row.get('model_hash')}, "
                              f"now {now}){hint}")


def absolute_folder(path: str | os.PathLike | None) -> str | None:
    """``path`` made absolute (None stays None): what workers get, since they may run in
    another folder or on another machine (Ray)."""
    return None if path is None else str(Path(path).resolve())


def limited_sizes(sets: Mapping[Any, Sized], limit: int | None) -> dict[Any, int]:
    """How many problems of each set a run covers: all of them, or the first ``limit``."""
    return {k: len(ps) if limit is None else min(len(ps), int(limit)) for k, ps in sets.items()}


def run_resumable(job: Job, trials: Sequence[K], out_dir: str | os.PathLike,
                  rows_file: RowsFile[K], *,
                  check_resume: Callable[[Path, list[dict[str, Any]]], None] | None = None,
                  executor: ExecutorSettings | None = None, progress: bool = True,
                  set_sizes: Mapping[str, int] | None = None, started: float | None = None,
                  # ignore: mypy cannot type a TypeVar'd parameter's default (mypy#3737)
                  run_type: type[RunT] = ResumableRun) -> RunT:  # type: ignore[assignment]
    """Run every trial of ``trials`` not yet in ``out_dir/<rows_file.name>``, appending its row.

    Under the folder lock: read the rows already there, let ``check_resume`` refuse them,
    run the trials the file does not hold (``job.fn(trial) -> row``) and append each row as it
    finishes; then sort all rows by trial and, if any row was added, rewrite the file sorted.

    Args:
        job: the task function (trial -> JSON-compatible row) and its worker initialiser.
        trials: every trial of the run, in the order to run them.
        out_dir: the output folder (created; locked while the run writes there).
        rows_file: the file's name, reader, trial key and order.
        check_resume: ``check_resume(path, rows)`` raises if the rows already in the file
            must not be mixed with this run's (another protocol, problem or model).
        executor: backend and workers (default: a local pool of 2).
        progress: show a progress bar.
        set_sizes: recorded in the result as they are.
        started: :func:`time.perf_counter` at the start of the run, for ``wall_time``
            (None: now).
        run_type: the result's class (a :class:`ResumableRun`).

    Raises:
        OutputLockedError: another live run is writing into ``out_dir``.
        FileFormatError: the rows file holds a bad row (or ``check_resume`` refuses one).
        CbfincError: the first one a trial raised (the rows finished so far are kept).
    """
    t0 = time.perf_counter() if started is None else started
    out = files.as_path(out_dir, "out")
    path = out / rows_file.name
    with folder_lock(out):
        rows = rows_file.read(path)
        if check_resume is not None:
            check_resume(path, rows)
        done = {rows_file.key(r) for r in rows}
        todo = [t for t in trials if t not in done]
        with files.JsonlAppender(path, name=ROWS_WHAT) as log:
            def sink(_trial: K, row: dict[str, Any]) -> None:
                log.append(row)
                rows.append(row)

            n_new = run_job(job, todo, sink, executor, progress=progress, total=len(trials),
                            initial=len(trials) - len(todo))
        rows.sort(key=lambda r: rows_file.order(rows_file.key(r)))
        if n_new:
            # the log is in completion order; store it sorted so that it does not depend on
            # the backend or the workers (atomic: a kill here leaves the unsorted log)
            files.write_text(path, rows_text(rows), name=ROWS_WHAT)
    return run_type(rows=rows, n_trials=len(trials), n_skipped=len(trials) - len(todo),
                    n_new=n_new, wall_time=time.perf_counter() - t0, path=path,
                    set_sizes=dict(set_sizes or {}))


# ------------------------------------------------------------------------ worker side
class WorkerCache:
    """A worker process's state for one job: the run's values, set by the job's initialiser,
    and what its trials load lazily (robots, problem sets, models, problem hashes), loaded once
    per process and shared by every trial the worker runs.

    Use one module-level instance per benchmark (the executor calls module-level functions,
    so the state must be reachable from them): ``reset`` in the initialiser, ``get`` in the
    task function.
    """

    def __init__(self) -> None:
        self.values: dict[str, Any] = {}
        self._tables: dict[str, dict[Any, Any]] = {}

    def reset(self, **values: Any) -> None:
        """Forget everything loaded; keep ``values`` (the initialiser's arguments)."""
        self.values = dict(values)
        self._tables = {}

    def get(self, table: str, key: Any, load: Callable[[], T]) -> T:
        """The entry ``key`` of ``table`` (``"robots"``...), from ``load()`` the first time."""
        entries = self._tables.setdefault(table, {})
        if key not in entries:
            entries[key] = load()
        return entries[key]


@contextmanager
def trial_errors(label: str) -> Iterator[None]:
    """Name the trial in a user error raised in the block: a
    :class:`~cbfinc.errors.CbfincError` is raised again as the same type with the message
    ``trial <label>: <message>`` (one line, no chained traceback)."""
    try:
        yield
    except CbfincError as exc:
        raise type(exc)(f"trial {label}: {exc}") from None
