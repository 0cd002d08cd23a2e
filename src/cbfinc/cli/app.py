"""The ``cbfinc`` parser and entry point: parse, dispatch to a command module, map errors to
exit statuses."""

from __future__ import annotations

import argparse
import atexit
import importlib
import os
import sys
import traceback
from collections.abc import Sequence
from typing import NoReturn

from cbfinc.cli._args import (
    _MAX_MESSAGE,
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
)
from cbfinc.errors import CbfincError

#: The command modules of :mod:`cbfinc.cli` in the order ``cbfinc --help`` lists them, each with
#: the command names its ``register(sub)`` adds to the command subparsers (setting the handler
#: ``func``, called with the parsed arguments, returning the exit status).
COMMANDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("collect", ("collect",)), ("train", ("train",)), ("train_rl", ("train-rl",)),
    ("plan", ("plan", "demo")), ("view", ("view",)), ("problems", ("problems",)),
    ("bench", ("bench",)), ("imitation", ("il",)), ("robot", ("robot",)), ("docs", ("docs",)),
)
#: Commands that read the whole parser (``docs tables`` documents the CLI).
_NEEDS_EVERY_COMMAND = frozenset({"docs"})


def _named_command(argv: Sequence[str] | None) -> str | None:
    """The module of the command ``argv`` names, or None (none named, an unknown name, or one
    that needs every command): the first argument that is not an option (``--debug`` and
    ``-h`` take no value)."""
    if argv is None:
        return None
    name = next((a for a in argv if not a.startswith("-")), None)
    module = next((m for m, names in COMMANDS if name in names), None)
    return None if module in _NEEDS_EVERY_COMMAND else module


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line like every other bad input (exit status 2)."""

    def error(self, message: str) -> NoReturn:
        text = _one_line(f"{message} (see '{self.prog} --help')")
        self.exit(EXIT_BAD_INPUT, f"cbfinc: error: {text}\n")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every command (its subparsers are :class:`_Parser` too); with ``argv``
    that names a command, of that command only: the other command modules (and what they
    import: the experiments of ``bench``, ...) stay unimported, ~0.03 s of every start-up."""
    p = _Parser(
        prog="cbfinc",
        description="CBF-INC-RRT: motion planning for robot arms with a learned CBF steer.",
        epilog="Exit status: 0 success, 1 no path found, 2 bad input, 3 internal error, "
               "130 interrupted.",
    )
    p.add_argument("--debug", action="store_true",
                   help="on an internal error, print its traceback")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    only = _named_command(argv)
    for module, _names in COMMANDS:
        if only is None or module == only:
            importlib.import_module(f"cbfinc.cli.{module}").register(sub)
    # the parser itself, for a command that documents the CLI (`docs tables`): it reads it
    # from its arguments instead of importing this module (which imports it)
    p.set_defaults(cbfinc_parser=p)
    return p


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--start -0.1,0.2`` → ``--start=-0.1,0.2``: argparse would take ``-0.1,...`` for an
    option, and joint values often start with a minus sign."""
    out, it = [], iter(argv)
    for tok in it:
        if tok in ("--start", "--goal", "--q"):
            nxt = next(it, None)
            out.append(tok if nxt is None else f"{tok}={nxt}")
        else:
            out.append(tok)
    return out


def _one_line(text: str) -> str:
    """``text`` on one line of at most :data:`_MAX_MESSAGE` characters."""
    text = " ".join(text.split("\n")).strip()
    return text if len(text) <= _MAX_MESSAGE else text[:_MAX_MESSAGE] + "..."


def _error(text: str) -> int:
    print(f"cbfinc: error: {_one_line(text)}", file=sys.stderr)
    return EXIT_BAD_INPUT


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; return its exit status (never raises, but for SystemExit's code).

    0 success, 1 not solved, 2 bad input (one line on stderr), 3 internal error (one line; the
    traceback with ``--debug``), 130 interrupted.
    """
    argv = _join_negative_values(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error, already printed as one line
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    try:
        return int(args.func(args) or EXIT_OK)
    except CbfincError as exc:
        return _error(str(exc) or type(exc).__name__)
    except OSError as exc:  # a file or folder the user named could not be read or written
        where = f" ({exc.filename})" if exc.filename else ""
        return _error(f"{exc.strerror or exc}{where}")
    except KeyboardInterrupt:
        print("cbfinc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemExit as exc:  # a wrapped module's own argument parser gave up
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    except Exception as exc:  # a bug, not the user's input: say so, keep the trace for --debug
        if args.debug:
            traceback.print_exc()
        message = str(exc).strip().split("\n")[0] if str(exc).strip() else "(no message)"
        print(_one_line(f"cbfinc: internal error: {type(exc).__name__}: {message}")
              + " (run with --debug for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


#: The status :func:`_end_process` ends the process with: set once :func:`main` returned
#: (None until then: an exception that escaped is left to the interpreter's normal exit).
_STATUS: list[int | None] = [None]


def _end_process() -> None:
    """The last exit handler of the ``cbfinc`` script: flush the standard streams, then end
    the process at once with the command's status.

    Python's exit waits for the non-daemon threads, runs the :mod:`atexit` handlers (last
    registered first), flushes the standard streams, and then tears down every module and
    object: ~0.2 s after ``cbfinc plan``, ~1 s when numba's kernels were loaded (its code
    libraries are freed one by one), with nothing written; OMPL's nanobind bindings print a
    long "leaked instances" report during it. This handler is registered before the command
    runs, so it runs after every handler registered while it ran (logging's flush, ray's
    shutdown, multiprocessing's children, temporary folders): only the teardown is skipped.
    A stream that cannot be flushed (a closed pipe) turns a status of 0 into 120, as in
    Python's own exit.
    """
    code = _STATUS[0]
    if code is None:
        return
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            code = code or 120
    os._exit(code)


def console_main() -> None:
    """Entry point of the ``cbfinc`` script: :func:`main`, then Python's normal exit without
    the interpreter's teardown (:func:`_end_process`, registered first so that it runs
    last; importing :mod:`cbfinc.cli` registers no exit handler before it)."""
    atexit.register(_end_process)
    _STATUS[0] = main()
    sys.exit(_STATUS[0])
