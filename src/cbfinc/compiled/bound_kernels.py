"""Sphere bounds and candidate pairs for :class:`cbfinc.geometry.world.CollisionWorld`, fused.

Each query of the world needs, before its exact coal calls, the world centres of the robot's
bounding spheres, a lower bound on every body-obstacle (or body-body) signed distance, and the
pairs worth an exact call, in the order they are to be visited. Written with NumPy that is 15-20
small array calls, whose fixed cost (~1 µs each) dominates at this size. Here each query kind is
one ``numba`` kernel instead; the exact coal calls stay in Python.

Inputs shared by the kernels (laid out by the world once):

* ``P`` (J, 12): every joint's world pose, row ``j`` = the rotation column by column, then the
  translation (the memory layout of pinocchio's ``data.oMi``, which the world reads in place).
* ``body_f`` (B, 5): per robot body, its sphere centre in its joint's frame, its radius, and 0
  (inf for bodies exempt from the floor).
* ``body_joint`` (B,): the joint each body moves with.
* ``box_f`` (K, 15): per box, its rotation row by row, its centre in its own frame
  (``centre @ R``) and its half extents.
* ``scene_pid`` (B * n_cols,): pair id of slot ``body * n_cols + column`` (column K is the floor,
  present when ``n_cols > K``); -1 where there is no pair (its bound is inf).
* ``self_ab`` (S, 2), ``self_rsum`` (S,), ``self_pid`` (S,): the self pairs, their radius sums
  and pair ids.

Bounds. Body-box: the signed distance from the body's sphere to the box (point-to-box signed
distance of the centre, minus the radius). Body-floor: centre height minus radius. Body-body:
centre distance minus both radii. A convex body inside its sphere is never closer, nor deeper,
than the sphere, so each is a lower bound on the exact signed distance.

Upper bounds, for the candidate list. The exact signed distance is also at most the sphere
centre's (unsigned) distance to the box plus the radius (any point of the body is within the
radius of the centre), the centre height plus the radius for the floor, and the centre distance
plus both radii for a self pair. So the smallest upper bound ``T`` is at least the minimum
distance, and any pair whose lower bound exceeds ``T`` can never be visited by the search (it
stops at the first bound above the best distance found). The search kernels list the pairs with
``bound <= T`` sorted by (bound, slot), which is usually a handful, instead of sorting all of them;
the caller continues past ``T`` in the (numerically possible, practically unseen) case that
coal's best distance ends above ``T``, so the visited pairs are exactly those of a full sort.

The pure-NumPy versions (``*_numpy``) compute the same numbers with the same floating-point
operations in the same order, so both give bit-identical bounds; they are used when numba is not
installed (:data:`USE_NUMBA`), and tests compare the two.
"""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from cbfinc._numba import numba_enabled

#: True when the numba kernels are in use; False: the pure-NumPy fallbacks
#: (numba not installed, or CBFINC_KERNELS=numpy: see :mod:`cbfinc._numba`).
USE_NUMBA = numba_enabled()
if USE_NUMBA:
    pass

INF = math.inf


# ----------------------------------------------------------------------------- NumPy versions


def centres_numpy(P: np.ndarray, body_f: np.ndarray, body_joint: np.ndarray) -> np.ndarray:
    """(B, 3) world sphere centres: R_j c + t_j, summed in the order x, y, z, then t. ``P``
    may have leading axes ((..., J, 12) poses of several states: (..., B, 3) centres, each
    element computed as for one state)."""
    Pj = P[..., body_joint, :]
    return (Pj[..., 0:3] * body_f[:, 0:1] + Pj[..., 3:6] * body_f[:, 1:2]
            + Pj[..., 6:9] * body_f[:, 2:3] + Pj[..., 9:12])


