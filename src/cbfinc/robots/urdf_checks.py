"""What pinocchio's URDF loader lets through, refused with one line: a model must have a moving
joint, finite and ordered limits, finite joint placements within :data:`MAX_OFFSET`, joint axes
that are directions, and collision shapes with finite, positive extents. The loader's own C++
messages (urdfdom prints them on the process's stderr, and leaves out an element it cannot
parse) become that one line instead of stray stderr output.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable
from typing import Any

import numpy as np

from cbfinc.errors import RobotModelError

#: Largest offset [m] of a joint or a collision shape from its parent frame: no arm is a
#: kilometre long, and beyond it the kinematics lose every digit that matters.
MAX_OFFSET = 1e3


def quiet_build(build: Callable[[], Any], where: str) -> Any:
    """``build()`` with file descriptor 2 captured: urdfdom's ``Error: ...`` lines, which it
    prints to stderr, are put into the one-line RobotModelError (first line) instead."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as cap:
        os.dup2(cap.fileno(), 2)
        try:
            out, failure = build(), None
        except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
            out, failure = None, exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        cap.seek(0)
        said = [ln.strip() for ln in cap.read(4096).decode("utf-8", "replace").splitlines()
                if ln.strip().startswith("Error:")]
    # an element urdfdom could not parse is left out with an error line, the load going on:
    # a collision shape of NaN size would silently vanish
    if said or failure is not None:
        first = (said[0].removeprefix("Error:").strip() if said
                 else (str(failure).strip().splitlines() or [type(failure).__name__])[0])
        raise RobotModelError(f"could not load URDF {where}: {first[:300]}") from None
    return out


def check_urdf_model(model: Any, cmodel: Any, where: str) -> None:
    """Refuse a loaded model that no command can use (module docstring)."""
    if model.nq == 0:
        raise RobotModelError(f"URDF {where}: no moving joint (is the kinematic tree broken, "
                              "e.g. a cycle?)")
    lower, upper = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))
            and np.all(lower <= upper)):
        raise RobotModelError(f"URDF {where}: joint limits must be finite with lower <= upper, "
                              f"got lower {lower.tolist()}, upper {upper.tolist()}")
    for j in range(1, model.njoints):
        t = np.asarray(model.jointPlacements[j].translation)
        if not np.all(np.abs(t) <= MAX_OFFSET):
            raise RobotModelError(f"URDF {where}: joint '{model.names[j]}' has origin "
                                  f"{t.tolist()}, beyond ±{MAX_OFFSET:g} m or not finite")
    for g in cmodel.geometryObjects:
        t = np.asarray(g.placement.translation)
        g.geometry.computeLocalAABB()
        box = g.geometry.aabb_local
        lo, hi = np.asarray(box.min_), np.asarray(box.max_)
        if not (np.all(np.abs(t) <= MAX_OFFSET) and np.all(np.isfinite(lo))
                and np.all(np.isfinite(hi)) and np.all(hi - lo > 0.0)):
            raise RobotModelError(f"URDF {where}: collision shape '{g.name}' must have a finite "
                                  f"positive size and an origin within ±{MAX_OFFSET:g} m")


def check_urdf_axes(urdf_xml: str, where: str) -> None:
    """Refuse a joint ``<axis xyz>`` that is no direction (zero or not finite): the loader
    would silently turn it into the x axis."""
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as exc:
        raise RobotModelError(f"URDF {where}: not valid XML ({exc})") from None
    for joint in root.iter("joint"):
        axis = joint.find("axis")
        if axis is None or joint.get("type") in ("fixed", "floating", "planar"):
            continue
        try:
            xyz = [float(x) for x in (axis.get("xyz") or "").split()]
        except ValueError:
            xyz = []
        if len(xyz) != 3 or not all(map(math.isfinite, xyz)) or math.hypot(*xyz) == 0.0:
            raise RobotModelError(f"URDF {where}: joint '{joint.get('name')}' has axis "
                                  f"{axis.get('xyz')!r}: must be three finite numbers, not all 0")
