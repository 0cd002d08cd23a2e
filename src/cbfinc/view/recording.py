"""A plan as frames to draw: states, clearance, h and |u − u_nom| over time, the search tree.

One :class:`Recording` feeds both the HTML replay (:mod:`cbfinc.view.replay`) and the
interactive viewer (:mod:`cbfinc.view.viewer`). ``cbfinc plan`` saves it as ``view.npz`` in the
run folder (:func:`save_recording`), so ``cbfinc view RUN_DIR`` shows the plan without planning
again. Values a method does not produce (h and the QP's correction of a straight-line steer or
BIT*) are nan and drawn as "–".
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.robots.robot import Robot

#: Tree nodes kept for drawing (a long search keeps its first ones).
MAX_TREE_NODES = 20_000

FORMAT = "cbfinc.view"
VERSION = 1


@dataclass(frozen=True)
class Recording:
    """What the replay and the viewer draw.

    Attributes:
        robot: robot name (``panda``, ``magician``).
        title: one line (robot, problem, method).
        times: (T,) frame times [s] (30 Hz plus the path's corners; a single frame for a scene
            without a plan).
        states: (T, n) joint angles [rad].
        clearance: (T,) minimum signed distance to the scene [m].
        h: (T,) the learned barrier's value of the control step that led to the frame's state
            (nan where none: the start, straight segments, the goal join, non-CBF methods).
        correction: (T,) |u − u_nom| [rad/s] of that control step (nan where none).
        tree_states: (N, n) search-tree nodes [rad] (N = 0 without a tree).
        tree_parent: (N,) parent index per node (−1: root).
        goal: (n,) the goal configuration [rad], or None.
    """

    robot: str
    title: str
    times: np.ndarray
    states: np.ndarray
    clearance: np.ndarray
    h: np.ndarray
    correction: np.ndarray
    tree_states: np.ndarray
    tree_parent: np.ndarray
    goal: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Last frame time minus the first [s]."""
        return float(self.times[-1] - self.times[0])


def _hold(src_times: np.ndarray, values: np.ndarray | None, times: np.ndarray) -> np.ndarray:
    """``values`` (aligned with ``src_times``) at ``times`` by zero-order hold (nan if None)."""
    if values is None or len(values) == 0:
        return np.full(len(times), np.nan)
    idx = np.clip(np.searchsorted(src_times, times, side="right") - 1, 0, len(values) - 1)
    return np.asarray(values, dtype=float)[idx]


def record_plan(robot: Robot, world, traj30, *, title: str, path=None,
                path_h: np.ndarray | None = None, path_correction: np.ndarray | None = None,
                clearance: np.ndarray | None = None, tree=None,
                goal: np.ndarray | None = None) -> Recording:
    """The recording of a planned trajectory.

    Args:
        robot, world: the robot and its :class:`~cbfinc.geometry.CollisionWorld`.
        traj30: the trajectory to show (e.g. 30 Hz with corners).
        title: one line shown above the view.
        path: the planner's own trajectory that ``path_h`` / ``path_correction`` are aligned
            with (its states' times), or None.
        path_h, path_correction: (len(path),) per-state read-outs, or None.
        clearance: (T,) clearance of ``traj30``'s states [m] if already computed.
        tree: a :class:`~cbfinc.planning.result.SearchTree`, or None.
        goal: (n,) goal configuration to mark, or None.
    """
    times = np.asarray(traj30.times, dtype=float)
    states = np.asarray(traj30.states, dtype=float)
    if clearance is None:
        clearance = np.array([world.distance(q, t) for q, t in zip(states, times, strict=True)])
    src_t = None if path is None else np.asarray(path.times, dtype=float)
    h = _hold(src_t, path_h, times) if src_t is not None else np.full(len(times), np.nan)
    corr = (_hold(src_t, path_correction, times) if src_t is not None
            else np.full(len(times), np.nan))
    n = robot.n_dof
    if tree is not None:
        k = min(len(tree.states), MAX_TREE_NODES)
        tree_states, tree_parent = np.asarray(tree.states[:k]), np.asarray(tree.parent[:k])
    else:
        tree_states, tree_parent = np.zeros((0, n)), np.zeros(0, dtype=np.int64)
    return Recording(robot.name, title, times, states, np.asarray(clearance, dtype=float), h,
                     corr, tree_states, tree_parent.astype(np.int64), goal)


