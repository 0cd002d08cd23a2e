"""Test-session hooks.

OMPL's nanobind bindings print a long "leaked instances" report to stderr when the interpreter
shuts down (harmless: the Python wrappers of OMPL objects are not freed before exit). Printed after
pytest's summary, it would bury the result line, so when OMPL was imported the session ends with
``os._exit`` right after pytest has finished and flushed its output, with pytest's exit status.
"""

from __future__ import annotations

import os
import sys

_EXIT_STATUS = {"code": 0}


def pytest_sessionfinish(session, exitstatus) -> None:
    _EXIT_STATUS["code"] = int(exitstatus)


def pytest_unconfigure(config) -> None:
    if "ompl" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["code"])
