"""The compiled fast path's interface: what each part hands the compiled kernels.

A part that can run compiled (the world, the motion validator, the observation, the barrier,
the nominal LQR, the CBF-QP filter, the roll-out buffers) says so through a public
``compiled_spec()`` method. It returns a small typed spec of the arrays and constants the
kernels need, or a :class:`NotCompiled` that names the part and says why it has no compiled
form (numba off, a setting the kernels do not model, a subclass that overrides what the
kernels replace, ...). Consumers (the CBF-QP filter's fused step, the fused roll-out of
:mod:`cbfinc.compiled.fused_rollout`) compose only these specs: no private attribute of a part
is read, and no exact type test picks the path, so a new part joins the fast path by
implementing ``compiled_spec()``, and a part that misses it is told why
(``ControllerSteer.fallback_reason``).

This module is the lowest layer of the fast path: it imports NumPy only, so that every layer
(geometry, control, cbf, planning) can build and read specs without importing another.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

#: The obstacle index of the floor, in the kernels' results and in
#: :class:`~cbfinc.geometry.clearance.Clearance` (boxes are 0, 1, ...).
FLOOR = -1


@dataclass(frozen=True)
class NotCompiled:
    """Why a part (or a composition of parts) has no compiled form.

    Attributes:
        part: the part at fault, as a role: ``"kernels"``, ``"world"``, ``"validator"``,
            ``"observation"``, ``"barrier"``, ``"nominal"``, ``"filter"``, ``"controller"``.
        reason: one line, naming the class and the setting that keeps it off the kernels.
    """

    part: str
    reason: str

    def __str__(self) -> str:
        return f"{self.part}: {self.reason}"


def spec_of(obj: Any, part: str) -> Any:
    """``obj.compiled_spec()``, or a :class:`NotCompiled` for ``part`` when ``obj`` has no such
    method (any class that does not declare a compiled form)."""
    method = getattr(obj, "compiled_spec", None)
    if not callable(method):
        return NotCompiled(part, f"{type(obj).__name__} has no compiled form "
                                 "(no compiled_spec method)")
    return method()


def overridden(obj: Any, base: type) -> list[str]:
    """The methods and properties of ``base`` (dunders and ``compiled_spec`` apart) that
    ``type(obj)`` redefines.

    A part's spec describes what ``base``'s own methods compute; a subclass that redefines one
    of them computes something else, so its inherited ``compiled_spec`` must not stand for it
    (it declares its own compiled form, or none)."""
    cls = type(obj)
    if cls is base:
        return []
    names = []
    for name, value in vars(base).items():
        if name.startswith("__") or name == "compiled_spec" or not (callable(value) or isinstance(
                value, (property, staticmethod, classmethod))):
            continue
        # the first class of the MRO that defines the name: base itself, or a redefinition
        owner = next(k for k in cls.__mro__ if name in vars(k))
        if owner is not base:
            names.append(name)
    return names


def not_overridden(obj: Any, base: type, part: str) -> NotCompiled | None:
    """A :class:`NotCompiled` for ``part`` when ``type(obj)`` redefines a method of ``base``
    (see :func:`overridden`), else None."""
    names = overridden(obj, base)
    if not names:
        return None
    return NotCompiled(part, f"{type(obj).__name__} redefines {', '.join(names)} of "
                             f"{base.__name__}, which the kernels replace")


# ----------------------------------------------------------------------------- geometry
class WorldSpec(NamedTuple):
    """A :class:`~cbfinc.geometry.world.CollisionWorld`'s compiled form.

    Attributes:
        constants: the :class:`~cbfinc.compiled.state_kernels.WorldConstants` (12 arrays, in
            the order the kernels take them: pass as ``*constants``).
        scene: whether any (body, obstacle) pair is checked (boxes or a floor).
        self_pairs: whether any pair of robot bodies is checked.
    """

    constants: tuple
    scene: bool
    self_pairs: bool


class ValidatorSpec(NamedTuple):
    """A :class:`~cbfinc.geometry.motion.MotionValidator`'s compiled form.

    Attributes:
        certified: the certified method (else the discrete one).
        resolution: the discrete check's step [rad].
        v_max: the fastest box's speed [m/s] (0 without boxes).
        margin: the scene margin [m].
        contact_tolerance: the certified check's contact tolerance [m].
        reach: (n,) float64 the robot's reach bound per joint [m/rad].
        world: the world's :class:`WorldSpec`.
    """

    certified: bool
    resolution: float
    v_max: float
    margin: float
    contact_tolerance: float
    reach: np.ndarray
    world: WorldSpec


class SceneClearanceSpec(NamedTuple):
    """An observation whose ``observe(q, t)`` is ``world.clearance(q, t)``: the closest
    robot-scene pair with ∂d/∂q (the state CBF's input), searched by the compiled scene search
    of ``world``.

    Attributes:
        world: the :class:`~cbfinc.geometry.world.CollisionWorld` observed (a consumer that
            runs the search itself leaves it as the query would:
            :meth:`~cbfinc.geometry.world.CollisionWorld.note_scene_distance`).
    """

    world: Any


# ----------------------------------------------------------------------------- control
class StateMlpSpec(NamedTuple):
    """A ReLU MLP h(q, d) (the state CBF) packed for the fused CBF-QP kernel.

    Attributes:
        weights: (L, W, W) every hidden layer's (out, in) matrix in the top-left corner of a
            zero (W, W) block, W the widest layer side (input n + 1 included).
        weights_t: the same transposed (the forward pass reads columns).
        biases: (L, W).
        dims: (L, 2) int64 (out, in) per hidden layer (the joint-limit normalisation folded
            into the first).
        w_out: (H_L,) the output layer's weights.
        b_out: its bias.
    """

    weights: np.ndarray
    weights_t: np.ndarray
    biases: np.ndarray
    dims: np.ndarray
    w_out: np.ndarray
    b_out: float

    @property
    def n_dof(self) -> int:
        """Number of joints n (the first layer takes [q, d])."""
        return int(self.dims[0, 1]) - 1

    @classmethod
    def pack(cls, layers: Any, w_out: np.ndarray, b_out: float) -> StateMlpSpec:
        """The blocks of a ReLU MLP's hidden ``layers``, a sequence of ((out, in) matrix,
        (out,) bias) pairs, with the output layer's (H_L,) ``w_out`` and ``b_out``.

        Per-layer blocks rather than one flat vector: the kernel's loops then index
        ``[layer, c, r]``, which LLVM vectorises (a flat ``base + r`` index did not: the MLP
        cost 5.2 µs instead of 1.7 µs on the Panda's 3×48 network)."""
        width = max(max(w.shape) for w, _ in layers)
        weights = np.zeros((len(layers), width, width))
        weights_t = np.zeros((len(layers), width, width))
        biases = np.zeros((len(layers), width))
        for layer, (w, b) in enumerate(layers):
            rows, cols = w.shape
            weights[layer, :rows, :cols] = w
            weights_t[layer, :cols, :rows] = w.T
            biases[layer, :rows] = b
        dims = np.array([w.shape for w, _ in layers], dtype=np.int64)
        return cls(weights, weights_t, biases, dims, np.ascontiguousarray(w_out), float(b_out))


class LqrSpec(NamedTuple):
    """The per-joint clipped LQR u = clip(K (q_goal − q), −u_max, u_max).

    Attributes:
        gain: (n, n) float64 K [1/s].
        u_max: (n,) float64 the box [rad/s].
    """

    gain: np.ndarray
    u_max: np.ndarray


class CbfQpSpec(NamedTuple):
    """The CBF-QP filter of a state CBF over the clipped LQR (no L_f h: a static barrier).

    Attributes:
        barrier: the packed network.
        nominal: the LQR (its ``u_max``: the filter's box).
        alpha: α [1/s].
        penalty: the slack price.
    """

    barrier: StateMlpSpec
    nominal: LqrSpec
    alpha: float
    penalty: float


class RolloutSpec(NamedTuple):
    """A :class:`~cbfinc.control.rollout.ZohRollout`'s constant arrays for the hold kernel.

    Attributes:
        offsets: (substeps, 1) i·sim_dt [s].
        lower, upper: (n,) joint limits [rad].
        limit_mode: 0 none, 1 clip, 2 stop (the kernel's codes).
    """

    offsets: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    limit_mode: int


# ----------------------------------------------------------------------------- point clouds
class PointNetSpec(NamedTuple):
    """The oCBF-INF PointNet (float32) packed for :mod:`cbfinc.compiled.pointnet_kernel`.

    Each MLP stack is (weights (layers, W, W) transposed (in × out) in the top-left corner of a
    zero block, the same not transposed (out × in: the backward pass), biases (layers, W), dims
    (layers, 2) int64 [out, in]); W the stack's widest layer.

    Attributes:
        geo_t: (6, H1) the per-point MLP's first layer on [p', n'], transposed.
        link_bias: (L, H1) its bias plus the one-hot link column of each link.
        point: the per-point MLP's other layers (the last one not activated: max-pooled).
        link, combine: the per-link and combine MLPs.
        head: the head on [q, feature] (q's normalisation folded in; last layer linear, one
            output).
        consts: (3,) float32 the LeakyReLU slope s, (1 − s) + s and s (its derivative).
        n_dof: n; n_links: L.
        point_exact: the per-point MLP's matrices at their own sizes for BLAS products over
            all points at once: its layers' (in × out) matrices, the first layer's on [p', n']
            first, then the same layers' (out × in) ones (the backward pass).
    """

    geo_t: np.ndarray
    link_bias: np.ndarray
    point: tuple
    link: tuple
    combine: tuple
    head: tuple
    consts: np.ndarray
    n_dof: int
    n_links: int
    point_exact: tuple = ()

    @property
    def arrays(self) -> tuple:
        """The kernel's weight arguments, in its order."""
        return (self.geo_t, self.link_bias, *self.point, *self.link, *self.combine, *self.head,
                self.consts, self.point_exact)

    @property
    def width(self) -> int:
        """The per-point stack's widest layer (the first one's included)."""
        return int(self.point[0].shape[1])

    @property
    def max_width(self) -> int:
        """The widest layer of all stacks."""
        return max(int(s[0].shape[1]) for s in (self.point, self.link, self.combine, self.head))

    @property
    def depth(self) -> int:
        """Layers of the link, combine and head stacks together."""
        return sum(int(s[3].shape[0]) for s in (self.link, self.combine, self.head))


class LinkCloudSpec(NamedTuple):
    """A static cloud seen from every link with the ``"nearest"`` selection, for the compiled
    observation (:meth:`FullCloudObservation.compiled_spec
    <cbfinc.geometry.point_cloud.FullCloudObservation.compiled_spec>`).

    Attributes:
        points, normals: (N, 3) the world cloud [m] and its unit normals.
        grid: the candidate slots' :class:`~cbfinc.compiled.cloud_index.CloudGrid` (built
            once per static cloud).
        k: K points per link.
        floor: whether the floor point is appended to each link's cloud.
        sphere_c, sphere_r, sphere_start: the links' covering spheres (link frame [m], radii
            [m], link l's are ``sphere_start[l]:sphere_start[l + 1]``).
        chain_i, chain_f: the robot's chain constants (parent, q index, joint kind; axis and
            placement), as the world's kernels take them.
    """

    points: np.ndarray
    normals: np.ndarray
    grid: Any
    k: int
    floor: bool
    sphere_c: np.ndarray
    sphere_r: np.ndarray
    sphere_start: np.ndarray
    chain_i: np.ndarray
    chain_f: np.ndarray


class CloudCbfQpSpec(NamedTuple):
    """The CBF-QP filter of the point-cloud CBF over the clipped LQR (static scenes: no L_f h).

    Attributes:
        barrier: the packed PointNet.
        nominal: the LQR (its ``u_max``: the filter's box).
        alpha: α [1/s].
        penalty: the slack price.
    """

    barrier: PointNetSpec
    nominal: LqrSpec
    alpha: float
    penalty: float