def record_still(robot: Robot, world, states: Any, *, title: str) -> Recording:
    """A recording without a plan: the given (K, n) configurations (e.g. start and goal) shown
    one after the other at 1 s intervals."""
    states = np.atleast_2d(np.asarray(states, dtype=float))
    times = np.arange(len(states), dtype=float)
    d = np.array([world.distance(q, t) for q, t in zip(states, times, strict=True)])
    nan = np.full(len(times), np.nan)
    return Recording(robot.name, title, times, states, d, nan, nan.copy(),
                     np.zeros((0, robot.n_dof)), np.zeros(0, dtype=np.int64),
                     states[-1] if len(states) > 1 else None)


def save_recording(path: Path, rec: Recording) -> None:
    """Write ``rec`` as an ``.npz`` (no pickle) atomically."""
    import json

    buf = io.BytesIO()
    meta = json.dumps({"format": FORMAT, "version": VERSION, "robot": rec.robot,
                       "title": rec.title})
    arrays: dict[str, Any]  # Any: numpy's stubs would bind a value to allow_pickle
    arrays = {"meta": np.array(meta), "times": rec.times, "states": rec.states,
              "clearance": rec.clearance, "h": rec.h, "correction": rec.correction,
              "tree_states": rec.tree_states, "tree_parent": rec.tree_parent}
    if rec.goal is not None:
        arrays["goal"] = rec.goal
    np.savez_compressed(buf, **arrays)
    files.write_bytes(path, buf.getvalue(), name="recording")


#: The arrays of a recording file (``goal`` optional).
_ARRAYS = ("meta", "times", "states", "clearance", "h", "correction", "tree_states",
           "tree_parent")


def load_recording(path: Path) -> Recording:
    """Read a file of :func:`save_recording`, every array checked against the others.

    Raises:
        FileFormatError: missing, unreadable, not a ``cbfinc.view`` v1 file, an array missing,
            extra, of the wrong shape or type, or not finite where the format needs a value
            (times, states, clearance, the tree, the goal; h and the correction may be nan).
    """
    from cbfinc.errors import FileFormatError

    z = files.read_npz(path, "recording")
    where = f"recording {path}"
    missing = [k for k in _ARRAYS if k not in z]
    extra = sorted(set(z) - {*_ARRAYS, "goal"})
    if missing or extra:
        raise FileFormatError(f"{where}: must hold the arrays {', '.join(_ARRAYS)} (and goal), "
                              + (f"missing {', '.join(missing)}" if missing
                                 else f"got also {', '.join(extra)[:200]}"))
    if z["meta"].shape != () or z["meta"].dtype.kind != "U":
        raise FileFormatError(f"{where}: array 'meta' must be one JSON string")
    meta = files.parse_json_meta(str(z["meta"][()]), where=f"{where}: array 'meta'",
                                 fmt=FORMAT, version=VERSION)
    if not isinstance(meta.get("robot"), str) or not isinstance(meta.get("title"), str):
        raise FileFormatError(f"{where}: meta: robot and title must be strings")

    def real(name: str, ndim: int, *, finite: bool = True) -> np.ndarray:
        arr = z[name]
        if arr.dtype.kind not in "fiu" or arr.ndim != ndim:
            raise FileFormatError(f"{where}: array {name!r} must be {ndim}-D numbers, got "
                                  f"{arr.dtype} of shape {arr.shape}")
        arr = arr.astype(np.float64)
        if not (np.isfinite(arr) | (not finite and np.isnan(arr))).all():
            raise FileFormatError(f"{where}: array {name!r} must be finite"
                                  + ("" if finite else " or nan"))
        return arr

    times, states = real("times", 1), real("states", 2)
    T = len(times)
    if T == 0 or np.any(np.diff(times) < 0):
        raise FileFormatError(f"{where}: array 'times' must be non-empty and non-decreasing")
    for name, arr in (("states", states), *((k, real(k, 1, finite=k == "clearance"))
                                            for k in ("clearance", "h", "correction"))):
        if len(arr) != T:
            raise FileFormatError(f"{where}: array {name!r} must have one entry per time "
                                  f"({T}), got {len(arr)}")
    n = states.shape[1]
    tree_states, parent = real("tree_states", 2), z["tree_parent"]
    if (tree_states.shape[1] != n or parent.dtype != np.int64 or parent.shape
            != (len(tree_states),) or np.any(parent < -1) or np.any(parent >= len(parent))):
        raise FileFormatError(f"{where}: the tree must be (N, {n}) states and N parent "
                              "indices in [-1, N)")
    goal = None
    if "goal" in z:
        goal = real("goal", 1)
        if goal.shape != (n,):
            raise FileFormatError(f"{where}: array 'goal' must have {n} entries")
    return Recording(meta["robot"], meta["title"], times, states,
                     real("clearance", 1), real("h", 1, finite=False),
                     real("correction", 1, finite=False), tree_states,
                     parent.astype(np.int64), goal)
