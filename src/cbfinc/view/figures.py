"""Pictures of plans with matplotlib (the paper-style figures of the experiments): the arm's
path among the boxes, and the clearance along the path. ``cbfinc plan`` and ``cbfinc demo``
draw theirs as SVG without matplotlib (:mod:`cbfinc.view.svg_figures`).

matplotlib only, with the non-interactive Agg backend (no screen needed). Figures are written
by :func:`cbfinc.files.save_figure`: atomically (temporary file, then rename), so a failed run
never leaves a half-written PNG, and never over a device, FIFO or folder.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from cbfinc.files import save_figure  # noqa: E402
from cbfinc.robots.robot import Robot  # noqa: E402
from cbfinc.view.svg_figures import FACES, skeleton  # noqa: E402  (shared with the SVGs)

#: ``save_figure`` (atomic PNG write that refuses special targets, then close) lives in
#: :mod:`cbfinc.files`; the plotting callers import it from here with the plots.
__all__ = ["plot_clearance", "plot_path", "save_figure"]

def plot_path(robot: Robot, scene, states: np.ndarray, *, title: str = "",
              n_ghosts: int = 6, ax=None) -> plt.Figure:
    """3-D picture of the obstacles, the arm at ``n_ghosts`` poses along (T, n) ``states``, and the
    tool-tip trace. Start pose in green, goal pose in red."""
    fig = None
    if ax is None:
        fig = plt.figure(figsize=(6.4, 5.6))
        ax = fig.add_subplot(projection="3d")
    for k, box in enumerate(scene.boxes):
        c = box.corners()
        faces = [[c[i] for i in f] for f in FACES]
        ax.add_collection3d(Poly3DCollection(faces, facecolor="tab:gray", edgecolor="k",
                                             linewidths=0.3, alpha=0.25))
        ax.text(*box.center, str(k), fontsize=7, color="dimgray")
    for k, shape in enumerate(scene.shapes, start=len(scene.boxes)):
        v, f = shape.local_mesh(24)
        w = shape.center + v @ shape.rotation.T
        ax.add_collection3d(Poly3DCollection(w[f], facecolor="tab:gray", edgecolor="none",
                                             alpha=0.25))
        ax.text(*shape.center, str(k), fontsize=7, color="dimgray")
    idx = np.unique(np.linspace(0, len(states) - 1, max(2, n_ghosts)).round().astype(int))
    for rank, i in enumerate(idx):
        sk = skeleton(robot, states[i])
        frac = rank / max(1, len(idx) - 1)
        color = plt.cm.RdYlGn_r(frac) if 0 < rank < len(idx) - 1 else (
            "tab:green" if rank == 0 else "tab:red")
        ax.plot(sk[:, 0], sk[:, 1], sk[:, 2], "-o", color=color, lw=2.0, ms=2.5,
                alpha=0.9 if rank in (0, len(idx) - 1) else 0.5)
    tips = np.array([skeleton(robot, q)[-1] for q in states])
    ax.plot(tips[:, 0], tips[:, 1], tips[:, 2], "--", color="tab:blue", lw=1.0,
            label="tool tip")
    lim = 0.9 if robot.n_dof > 4 else 0.8
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_zlim(0, 1.2)
    ax.set_box_aspect((2 * lim, 2 * lim, 1.2))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    return fig if fig is not None else ax.figure


def plot_clearance(times: np.ndarray | dict[str, np.ndarray],
                   clearances: dict[str, np.ndarray], *,
                   safe_margin: float = 0.02, title: str = "") -> plt.Figure:
    """Minimum signed distance along paths (the paper's Fig. 7 right): one curve per entry of
    ``clearances`` (label → (T,) distances [m]) against (T,) ``times`` [s] (or a dict of times
    keyed the same way)."""
    fig, ax = plt.subplots(figsize=(6.0, 3.0))
    for label, d in clearances.items():
        t = times[label] if isinstance(times, dict) else times
        ax.plot(t, d, lw=1.5, label=label)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhline(safe_margin, color="tab:red", lw=0.8, ls="--", label=f"{safe_margin} m margin")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("min signed distance [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig
