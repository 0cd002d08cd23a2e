"""Barrier slices (the paper's Fig. 5 left): a learned h over two joints beside the true zero set.

Two joints (i, j) sweep their limits on a grid while every other joint stays at the base
configuration q0 and the scene stays fixed. At every cell we evaluate

* h of each method's barrier (h < 0 safe), fed by that method's own observation model, and
* the ground truth: the scene's signed distance d [m] (floor included) and self-collision.

The truth gives each cell the training label of :mod:`cbfinc.cbf.collect`: UNSAFE (d < 0 or
self-collision), SAFE (no self-collision and d >= r_thres) and BOUNDARY (the rest); the
agreement of sign(h) with it is a small confusion table per method.

Methods are named as in :mod:`cbfinc.methods` and built only through
:func:`~cbfinc.methods.make_controller` and :func:`~cbfinc.methods.make_observation`: any RRT
method whose controller exposes a ``barrier`` with ``value_and_grad(q, obs)`` works (``scbf-rrt``,
``hcbf-rrt``, a point-cloud ``ocbf-rrt`` with the same two calls). A barrier may also be given
directly (:class:`BarrierSource`), e.g. an analytic one in tests.

Array layout: every map is (R_j, R_i): row a is joint j at ``y[a]``, column b is joint i at
``x[b]`` (what ``matplotlib.contourf(x, y, Z)`` expects).

Speed: the observation is computed cell by cell (observation models take one q); h is evaluated
a grid row at a time in one batch when the barrier allows it (a ``value_batch(Q, observations)``
method, or the sCBF-INF MLP's batch path), else cell by cell. Measured on the project's 2-core
machine, a 101 × 101 slice costs 0.2–0.3 s for the truth map and 0.2–0.3 s for sCBF (the
observation dominates); the hand-crafted barrier (every link ellipsoid against every box and the
floor, cell by cell) 3–5 s.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cbfinc._checks import count, positive
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.world import CollisionWorld
from cbfinc.robots.robot import Robot

#: r_thres [m] of the SAFE label (training data and problem generation, FACTS.md).
R_THRES = 0.05
#: Default grid points per joint.
DEFAULT_RESOLUTION = 101
#: Most grid points per joint (R² cells; 1001² cells of sCBF take about a minute).
MAX_RESOLUTION = 1001
#: The three truth labels, as stored in :attr:`BarrierSlice.labels`.
LABELS = ("safe", "boundary", "unsafe")
SAFE, BOUNDARY, UNSAFE = 0, 1, 2

#: observe(q (n,) [rad], t [s]) -> the observation the barrier consumes.
ObserveFn = Callable[[np.ndarray, float], Any]


class NoBarrierError(InvalidInputError):
    """A method's controller exposes no barrier with ``value_and_grad(q, obs)``."""


@dataclass(frozen=True)
class BarrierSource:
    """A barrier and what feeds it.

    Attributes:
        barrier: any object with ``value_and_grad(q, obs) -> (h, dh/dq)`` (h < 0 safe).
        observe: ``observe(q, t)`` returning the ``obs`` the barrier takes.
        label: how figures name it (default: the key it is given under).
    """

    barrier: Any
    observe: ObserveFn
    label: str | None = None


def method_barrier(name: str, robot: Robot, world: CollisionWorld, *,
                   settings: Any = None) -> BarrierSource:
    """The barrier of RRT method ``name`` and its observation model in ``world``.

    Built only with :func:`cbfinc.methods.make_controller` (the controller's ``barrier``) and
    :func:`cbfinc.methods.make_observation`.

    Raises:
        NoBarrierError: the method has no controller, or its controller no ``barrier`` with a
            ``value_and_grad`` method (e.g. ``rrt``: the plain LQR).
        InvalidInputError: an unknown method, a robot the method does not support, a missing
            model file.
    """
    from cbfinc.methods import get_method, make_controller, make_observation

    method = get_method(name)
    if method.build_controller is None or method.observation is None:
        raise NoBarrierError(f"method {name}: has no controller with a barrier to slice")
    controller = make_controller(name, robot, settings=settings)
    barrier = getattr(controller, "barrier", None)
    if not callable(getattr(barrier, "value_and_grad", None)):
        raise NoBarrierError(
            f"method {name}: its controller ({type(controller).__name__}) exposes no barrier "
            "with value_and_grad(q, obs), so it has no h to slice"
        )
    observation = make_observation(name, world, settings=settings)
    return BarrierSource(barrier, observation.observe, method.label)


