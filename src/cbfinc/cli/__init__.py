"""The ``cbfinc`` command line: parse, call the library, print.

Exit status (docs/formats.md, "Exit codes"): 0 success, 1 a plan or grading that found no path,
2 bad input (one line ``cbfinc: error: ...`` on stderr, usage errors included), 3 an internal
error (one line; the traceback only with ``--debug``), 130 interrupted. Heavy imports (torch,
OMPL, matplotlib) happen inside the subcommands that need them, so ``cbfinc --help`` is instant,
and a command imports only its own module (:func:`.app.build_parser`).

Modules: :mod:`.app` (the top-level parser, the list of commands, dispatch, errors to exit
statuses); one module per command, each with ``register(sub)`` adding its parser(s) and setting
its handler: :mod:`.collect`, :mod:`.train`, :mod:`.train_rl`, :mod:`.plan` (plan, demo),
:mod:`.view`, :mod:`.problems` (with :mod:`.problems_controller`,
:mod:`.problems_report`),
:mod:`.bench` (the group: :mod:`.bench_table1`, :mod:`.bench_arena`, :mod:`.bench_slices`,
:mod:`.bench_controller`, :mod:`.bench_combine`, :mod:`.bench_fig6`), :mod:`.imitation` (il);
shared: :mod:`.runs` (executor options, the rows-then-report flow of a benchmark) and
:mod:`._args` (exit statuses, typed arguments).
"""

from cbfinc.cli._args import (
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_NOT_SOLVED,
    EXIT_OK,
)
from cbfinc.cli.app import build_parser, console_main, main

__all__ = [
    "EXIT_BAD_INPUT", "EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_NOT_SOLVED", "EXIT_OK",
    "build_parser", "console_main", "main",
]


def __getattr__(name: str):
    """A command module on first use (``cbfinc.cli.plan``...): :func:`main` imports only the
    one its command needs."""
    import importlib.util

    if importlib.util.find_spec(f"{__name__}.{name}") is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return importlib.import_module(f"{__name__}.{name}")
