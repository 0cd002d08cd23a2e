"""Shared fixtures and test-session hooks.

Fixtures: ``panda_robot`` and ``magician_robot`` (loaded once per session; a Robot is read-only
after construction, so tests may share it) and ``robot``, parametrised over both.

OMPL's nanobind bindings print a long "leaked instances" report to stderr when the interpreter
shuts down (harmless: the Python wrappers of OMPL objects are not freed before exit). Printed after
pytest's summary, it would bury the result line, so when OMPL was imported the session ends with
``os._exit`` right after pytest has finished and flushed its output, with pytest's exit status.
"""

from __future__ import annotations

import os
import sys

import pytest

from cbfinc.robots import load_robot
from cbfinc.robots.robot import Robot

ROBOT_NAMES = ("panda", "magician")


@pytest.fixture(scope="session")
def panda_robot() -> Robot:
    return load_robot("panda")


@pytest.fixture(scope="session")
def magician_robot() -> Robot:
    return load_robot("magician")


@pytest.fixture(scope="session", params=ROBOT_NAMES)
def robot(request: pytest.FixtureRequest, panda_robot: Robot, magician_robot: Robot) -> Robot:
    return {"panda": panda_robot, "magician": magician_robot}[request.param]


_EXIT_STATUS = {"code": 0}


def pytest_sessionfinish(session, exitstatus) -> None:
    _EXIT_STATUS["code"] = int(exitstatus)


def pytest_unconfigure(config) -> None:
    if "ompl" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["code"])
