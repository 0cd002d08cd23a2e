"""Shared pieces of the command line: exit statuses and typed argument parsers.

Every value given on the command line is parsed here into a checked Python value or refused
with one line (an argparse usage error, exit status 2).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable

from cbfinc.errors import InvalidInputError
from cbfinc.files import as_path

EXIT_OK = 0
EXIT_NOT_SOLVED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

#: Longest message printed [characters]: a hostile value echoed back stays one readable line.
_MAX_MESSAGE = 1000
#: Most digits of an integer option: every accepted value fits in an int64 and far below
#: Python's 4300-digit conversion limit.
_MAX_INT_DIGITS = 18
#: Most processes or threads one option may ask for: such options act before any settings
#: class sees them, and a huge count would exhaust the machine.
_MAX_WORKERS = 256
#: Seeds of the planners (BIT* through OMPL takes seeds below 2^31 - 1).
_MAX_SEED = 2**31 - 2

_INT_RE = re.compile(rf"[+-]?[0-9]{{1,{_MAX_INT_DIGITS}}}")
# ASCII only: float() also takes "nan", "1_0" and Unicode digits such as "٣"
_FLOAT_RE = re.compile(
    r"[+-]?(?:[0-9]{1,40}(?:\.[0-9]{0,40})?|\.[0-9]{1,40})(?:[eE][+-]?[0-9]{1,4})?"
)
_PROBLEM_RE = re.compile(r"([a-z][a-z-]{0,39}):([0-9]{1,9})")


def _shown(text: str, limit: int = 40) -> str:
    """``repr(text)``, cut to ``limit`` characters: a 5000-digit value is not echoed whole."""
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}... ({len(text)} characters)"


def _int_arg(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=``: a plain ASCII integer (optionally in [lo, hi]), else one line."""

    def parse(text: str) -> int:
        if not _INT_RE.fullmatch(text):
            raise argparse.ArgumentTypeError(
                f"must be an integer of at most {_MAX_INT_DIGITS} ASCII digits, got {_shown(text)}"
            )
        value = int(text)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            span = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {value}")
        return value

    return parse


#: The TCP ports a server may listen on (0: a free one chosen by the system).
_port_arg = _int_arg(0, 65535)
#: A planner seed on the command line (every planner, BIT* through OMPL included, takes it).
_seed_arg = _int_arg(0, _MAX_SEED)


def _int_list(text: str, what: str, lo: int = 0, hi: int = _MAX_SEED) -> tuple[int, ...]:
    """A comma list of plain ASCII integers in [lo, hi] (``"0,1,2"``), else one line naming
    ``what`` (``int()`` alone takes ``"٣"`` and ``"1_0"``)."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items or len(items) > 10_000:
        raise InvalidInputError(f"{what}: must be integers separated by commas (1 to 10000 of "
                                f"them), got {_shown(text)}")
    parse = _int_arg(lo, hi)
    try:
        return tuple(parse(x) for x in items)
    except argparse.ArgumentTypeError as exc:
        raise InvalidInputError(f"{what}: must be integers separated by commas; one {exc}"
                                ) from None


def _float_arg(text: str) -> float:
    """An argparse ``type=``: a finite decimal number; ``nan``, ``inf`` and ``1e999`` refused."""
    value = float(text) if _FLOAT_RE.fullmatch(text) else math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite decimal number, got {_shown(text)}")
    return value


def _path_arg(text: str) -> str:
    """An argparse ``type=`` for a file or folder: never empty (``--out ''`` once meant "the
    default" and overwrote a shipped model)."""
    try:
        as_path(text, "path")
    except InvalidInputError as exc:
        raise argparse.ArgumentTypeError(str(exc).partition(": ")[2]) from None
    return text


def _nonempty_arg(text: str) -> str:
    """An argparse ``type=`` for a name or address: not empty or blank."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must not be empty, got {text!r}")
    return text


def _parse_q(text: str, what: str) -> list[float]:
    """Joint values separated by commas and/or spaces; each a finite ASCII decimal number."""
    tokens = re.split(r"\s*,\s*|\s+", text.strip())
    if len(tokens) > 64:  # no robot has that many joints; refuse before converting them all
        raise InvalidInputError(
            f"{what}: must be at most 64 joint values, got {len(tokens)} of them"
        )
    for tok in tokens:
        if not _FLOAT_RE.fullmatch(tok) or not math.isfinite(float(tok)):
            raise InvalidInputError(
                f"{what}: must be finite joint values separated by commas, got {_shown(text)}"
            )
    return [float(tok) for tok in tokens]



def _check_seed(seed: int) -> None:
    """A planner seed: every planner (BIT* included, through OMPL) takes the same range."""
    if not 0 <= seed <= _MAX_SEED:
        raise InvalidInputError(f"--seed: must be an integer in [0, {_MAX_SEED}], got {seed}")


def _parse_problem(text: str, what: str = "--problem") -> tuple[str, int]:
    """(set name, index) of a shipped problem ``SET:N``: ``easy:N``, ``hard:N``, ``shelf:N``,
    ``shelf-tune:N``... (the set names of :data:`cbfinc.planning.problem.SET_NAMES`)."""
    from cbfinc.planning.problem import SET_NAMES
    from cbfinc.scene.families import FAMILIES

    m = _PROBLEM_RE.fullmatch(text)
    if m is None or m.group(1) not in SET_NAMES:
        raise InvalidInputError(
            f"{what}: must be easy:N or hard:N, or FAMILY:N or FAMILY-tune:N with FAMILY one of "
            f"{', '.join(FAMILIES)} (N a problem index of at most 9 ASCII digits), got "
            f"{_shown(text)}"
        )
    return m.group(1), int(m.group(2))
