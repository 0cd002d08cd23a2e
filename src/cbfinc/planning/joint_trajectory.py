"""A planned trajectory in the shape of a ROS 2 ``trajectory_msgs/msg/JointTrajectory``.

No ROS dependency: :func:`joint_trajectory_message` builds the message as plain JSON-compatible
data (``header``, ``joint_names``, ``points`` with ``positions``, ``velocities``,
``accelerations``, ``effort`` and ``time_from_start: {sec, nanosec}``), which is also valid
YAML for ``ros2 topic pub`` / ``ros2 action send_goal`` (docs/viewer.md, "Playing a plan on a
real arm"). Joint names are the URDF's, in configuration order.

Knots are the trajectory's states (``cbfinc plan`` writes the 30 Hz trajectory with its
corners, i.e. the validated piecewise-linear path). A cbfinc path is piecewise linear in joint
space (zero-order-hold velocities), so its velocity jumps at corners: the knot velocities are
the mean of the two adjacent segments' velocities (0 at both ends), and the accelerations their
finite differences (0 at both ends). A controller that splines between knots follows the
piecewise-linear path closely but not exactly: it is not the certified path.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from cbfinc import files
from cbfinc.errors import FileFormatError
from cbfinc.planning.trajectory import Trajectory


def _duration(t: float) -> dict[str, int]:
    """``builtin_interfaces/Duration`` of ``t`` >= 0 seconds (nanoseconds rounded)."""
    ns = round(t * 1e9)
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def knot_derivatives(times: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, n) velocities [rad/s] and (T, n) accelerations [rad/s²] at the knots of a
    piecewise-linear path (see the module docstring); ``times`` strictly increasing."""
    T = len(times)
    vel = np.zeros_like(states)
    acc = np.zeros_like(states)
    if T < 2:
        return vel, acc
    seg = np.diff(states, axis=0) / np.diff(times)[:, None]       # (T-1, n)
    vel[1:-1] = 0.5 * (seg[:-1] + seg[1:])
    if T > 2:
        mid = 0.5 * (times[2:] - times[:-2])
        acc[1:-1] = (seg[1:] - seg[:-1]) / mid[:, None]
    return vel, acc


def joint_trajectory_message(traj: Trajectory, joint_names: tuple[str, ...] | list[str], *,
                             frame_id: str = "", time_scale: float = 1.0) -> dict[str, Any]:
    """The JointTrajectory message of ``traj`` (times taken from its first time stamp).

    Knots at the same time stamp as the previous one are dropped (a message's
    ``time_from_start`` must increase). ``time_scale`` > 1 plays the same path slower: times
    multiplied by it, velocities divided by it, accelerations by its square (the planned
    velocities reach the robot's bounds; a real arm's acceleration limits may need this).

    Raises:
        ValueError: ``joint_names`` does not match the trajectory's joint count, or
            ``time_scale`` is not a finite number > 0.
    """
    if len(joint_names) != traj.n_dof:
        raise ValueError(f"joint_names: {len(joint_names)} names for {traj.n_dof} joints")
    if not (math.isfinite(time_scale) and time_scale > 0):
        raise ValueError(f"time_scale: must be a finite number > 0, got {time_scale}")
    t = (np.asarray(traj.times, dtype=float) - float(traj.times[0])) * time_scale
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, q = t[keep], np.asarray(traj.states, dtype=float)[keep]
    vel, acc = knot_derivatives(t, q)
    points = [{"positions": q[i].tolist(), "velocities": vel[i].tolist(),
               "accelerations": acc[i].tolist(), "effort": [],
               "time_from_start": _duration(float(t[i]))} for i in range(len(t))]
    return {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
            "joint_names": list(joint_names), "points": points}


def write_joint_trajectory(path: str | os.PathLike, traj: Trajectory,
                           joint_names: tuple[str, ...] | list[str], *,
                           time_scale: float = 1.0) -> None:
    """Write the message as JSON (atomically). JSON is YAML: the file is the message text
    that ``ros2 topic pub`` takes."""
    files.write_json(path, joint_trajectory_message(traj, joint_names, time_scale=time_scale),
                     indent=1)


def read_joint_trajectory(path: str | os.PathLike) -> tuple[list[str], Trajectory]:
    """(joint names, trajectory of the knot positions, times from 0) of a file of
    :func:`write_joint_trajectory` (or any JointTrajectory message as JSON).

    Raises:
        FileFormatError: not a JointTrajectory message.
    """
    msg = files.read_json(path, "joint trajectory")
    try:
        names = [str(n) for n in msg["joint_names"]]
        times = [p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9
                 for p in msg["points"]]
        states = [[float(x) for x in p["positions"]] for p in msg["points"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: not a JointTrajectory message ({exc})") from None
    if not states or any(len(s) != len(names) for s in states) or not all(
            math.isfinite(x) for x in times):
        raise FileFormatError(f"{path}: every point needs one position per joint name")
    return names, Trajectory(np.array(times), np.array(states))
