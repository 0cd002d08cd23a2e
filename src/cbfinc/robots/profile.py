"""The ``profile.json`` of a robot folder (``cbfinc.robot_profile`` v2, docs/formats.md), as
``cbfinc robot setup`` writes it; its typed reader is :mod:`cbfinc.robots.robot_profile`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from cbfinc.files import as_path, read_json
from cbfinc.robots.collision_matrix import ALWAYS_FRACTION
from cbfinc.robots.robot import Robot
from cbfinc.robots.robot_folder import SRDF_NAME, URDF_NAME
from cbfinc.robots.robot_profile import PROFILE_FORMAT, parse_profile
from cbfinc.robots.urdf_tree import UrdfTree

#: The version of ``profile.json`` a new folder gets (:func:`read_profile` reads 1 and 2).
PROFILE_VERSION = 2
#: The problem-set split a new profile gets, to tune for the arm (docs/problems.md: E1 about
#: the 55th percentile of a pilot's solved BIT* efforts, E2 the check budget): the Panda's.
PROBLEM_SET_DEFAULTS: dict[str, Any] = {
    "folder": "problems", "effort_thresholds": [600, 6000], "bitstar_max_checks": 6000,
}
#: The planner defaults written into a new profile, to tune for the arm: RRT's node limit (the
#: tree planners' default, :class:`cbfinc.planning.tree.TreeSettings`), the CBF-QP's α and slack
#: price (the tuned values of :func:`cbfinc.methods.scbf.tuned_cbf`), the goal tolerance [rad].
PLANNER_DEFAULTS: dict[str, Any] = {
    "max_explored": 500, "cbf_alpha": 1.0, "cbf_penalty": 5000.0, "goal_tolerance": 0.2,
}


def profile_dict(robot: Robot, tree: UrdfTree, *, tool: str, tool_named: bool,
                 floor_exempt: Sequence[str], mounts: Sequence[str], mounts_named: bool,
                 samples: int, seed: int) -> dict[str, Any]:
    """The ``cbfinc.robot_profile`` v2 object (docs/formats.md)."""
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
        "problem_sets": {**PROBLEM_SET_DEFAULTS, "tuned": False},
        "models": {},
        "self_collision": {"samples": samples, "seed": seed, "always_fraction": ALWAYS_FRACTION},
    }


def read_profile(path: str | os.PathLike) -> dict[str, Any]:
    """Read a ``profile.json`` as its JSON object, checked by the typed reader
    (:func:`cbfinc.robots.robot_profile.parse_profile`: FileFormatError on a wrong format,
    version, missing field or a value out of range)."""
    p = as_path(path, "profile")
    obj = read_json(p, "profile")
    parse_profile(obj, p.absolute().parent, p)
    return obj