def scene_bounds_numpy(C: np.ndarray, body_f: np.ndarray, box_f: np.ndarray, n_cols: int
                       ) -> tuple[np.ndarray, float]:
    """(B * n_cols,) lower bounds on the body-obstacle signed distances, and ``T``. ``C`` may
    have leading axes ((..., B, 3): (..., B * n_cols) bounds, each element computed as for one
    state; ``T`` is then the smallest over all of them)."""
    B, K = C.shape[-2], len(box_f)
    lb = np.empty((*C.shape[:-2], B, n_cols))
    r = body_f[:, 3:4]
    T = INF
    if K:
        # (B, K, 3) box-frame coordinates, all axes at once: x R[0, a] + y R[1, a] + z R[2, a]
        c = C[..., None, :]
        e = np.abs(c[..., 0:1] * box_f[:, 0:3] + c[..., 1:2] * box_f[:, 3:6]
                   + c[..., 2:3] * box_f[:, 6:9] - box_f[:, 9:12])
        e -= box_f[:, 12:15]
        p = np.maximum(e, 0.0)
        p *= p
        out = np.sqrt(p[..., 0] + p[..., 1] + p[..., 2])
        inside = np.minimum(np.maximum(np.maximum(e[..., 0], e[..., 1]), e[..., 2]), 0.0)
        lb[..., :K] = (out + inside) - r
        T = float((out + r).min())
    if n_cols > K:
        z = C[..., 2:3] + body_f[:, 4:5]
        lb[..., K:] = z - r
        T = min(T, float((z + r).min()))
    return lb.reshape(*C.shape[:-2], B * n_cols), T


def self_bounds_numpy(C: np.ndarray, self_ab: np.ndarray, self_rsum: np.ndarray
                      ) -> tuple[np.ndarray, float]:
    """(S,) lower bounds on the self-pair signed distances, and ``T`` (``C`` with leading axes:
    as :func:`scene_bounds_numpy`)."""
    d = C[..., self_ab[:, 0], :] - C[..., self_ab[:, 1], :]
    dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])
    T = float((dist + self_rsum).min()) if len(self_ab) and dist.size else INF
    return dist - self_rsum, T


def _sorted_candidates(lb: np.ndarray, T: float, pid: np.ndarray, cand_pid: np.ndarray,
                       cand_lb: np.ndarray) -> int:
    sel = np.flatnonzero((lb <= T) & (lb < INF))
    sel = sel[np.argsort(lb[sel], kind="stable")]
    n = len(sel)
    cand_pid[:n] = pid[sel]
    cand_lb[:n] = lb[sel]
    return n


