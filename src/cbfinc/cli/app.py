"""The ``cbfinc`` parser and entry point: parse, dispatch to a command module, map errors to
exit statuses."""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Sequence

from cbfinc.cli import (
    bench_arena,
    bench_slices,
    bench_table1,
    collect,
    imitation,
    plan,
    problems,
    runs,
    train,
    train_rl,
    view,
)
from cbfinc.cli._args import (
    _MAX_MESSAGE,
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    _float_arg,
    _int_arg,
    _path_arg,
)
from cbfinc.errors import CbfincError
from cbfinc.experiments.controller_variants import VARIANT_NAMES


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line like every other bad input (exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        text = _one_line(f"{message} (see '{self.prog} --help')")
        self.exit(EXIT_BAD_INPUT, f"cbfinc: error: {text}\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (its subparsers are :class:`_Parser` too)."""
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
    integer = _int_arg()  # ranges are checked by the settings each value goes to

    collect.register(sub)

    train.register(sub)
    train_rl.register(sub)

    plan.register(sub)
    view.add_parser(sub)

    problems.register(sub)

    be = sub.add_parser("bench", help="benchmarks of the paper (Table I, Fig. 5 left slices, "
                                      "Fig. 6 controllers)")
    bsub = be.add_subparsers(dest="bench_command", metavar="BENCH")
    bsub.required = True
    bench_table1.register(bsub)
    bench_arena.register(bsub)
    bench_slices.register(bsub)
    bc = bsub.add_parser("controller", help="Fig. 6: controllers alone, no planner, static and "
                         "moving scenes (parallel, resumable; rows.jsonl + controller.md/.csv/"
                         ".png)")
    bc.add_argument("--robots", default="magician,panda", help="comma-separated robot names")
    bc.add_argument("--settings", default="static,moving",
                    help="comma-separated: static (full observation), moving (boxes at "
                         "0.03 m/s; oCBF with LiDAR)")
    bc.add_argument("--methods", default=None,
                    help="comma-separated controller variants: "
                         f"{', '.join(VARIANT_NAMES)} (default: all this build can run, per "
                         "robot)")
    bc.add_argument("--seeds", default="0,1,2",
                    help="comma-separated seeds (each perturbs the start; default 0,1,2)")
    bc.add_argument("--limit", type=integer, default=None,
                    help="only the first N problems of each robot's set (default: all 1000)")
    bc.add_argument("--horizon", type=integer, default=600, help="control steps (default 600)")
    bc.add_argument("--goal-tolerance", type=_float_arg, default=0.2,
                    help="goal reached at ||q - goal||_2 <= this [rad] (default 0.2)")
    bc.add_argument("--margin", type=_float_arg, default=0.0,
                    help="a state is unsafe below this scene distance [m] (default 0: contact)")
    bc.add_argument("--start-noise", type=_float_arg, default=0.02,
                    help="per-joint uniform start perturbation drawn from the seed [rad] "
                         "(default 0.02)")
    bc.add_argument("--action-noise", type=_float_arg, default=0.0,
                    help="per-joint uniform action noise, fraction of u_max (default 0)")
    bc.add_argument("--stop-at-collision", action="store_true",
                    help="end an episode at its first unsafe state (default: go on, for the "
                         "per-state safety rate)")
    runs._add_executor_args(bc)
    bc.add_argument("--problem-dir", default=None, type=_path_arg,
                    help="folder of {robot}.npz controller sets (default: the shipped ones)")
    bc.add_argument("--out", default="runs/bench_controller", type=_path_arg,
                    help="folder of rows.jsonl and the report (default runs/bench_controller)")
    bc.add_argument("--report-only", action="store_true",
                    help="only rebuild the report from OUT/rows.jsonl")
    bc.add_argument("--quiet", action="store_true", help="no progress bar")
    bc.set_defaults(func=runs._cmd_bench_controller)
    imitation.register(sub)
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
    parser = build_parser()
    try:
        args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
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


def console_main() -> None:
    """Entry point of the ``cbfinc`` script.

    OMPL's nanobind bindings print a long "leaked instances" report at interpreter exit (harmless);
    when OMPL was used, exit right after flushing so users see only cbfinc's own output.
    """
    code = main()
    if "ompl" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
