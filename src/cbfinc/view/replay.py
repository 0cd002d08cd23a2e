"""``replay.html``: one self-contained file that animates a plan in any browser, offline.

The page holds everything inline: the renderer (``replay.js`` next to this module, a minimal
WebGL 1 renderer written for cbfinc: no library, nothing fetched), the robot's decimated visual
meshes (:mod:`cbfinc.view.meshes`), the world pose of every mesh at every frame, the boxes
(centre, velocity: moving boxes move), the tool-tip trace, the search tree's edges (as tool-tip
segments, toggled) and the read-outs (clearance; h and |u − u_nom| where the method has them).
Binary arrays are base64 float32 / uint16. A hard Panda plan is about 1-2 MB.

The page exposes ``window.__replay`` (``frames`` drawn, ``duration``, ``setTime(s)``,
``play()``, ``pause()``) for scripted checks.
"""

from __future__ import annotations

import base64
import html
import json
from importlib import resources
from pathlib import Path

import numpy as np

from cbfinc import files
from cbfinc.robots.robot import Robot
from cbfinc.robots.robot_profile import DEFAULTS, profile_of
from cbfinc.view.meshes import LinkMesh, frame_poses, visual_meshes
from cbfinc.view.recording import Recording


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _numbers(a: np.ndarray, digits: int = 5) -> list[float | None]:
    """A JSON list with nan as null."""
    return [None if not np.isfinite(x) else round(float(x), digits) for x in a]


def tool_tip(robot: Robot, states: np.ndarray) -> np.ndarray:
    """(T, 3) world positions of the tool tip (the last collision body's point farthest from
    its joint, as in the matplotlib pictures) along (T, n) ``states``."""
    last = robot.bodies[-1]
    tip_local = last.points[np.argmax(np.linalg.norm(last.points, axis=1))]
    out = np.empty((len(states), 3))
    for i, q in enumerate(states):
        H = robot.joint_poses(q)[last.joint]
        out[i] = H[:3, :3] @ tip_local + H[:3, 3]
    return out


def tree_segments(robot: Robot, rec: Recording) -> np.ndarray:
    """(E, 2, 3) tool-tip segments of the search tree's edges (parent, child)."""
    if len(rec.tree_states) < 2:
        return np.zeros((0, 2, 3))
    tips = tool_tip(robot, rec.tree_states)
    child = np.flatnonzero(rec.tree_parent >= 0)
    return np.stack([tips[rec.tree_parent[child]], tips[child]], axis=1)


def replay_data(robot: Robot, scene, rec: Recording, meshes: list[LinkMesh] | None = None
                ) -> dict:
    """The JSON object the page reads (see the module docstring)."""
    meshes = visual_meshes(robot) if meshes is None else meshes
    frames = [m.frame for m in meshes]
    F = frame_poses(robot, rec.states, frames)                      # (T, L, 4, 4)
    P = np.stack([m.placement for m in meshes])                     # (L, 4, 4)
    world = F @ P[None]                                             # mesh poses
    poses = np.transpose(world, (0, 1, 3, 2)).reshape(-1)           # column-major 4x4
    # the view of the robot's profile (target [m], distance [m])
    profile = profile_of(robot)
    target, dist = ((DEFAULTS["replay_target"], DEFAULTS["replay_distance"]) if profile is None
                    else (profile.replay_target, profile.replay_distance))
    mesh_json = []
    for m in meshes:
        u32 = len(m.vertices) > 65535
        mesh_json.append({"v": _b64(m.vertices, "<f4"),
                          "f": _b64(m.faces.reshape(-1), "<u4" if u32 else "<u2"),
                          "u32": u32, "color": [round(float(c), 3) for c in m.color]})
    boxes = [{"half": b.half_extents.tolist(), "rot": b.rotation.reshape(-1).tolist(),
              "center": b.center.tolist(), "vel": b.velocity.tolist()} for b in scene.boxes]
    seg = tree_segments(robot, rec)
    data = {
        "title": rec.title, "robot": rec.robot,
        "times": _b64(rec.times, "<f4"),
        "poses": _b64(poses, "<f4"), "meshes": mesh_json, "boxes": boxes,
        "tip": _b64(tool_tip(robot, rec.states), "<f4"),
        "tree": _b64(seg.reshape(-1), "<f4") if len(seg) else None,
        "clearance": _numbers(rec.clearance), "h": _numbers(rec.h),
        "correction": _numbers(rec.correction),
        "camera": {"target": list(target), "distance": dist, "azimuth": 0.9, "elevation": 0.45},
    }
    if scene.shapes:  # cylinders, spheres, capsules: a mesh each, placed as a box is
        data["shapes"] = [_shape_json(s) for s in scene.shapes]
    return data


def _shape_json(shape) -> dict:
    """A primitive as the page draws it: its surface mesh in its own frame, and its pose."""
    v, f = shape.local_mesh(_SHAPE_SEGMENTS)
    return {"kind": shape.kind, "v": _b64(v, "<f4"), "f": _b64(f.reshape(-1), "<u2"),
            "rot": shape.rotation.reshape(-1).tolist(), "center": shape.center.tolist(),
            "vel": shape.velocity.tolist()}


#: Segments around a drawn primitive's axis.
_SHAPE_SEGMENTS = 32


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
html, body {{ margin: 0; height: 100%; overflow: hidden; font: 13px system-ui, sans-serif; }}
#cbfinc-canvas {{ width: 100%; height: 100%; display: block; }}
#cbfinc-ui {{ position: absolute; left: 0; right: 0; bottom: 0; padding: 8px 12px;
  background: rgba(255,255,255,0.85); display: flex; gap: 12px; align-items: center; }}
#cbfinc-slider {{ flex: 1; }}
#cbfinc-readout {{ white-space: pre; font-variant-numeric: tabular-nums; }}
#cbfinc-title {{ position: absolute; left: 12px; top: 8px; font-weight: 600; }}
#cbfinc-info {{ position: absolute; right: 12px; top: 8px; color: #555; }}
</style></head><body>
<canvas id="cbfinc-canvas"></canvas>
<div id="cbfinc-title"></div><div id="cbfinc-info">drag: rotate, wheel: zoom</div>
<div id="cbfinc-ui"><button id="cbfinc-play">play</button>
<input id="cbfinc-slider" type="range" min="0" max="1" step="0.001" value="0">
<span id="cbfinc-time"></span><span id="cbfinc-readout"></span>
<label><input id="cbfinc-trace" type="checkbox" checked> tool tip</label>
<label><input id="cbfinc-tree" type="checkbox"> search tree</label></div>
<script id="cbfinc-data" type="application/json">{data}</script>
<script>{script}</script>
</body></html>
"""


def replay_html(robot: Robot, scene, rec: Recording, meshes: list[LinkMesh] | None = None
                ) -> str:
    """The whole page as text."""
    script = resources.files("cbfinc.view").joinpath("replay.js").read_text(encoding="utf-8")
    data = json.dumps(replay_data(robot, scene, rec, meshes), separators=(",", ":"))
    # nothing in the JSON can close the script element: base64, numbers and escaped titles
    data = data.replace("</", "<\\/")
    return _PAGE.format(title=html.escape(rec.title), data=data, script=script)


def write_replay(path: Path, robot: Robot, scene, rec: Recording,
                 meshes: list[LinkMesh] | None = None) -> Path:
    """Write ``replay.html`` atomically; returns the path."""
    return files.write_text(path, replay_html(robot, scene, rec, meshes), name="replay")