def _batch_values(barrier: Any) -> Callable[[np.ndarray, list], np.ndarray] | None:
    """A function (N, n) Q, N observations -> (N,) h, if ``barrier`` can evaluate in batches."""
    own = getattr(barrier, "value_batch", None)
    if callable(own):
        return lambda Q, obs: np.asarray(own(Q, obs), dtype=np.float64).reshape(-1)
    from cbfinc.cbf.barrier import StateCbfBarrier

    if isinstance(barrier, StateCbfBarrier):  # h(q, d): the MLP's batch forward pass
        model = barrier.model
        return lambda Q, obs: model.value_batch(Q, np.array([o.distance for o in obs]))
    return None


def _joint_index(value: Any, robot: Robot, what: str) -> int:
    """A joint as a 0-based index into q, from an index or a joint name."""
    names = robot.joint_names
    if isinstance(value, str):
        if value in names:
            return names.index(value)
        raise InvalidInputError(f"{what}: must be a joint index 0..{robot.n_dof - 1} or one of "
                                f"{', '.join(names)}, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, int | np.integer) \
            or not 0 <= value < robot.n_dof:
        raise InvalidInputError(f"{what}: must be a joint index 0..{robot.n_dof - 1} of robot "
                                f"'{robot.name}', got {value!r}")
    return int(value)


def check_joints(joints: Sequence[Any], robot: Robot) -> tuple[int, int]:
    """Two distinct joints of ``robot`` (0-based indices or joint names) as (i, j) indices.

    Raises:
        InvalidInputError: not two, out of range, unknown name, or the same joint twice.
    """
    if isinstance(joints, str) or len(joints) != 2:
        raise InvalidInputError(f"joints: must be two joints (i, j), got {joints!r}")
    i, j = (_joint_index(v, robot, "joints") for v in joints)
    if i == j:
        raise InvalidInputError(f"joints: must be two different joints, got {i} twice")
    return i, j


@dataclass
class BarrierSlice:
    """One slice: the grid, h per barrier and the truth.

    Attributes:
        robot: robot name.
        joints: (i, j), 0-based indices into q of the horizontal and vertical axes.
        joint_names: their names.
        q0: (n,) base configuration [rad] (its entries i and j are the marked point).
        x: (R_i,) values of joint i [rad]; y: (R_j,) values of joint j [rad].
        distance: (R_j, R_i) scene signed distance d [m] (boxes and floor; < 0 penetrating).
        self_collision: (R_j, R_i) bool, two robot bodies in contact.
        h: barrier label -> (R_j, R_i) h (h < 0 safe; NaN where the barrier gave no number).
        labels: method key -> figure label.
        seconds: method key -> wall time of its observations and h over the grid [s];
            ``"truth"``: of d and the self-collision mask.
        r_thres: SAFE/BOUNDARY threshold of d [m].
        scene_name: where the scene came from (for titles and the summary).
    """

    robot: str
    joints: tuple[int, int]
    joint_names: tuple[str, str]
    q0: np.ndarray
    x: np.ndarray
    y: np.ndarray
    distance: np.ndarray
    self_collision: np.ndarray
    h: dict[str, np.ndarray]
    labels: dict[str, str]
    seconds: dict[str, float]
    r_thres: float = R_THRES
    scene_name: str = ""
    skipped: dict[str, str] = field(default_factory=dict)

    @property
    def truth(self) -> np.ndarray:
        """(R_j, R_i) int8 truth label: :data:`SAFE` 0, :data:`BOUNDARY` 1, :data:`UNSAFE` 2."""
        out = np.full(self.distance.shape, BOUNDARY, dtype=np.int8)
        out[(self.distance >= self.r_thres) & ~self.self_collision] = SAFE
        out[(self.distance < 0.0) | self.self_collision] = UNSAFE
        return out

    def agreement(self, key: str) -> dict[str, Any]:
        """How sign(h) of barrier ``key`` agrees with the truth.

        Returns a dict of: ``confusion`` {truth label: {"pred_safe": cells with h < 0,
        "pred_unsafe": cells with h >= 0}} (cells with a non-finite h in neither, counted in
        ``n_undefined``); ``unsafe_recall`` (share of UNSAFE cells with h >= 0),
        ``penetration_recall`` (share of cells with d < 0 with h >= 0: the scene alone),
        ``safe_recall`` (share of SAFE cells with h < 0), ``accuracy`` (over SAFE and UNSAFE
        cells), ``false_safe`` (share of all cells UNSAFE with h < 0: the costly error), and
        the share of each truth label in the grid. A share with no cells to count is None.
        """
        h = self.h[key]
        finite = np.isfinite(h)
        pred_unsafe = finite & (h >= 0.0)
        pred_safe = finite & (h < 0.0)
        truth = self.truth

        def share(num: np.ndarray, den: np.ndarray) -> float | None:
            n = int(np.count_nonzero(den))
            return None if n == 0 else float(np.count_nonzero(num & den)) / n

        unsafe, safe = truth == UNSAFE, truth == SAFE
        decided = unsafe | safe
        correct = (unsafe & pred_unsafe) | (safe & pred_safe)
        return {
            "confusion": {name: {"pred_safe": int(np.count_nonzero((truth == k) & pred_safe)),
                                 "pred_unsafe": int(np.count_nonzero((truth == k) & pred_unsafe))}
                          for k, name in enumerate(LABELS)},
            "unsafe_recall": share(pred_unsafe, unsafe),
            "penetration_recall": share(pred_unsafe, self.distance < 0.0),
            "safe_recall": share(pred_safe, safe),
            "accuracy": share(correct, decided),
            "false_safe": float(np.count_nonzero(unsafe & pred_safe)) / truth.size,
            "truth_shares": {name: float(np.count_nonzero(truth == k)) / truth.size
                             for k, name in enumerate(LABELS)},
            "n_cells": int(truth.size),
            "n_undefined": int(np.count_nonzero(~finite)),
        }

    def summary(self) -> dict[str, Any]:
        """JSON-ready description: grid, timings and every barrier's :meth:`agreement`."""
        return {
            "format": "cbfinc.slices", "version": 1,
            "robot": self.robot, "scene": self.scene_name,
            "joints": list(self.joints), "joint_names": list(self.joint_names),
            "q0": [float(v) for v in self.q0],
            "resolution": [len(self.x), len(self.y)],
            "ranges": [[float(self.x[0]), float(self.x[-1])],
                       [float(self.y[0]), float(self.y[-1])]],
            "r_thres": self.r_thres,
            "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
            "methods": {k: {"label": self.labels[k], **self.agreement(k)} for k in self.h},
            "skipped": dict(self.skipped),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays for an ``.npz``: ``x``, ``y``, ``q0``, ``joints``, ``distance``,
        ``self_collision``, ``truth`` and ``h_<key>`` per barrier."""
        out = {"x": self.x, "y": self.y, "q0": self.q0, "joints": np.array(self.joints),
               "distance": self.distance, "self_collision": self.self_collision,
               "truth": self.truth}
        out.update({f"h_{k}": v for k, v in self.h.items()})
        return out


def slice_configurations(q0: np.ndarray, joints: tuple[int, int], x: np.ndarray,
                         y: np.ndarray) -> np.ndarray:
    """(R_j, R_i, n) configurations: q0 with q[i] = x[b], q[j] = y[a] at [a, b]."""
    i, j = joints
    Q = np.broadcast_to(np.asarray(q0, dtype=np.float64), (len(y), len(x), len(q0))).copy()
    Q[:, :, i] = x[None, :]
    Q[:, :, j] = y[:, None]
    return Q


def _evaluate(source: BarrierSource, Q: np.ndarray, tick: Callable[[int], object]) -> np.ndarray:
    """(R_j, R_i) h of ``source`` at the (R_j, R_i, n) configurations, a row at a time."""
    batch = _batch_values(source.barrier)
    out = np.empty(Q.shape[:2])
    for a, row in enumerate(Q):
        obs = [source.observe(q, 0.0) for q in row]
        if batch is not None:
            out[a] = batch(row, obs)
        else:
            out[a] = [float(source.barrier.value_and_grad(q, o)[0]) for q, o in zip(row, obs,
                                                                                     strict=True)]
        tick(len(row))
    return np.where(np.isfinite(out), out, np.nan)


def _slice_sources(robot: Robot, world: CollisionWorld, names: Sequence[str],
                   barriers: Mapping[str, BarrierSource] | None,
                   settings: Mapping[str, Any] | None, skip_without_barrier: bool
                   ) -> tuple[dict[str, BarrierSource], dict[str, str]]:
    """The barriers :func:`compute_slice` evaluates, by key: those of the methods ``names``
    (built on ``world``), then the ``barriers`` given directly (checked to be barrier
    sources); and the methods skipped for want of a barrier, with why."""
    sources: dict[str, BarrierSource] = {}
    skipped: dict[str, str] = {}
    for name in names:
        try:
            sources[name] = method_barrier(name, robot, world,
                                           settings=(settings or {}).get(name))
        except NoBarrierError as exc:
            if not skip_without_barrier:
                raise
            skipped[name] = str(exc)
    for key, src in (barriers or {}).items():
        if not callable(getattr(src, "observe", None)) or \
                not callable(getattr(getattr(src, "barrier", None), "value_and_grad", None)):
            raise InvalidInputError(f"barriers[{key!r}]: must be a BarrierSource with a "
                                    f"barrier that has value_and_grad, got {type(src).__name__}")
        sources[key] = src
    if not sources:
        raise NoBarrierError("methods: none has a barrier to slice: "
                             + "; ".join(skipped.values()))
    return sources, skipped


def _sweep(world: CollisionWorld, Q: np.ndarray, sources: Mapping[str, BarrierSource],
           progress: bool) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray],
                                    dict[str, float]]:
    """The truth and every barrier over the (R, R, n) grid of configurations ``Q``: scene
    distance d (R, R) [m], self-collision (R, R) bool, h (R, R) per key, and the seconds each
    took (``"truth"`` for d and self-collision)."""
    from tqdm import tqdm

    bar = tqdm(total=Q.shape[0] * Q.shape[1] * (1 + len(sources)), desc="slice", unit="cell",
               disable=not progress, leave=False)
    try:
        t0 = time.perf_counter()
        dist = np.empty(Q.shape[:2])
        selfc = np.empty(Q.shape[:2], dtype=bool)
        for a, row in enumerate(Q):
            dist[a] = [world.distance(q) for q in row]
            selfc[a] = [world.in_self_collision(q) for q in row]
            bar.update(len(row))
        seconds = {"truth": time.perf_counter() - t0}
        h = {}
        for key, src in sources.items():
            bar.set_description(f"slice {key}")
            t0 = time.perf_counter()
            h[key] = _evaluate(src, Q, bar.update)
            seconds[key] = time.perf_counter() - t0
    finally:
        bar.close()
    return dist, selfc, h, seconds


def compute_slice(robot: Robot, scene: Any, q0: Any, joints: Sequence[Any], *,
                  resolution: int = DEFAULT_RESOLUTION, methods: Sequence[str] = ("scbf-rrt",),
                  barriers: Mapping[str, BarrierSource] | None = None,
                  settings: Mapping[str, Any] | None = None, r_thres: float = R_THRES,
                  skip_without_barrier: bool = True, scene_name: str = "",
                  progress: bool = False) -> BarrierSlice:
    """Sweep joints (i, j) over their limits with the rest at q0; h per method and the truth.

    Args:
        robot: the robot.
        scene: the (static) scene; boxes are placed at t = 0.
        q0: (n,) base configuration [rad].
        joints: (i, j): 0-based indices into q (or joint names); i is the horizontal axis.
        resolution: grid points per joint R (2..:data:`MAX_RESOLUTION`), evenly spaced over
            each joint's limits, ends included.
        methods: RRT method names whose barriers to slice (:func:`method_barrier`).
        barriers: further barriers by key, given directly (evaluated after ``methods``).
        settings: method name -> its settings object (default: the method's defaults).
        r_thres: SAFE threshold of d [m], > 0.
        skip_without_barrier: a method without a barrier is recorded in ``skipped`` (True)
            instead of raising :class:`NoBarrierError`.
        scene_name: where the scene came from (kept in the summary).
        progress: show a tqdm bar over cells.

    Returns:
        The :class:`BarrierSlice`. It is a deterministic function of its inputs.

    Raises:
        InvalidInputError: bad joints, resolution, q0 (wrong length, outside the limits) or
            r_thres; an unknown method; a method name given twice; no barrier at all.
    """
    i, j = check_joints(joints, robot)
    resolution = count(resolution, "resolution", minimum=2)
    if resolution > MAX_RESOLUTION:
        raise InvalidInputError(f"resolution: must be at most {MAX_RESOLUTION}, got {resolution}")
    r_thres = positive(r_thres, "r_thres")
    q0 = robot.check_configuration(q0, "q0")
    if not robot.within_limits(q0):
        raise InvalidInputError(f"q0: must lie within the joint limits of robot '{robot.name}', "
                                f"got {np.round(q0, 4).tolist()}")
    names = list(methods)
    keys = names + list(barriers or {})
    if len(set(keys)) != len(keys):
        raise InvalidInputError(f"methods: must name each barrier once, got {keys}")
    world = CollisionWorld(robot, scene)
    sources, skipped = _slice_sources(robot, world, names, barriers, settings,
                                      skip_without_barrier)

    x = np.linspace(robot.lower[i], robot.upper[i], resolution)
    y = np.linspace(robot.lower[j], robot.upper[j], resolution)
    Q = slice_configurations(q0, (i, j), x, y)
    dist, selfc, h, seconds = _sweep(world, Q, sources, progress)
    labels = {k: (s.label or k) for k, s in sources.items()}
    return BarrierSlice(robot=robot.name, joints=(i, j),
                        joint_names=(robot.joint_names[i], robot.joint_names[j]), q0=q0,
                        x=x, y=y, distance=dist, self_collision=selfc, h=h, labels=labels,
                        seconds=seconds, r_thres=r_thres, scene_name=scene_name,
                        skipped=skipped)


# ------------------------------------------------------------------------------ figure
def _fmt_share(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.2f} %"


def plot_slice(sl: BarrierSlice, *, title: str = ""):
    """One panel per barrier: filled contour of h on a shared colour scale, h = 0 (black),
    the true d = 0 and d = r_thres (green, solid and dashed), self-collision hatched, q0 a star.

    The colour scale is symmetric about 0 and spans the 98th percentile of |h| of the barrier
    with the smallest such value (values beyond it saturate), so that every panel shows its
    h = 0 neighbourhood; h = 0 is the white band.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    keys = list(sl.h)
    spans = [float(np.nanpercentile(np.abs(sl.h[k]), 98)) for k in keys
             if np.isfinite(sl.h[k]).any()]
    vlim = max(min(spans), 1e-6) if spans else 1.0
    levels = np.linspace(-vlim, vlim, 21)
    fig, axes = plt.subplots(1, len(keys), figsize=(6.0 * len(keys) + 0.8, 5.0), squeeze=False)
    X, Y = np.meshgrid(sl.x, sl.y)
    cf = None
    for ax, key in zip(axes[0], keys, strict=True):
        h = np.ma.masked_invalid(sl.h[key])
        cf = ax.contourf(X, Y, np.clip(h, -vlim, vlim), levels=levels, cmap="RdBu_r",
                         extend="neither")
        if np.nanmin(sl.h[key]) < 0 < np.nanmax(sl.h[key]):
            ax.contour(X, Y, h, levels=[0.0], colors="k", linewidths=1.6)
        d = sl.distance
        if np.nanmin(d) < 0 < np.nanmax(d):
            ax.contour(X, Y, d, levels=[0.0], colors="limegreen", linewidths=1.8)
        if np.nanmin(d) < sl.r_thres < np.nanmax(d):
            ax.contour(X, Y, d, levels=[sl.r_thres], colors="limegreen", linewidths=1.4,
                       linestyles="--")
        if sl.self_collision.any():
            ax.contourf(X, Y, sl.self_collision.astype(float), levels=[0.5, 1.5],
                        colors="none", hatches=["xxx"])
            ax.contour(X, Y, sl.self_collision.astype(float), levels=[0.5], colors="0.3",
                       linewidths=0.8)
        ax.plot(sl.q0[sl.joints[0]], sl.q0[sl.joints[1]], "*", color="gold", mec="k", ms=12)
        ag = sl.agreement(key)
        ax.set_title(f"{sl.labels[key]}\nunsafe cells with h ≥ 0: {_fmt_share(ag['unsafe_recall'])}"
                     f", safe cells with h < 0: {_fmt_share(ag['safe_recall'])}", fontsize=9)
        ax.set_xlabel(f"{sl.joint_names[0]} (q[{sl.joints[0]}]) [rad]")
        ax.set_ylabel(f"{sl.joint_names[1]} (q[{sl.joints[1]}]) [rad]")
    handles = [Line2D([], [], color="k", lw=1.6, label="h = 0 (barrier boundary)"),
               Line2D([], [], color="limegreen", lw=1.8, label="d = 0 (true contact)"),
               Line2D([], [], color="limegreen", lw=1.4, ls="--",
                      label=f"d = {sl.r_thres:g} m (r_thres)"),
               Patch(facecolor="none", edgecolor="0.3", hatch="xxx", label="self-collision"),
               Line2D([], [], marker="*", color="gold", mec="k", ls="", ms=10,
                      label="base configuration q0")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, -0.06))
    assert cf is not None  # one panel at least (keys)
    cb = fig.colorbar(cf, ax=axes[0].tolist(), shrink=0.9, pad=0.02,
                      ticks=np.linspace(-vlim, vlim, 5), format="%.2g")
    cb.set_label(f"h (< 0 safe; clipped to ±{vlim:.3g})")
    if title:
        fig.suptitle(title, fontsize=10, y=1.06)
    return fig


def write_slice(sl: BarrierSlice, out_dir: Any, stem: str, *, title: str = "") -> dict[str, Any]:
    """Write ``<stem>.png`` (the figure), ``<stem>.npz`` (:meth:`BarrierSlice.arrays`) and
    ``<stem>.json`` (:meth:`BarrierSlice.summary`) into ``out_dir`` (created).

    Each file is written atomically, and all three are rendered in memory before the first is
    written, so a failure (a bad target, a plotting error) leaves no half file.

    Returns:
        The paths by kind (``png``, ``npz``, ``json``).
    """
    import matplotlib.pyplot as plt

    from cbfinc.files import ensure_folder, write_bytes, write_json

    folder = ensure_folder(out_dir, "out")
    paths = {ext: folder / f"{stem}.{ext}" for ext in ("png", "npz", "json")}
    fig = plot_slice(sl, title=title)
    try:
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    npz = io.BytesIO()
    arrays: dict[str, Any] = sl.arrays()  # Any: numpy's stubs would bind a value to allow_pickle
    np.savez_compressed(npz, **arrays)
    summary = sl.summary()
    write_bytes(paths["npz"], npz.getvalue(), name="out")
    write_json(paths["json"], summary, name="out")
    write_bytes(paths["png"], png.getvalue(), name="out")
    return paths
