"""What `cbfinc plan` and `cbfinc demo` write: a whole output folder, replaced at once.

* :func:`replaced_folder` - write a folder's new content into a temporary sibling and swap it
  in whole, so a kill leaves the old folder or the new one complete, never a mix.
* :func:`write_plan_outputs` - trajectory.csv/.json (30 Hz plus corners), path.png,
  clearance.png and summary.json of one plan.
* :func:`summary_line` - the one line the commands print per plan.

Clearance keys of summary.json: ``min_clearance_waypoints_m`` is the minimum scene distance over
the written trajectory's states; ``min_clearance_lower_bound_m`` is a certified lower bound on
the minimum over the continuous path between them (:func:`cbfinc.geometry.path_clearance`;
the true minimum is at most 0.1 mm above it).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc._atomic import atomic_output
from cbfinc.errors import InvalidInputError

#: Precision of the certified clearance bound [m].
CLEARANCE_TOL = 1e-4


def prepare_out_dir(out_dir: Path) -> None:
    """Check, before any work, that ``out_dir`` can be (re)placed: its parent is created and
    writable, and ``out_dir`` is a folder if it exists. Raises InvalidInputError (one line)."""
    parent = out_dir.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(f"cannot create the output folder {out_dir}: {exc.strerror}"
                                ) from None
    if out_dir.exists() and not out_dir.is_dir():
        raise InvalidInputError(f"the output folder {out_dir} is a file, not a folder")
    if not os.access(parent, os.W_OK):
        raise InvalidInputError(f"the output folder {out_dir} cannot be replaced: its parent "
                                f"{parent} is not writable")


@contextmanager
def replaced_folder(out_dir: Path) -> Iterator[Path]:
    """Yield an empty temporary sibling of ``out_dir``; when the block succeeds it becomes
    ``out_dir``.

    The swap is two renames on one file system: the old folder aside (to a hidden sibling),
    the new one in, then the old one deleted. A kill before the first rename leaves the old
    folder as it was; between the two (a moment) the complete old folder is in the hidden
    sibling ``.<name>.old-*``; after the second, the new folder is in place. On an exception
    in the block the temporary folder is deleted and ``out_dir`` is untouched.
    """
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp = out_dir.with_name(f".{out_dir.name}.new-{tag}")
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = out_dir.with_name(f".{out_dir.name}.old-{tag}")
    had_old = out_dir.exists() or out_dir.is_symlink()
    if had_old:
        os.rename(out_dir, old)
    try:
        os.rename(tmp, out_dir)
    except BaseException:
        if had_old:
            os.rename(old, out_dir)  # put the old folder back before reporting the error
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if had_old:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        else:
            old.unlink()


def write_plan_outputs(out_dir: Path, robot, scene, world, traj, summary: dict[str, Any],
                       title: str) -> dict[str, Any]:
    """Write one plan's files into the folder ``out_dir`` (created) and return the summary
    with the trajectory's clearance and duration added.

    Args:
        out_dir: the folder (normally a fresh one from :func:`replaced_folder`).
        robot, scene, world: the problem (world = the robot in the scene).
        traj: the planned :class:`~cbfinc.planning.Trajectory`, or None (only summary.json is
            written).
        summary: the JSON-compatible numbers of the plan.
        title: the figures' title.
    """
    from cbfinc.experiments.viz import plot_clearance, plot_path, save_figure
    from cbfinc.geometry import path_clearance

    out_dir.mkdir(parents=True, exist_ok=True)
    if traj is not None:
        # the control rate plus every corner of the validated path: exactly the checked path
        traj30 = traj.resample(1 / 30, keep_corners=True)
        traj30.to_csv(out_dir / "trajectory.csv")
        traj30.to_json(out_dir / "trajectory.json")
        clear = path_clearance(world, traj30.states, traj30.times, tol=CLEARANCE_TOL)
        d = np.array([world.distance(q, t) for q, t in zip(traj30.states, traj30.times,
                                                          strict=True)])
        summary = {**summary, "min_clearance_waypoints_m": clear.at_states,
                   "min_clearance_lower_bound_m": clear.lower_bound,
                   "duration_s": float(traj30.duration)}
        save_figure(plot_path(robot, scene, traj30.states, title=title), out_dir / "path.png")
        save_figure(plot_clearance(traj30.times, {"path": d}, title=title),
                    out_dir / "clearance.png")
    with atomic_output(out_dir / "summary.json", text=True) as fh:
        json.dump(summary, fh, indent=2)
    return summary


def summary_line(method: str, s: dict[str, Any]) -> str:
    """One line: verdict, effort, times, the clearance bound, and why an unsolved plan ended."""
    nodes = "-" if s.get("explored_nodes") is None else s["explored_nodes"]
    line = (f"{method:9s} {'solved' if s['success'] else 'FAILED':6s}  explored {nodes}, "
            f"{s['collision_checks']} checks, planning {s['planning_time']:.2f} s, "
            f"online {s['online_time'] * 1000:.1f} ms")
    if "min_clearance_lower_bound_m" in s:
        line += (f", min clearance >= {s['min_clearance_lower_bound_m'] * 1000:.1f} mm "
                 f"({s['min_clearance_waypoints_m'] * 1000:.1f} mm at the waypoints)")
    if not s["success"]:
        why = s.get("stop_reason", "")
        if s.get("dense_valid") is False:
            why = "the path fails the 0.005 rad dense re-check"
        elif s.get("region_reached") and s.get("join_attempts"):
            why += (f"; reached the goal region, but all {s['join_attempts']} joins to the "
                    "exact goal were blocked")
        if why:
            line += f" [{why}]"
    return line
