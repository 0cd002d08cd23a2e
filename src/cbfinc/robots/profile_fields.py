"""The field checks of ``profile.json`` (:mod:`cbfinc.robots.robot_profile`): each section of
the file -> the keyword values of :class:`~cbfinc.robots.robot_profile.RobotProfile`, every
value's type and range checked, one :class:`~cbfinc.errors.FileFormatError` line naming the
file and the key."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from cbfinc._checks import MAX_SEED
from cbfinc.errors import FileFormatError

#: The steer variants of ``scbf-rrt-robust`` (:func:`cbfinc.methods.scbf.robust_settings`).
ROBUST_STEERS = ("lqr-near-goal", "line-first")
#: Defaults of the fields a version-1 profile may lack.
DEFAULTS: Mapping[str, Any] = MappingProxyType({
    "max_explored": 500, "cbf_alpha": 1.0, "cbf_penalty": 5000.0, "goal_tolerance": 0.2,
    "robust_steer": "lqr-near-goal", "replay_target": (0.0, 0.0, 0.4), "replay_distance": 2.5,
    "live_target": (0.0, 0.0, 0.4), "slice_joints": (0, 1), "demo_problem": 0,
})
#: The largest node limit a profile may set (the CLI's --max-nodes bound).
MAX_NODES = 100_000


class Reader:
    """Field checks that name the file and the field in one line."""

    def __init__(self, where: Path) -> None:
        self.where = where

    def fail(self, key: str, msg: str) -> FileFormatError:
        return FileFormatError(f"{self.where}: {key}: {msg}")

    def obj(self, value: Any, key: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"must be an object, got {type(value).__name__}")
        return value

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a non-empty string, got {value!r}")
        return value

    def relpath(self, value: Any, key: str) -> str:
        """A path inside the folder's tree (relative; ``package://`` allowed)."""
        s = self.string(value, key)
        if not s.startswith("package://") and os.path.isabs(s):
            raise self.fail(key, f"must be relative to the robot folder, got {s!r}")
        return s

    def number(self, value: Any, key: str, *, low: float = -math.inf, positive: bool = False
               ) -> float:
        if type(value) not in (int, float) or not math.isfinite(value):
            raise self.fail(key, f"must be a finite number, got {value!r}")
        if (positive and value <= 0) or value < low:
            raise self.fail(key, f"must be {'> 0' if positive else f'>= {low:g}'}, got {value!r}")
        return float(value)

    def integer(self, value: Any, key: str, low: int, high: int | None = None) -> int:
        if type(value) is not int or value < low or (high is not None and value > high):
            raise self.fail(key, f"must be an integer in [{low}, {high or 'inf'}], got "
                                 f"{value!r}")
        return value

    def numbers(self, value: Any, key: str, n: int | None = None, **kw: Any
                ) -> tuple[float, ...]:
        if not isinstance(value, list) or (n is not None and len(value) != n):
            raise self.fail(key, f"must be a list of {n if n is not None else ''} numbers, "
                                 f"got {value!r}")
        return tuple(self.number(v, f"{key}[{i}]", **kw) for i, v in enumerate(value))

    def strings(self, value: Any, key: str) -> tuple[str, ...]:
        if not isinstance(value, list):
            raise self.fail(key, f"must be a list of names, got {value!r}")
        return tuple(self.string(v, f"{key}[{i}]") for i, v in enumerate(value))


def frozen(value: Any) -> Any:
    """JSON values made read-only: lists -> tuples, objects -> read-only mappings."""
    if isinstance(value, list):
        return tuple(frozen(v) for v in value)
    if isinstance(value, dict):
        return MappingProxyType({k: frozen(v) for k, v in value.items()})
    return value


def joints_fields(r: Reader, obj: dict[str, Any]) -> dict[str, Any]:
    """The ``joints`` list -> names, limits and velocity bounds (checked)."""
    joints = obj["joints"]
    if not isinstance(joints, list) or not joints:
        raise r.fail("joints", f"must be a non-empty list, got {joints!r}")
    names, lower, upper, vel = [], [], [], []
    for i, j in enumerate(joints):
        j = r.obj(j, f"joints[{i}]")
        names.append(r.string(j.get("name"), f"joints[{i}].name"))
        lo = r.number(j.get("lower"), f"joints[{i}].lower")
        hi = r.number(j.get("upper"), f"joints[{i}].upper")
        if not lo < hi:
            raise r.fail(f"joints[{i}]", f"lower must be < upper, got [{lo}, {hi}]")
        lower.append(lo)
        upper.append(hi)
        vel.append(r.number(j.get("velocity"), f"joints[{i}].velocity", positive=True))
    if len(set(names)) != len(names):
        raise r.fail("joints", "joint names must be unique")
    acc = obj.get("acceleration")
    if acc is not None:
        acc = r.numbers(acc, "acceleration", len(names), positive=True)
    locked = r.obj(obj.get("locked_joints", {}), "locked_joints")
    return {"joint_names": tuple(names), "lower": tuple(lower), "upper": tuple(upper),
            "velocity": tuple(vel), "acceleration": acc,
            "locked_joints": MappingProxyType({k: r.number(v, f"locked_joints.{k}")
                                               for k, v in locked.items()})}


