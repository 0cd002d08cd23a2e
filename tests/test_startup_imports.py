"""What `cbfinc plan --planner rrt-line` imports before its answer (the start-up target of issue
22): none of the modules that only other planners, steers or outputs need."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

from cbfinc.infra.output_lock import _host

#: Run in a fresh process: the modules loaded when the answer line is printed.
_AT_ANSWER = r"""
import builtins, json, sys
seen = {}
_print = builtins.print
def hook(*args, **kwargs):
    if not seen and args and "solved" in str(args[0]):
        seen["modules"] = sorted(sys.modules)
    return _print(*args, **kwargs)
builtins.print = hook
from cbfinc.cli import main
status = main(["plan", "--robot", "panda", "--problem", "easy:0", "--planner", "rrt-line",
               "--out-dir", sys.argv[1], "--no-figures", "--no-replay"])
_print(json.dumps({"status": status, "modules": seen.get("modules")}))
"""


def test_a_straight_line_plan_answers_without_the_modules_it_does_not_use(tmp_path) -> None:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    env.pop("CBFINC_KERNELS", None)
    out = subprocess.run([sys.executable, "-c", _AT_ANSWER, str(tmp_path / "o")],
                         capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["status"] == 0
    modules = set(report["modules"])
    assert "cbfinc.geometry.world" in modules and "cbfinc.planning.rrt" in modules
    unused = {"numpy.ma", "socket", "logging", "daqp", "torch", "numba", "matplotlib", "scipy",
              "cbfinc.control.hcbf", "cbfinc.control.cbf_filter", "cbfinc.control.qp_solver",
              "cbfinc.geometry.lidar", "cbfinc.geometry.point_cloud",
              "cbfinc.geometry.link_frames"}
    assert not unused & modules, sorted(unused & modules)


def test_the_lock_names_the_host_as_socket_does() -> None:
    assert _host() == socket.gethostname()


def test_the_lazy_package_names_resolve() -> None:
    import cbfinc.control as control
    import cbfinc.geometry as geometry

    for package in (control, geometry):
        for name in package.__all__:
            assert getattr(package, name) is not None, (package.__name__, name)
    assert control.HcbfSettings.__module__ == "cbfinc.control.hcbf"
    assert geometry.LidarSettings.__module__ == "cbfinc.geometry.lidar"
