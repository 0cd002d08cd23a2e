"""One executor for every long run: collection, problem-set generation, Table I.

A *job* is a pure top-level function mapping one task key to one record (a JSON-compatible dict,
or a dict of arrays for a collection shard) plus an optional per-worker initialiser that loads
what every task of the worker shares (robot, problem sets, models). :func:`run_job` runs the job
on a stream of keys and hands every ``(key, record)`` to a *sink* in the calling process, in
completion order, as soon as it is done; the sink persists it (a JSONL line, a shard file). The
callers skip the keys their files already hold and sort what they return by key, so a result
never depends on the backend, the worker count or the completion order, and a killed run
resumes where it stopped.

Backends (:class:`ExecutorSettings`):

* ``local`` (default): ``workers`` spawn processes (one BLAS/OpenMP thread each);
  ``workers=1`` runs every task in this process.
* ``ray``: ``workers`` Ray actors, each initialised once, on the cluster at ``address`` (None:
  a Ray instance already started in this process, else a new local instance with ``workers``
  CPUs, stopped at the end). Ray is imported only here, in :mod:`.executor_ray`.

An error a user can cause (:class:`~cbfinc.errors.CbfincError`) raised by a task or by the
initialiser comes back to the caller as the same exception with its one-line message, on every
backend; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import os
import queue
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

from cbfinc.errors import InvalidInputError
from cbfinc.infra.jobs import Job, call_task, init_worker

BACKENDS = ("local", "ray")
#: Tasks in flight per worker: enough to keep every worker busy while the sink writes.
IN_FLIGHT_PER_WORKER = 2
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class ExecutorSettings:
    """Where and how wide a job runs.

    Attributes:
        backend: ``"local"`` (a spawn process pool) or ``"ray"``.
        workers: processes or Ray actors (integer >= 1); local ``workers=1`` runs in-process.
        address: the Ray cluster to join (``ray`` only; None: start a local instance).
    """

    backend: str = "local"
    workers: int = 2
    address: str | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise InvalidInputError(
                f"executor: must be one of {', '.join(BACKENDS)}, got {self.backend!r}"
            )
        w = self.workers
        if isinstance(w, bool) or not isinstance(w, int) or w < 1:
            raise InvalidInputError(f"workers: must be an integer >= 1, got {w!r}")
        if self.address is not None:
            if self.backend != "ray":
                raise InvalidInputError(
                    f"address: only used by the ray executor, got {self.address!r} with "
                    f"executor {self.backend!r}"
                )
            if not isinstance(self.address, str) or not self.address.strip():
                raise InvalidInputError(
                    f"address: must be a Ray cluster address, got {self.address!r}")
        if self.backend == "ray":
            from cbfinc.infra.executor_ray import check_ray

            check_ray()


# ------------------------------------------------------------------------ backends
class Backend(Protocol):
    """Runs tasks; results come back through :meth:`next_done` in completion order."""

    capacity: int

    def submit(self, key: Any) -> None: ...

    def next_done(self) -> tuple[Any, tuple[bool, Any]]: ...

    def close(self, abort: bool) -> None: ...


class _InProcess:
    """Every task in the calling process, one at a time (``local`` with ``workers=1``)."""

    capacity = 1

    def __init__(self, job: Job) -> None:
        self.job = job
        self.pending: list[Any] = []
        init_worker(job.init, job.init_args)

    def submit(self, key: Any) -> None:
        self.pending.append(key)

    def next_done(self) -> tuple[Any, tuple[bool, Any]]:
        key = self.pending.pop(0)
        return key, call_task(self.job.fn, key)

    def close(self, abort: bool) -> None:
        self.pending.clear()


class _SpawnPool:
    """``workers`` spawn processes; each runs the initialiser once."""

    def __init__(self, job: Job, workers: int) -> None:
        self.job = job
        self.capacity = IN_FLIGHT_PER_WORKER * workers
        self.done: queue.SimpleQueue[tuple[Any, Future]] = queue.SimpleQueue()
        # one BLAS/OpenMP thread per worker (the workers already use every core); set for the
        # pool's life because ProcessPoolExecutor starts its processes on demand
        self.saved_env = {k: os.environ.get(k) for k in _THREAD_VARS}
        for k in _THREAD_VARS:
            os.environ.setdefault(k, "1")
        import multiprocessing as mp

        self.pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                        initializer=init_worker,
                                        initargs=(job.init, job.init_args))

    def submit(self, key: Any) -> None:
        fut = self.pool.submit(call_task, self.job.fn, key)
        fut.add_done_callback(lambda f: self.done.put((key, f)))  # key: this call's own

    def next_done(self) -> tuple[Any, tuple[bool, Any]]:
        key, fut = self.done.get()
        return key, fut.result()  # a worker's bug re-raises here with its traceback

    def close(self, abort: bool) -> None:
        if abort:
            # a stopped or failed run must not wait minutes for the tasks in flight:
            # ProcessPoolExecutor has no public way to stop running workers (3.14 adds
            # terminate_workers), so terminate its processes directly
            procs = list(getattr(self.pool, "_processes", {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.terminate()
            for p in procs:
                p.join()
        else:
            self.pool.shutdown(wait=True)
        for k, v in self.saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def make_backend(job: Job, settings: ExecutorSettings, n_tasks: int | None) -> Backend:
    """The backend of ``settings`` for ``job`` (never more workers than tasks, if known)."""
    workers = settings.workers if n_tasks is None else max(1, min(settings.workers, n_tasks))
    if settings.backend == "ray":
        from cbfinc.infra.executor_ray import RayActors

        return RayActors(job, workers, settings.address)
    if workers == 1:
        return _InProcess(job)
    return _SpawnPool(job, workers)


# ------------------------------------------------------------------------ the loop
def run_job(job: Job, keys: Iterable[Any], sink: Callable[[Any, Any], None],
            settings: ExecutorSettings | None = None, *, progress: bool = True,
            total: int | None = None, initial: int = 0,
            stop: Callable[[], bool] | None = None,
            postfix: Callable[[], dict[str, Any]] | None = None) -> int:
    """Run ``job.fn`` on every key and hand each ``(key, record)`` to ``sink`` as it finishes.

    Keys are drawn lazily (an endless range is fine with ``stop``): at most a few tasks per
    worker are in flight. The sink runs in this process, in completion order; the caller
    persists the record there and sorts by key afterwards.

    Args:
        job: the function, its per-worker initialiser and the bar's label.
        keys: the task keys still to do (the caller leaves out those already done).
        sink: ``sink(key, record)``; an exception it raises stops the run (tasks in flight
            are abandoned) and propagates.
        settings: backend and workers (default :class:`ExecutorSettings`).
        progress: show a tqdm bar.
        total, initial: the bar's total (None: unknown) and already-done count.
        stop: called after each sink; True ends the run early (tasks in flight abandoned).
        postfix: called after each sink; its dict is shown on the bar.

    Returns:
        The number of records handed to the sink.

    Raises:
        CbfincError: the first one a task or an initialiser raised (the run stops there).
    """
    from tqdm import tqdm

    settings = settings or ExecutorSettings()
    key_list = keys if isinstance(keys, list | tuple | range) else None
    it: Iterator[Any] = iter(keys)
    n_keys = len(key_list) if key_list is not None else None
    if n_keys == 0:
        return 0
    bar = tqdm(total=total, initial=initial, desc=job.desc, disable=not progress,
               dynamic_ncols=True, smoothing=0.05)
    backend = make_backend(job, settings, n_keys)
    in_flight = n_done = 0
    aborted = True
    try:
        exhausted = False
        while True:
            while not exhausted and in_flight < backend.capacity:
                key = next(it, _END)
                if key is _END:
                    exhausted = True
                    break
                backend.submit(key)
                in_flight += 1
            if in_flight == 0:
                break
            key, (ok, value) = backend.next_done()
            in_flight -= 1
            if not ok:
                raise value
            sink(key, value)
            n_done += 1
            bar.update(1)
            if postfix is not None:
                bar.set_postfix(postfix())
            if stop is not None and stop():
                break
        aborted = in_flight > 0
    finally:
        bar.close()
        backend.close(abort=aborted)
    return n_done


_END = object()
