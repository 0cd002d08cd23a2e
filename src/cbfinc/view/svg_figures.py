"""The pictures of a plan as SVG, drawn directly: no matplotlib (whose import and two PNGs
took ~0.5 s of every ``cbfinc plan``, more than the plan itself).

* :func:`path_svg` - the arm among the boxes: the boxes (translucent, numbered), the arm's
  skeleton at a few poses along the path (start green, goal red, the poses between from green
  to red), the tool-tip trace (dashed blue), the axes' box with its ticks in metres; an
  orthographic view from matplotlib's default 3-D camera (elevation 30°, azimuth −60°) with
  one scale on all three axes, so lengths and angles are true in every direction it shows.
* :func:`clearance_svg` - minimum signed distance against time, one curve per path, the
  contact line (0 m) and the safety margin (dashed red), ticks, grid and legend.

Both return the document as a string (write it with :func:`cbfinc.files.write_text`, atomic);
:func:`panels_svg` puts several path panels side by side (``cbfinc demo``). Coordinates in the
documents are pixels (1 px = 1/100 in); numbers are written with 2 decimals.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["clearance_svg", "panels_svg", "path_panel", "path_svg", "skeleton"]

#: matplotlib's "tab10" colours, for the curves of :func:`clearance_svg`.
TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
         "#7f7f7f", "#bcbd22", "#17becf")
START_COLOR, GOAL_COLOR, TIP_COLOR = "#2ca02c", "#d62728", "#1f77b4"
#: Anchors of the colour ramp of the poses between start and goal (matplotlib's RdYlGn_r).
_RAMP = ((0.0, (26, 152, 80)), (0.5, (255, 255, 191)), (1.0, (215, 48, 39)))
#: The six faces of a box, as indices into Box.corners() (ordered by sign pattern x, y, z).
FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
#: The camera of the path pictures [deg] (matplotlib's default 3-D view).
ELEVATION, AZIMUTH = 30.0, -60.0


def skeleton(robot, q: np.ndarray) -> np.ndarray:
    """(J + 1, 3) world positions [m] of the joint origins at (n,) ``q``, plus the last body's
    farthest point (the tool tip)."""
    H = robot.joint_poses(q)
    pts = [H[j][:3, 3] for j in range(H.shape[0])]
    last = robot.bodies[-1]
    tip_local = last.points[np.argmax(np.linalg.norm(last.points, axis=1))]
    pts.append(H[last.joint][:3, :3] @ tip_local + H[last.joint][:3, 3])
    return np.array(pts)


def ramp_color(frac: float) -> str:
    """The colour at ``frac`` in [0, 1] of the green-yellow-red ramp, as ``#rrggbb``."""
    frac = min(1.0, max(0.0, frac))
    for (f0, c0), (f1, c1) in zip(_RAMP, _RAMP[1:], strict=False):
        if frac <= f1:
            w = (frac - f0) / (f1 - f0)
            return "#" + "".join(f"{round(a + w * (b - a)):02x}" for a, b in zip(c0, c1,
                                                                                 strict=True))
    raise AssertionError("unreachable")  # pragma: no cover


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` round tick values (steps of 1, 2 or 5 × 10^k) covering [lo, hi]."""
    if not hi > lo:
        hi = lo + 1.0
    raw = (hi - lo) / max(1, n)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step - 1e-9)
    ticks = [k * step for k in range(first, math.floor(hi / step + 1e-9) + 1)]
    return [0.0 if abs(t) < step * 1e-9 else t for t in ticks]


def _label(value: float, ticks: Sequence[float]) -> str:
    """A tick value with as many decimals as the tick step needs."""
    step = abs(ticks[1] - ticks[0]) if len(ticks) > 1 else 1.0
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    return f"{value:.{decimals}f}"


def _text(x: float, y: float, s: str, *, size: float = 9, anchor: str = "middle",
          color: str = "#000", extra: str = "") -> str:
    return (f'<text x="{x:.2f}" y="{y:.2f}" font-size="{size}" text-anchor="{anchor}" '
            f'fill="{color}"{extra}>{html.escape(s)}</text>')


def _points(xy: np.ndarray) -> str:
    return " ".join(f"{x:.2f},{y:.2f}" for x, y in xy)


def _document(width: float, height: float, body: list[str], title: str) -> str:
    """A standalone SVG document of ``body`` elements on a white background."""
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" height="{height:.0f}" '
        f'viewBox="0 0 {width:.0f} {height:.0f}" font-family="DejaVu Sans, Arial, sans-serif">',
        f"<title>{html.escape(title)}</title>",
        f'<rect width="{width:.0f}" height="{height:.0f}" fill="#fff"/>',
        *body, "</svg>", ""])


class _Camera:
    """Orthographic projection of world points [m] into a panel [px], y down."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, x0: float, y0: float, w: float,
                 h: float) -> None:
        e, a = math.radians(ELEVATION), math.radians(AZIMUTH)
        self.right = np.array([-math.sin(a), math.cos(a), 0.0])
        self.up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a),
                            math.cos(e)])
        self.toward = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a),
                                math.sin(e)])  # toward the eye: larger is nearer
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        sx, sy = corners @ self.right, corners @ self.up
        # one scale for every axis (true lengths), the limits' box centred in the panel
        self.scale = min(w / (sx.max() - sx.min()), h / (sy.max() - sy.min()))
        self.cx = x0 + w / 2 - self.scale * (sx.max() + sx.min()) / 2
        self.cy = y0 + h / 2 + self.scale * (sy.max() + sy.min()) / 2

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) world points → (..., 2) panel pixels."""
        p = np.asarray(p, dtype=float)
        return np.stack([self.cx + self.scale * (p @ self.right),
                         self.cy - self.scale * (p @ self.up)], axis=-1)

    def depth(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, dtype=float) @ self.toward


def _axes_box(cam: _Camera, lo: np.ndarray, hi: np.ndarray) -> list[str]:
    """The limits' box (its three back panes) with ticks and axis labels."""
    out = []
    corner = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
    pts = lo + corner * (hi - lo)
    # the back panes: on each axis, the face whose outward normal points away from the eye
    for axis in range(3):
        side = 0 if cam.toward[axis] > 0 else 1
        idx = [i for i in range(8) if corner[i, axis] == side]
        a, b = [k for k in range(3) if k != axis]
        idx.sort(key=lambda i: math.atan2(corner[i, b] - 0.5, corner[i, a] - 0.5))
        out.append(f'<polygon points="{_points(cam(pts[idx]))}" fill="#f2f2f2" '
                   'stroke="#bbb" stroke-width="0.6"/>')
    # ticks along one outer edge per axis: x and y on the bottom edge lowest on the screen,
    # z on the leftmost vertical edge (where matplotlib puts them for this camera)
    names = ("x [m]", "y [m]", "z [m]")
    centre = cam((lo + hi) / 2)
    for axis in range(3):
        a_, b_ = [k for k in range(3) if k != axis]
        edges = []
        for va in (lo[a_], hi[a_]):
            for vb in (lo[b_], hi[b_]):
                p = np.empty(3)
                p[axis], p[a_], p[b_] = (lo[axis] + hi[axis]) / 2, va, vb
                edges.append(p)
        if axis < 2:
            edges = [p for p in edges if p[2] == lo[2]]
            fixed = max(edges, key=lambda p: cam(p)[1])
        else:
            fixed = min(edges, key=lambda p: cam(p)[0])
        ticks = nice_ticks(lo[axis], hi[axis], 4)
        direction = cam(fixed + np.eye(3)[axis]) - cam(fixed)  # screen direction of the axis
        normal = np.array([direction[1], -direction[0]])
        normal /= np.linalg.norm(normal) or 1.0
        if np.dot(normal, cam(fixed) - centre) < 0:
            normal = -normal  # outward, away from the box
        for t in ticks:
            p = fixed.copy()
            p[axis] = t
            tick_at = cam(p)
            tick_end = tick_at + 4 * normal
            out.append(f'<line x1="{tick_at[0]:.2f}" y1="{tick_at[1]:.2f}" x2="{tick_end[0]:.2f}" '
                       f'y2="{tick_end[1]:.2f}" stroke="#555" stroke-width="0.6"/>')
            c = tick_at + 14 * normal
            out.append(_text(c[0], c[1] + 3, _label(t, ticks), size=7, color="#333"))
        mid = fixed.copy()
        mid[axis] = (lo[axis] + hi[axis]) / 2
        m = cam(mid) + 30 * normal
        out.append(_text(m[0], m[1] + 3, names[axis], size=8))
    return out


def path_panel(robot, scene, states: np.ndarray, *, x0: float, y0: float, w: float, h: float,
               title: str = "", n_ghosts: int = 6) -> list[str]:
    """The SVG elements of one path picture in the panel (x0, y0, w, h) [px]: the boxes of
    ``scene``, the arm at ``n_ghosts`` poses along (T, n) ``states`` [rad] (at least the first
    and the last), the tool-tip trace, the axes' box, a legend and ``title``."""
    states = np.atleast_2d(np.asarray(states, dtype=float))
    lim = 0.9 if robot.n_dof > 4 else 0.8  # the workspace shown [m] (as the PNGs had it)
    lo, hi = np.array([-lim, -lim, 0.0]), np.array([lim, lim, 1.2])
    top = 22.0 if title else 6.0
    cam = _Camera(lo, hi, x0 + 56, y0 + top, w - 80, h - top - 36)  # room for the labels
    out = ['<g class="path-panel">'] + _axes_box(cam, lo, hi)
    # boxes: every face, farthest first (painter's order), translucent like the PNGs
    faces = []
    for k, box in enumerate(scene.boxes):
        c = np.asarray(box.corners(), dtype=float)
        for f in FACES:
            quad = c[list(f)]
            faces.append((float(cam.depth(quad.mean(axis=0))), k, quad))
    faces.sort(key=lambda item: item[0])
    for _, k, quad in faces:
        out.append(f'<polygon class="box" data-box="{k}" points="{_points(cam(quad))}" '
                   'fill="#7f7f7f" fill-opacity="0.25" stroke="#000" stroke-width="0.3" '
                   'stroke-opacity="0.8"/>')
    for k, box in enumerate(scene.boxes):
        p = cam(np.asarray(box.center, dtype=float))
        out.append(_text(p[0], p[1], str(k), size=7, color="#696969"))
    # the arm at poses spread evenly along the path
    # (sorted distinct indices; np.unique would import numpy.ma, ~20 ms of the command's exit)
    spread = np.linspace(0, len(states) - 1, max(2, n_ghosts)).round().astype(int)
    idx = sorted(set(spread.tolist()))
    for rank, i in enumerate(idx):
        last = rank == len(idx) - 1
        color = (START_COLOR if rank == 0 else GOAL_COLOR if last
                 else ramp_color(rank / max(1, len(idx) - 1)))
        opacity = 0.9 if rank == 0 or last else 0.5
        sk = cam(skeleton(robot, states[i]))
        out.append(f'<polyline class="pose" points="{_points(sk)}" fill="none" '
                   f'stroke="{color}" stroke-width="2" stroke-opacity="{opacity}" '
                   'stroke-linejoin="round"/>')
        out.extend(f'<circle cx="{x:.2f}" cy="{y:.2f}" r="1.6" fill="{color}" '
                   f'fill-opacity="{opacity}"/>' for x, y in sk)
    tips = cam(np.array([skeleton(robot, q)[-1] for q in states]))
    out.append(f'<polyline class="tool-tip" points="{_points(tips)}" fill="none" '
               f'stroke="{TIP_COLOR}" stroke-width="1" stroke-dasharray="4,2"/>')
    out += _legend(x0 + 8, y0 + top + 4, [("tool tip", TIP_COLOR, "4,2"),
                                          ("start", START_COLOR, None),
                                          ("goal", GOAL_COLOR, None)])
    if title:
        out.append(_text(x0 + w / 2, y0 + 14, title, size=9))
    return out + ["</g>"]


def _legend(x: float, y: float, entries: Sequence[tuple[str, str, str | None]]) -> list[str]:
    """A framed legend at (x, y) [px]: (label, colour, dash pattern or None) per line."""
    width = 34 + 5.6 * max(len(e[0]) for e in entries)
    out = [f'<rect x="{x:.2f}" y="{y:.2f}" width="{width:.2f}" height="{6 + 13 * len(entries)}"'
           ' fill="#fff" fill-opacity="0.8" stroke="#ccc" stroke-width="0.6" rx="2"/>']
    for i, (label, color, dash) in enumerate(entries):
        yy = y + 11 + 13 * i
        style = f' stroke-dasharray="{dash}"' if dash else ""
        out.append(f'<line x1="{x + 5:.2f}" y1="{yy - 3:.2f}" x2="{x + 25:.2f}" '
                   f'y2="{yy - 3:.2f}" stroke="{color}" stroke-width="1.5"{style}/>')
        out.append(_text(x + 29, yy, label, size=7.5, anchor="start"))
    return out


def path_svg(robot, scene, states: np.ndarray, *, title: str = "", n_ghosts: int = 6) -> str:
    """The path picture (:func:`path_panel`) as a 640 × 560 px SVG document."""
    return _document(640, 560, path_panel(robot, scene, states, x0=0, y0=0, w=640, h=560,
                                          title=title, n_ghosts=n_ghosts), title or "path")


def panels_svg(panels: Sequence[dict], *, title: str = "") -> str:
    """Path panels side by side, 600 × 550 px each: one :func:`path_panel` per dict of its
    keywords (``robot``, ``scene``, ``states``, ``title``, ``n_ghosts``)."""
    body = []
    for k, kw in enumerate(panels):
        body += path_panel(x0=600 * k, y0=0, w=600, h=550, **kw)
    return _document(600 * len(panels), 550, body, title or "paths")


def clearance_svg(times: np.ndarray | Mapping[str, np.ndarray],
                  clearances: Mapping[str, np.ndarray], *, safe_margin: float = 0.02,
                  title: str = "") -> str:
    """Minimum signed distance along paths (the paper's Fig. 7 right) as a 600 × 300 px SVG:
    one curve per entry of ``clearances`` (label → (T,) distances [m]) against (T,) ``times``
    [s] (or a mapping of times keyed the same way), the 0 m line and the ``safe_margin`` [m]
    line (dashed red)."""
    width, height = 600.0, 300.0
    left, right, top, bottom = 62.0, 14.0, 24.0 if title else 10.0, 40.0
    pw, ph = width - left - right, height - top - bottom
    series = []
    for label, d in clearances.items():
        t = np.asarray(times[label] if isinstance(times, Mapping) else times, dtype=float)
        series.append((label, t, np.asarray(d, dtype=float)))
    t_all = np.concatenate([s[1] for s in series]) if series else np.zeros(1)
    d_all = np.concatenate([s[2] for s in series] + [np.array([0.0, safe_margin])])
    t_lo, t_hi = float(t_all.min()), float(t_all.max())
    if not t_hi > t_lo:
        t_hi = t_lo + 1.0
    d_lo, d_hi = float(d_all.min()), float(d_all.max())
    pad = 0.05 * (d_hi - d_lo or 1.0)
    d_lo, d_hi = d_lo - pad, d_hi + pad
    tx, ty = nice_ticks(t_lo, t_hi, 6), nice_ticks(d_lo, d_hi, 6)

    def px_t(t):
        return left + (np.asarray(t) - t_lo) / (t_hi - t_lo) * pw

    def px_d(d):
        return top + (d_hi - np.asarray(d)) / (d_hi - d_lo) * ph

    out = [f'<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" '
           'stroke="#000" stroke-width="0.8"/>']
    for t_tick in tx:
        x = float(px_t(t_tick))
        out.append(f'<line x1="{x:.2f}" y1="{top}" x2="{x:.2f}" y2="{top + ph}" '
                   'stroke="#b0b0b0" stroke-opacity="0.3" stroke-width="0.8"/>')
        out.append(_text(x, top + ph + 14, _label(t_tick, tx), size=8))
    for d_tick in ty:
        y = float(px_d(d_tick))
        out.append(f'<line x1="{left}" y1="{y:.2f}" x2="{left + pw}" y2="{y:.2f}" '
                   'stroke="#b0b0b0" stroke-opacity="0.3" stroke-width="0.8"/>')
        out.append(_text(left - 5, y + 3, _label(d_tick, ty), size=8, anchor="end"))
    out.append(_text(left + pw / 2, height - 8, "time [s]", size=9))
    out.append(_text(14, top + ph / 2, "min signed distance [m]", size=9,
                     extra=f' transform="rotate(-90 14 {top + ph / 2:.2f})"'))
    out.append(f'<line class="contact" x1="{left}" y1="{float(px_d(0.0)):.2f}" x2="{left + pw}" '
               f'y2="{float(px_d(0.0)):.2f}" stroke="#000" stroke-width="0.8"/>')
    out.append(f'<line class="margin" x1="{left}" y1="{float(px_d(safe_margin)):.2f}" '
               f'x2="{left + pw}" y2="{float(px_d(safe_margin)):.2f}" stroke="{TAB10[3]}" '
               'stroke-width="0.8" stroke-dasharray="4,2"/>')
    legend: list[tuple[str, str, str | None]] = []
    for k, (label, t, d) in enumerate(series):
        color = TAB10[k % len(TAB10)]
        xy = np.stack([px_t(t), px_d(d)], axis=1)
        out.append(f'<polyline class="clearance" data-label="{html.escape(label)}" '
                   f'points="{_points(xy)}" fill="none" stroke="{color}" '
                   'stroke-width="1.5" stroke-linejoin="round"/>')
        legend.append((label, color, None))
    legend.append((f"{safe_margin:g} m margin", TAB10[3], "4,2"))
    legend_width = 34 + 5.6 * max(len(e[0]) for e in legend)
    out += _legend(left + pw - legend_width - 6, top + 6, legend)
    if title:
        out.append(_text(left + pw / 2, 15, title, size=9))
    return _document(width, height, out, title or "clearance")