def scene_candidates_numpy(P, body_f, body_joint, box_f, scene_pid, lb_out, cand_pid, cand_lb):
    """Fills ``lb_out`` with every scene bound and ``cand_pid[:n]``/``cand_lb[:n]`` with the
    pairs whose bound is <= T, sorted by (bound, slot); returns (n, T)."""
    C = centres_numpy(P, body_f, body_joint)
    lb, T = scene_bounds_numpy(C, body_f, box_f, len(scene_pid) // len(C))
    lb_out[:] = lb
    return _sorted_candidates(lb, T, scene_pid, cand_pid, cand_lb), T


def self_candidates_numpy(P, body_f, body_joint, self_ab, self_rsum, self_pid, lb_out,
                          cand_pid, cand_lb):
    """As :func:`scene_candidates_numpy`, for the self pairs."""
    C = centres_numpy(P, body_f, body_joint)
    lb, T = self_bounds_numpy(C, self_ab, self_rsum)
    lb_out[:] = lb
    return _sorted_candidates(lb, T, self_pid, cand_pid, cand_lb), T


def hit_candidates_numpy(P, body_f, body_joint, box_f, scene_pid, margin, self_ab, self_rsum,
                         self_pid, do_self, out_pid):
    """Pair ids, in slot order, of the scene pairs with bound < margin (``out_pid[:n_scene]``),
    then, if ``do_self``, of the self pairs with bound < 0 (up to ``out_pid[:n_all]``); returns
    (n_scene, n_all)."""
    C = centres_numpy(P, body_f, body_joint)
    n = 0
    if len(scene_pid):
        lb, _ = scene_bounds_numpy(C, body_f, box_f, len(scene_pid) // len(C))
        sel = scene_pid[lb < margin]
        n = len(sel)
        out_pid[:n] = sel
    n_all = n
    if do_self and len(self_pid):
        lb, _ = self_bounds_numpy(C, self_ab, self_rsum)
        sel = self_pid[lb < 0.0]
        n_all = n + len(sel)
        out_pid[n:n_all] = sel
    return n, n_all



def hit_flags_numpy(Ps: np.ndarray, body_f: np.ndarray, body_joint: np.ndarray,
                    box_f: np.ndarray, scene_pid: np.ndarray, margin: float,
                    self_ab: np.ndarray, self_rsum: np.ndarray, self_pid: np.ndarray,
                    do_self: bool) -> np.ndarray:
    """(M,) True where :func:`hit_candidates_numpy` of the joint poses ``Ps[i]`` ((M, J, 12),
    all at one scene time) would list a pair (``n_all > 0``): the states whose collision test
    must ask coal; False means no bound is small enough, the test's verdict is "free".

    The same functions as :func:`hit_candidates_numpy` on one more leading axis (the same
    floating-point operations, element by element), so every bound, and hence every flag, is
    bit-identical to the per-state function's; one pass of ~40 NumPy calls for all M states
    instead of M passes (each call's fixed cost is what a single state's test spends its time
    on).
    """
    C = centres_numpy(Ps, body_f, body_joint)  # (M, B, 3)
    hit = np.zeros(len(Ps), dtype=bool)
    if len(scene_pid):
        lb, _ = scene_bounds_numpy(C, body_f, box_f, len(scene_pid) // C.shape[1])
        hit |= (lb < margin).any(axis=1)
    if do_self and len(self_pid):
        lb, _ = self_bounds_numpy(C, self_ab, self_rsum)
        hit |= (lb < 0.0).any(axis=1)
    return hit

NUMPY = SimpleNamespace(
    scene_candidates=scene_candidates_numpy,
    self_candidates=self_candidates_numpy,
    hit_candidates=hit_candidates_numpy,
)

# ----------------------------------------------------------------------------- numba versions

if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit

    @_jit
    def centres_numba(P, body_f, body_joint):
        """(B, 3) world sphere centres (same operations as :func:`centres_numpy`)."""
        B = body_joint.shape[0]
        C = np.empty((B, 3))
        for i in range(B):
            j = body_joint[i]
            x, y, z = body_f[i, 0], body_f[i, 1], body_f[i, 2]
            for a in range(3):
                C[i, a] = P[j, a] * x + P[j, 3 + a] * y + P[j, 6 + a] * z + P[j, 9 + a]
        return C

    @_jit
    def scene_bounds_numba(C, body_f, box_f, lb):
        """Fills ``lb`` (B * n_cols,) as :func:`scene_bounds_numpy`; returns ``T``."""
        B = C.shape[0]
        K = box_f.shape[0]
        n_cols = lb.shape[0] // B
        T = INF
        for i in range(B):
            cx, cy, cz = C[i, 0], C[i, 1], C[i, 2]
            r = body_f[i, 3]
            row = i * n_cols
            for k in range(K):
                ex = abs(cx * box_f[k, 0] + cy * box_f[k, 3] + cz * box_f[k, 6] - box_f[k, 9]
                         ) - box_f[k, 12]
                ey = abs(cx * box_f[k, 1] + cy * box_f[k, 4] + cz * box_f[k, 7] - box_f[k, 10]
                         ) - box_f[k, 13]
                ez = abs(cx * box_f[k, 2] + cy * box_f[k, 5] + cz * box_f[k, 8] - box_f[k, 11]
                         ) - box_f[k, 14]
                px, py, pz = max(ex, 0.0), max(ey, 0.0), max(ez, 0.0)
                out = math.sqrt(px * px + py * py + pz * pz)
                inside = min(max(max(ex, ey), ez), 0.0)
                lb[row + k] = (out + inside) - r
                ub = out + r
                if ub < T:
                    T = ub
            if n_cols > K:
                z = cz + body_f[i, 4]
                lb[row + K] = z - r
                ub = z + r
                if ub < T:
                    T = ub
        return T

    @_jit
    def self_bounds_numba(C, self_ab, self_rsum, lb):
        """Fills ``lb`` (S,) as :func:`self_bounds_numpy`; returns ``T``."""
        T = INF
        for m in range(self_ab.shape[0]):
            a, b = self_ab[m, 0], self_ab[m, 1]
            dx = C[a, 0] - C[b, 0]
            dy = C[a, 1] - C[b, 1]
            dz = C[a, 2] - C[b, 2]
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            lb[m] = dist - self_rsum[m]
            ub = dist + self_rsum[m]
            if ub < T:
                T = ub
        return T

    @_jit
    def _sorted_candidates_numba(lb, T, pid, cand_pid, cand_lb):
        # insertion sort by (bound, slot): slots arrive in increasing order and an element only
        # moves past strictly larger bounds, so ties keep slot order (a stable sort)
        n = 0
        for s in range(lb.shape[0]):
            v = lb[s]
            if v <= T and v < INF:
                p = n
                while p > 0 and cand_lb[p - 1] > v:
                    cand_lb[p] = cand_lb[p - 1]
                    cand_pid[p] = cand_pid[p - 1]
                    p -= 1
                cand_lb[p] = v
                cand_pid[p] = pid[s]
                n += 1
        return n

    @_jit
    def scene_candidates_numba(P, body_f, body_joint, box_f, scene_pid, lb_out, cand_pid,
                               cand_lb):
        """As :func:`scene_candidates_numpy`."""
        C = centres_numba(P, body_f, body_joint)
        T = scene_bounds_numba(C, body_f, box_f, lb_out)
        return _sorted_candidates_numba(lb_out, T, scene_pid, cand_pid, cand_lb), T

    @_jit
    def self_candidates_numba(P, body_f, body_joint, self_ab, self_rsum, self_pid, lb_out,
                              cand_pid, cand_lb):
        """As :func:`self_candidates_numpy`."""
        C = centres_numba(P, body_f, body_joint)
        T = self_bounds_numba(C, self_ab, self_rsum, lb_out)
        return _sorted_candidates_numba(lb_out, T, self_pid, cand_pid, cand_lb), T

    @_jit
    def hit_candidates_numba(P, body_f, body_joint, box_f, scene_pid, margin, self_ab,
                             self_rsum, self_pid, do_self, out_pid):
        """As :func:`hit_candidates_numpy`."""
        C = centres_numba(P, body_f, body_joint)
        n = 0
        if scene_pid.shape[0]:
            lb = np.empty(scene_pid.shape[0])
            scene_bounds_numba(C, body_f, box_f, lb)
            for s in range(lb.shape[0]):
                if lb[s] < margin:
                    out_pid[n] = scene_pid[s]
                    n += 1
        n_all = n
        if do_self and self_pid.shape[0]:
            lb = np.empty(self_pid.shape[0])
            self_bounds_numba(C, self_ab, self_rsum, lb)
            for s in range(lb.shape[0]):
                if lb[s] < 0.0:
                    out_pid[n_all] = self_pid[s]
                    n_all += 1
        return n, n_all

    NUMBA: SimpleNamespace | None = SimpleNamespace(
        scene_candidates=scene_candidates_numba,
        self_candidates=self_candidates_numba,
        hit_candidates=hit_candidates_numba,
    )
else:  # pragma: no cover
    NUMBA = None

#: The kernels a new :class:`~cbfinc.geometry.world.CollisionWorld` uses.
KERNELS = NUMBA if USE_NUMBA else NUMPY


_WARM = {"done": False}


def warm_up_once(world: Any) -> None:
    """Compile (or load from numba's disk cache) every kernel in the first world of a process,
    so that the first query of a timed run does not pay the 0.3-4 s of JIT work."""
    if _WARM["done"]:
        return
    _WARM["done"] = True
    # on a copy: the user's world keeps a call history that does not depend on being first
    scratch = copy.deepcopy(world)
    q = np.clip(np.zeros(world.robot.n_dof), world.robot.lower, world.robot.upper)
    scratch.min_distance(q)
    scratch.in_collision(q)
