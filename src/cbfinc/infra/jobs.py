"""What a worker runs: the :class:`Job` and the worker side of every executor backend.

Kept apart from :mod:`cbfinc.infra.executor` (the driver side) so that a backend module, such as
:mod:`cbfinc.infra.executor_ray`, needs only this one and the executor imports its backends
without a cycle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from cbfinc.errors import CbfincError


@dataclass(frozen=True)
class Job:
    """What to run.

    Attributes:
        fn: top-level function ``key -> record`` (picklable by reference; pure: its result
            depends on the key and the initialiser's arguments only).
        init: top-level function called once per worker with ``init_args`` before its first
            task (None: nothing to set up).
        init_args: picklable arguments of ``init``.
        desc: label of the progress bar.
    """

    fn: Callable[[Any], Any]
    init: Callable[..., None] | None = None
    init_args: tuple = ()
    desc: str = "tasks"


# ------------------------------------------------------------------------ worker side
# A CbfincError raised by the initialiser is kept here and returned by every task of the worker:
# a failed initialiser would otherwise kill the worker (an opaque BrokenProcessPool /
# RayActorError) instead of reporting the user's mistake.
_INIT_ERROR: list[CbfincError] = []


def init_worker(init: Callable[..., None] | None, init_args: tuple) -> None:
    """Run a job's initialiser in this worker, keeping a CbfincError for the first task."""
    _INIT_ERROR.clear()
    if init is None:
        return
    try:
        init(*init_args)
    except CbfincError as exc:
        _INIT_ERROR.append(exc)


def call_task(fn: Callable[[Any], Any], key: Any) -> tuple[bool, Any]:
    """``(True, fn(key))``, or ``(False, error)`` for a CbfincError (returned, not raised, so
    that every backend hands back the same exception with its one-line message)."""
    if _INIT_ERROR:
        return False, _INIT_ERROR[0]
    try:
        return True, fn(key)
    except CbfincError as exc:
        return False, exc
