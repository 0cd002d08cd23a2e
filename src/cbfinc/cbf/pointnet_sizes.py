"""The point-cloud PointNet's default layer widths, without torch.

Below both the network (:mod:`cbfinc.cbf.pointnet`, torch) and the inputs that build it
(:mod:`cbfinc.cbf.inputs`, torch-free on import), so that neither imports the other for them;
the imitation and RL point-cloud networks share the same widths.
"""

from __future__ import annotations

#: The PointNet's default widths, chosen by speed on the 2-core machine (docs/performance.md,
#: "oCBF network"): the per-point MLP runs on every one of the L·K points and dominates both
#: inference and training, so it is kept narrow; the later MLPs run L times or once.
DEFAULT_CLOUD_SIZES: dict[str, tuple[int, ...]] = {
    "point_hidden": (32, 32, 64),
    "link_hidden": (64, 32),
    "combine_hidden": (128, 32),
    "head_hidden": (48, 48, 48),
}
