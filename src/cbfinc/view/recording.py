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


def record_still(robot: Robot, world, states: np.ndarray, *, title: str) -> Recording:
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
    arrays = {"meta": np.array(meta), "times": rec.times, "states": rec.states,
              "clearance": rec.clearance, "h": rec.h, "correction": rec.correction,
              "tree_states": rec.tree_states, "tree_parent": rec.tree_parent}
    if rec.goal is not None:
        arrays["goal"] = rec.goal
    np.savez_compressed(buf, **arrays)
    files.write_bytes(path, buf.getvalue(), name="recording")


def load_recording(path: Path) -> Recording:
    """Read a file of :func:`save_recording`.

    Raises:
        FileFormatError: missing, unreadable or not a ``cbfinc.view`` v1 file.
    """
    from cbfinc.errors import FileFormatError

    z = files.read_npz(path, "recording")
    try:
        meta = files.parse_json_meta(str(z["meta"][()]), where=f"{path}: array 'meta'",
                                     fmt=FORMAT, version=VERSION)
        T = len(z["times"])
        rec = Recording(str(meta["robot"]), str(meta.get("title", "")), z["times"],
                        z["states"].reshape(T, -1), z["clearance"], z["h"], z["correction"],
                        z["tree_states"], z["tree_parent"], z.get("goal"))
    except KeyError as exc:
        raise FileFormatError(f"{path}: not a recording (missing {exc})") from None
    return rec
