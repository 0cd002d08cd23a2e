"""Where the SRDF of a user's URDF lies when none is named: beside it, or as ROS packages keep it.

The rule (first match wins), for ``<dir>/<stem>.urdf``:

1. ``<dir>/<stem>.srdf`` (the two files side by side);
2. ``<dir>/../srdf/<stem>.srdf`` (a ROS description package: ``urdf/`` and ``srdf/`` folders,
   e.g. example-robot-data's ``ur_description/urdf/ur5_joint_limited_robot.urdf`` and
   ``ur_description/srdf/ur5_joint_limited_robot.srdf``).

Only the same stem counts: a package often ships several SRDFs (``ur5.srdf``,
``ur5_gripper.srdf``) for different URDFs, and guessing among them would disable the wrong pairs.
"""

from __future__ import annotations

import os
from pathlib import Path


def srdf_candidates(urdf: str | os.PathLike) -> tuple[Path, Path]:
    """The two places (in order) where the SRDF of ``urdf`` is looked for."""
    p = Path(urdf)
    return p.with_suffix(".srdf"), p.parent.parent / "srdf" / (p.stem + ".srdf")


def find_srdf(urdf: str | os.PathLike) -> Path | None:
    """The SRDF found beside ``urdf`` by the rule of this module, or None."""
    for cand in srdf_candidates(urdf):
        if cand.is_file():
            return cand
    return None
