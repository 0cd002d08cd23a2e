"""What `cbfinc plan` and `cbfinc demo` write: a whole output folder, replaced at once.

The folder is written through :func:`cbfinc.files.replaced_folder` (a temporary sibling swapped
in whole, so a kill leaves the old folder or the new one complete, never a mix).

* :func:`finish_plan` - the summary with the path's clearance (the printed answer), then
  :func:`write_plan_files` - trajectory.csv/.json (30 Hz plus corners), joint_trajectory.json,
  scene.json, view.npz, replay.html, path.svg, clearance.svg and summary.json of one plan
  (:func:`write_plan_outputs`: both).
* :func:`summary_line` - the one line the commands print per plan.

Clearance keys of summary.json: ``min_clearance_waypoints_m`` is the minimum scene distance over
the written trajectory's states; ``min_clearance_lower_bound_m`` is a certified lower bound on
the minimum over the continuous path between them (:func:`cbfinc.geometry.path_clearance`;
the true minimum is at most 0.1 mm above it).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbfinc import files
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


@dataclass(frozen=True)
class PlanOutcome:
    """A plan ready to be reported: its summary and what the files are written from.

    Attributes:
        summary: the JSON-compatible numbers (clearance and duration added when solved).
        traj30: the trajectory at 30 Hz plus every corner (the validated path), or None.
        clearance: (T,) signed distance at ``traj30``'s states [m], or None.
        result: the planner's :class:`~cbfinc.planning.PlanResult` (tree, read-outs), or None.
    """

    summary: dict[str, Any]
    traj30: Any = None
    clearance: np.ndarray | None = None
    result: Any = None


def finish_plan(world, traj, summary: dict[str, Any], result=None) -> PlanOutcome:
    """The summary with the trajectory's certified clearance and duration added (the answer
    ``cbfinc plan`` prints), before any file is written. ``traj`` None: nothing added."""
    from cbfinc.geometry import path_clearance

    if traj is None:
        return PlanOutcome(summary, result=result)
    # the control rate plus every corner of the validated path: exactly the checked path
    traj30 = traj.resample(1 / 30, keep_corners=True)
    clear = path_clearance(world, traj30.states, traj30.times, tol=CLEARANCE_TOL)
    d = clear.state_distances  # the distance at each written state (for the files)
    summary = {**summary, "min_clearance_waypoints_m": clear.at_states,
               "min_clearance_lower_bound_m": clear.lower_bound,
               "duration_s": float(traj30.duration)}
    return PlanOutcome(summary, traj30, d, result)


def write_plan_files(out_dir: Path, robot, scene, world, outcome: PlanOutcome, title: str, *,
                     figures: bool = True, replay: bool = True) -> None:
    """Write one plan's files into the folder ``out_dir`` (created): summary.json and
    scene.json; with a trajectory also trajectory.csv/.json, joint_trajectory.json (the ROS 2
    JointTrajectory shape), view.npz (what ``cbfinc view`` shows), replay.html (``replay``)
    and path.svg/clearance.svg (``figures``: :mod:`cbfinc.view.svg_figures`)."""
    from cbfinc.scene import save_scene

    out_dir.mkdir(parents=True, exist_ok=True)
    save_scene(scene, out_dir / "scene.json")
    traj30 = outcome.traj30
    if traj30 is not None and outcome.clearance is not None:  # set together (finish_plan)
        from cbfinc.planning.joint_trajectory import write_joint_trajectory
        from cbfinc.view.recording import record_plan, save_recording

        traj30.to_csv(out_dir / "trajectory.csv")
        traj30.to_json(out_dir / "trajectory.json")
        write_joint_trajectory(out_dir / "joint_trajectory.json", traj30, robot.joint_names)
        res = outcome.result
        rec = record_plan(robot, world, traj30, title=title, clearance=outcome.clearance,
                          path=None if res is None else res.path,
                          path_h=None if res is None else res.path_h,
                          path_correction=None if res is None else res.path_correction,
                          tree=None if res is None else res.tree)
        save_recording(out_dir / "view.npz", rec)
        if replay:
            from cbfinc.view.replay import write_replay

            write_replay(out_dir / "replay.html", robot, scene, rec)
        if figures:  # SVG drawn directly: matplotlib's import alone took ~0.3 s
            from cbfinc.view.svg_figures import clearance_svg, path_svg

            files.write_text(out_dir / "path.svg", path_svg(robot, scene, traj30.states,
                                                            title=title), name="figure")
            files.write_text(out_dir / "clearance.svg",
                             clearance_svg(traj30.times, {"path": outcome.clearance},
                                           title=title), name="figure")
    files.write_json(out_dir / "summary.json", outcome.summary, indent=2)


def write_plan_outputs(out_dir: Path, robot, scene, world, traj, summary: dict[str, Any],
                       title: str, result=None) -> dict[str, Any]:
    """:func:`finish_plan` then :func:`write_plan_files`; returns the finished summary.

    Args:
        out_dir: the folder (normally a fresh one from :func:`cbfinc.files.replaced_folder`).
        robot, scene, world: the problem (world = the robot in the scene).
        traj: the planned :class:`~cbfinc.planning.Trajectory`, or None (only summary.json
            and scene.json are written).
        summary: the JSON-compatible numbers of the plan.
        title: the figures' title.
        result: the planner's result (for the viewer's tree and read-outs), or None.
    """
    outcome = finish_plan(world, traj, summary, result)
    write_plan_files(out_dir, robot, scene, world, outcome, title)
    return outcome.summary


def summary_line(method: str, s: dict[str, Any]) -> str:
    """One line: verdict, effort, times, the clearance bound, and why an unsolved plan ended."""
    nodes = "-" if s.get("explored_nodes") is None else s["explored_nodes"]
    line = (f"{method:9s} {'solved' if s['success'] else 'FAILED':6s}  explored {nodes}, "
            f"{s['collision_checks']} checks, planning {s['planning_time']:.2f} s"
            + (f" (of which {s['compile_time_s']:.2f} s compiling numba kernels, first run "
               "only)" if s.get("compile_time_s") else "")
            + (f" (of which {s['kernel_load_time_s']:.2f} s loading numba's cached kernels)"
               if s.get("kernel_load_time_s") and not s.get("compile_time_s") else "")
            + f", online {s['online_time'] * 1000:.1f} ms")
    if "min_clearance_lower_bound_m" in s:
        line += (f", min clearance >= {s['min_clearance_lower_bound_m'] * 1000:.1f} mm "
                 f"({s['min_clearance_waypoints_m'] * 1000:.1f} mm at the waypoints)")
    post = s.get("postprocess")
    if isinstance(post, dict) and "duration_s" in post:
        line += (f", executable {post['duration_s']:.2f} s (raw path "
                 f"{post['raw_duration_s']:.2f} s)")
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
