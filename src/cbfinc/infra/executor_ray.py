"""The Ray backend of :mod:`cbfinc.infra.executor` (imported only when it is chosen).

``workers`` actors (one CPU each) are created per job; each runs the job's initialiser once and
then one task at a time, handed to it when it is idle. Records come back to the driver, which
writes every file: workers never need the output folder, so a remote cluster works as long as
cbfinc (and its data) is installed on its nodes.

If Ray is already initialised in this process (a notebook, the tests) that instance is used and
left running; otherwise ``address`` is joined, or a local instance with ``workers`` CPUs is
started and stopped at the end of the job.
"""

from __future__ import annotations

import logging
import os
from typing import Any

from cbfinc.errors import InvalidInputError
from cbfinc.infra.jobs import Job, call_task, init_worker

INSTALL_HINT = "pip install 'cbfinc[ray]'"


def check_ray() -> None:
    """Raise a one-line InvalidInputError if Ray cannot be imported."""
    try:
        import ray  # noqa: F401
    except ImportError:
        raise InvalidInputError(
            f"executor: 'ray' needs Ray, which is not installed; install it with {INSTALL_HINT}"
        ) from None


class _Worker:
    """One Ray actor: the job's initialiser at creation, then ``run(key)`` per task."""

    def __init__(self, fn: Any, init: Any, init_args: tuple) -> None:
        self.fn = fn
        init_worker(init, init_args)

    def run(self, key: Any) -> tuple[bool, Any]:
        return call_task(self.fn, key)


class RayActors:
    """The executor backend on Ray actors (see the module docstring)."""

    def __init__(self, job: Job, workers: int, address: str | None) -> None:
        import ray

        check_ray()
        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            quiet: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
            if address is None:
                ray.init(num_cpus=workers, **quiet)
            else:
                try:
                    ray.init(address=address, **quiet)
                except (ConnectionError, ValueError, RuntimeError) as exc:
                    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                    raise InvalidInputError(
                        f"address: cannot join the Ray cluster at {address!r} ({first})"
                    ) from None
            self.started = True
        cpus = ray.cluster_resources().get("CPU", 0)
        if workers > cpus:
            # an actor that cannot be placed would wait forever, and the job with it
            self.close(abort=True)
            raise InvalidInputError(
                f"workers: must be at most the Ray cluster's {cpus:g} CPUs, got {workers}"
            )
        # the project's settings travel to the actors, e.g. the robot folders a --robot FOLDER
        # registered (CBFINC_ROBOT_FOLDERS), as they do to the local pool's spawned workers
        env = {k: v for k, v in os.environ.items() if k.startswith("CBFINC_") and v}
        options: dict[str, Any] = {"runtime_env": {"env_vars": env}} if env else {}
        actor = ray.remote(num_cpus=1, **options)(_Worker)
        # Any: ray types an actor handle's methods as plain methods, without their ``.remote``
        self.actors: list[Any] = [actor.remote(job.fn, job.init, job.init_args)
                                  for _ in range(workers)]
        self.idle = list(self.actors)
        self.capacity = workers
        self.running: dict[Any, tuple[Any, Any]] = {}  # ObjectRef -> (key, actor)

    def submit(self, key: Any) -> None:
        actor = self.idle.pop()
        self.running[actor.run.remote(key)] = (key, actor)

    def next_done(self) -> tuple[Any, tuple[bool, Any]]:
        (ref,), _ = self.ray.wait(list(self.running), num_returns=1)
        key, actor = self.running.pop(ref)
        self.idle.append(actor)
        return key, self.ray.get(ref)  # a worker's bug re-raises here with its traceback

    def close(self, abort: bool) -> None:
        for actor in getattr(self, "actors", []):
            self.ray.kill(actor)  # frees its CPU now, whether or not a task is running
        self.actors = []
        self.running = {}
        if self.started:
            self.ray.shutdown()
            self.started = False