def planner_fields(r: Reader, obj: dict[str, Any]) -> dict[str, Any]:
    """The ``planner`` section (checked ranges, defaults for what it lacks)."""
    p = r.obj(obj["planner"], "planner")
    out = {
        "max_explored": r.integer(p.get("max_explored", DEFAULTS["max_explored"]),
                                  "planner.max_explored", 1, MAX_NODES),
        "cbf_alpha": r.number(p.get("cbf_alpha", DEFAULTS["cbf_alpha"]), "planner.cbf_alpha",
                              positive=True),
        "cbf_penalty": r.number(p.get("cbf_penalty", DEFAULTS["cbf_penalty"]),
                                "planner.cbf_penalty", positive=True),
        "goal_tolerance": r.number(p.get("goal_tolerance", DEFAULTS["goal_tolerance"]),
                                   "planner.goal_tolerance", positive=True),
    }
    robust = p.get("robust_steer", DEFAULTS["robust_steer"])
    if robust not in ROBUST_STEERS:
        raise r.fail("planner.robust_steer", f"must be one of {', '.join(ROBUST_STEERS)}, "
                                             f"got {robust!r}")
    out["robust_steer"] = robust
    return out


def problem_sets_fields(r: Reader, obj: dict[str, Any]) -> dict[str, Any]:
    """The ``problem_sets`` section: the split, BIT*'s budget, the folder, the base seed that
    made the sets (all optional)."""
    ps = r.obj(obj.get("problem_sets", {}), "problem_sets")
    e = ps.get("effort_thresholds")
    if e is not None:
        if not isinstance(e, list) or len(e) != 2:
            raise r.fail("problem_sets.effort_thresholds", f"must be [E1, E2], got {e!r}")
        e = (r.integer(e[0], "problem_sets.effort_thresholds[0]", 1),
             r.integer(e[1], "problem_sets.effort_thresholds[1]", 1))
        if e[0] > e[1]:
            raise r.fail("problem_sets.effort_thresholds", f"E1 must be <= E2, got {list(e)}")
    budget = ps.get("bitstar_max_checks")
    if budget is not None:
        budget = r.integer(budget, "problem_sets.bitstar_max_checks", 1)
        if e is not None and budget < e[1]:
            raise r.fail("problem_sets.bitstar_max_checks", f"must be >= E2 = {e[1]}, got "
                                                            f"{budget}")
    folder = ps.get("folder")
    seed = ps.get("seed")
    return {"effort_thresholds": e, "bitstar_max_checks": budget,
            "problem_dir": None if folder is None else r.relpath(folder, "problem_sets.folder"),
            "problem_seed": None if seed is None else r.integer(seed, "problem_sets.seed", 0,
                                                                MAX_SEED)}


def viewer_fields(r: Reader, obj: dict[str, Any]) -> dict[str, Any]:
    """The ``viewer`` section (optional)."""
    v = r.obj(obj.get("viewer", {}), "viewer")
    out: dict[str, Any] = {}
    for key in ("replay_target", "live_target"):
        if key in v:
            out[key] = r.numbers(v[key], f"viewer.{key}", 3)
    if "replay_distance" in v:
        out["replay_distance"] = r.number(v["replay_distance"], "viewer.replay_distance",
                                          positive=True)
    return out


def extras_fields(r: Reader, obj: dict[str, Any], n: int) -> dict[str, Any]:
    """The version-2 sections besides the planner, problem sets and viewer."""
    out: dict[str, Any] = {}
    models = r.obj(obj.get("models", {}), "models")
    out["models"] = MappingProxyType({k: r.relpath(v, f"models.{k}") for k, v in models.items()})
    fams = r.obj(obj.get("scene_families", {}), "scene_families")
    out["scene_families"] = MappingProxyType(
        {k: frozen(r.obj(v, f"scene_families.{k}")) for k, v in fams.items()})
    nf = r.obj(obj.get("not_fitting", {}), "not_fitting")
    out["not_fitting"] = MappingProxyType({k: r.string(v, f"not_fitting.{k}")
                                           for k, v in nf.items()})
    h = obj.get("hcbf_links")
    if h is not None:
        h = MappingProxyType({k: r.strings(v, f"hcbf_links.{k}")
                              for k, v in r.obj(h, "hcbf_links").items()})
    out["hcbf_links"] = h
    if "slice_joints" in obj:
        sj = obj["slice_joints"]
        if not isinstance(sj, list) or len(sj) != 2 or sj[0] == sj[1]:
            raise r.fail("slice_joints", f"must be two different joint indices, got {sj!r}")
        out["slice_joints"] = (r.integer(sj[0], "slice_joints[0]", 0, n - 1),
                               r.integer(sj[1], "slice_joints[1]", 0, n - 1))
    if "demo_problem" in obj:
        out["demo_problem"] = r.integer(obj["demo_problem"], "demo_problem", 0)
    return out
