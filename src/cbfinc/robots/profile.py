"""The ``profile.json`` of a robot folder (``cbfinc.robot_profile`` v1, docs/formats.md)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from cbfinc.errors import FileFormatError
from cbfinc.files import as_path, read_json
from cbfinc.robots.collision_matrix import ALWAYS_FRACTION
from cbfinc.robots.robot import Robot
from cbfinc.robots.robot_folder import SRDF_NAME, URDF_NAME
from cbfinc.robots.urdf_tree import UrdfTree

#: Format name and version of ``profile.json``.
PROFILE_FORMAT = "cbfinc.robot_profile"
PROFILE_VERSION = 1
#: The planner defaults written into a new profile, to tune for the arm: RRT's node limit (the
#: tree planners' default, :class:`cbfinc.planning.tree.TreeSettings`), the CBF-QP's α and slack
#: price (the tuned values of :func:`cbfinc.methods.scbf.tuned_cbf`), the goal tolerance [rad].
PLANNER_DEFAULTS: dict[str, Any] = {
    "max_explored": 500, "cbf_alpha": 1.0, "cbf_penalty": 5000.0, "goal_tolerance": 0.2,
}


def profile_dict(robot: Robot, tree: UrdfTree, *, tool: str, tool_named: bool,
                 floor_exempt: Sequence[str], mounts: Sequence[str], mounts_named: bool,
                 samples: int, seed: int) -> dict[str, Any]:
    """The ``cbfinc.robot_profile`` v1 object (docs/formats.md)."""
    types = {j.name: j.type for j in tree.joints}
    return {
        "format": PROFILE_FORMAT,
        "version": PROFILE_VERSION,
        "name": robot.name,
        "urdf": URDF_NAME,
        "srdf": SRDF_NAME,
        "joints": [{"name": n, "type": types.get(n, ""), "lower": float(lo),
                    "upper": float(hi), "velocity": float(v)}
                   for n, lo, hi, v in zip(robot.joint_names, robot.lower, robot.upper,
                                           robot.u_max, strict=True)],
        "acceleration": None,
        "tool_frame": {"link": tool, "offset": [0.0, 0.0, 0.0],
                       "chosen": "named" if tool_named else "default: last link of the chain"},
        "floor_exempt_links": list(floor_exempt),
        "lidar_mounts": {"links": list(mounts),
                         "chosen": "named" if mounts_named else
                         "default: links nearest to 50 % and 85 % of the chain's length"},
        "planner": {**PLANNER_DEFAULTS, "tuned": False},
        "self_collision": {"samples": samples, "seed": seed, "always_fraction": ALWAYS_FRACTION},
    }


def read_profile(path: str | os.PathLike) -> dict[str, Any]:
    """Read a ``profile.json`` (FileFormatError on a wrong format, version or field)."""
    p = as_path(path, "profile")
    obj = read_json(p, "profile")
    if not isinstance(obj, dict) or obj.get("format") != PROFILE_FORMAT:
        raise FileFormatError(f"{p}: not a {PROFILE_FORMAT} file")
    v = obj.get("version")
    if type(v) is not int or v != PROFILE_VERSION:
        raise FileFormatError(f"{p}: version must be {PROFILE_VERSION}, got {v!r}")
    for key in ("name", "urdf", "srdf", "joints", "tool_frame", "floor_exempt_links",
                "lidar_mounts", "planner"):
        if key not in obj:
            raise FileFormatError(f"{p}: field '{key}' is missing")
    return obj
