"""Tiny executor jobs for tests/test_executor.py, in a module that imports almost nothing (a
spawn worker imports the module of the function it runs: the test module would cost seconds).

The per-worker state lives in the worker's environment: a module global would be copied with
each function Ray pickles by value.
"""

from __future__ import annotations

import os

from cbfinc.errors import InvalidInputError

OFFSET = "CBFINC_TEST_EXECUTOR_OFFSET"


def square(x: int) -> dict:
    """``{"x", "y": x², "offset"}``; x = 13 raises InvalidInputError."""
    if x == 13:
        raise InvalidInputError("x: must not be 13, got 13")
    return {"x": x, "y": x * x, "offset": int(os.environ.get(OFFSET, "0"))}


def set_offset(offset: int) -> None:
    """The initialiser: remember ``offset`` in this worker; a negative one is refused."""
    if offset < 0:
        raise InvalidInputError(f"offset: must be >= 0, got {offset}")
    os.environ[OFFSET] = str(offset)


FORWARDED = "CBFINC_TEST_FORWARDED"


def forwarded(x: int) -> dict:
    """``{"x", "env"}``: the value of :data:`FORWARDED` in the worker's environment."""
    return {"x": x, "env": os.environ.get(FORWARDED)}
