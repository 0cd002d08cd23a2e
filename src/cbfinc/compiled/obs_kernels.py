"""Kernels of the point-cloud observations: ray casting, padding, per-link transform and distance.

Each has a NumPy version and a numba one that compute the same numbers (to rounding: sums are
taken in another order); :data:`CAST`, :data:`PAD`, :data:`TRANSFORM`, :data:`LINK_DISTANCE` and
:data:`PULLBACK` are the numba ones when numba is installed. At this size (1024 rays × 8 boxes,
7 links × 1024 points) NumPy's temporaries and strided copies, not the arithmetic, dominated
(docs/performance.md, "Observations").

**Ray casting.** Rays come in groups that share an origin and a frame (a sensor): ``origins``
(S, 3) and ``rotations`` (S, 3, 3) world-from-sensor, ``starts`` (S + 1,) with group s the rays
``starts[s]:starts[s + 1]``, unit ``local_dirs`` (R, 3) in their sensor's frame. Every ray is
tested against every box with the slab method in the box's own frame (``box_rot`` (K, 3, 3)
world-from-box, ``box_center`` (K, 3), ``box_half`` (K, 3) [m]), and against the floor half-space
z <= 0 when ``floor``; the nearest surface crossing at a distance t in [0, ``max_range``] is kept
(ties: the lower box index, boxes before the floor). The numba version skips, per group, the boxes
farther than the range from the origin, and per ray the boxes whose circumscribed sphere it misses
(both exact: such a ray cannot hit the box). Conventions (docs/architecture.md, "Observations"):

* Boxes and the floor are closed solids: a ray that touches an edge or runs along a face hits it.
  On a tie between two axes' slabs the lower axis gives the normal.
* A ray that starts inside a box (the sensor penetrates it) reports where it leaves the box, with
  that face's outward normal (pointing along the ray); one that starts below the floor reports
  where it comes up through z = 0, if it does. A ray that starts on a surface hits at t = 0.

Outputs: ``t`` (R,) hit distance (inf: no hit), ``normal`` (R, 3) outward unit normal of the face
hit (0 where none), ``obstacle`` (R,) box index, :data:`~cbfinc.geometry.clearance.FLOOR` (-1) for
the floor, :data:`NO_OBSTACLE` (-2) for no hit, and the world ray directions (R, 3).

**Padding** (``pad``): one slot per ray, in ray order: a hit's point and normal (``valid``);
a missed ray's slot copies the (k mod H)-th of the H hits (in ray order) for the k-th miss; with
no hit at all, each slot is its ray's end point at ``max_range`` with normal −d (obstacle -2).

**Transform.** ``points``, ``normals`` (N, 3); ``idx`` (L, K) slots per link, or shape (0, 0) for
every slot; link frames ``R`` (L, 3, 3), ``o`` (L, 3); ``floor``: append the floor point. Output
(L, M, 6): [p', n'] = [(p − o) R, n R] (row vectors, i.e. Rᵀ(p − o), Rᵀn), M = K or N, + 1 with
the floor point [−o_z R[2], R[2]] (the foot of the origin on z = 0, normal +z, in the link frame).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cbfinc._numba import numba_enabled
from cbfinc.compiled.specs import FLOOR

#: True when the numba kernels are in use; False: the NumPy versions. (see :mod:`cbfinc._numba`)
USE_NUMBA = numba_enabled()
if USE_NUMBA:
    from cbfinc._numba import cached_njit

#: Obstacle index of a ray that hit nothing within range, and of a sentinel point.
NO_OBSTACLE = -2

_INF = math.inf

#: ``idx`` meaning "every slot"
EVERY = np.zeros((0, 0), dtype=np.int64)


def cast_numpy(origins: np.ndarray, rotations: np.ndarray, starts: np.ndarray,
               local_dirs: np.ndarray, box_rot: np.ndarray, box_center: np.ndarray,
               box_half: np.ndarray, floor: bool, max_range: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised over (rays, boxes, axes); see the module docstring."""
    n_rays = len(local_dirs)
    counts = np.diff(starts)
    ray_origin = np.repeat(origins, counts, axis=0)
    directions = np.einsum("rij,rj->ri", np.repeat(rotations, counts, axis=0), local_dirs)
    t_best = np.full(n_rays, _INF)
    normal = np.zeros((n_rays, 3))
    obstacle = np.full(n_rays, NO_OBSTACLE, dtype=np.int64)
    if len(box_rot):
        # box-frame rays (row vectors): o_b = (o - c) R, d_b = d R, shape (R, K, 3)
        ob = np.einsum("rki,kij->rkj", ray_origin[:, None, :] - box_center[None], box_rot)
        db = np.einsum("ri,kij->rkj", directions, box_rot)
        h = box_half[None]
        zero = db == 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h - ob) / db
            t2 = (h - ob) / db
        # a ray parallel to a slab is inside it for every t, or for none
        inside = np.abs(ob) <= h
        lo = np.where(zero, np.where(inside, -_INF, _INF), np.minimum(t1, t2))
        hi = np.where(zero, np.where(inside, _INF, -_INF), np.maximum(t1, t2))
        ax_near = np.argmax(lo, axis=2)
        ax_far = np.argmin(hi, axis=2)
        t_near = np.take_along_axis(lo, ax_near[..., None], 2)[..., 0]
        t_far = np.take_along_axis(hi, ax_far[..., None], 2)[..., 0]
        entering = t_near >= 0.0
        t_hit = np.where(entering, t_near, t_far)
        hit = (t_near <= t_far) & (t_far >= 0.0) & (t_hit <= max_range)
        t_hit = np.where(hit, t_hit, _INF)
        rows = np.arange(n_rays)
        k_best = np.argmin(t_hit, axis=1)
        t_best = t_hit[rows, k_best]
        got = np.isfinite(t_best)
        ax = np.where(entering, ax_near, ax_far)[rows, k_best]
        s = np.sign(db[rows, k_best, ax])
        # entering through the face on the -d side (outward normal -sign(d) e_a), leaving through
        # the one on the +d side (+sign(d) e_a); in the world, column a of R
        sign = np.where(entering[rows, k_best], -s, s)
        normal = box_rot[k_best, :, ax] * sign[:, None]
        normal[~got] = 0.0
        obstacle = np.where(got, k_best, NO_OBSTACLE).astype(np.int64)
    if floor:
        dz = directions[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            tf = -ray_origin[:, 2] / dz
        ok = (dz != 0.0) & (tf >= 0.0) & (tf <= max_range) & (tf < t_best)
        t_best = np.where(ok, tf, t_best)
        normal[ok] = (0.0, 0.0, 1.0)
        obstacle[ok] = FLOOR
    return t_best, normal, obstacle, directions


def pad_numpy(origins: np.ndarray, starts: np.ndarray, directions: np.ndarray, t: np.ndarray,
              normals: np.ndarray, obstacle: np.ndarray, max_range: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fixed-size cloud of a cast: (R, 3) points, (R, 3) normals, (R,) valid, (R,) obstacle."""
    ray_origin = np.repeat(origins, np.diff(starts), axis=0)
    hit = np.isfinite(t)
    if not hit.any():
        return (ray_origin + max_range * directions, -directions, hit,
                np.full(len(t), NO_OBSTACLE, dtype=np.int64))
    points = ray_origin + np.where(hit, t, 0.0)[:, None] * directions
    hits = np.flatnonzero(hit)
    misses = np.flatnonzero(~hit)
    src = np.arange(len(t))
    src[misses] = hits[np.arange(len(misses)) % len(hits)]
    return points[src], normals[src], hit, obstacle[src]


def transform_numpy(points: np.ndarray, normals: np.ndarray, idx: np.ndarray, R: np.ndarray,
                    o: np.ndarray, floor: bool) -> np.ndarray:
    """(L, M, 6) link-frame features; see the module docstring."""
    if idx.size:
        P, N = points[idx], normals[idx]
    else:
        P, N = points[None], normals[None]
    p_loc = P @ R - np.einsum("li,lij->lj", o, R)[:, None]
    feats = np.concatenate([p_loc, N @ R], axis=2)
    if floor:
        nf = R[:, 2, :]
        foot = np.concatenate([-o[:, 2:3] * nf, nf], axis=1)[:, None]
        feats = np.concatenate([feats, foot], axis=1)
    return feats


def link_distance_numpy(points: np.ndarray, cand: np.ndarray, R: np.ndarray, o: np.ndarray,
                        sphere_c: np.ndarray, sphere_r: np.ndarray, sphere_start: np.ndarray
                        ) -> np.ndarray:
    """(L, C) distance of the candidate points to each link: the smallest distance to the
    bounding spheres of its bodies, link l's spheres being ``sphere_start[l]:sphere_start[l+1]``
    (centres in the link frame, radii)."""
    link = np.repeat(np.arange(len(R)), np.diff(sphere_start))
    centres = np.einsum("sij,sj->si", R[link], sphere_c) + o[link]
    d = np.linalg.norm(points[cand][None] - centres[:, None], axis=2) - sphere_r[:, None]
    return np.minimum.reduceat(d, sphere_start[:-1], axis=0)


def pullback_numpy(features: np.ndarray, grad: np.ndarray, J: np.ndarray, floor: bool
                   ) -> np.ndarray:
    """(n,) ∂h/∂q from (L, M, 6) ``grad`` = ∂h/∂features, through the link-frame transforms.

    ``features`` (L, M, 6) [p', n'], ``J`` (L, 6, n) LOCAL link Jacobians [v; ω]; with ``floor``
    the last point of each link is the floor point. Since g·(−ω × x) = −ω·(x × g), each link needs
    two sums over its points: a = Σ g_p (the floor point: its component along n') and
    b = Σ (p' × g_p + n' × g_n); then ∂h/∂q = −Σ_l (J_vᵀ a + J_ωᵀ b) (link_frames docstring).
    """
    p, nrm = features[..., :3], features[..., 3:]
    gp, gn = grad[..., :3], grad[..., 3:]
    a = gp.sum(axis=1)
    if floor:
        nf = nrm[:, -1]
        a += np.einsum("li,li->l", gp[:, -1], nf)[:, None] * nf - gp[:, -1]
    # Σ_m x_m × g_m from the (L, 3, 3) sums of outer products (np.cross is ~10x slower)
    M = np.swapaxes(p, 1, 2) @ gp + np.swapaxes(nrm, 1, 2) @ gn
    b = np.stack([M[:, 1, 2] - M[:, 2, 1], M[:, 2, 0] - M[:, 0, 2],
                  M[:, 0, 1] - M[:, 1, 0]], axis=1)
    return -(np.einsum("li,lij->j", a, J[:, :3]) + np.einsum("li,lij->j", b, J[:, 3:]))


if USE_NUMBA:

    @cached_njit
    def _cast_numba(origins, rotations, starts, local_dirs, box_rot, box_center, box_half,
                    floor, max_range, t_out, n_out, obst_out, d_out):
        n_boxes = box_rot.shape[0]
        ob = np.empty((n_boxes, 3))
        oc = np.empty((n_boxes, 3))
        oc2 = np.empty(n_boxes)
        r2 = np.empty(n_boxes)
        near = np.empty(n_boxes, dtype=np.bool_)
        db = np.empty(3)
        d = np.empty(3)
        for s in range(origins.shape[0]):
            # the origin in every box frame, and which boxes are within range of it
            for k in range(n_boxes):
                dist2 = 0.0
                for a in range(3):
                    x = ((origins[s, 0] - box_center[k, 0]) * box_rot[k, 0, a]
                         + (origins[s, 1] - box_center[k, 1]) * box_rot[k, 1, a]
                         + (origins[s, 2] - box_center[k, 2]) * box_rot[k, 2, a])
                    ob[k, a] = x
                    oc[k, a] = box_center[k, a] - origins[s, a]
                    e = abs(x) - box_half[k, a]
                    if e > 0.0:
                        dist2 += e * e
                near[k] = dist2 <= max_range * max_range
                oc2[k] = oc[k, 0] ** 2 + oc[k, 1] ** 2 + oc[k, 2] ** 2
                # the box's circumscribed sphere, padded so that rounding never culls a hit
                r2[k] = (box_half[k, 0] ** 2 + box_half[k, 1] ** 2 + box_half[k, 2] ** 2) \
                    * (1.0 + 1e-9) + 1e-12
            oz = origins[s, 2]
            for r in range(starts[s], starts[s + 1]):
                for a in range(3):
                    d[a] = (rotations[s, a, 0] * local_dirs[r, 0]
                            + rotations[s, a, 1] * local_dirs[r, 1]
                            + rotations[s, a, 2] * local_dirs[r, 2])
                    d_out[r, a] = d[a]
                best = _INF
                nx = 0.0
                ny = 0.0
                nz = 0.0
                obst = NO_OBSTACLE
                for k in range(n_boxes):
                    if not near[k]:
                        continue
                    if oc2[k] > r2[k]:
                        # origin outside the sphere: skip rays that miss it (a cheap test
                        # that spares most rays the slab test)
                        tc = d[0] * oc[k, 0] + d[1] * oc[k, 1] + d[2] * oc[k, 2]
                        if tc < 0.0 or oc2[k] - tc * tc > r2[k]:
                            continue
                    for a in range(3):
                        db[a] = (d[0] * box_rot[k, 0, a] + d[1] * box_rot[k, 1, a]
                                 + d[2] * box_rot[k, 2, a])
                    t_near = -_INF
                    t_far = _INF
                    a_near = 0
                    a_far = 0
                    empty = False
                    for a in range(3):
                        h = box_half[k, a]
                        if db[a] == 0.0:
                            if abs(ob[k, a]) > h:
                                empty = True
                                break
                            continue
                        t1 = (-h - ob[k, a]) / db[a]
                        t2 = (h - ob[k, a]) / db[a]
                        if t1 > t2:
                            t1, t2 = t2, t1
                        if t1 > t_near:
                            t_near = t1
                            a_near = a
                        if t2 < t_far:
                            t_far = t2
                            a_far = a
                    if empty or t_near > t_far or t_far < 0.0:
                        continue
                    if t_near >= 0.0:
                        t_hit = t_near
                        a = a_near
                        sign = -1.0 if db[a] > 0.0 else 1.0
                    else:
                        t_hit = t_far
                        a = a_far
                        sign = 1.0 if db[a] > 0.0 else -1.0
                    if t_hit <= max_range and t_hit < best:
                        best = t_hit
                        nx = sign * box_rot[k, 0, a]
                        ny = sign * box_rot[k, 1, a]
                        nz = sign * box_rot[k, 2, a]
                        obst = k
                if floor and d[2] != 0.0:
                    tf = -oz / d[2]
                    if tf >= 0.0 and tf <= max_range and tf < best:
                        best = tf
                        nx = 0.0
                        ny = 0.0
                        nz = 1.0
                        obst = FLOOR
                t_out[r] = best
                n_out[r, 0] = nx
                n_out[r, 1] = ny
                n_out[r, 2] = nz
                obst_out[r] = obst

    def cast_numba(origins: np.ndarray, rotations: np.ndarray, starts: np.ndarray,
                   local_dirs: np.ndarray, box_rot: np.ndarray, box_center: np.ndarray,
                   box_half: np.ndarray, floor: bool, max_range: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """As :func:`cast_numpy`: one compiled loop over groups, rays and boxes."""
        n_rays = len(local_dirs)
        t = np.empty(n_rays)
        normal = np.empty((n_rays, 3))
        obstacle = np.empty(n_rays, dtype=np.int64)
        dirs = np.empty((n_rays, 3))
        _cast_numba(origins, rotations, starts, local_dirs, box_rot, box_center, box_half,
                    bool(floor), float(max_range), t, normal, obstacle, dirs)
        return t, normal, obstacle, dirs

    @cached_njit
    def pad_numba(origins, starts, directions, t, normals, obstacle, max_range):
        """As :func:`pad_numpy`, in two passes over the rays."""
        n_rays = t.shape[0]
        points = np.empty((n_rays, 3))
        normals_out = np.empty((n_rays, 3))
        valid = np.empty(n_rays, dtype=np.bool_)
        obstacle_out = np.empty(n_rays, dtype=np.int64)
        hits = np.empty(n_rays, dtype=np.int64)
        n_hits = 0
        for s in range(origins.shape[0]):
            for r in range(starts[s], starts[s + 1]):
                hit = t[r] < _INF
                valid[r] = hit
                d = t[r] if hit else max_range
                for a in range(3):
                    points[r, a] = origins[s, a] + d * directions[r, a]
                    normals_out[r, a] = normals[r, a] if hit else -directions[r, a]
                obstacle_out[r] = obstacle[r] if hit else NO_OBSTACLE
                if hit:
                    hits[n_hits] = r
                    n_hits += 1
        if n_hits:
            k = 0
            for r in range(n_rays):
                if not valid[r]:
                    src = hits[k % n_hits]
                    k += 1
                    for a in range(3):
                        points[r, a] = points[src, a]
                        normals_out[r, a] = normals_out[src, a]
                    obstacle_out[r] = obstacle_out[src]
        return points, normals_out, valid, obstacle_out

    @cached_njit
    def _transform_numba(points, normals, idx, R, o, floor, out):
        L = R.shape[0]
        every = idx.shape[1] == 0
        m_pts = points.shape[0] if every else idx.shape[1]
        for li in range(L):
            ox, oy, oz = o[li, 0], o[li, 1], o[li, 2]
            for m in range(m_pts):
                i = m if every else idx[li, m]
                px = points[i, 0] - ox
                py = points[i, 1] - oy
                pz = points[i, 2] - oz
                nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
                for a in range(3):
                    out[li, m, a] = px * R[li, 0, a] + py * R[li, 1, a] + pz * R[li, 2, a]
                    out[li, m, 3 + a] = nx * R[li, 0, a] + ny * R[li, 1, a] + nz * R[li, 2, a]
            if floor:
                for a in range(3):
                    out[li, m_pts, a] = -oz * R[li, 2, a]
                    out[li, m_pts, 3 + a] = R[li, 2, a]

    def transform_numba(points: np.ndarray, normals: np.ndarray, idx: np.ndarray, R: np.ndarray,
                        o: np.ndarray, floor: bool) -> np.ndarray:
        """As :func:`transform_numpy`: one compiled loop writing the output in place."""
        m = idx.shape[1] if idx.size else len(points)
        out = np.empty((len(R), m + int(floor), 6))
        _transform_numba(points, normals, idx if idx.size else EVERY, R, o, bool(floor), out)
        return out

    @cached_njit
    def link_distance_numba(points, cand, R, o, sphere_c, sphere_r, sphere_start):
        """As :func:`link_distance_numpy`."""
        L = R.shape[0]
        out = np.empty((L, cand.shape[0]))
        for li in range(L):
            out[li, :] = _INF
            for s in range(sphere_start[li], sphere_start[li + 1]):
                cx = (R[li, 0, 0] * sphere_c[s, 0] + R[li, 0, 1] * sphere_c[s, 1]
                      + R[li, 0, 2] * sphere_c[s, 2] + o[li, 0])
                cy = (R[li, 1, 0] * sphere_c[s, 0] + R[li, 1, 1] * sphere_c[s, 1]
                      + R[li, 1, 2] * sphere_c[s, 2] + o[li, 1])
                cz = (R[li, 2, 0] * sphere_c[s, 0] + R[li, 2, 1] * sphere_c[s, 1]
                      + R[li, 2, 2] * sphere_c[s, 2] + o[li, 2])
                for m in range(cand.shape[0]):
                    i = cand[m]
                    dx = points[i, 0] - cx
                    dy = points[i, 1] - cy
                    dz = points[i, 2] - cz
                    d = math.sqrt(dx * dx + dy * dy + dz * dz) - sphere_r[s]
                    if d < out[li, m]:
                        out[li, m] = d
        return out

    @cached_njit
    def pullback_numba(features, grad, J, floor):
        """As :func:`pullback_numpy`: one pass over the points."""
        L, M = features.shape[0], features.shape[1]
        n = J.shape[2]
        out = np.zeros(n)
        a = np.empty(3)
        b = np.empty(3)
        for li in range(L):
            a[:] = 0.0
            b[:] = 0.0
            for m in range(M):
                f = features[li, m]
                g = grad[li, m]
                if floor and m == M - 1:
                    s = g[0] * f[3] + g[1] * f[4] + g[2] * f[5]
                    a[0] += s * f[3]
                    a[1] += s * f[4]
                    a[2] += s * f[5]
                else:
                    a[0] += g[0]
                    a[1] += g[1]
                    a[2] += g[2]
                b[0] += f[1] * g[2] - f[2] * g[1] + f[4] * g[5] - f[5] * g[4]
                b[1] += f[2] * g[0] - f[0] * g[2] + f[5] * g[3] - f[3] * g[5]
                b[2] += f[0] * g[1] - f[1] * g[0] + f[3] * g[4] - f[4] * g[3]
            for j in range(n):
                out[j] -= (a[0] * J[li, 0, j] + a[1] * J[li, 1, j] + a[2] * J[li, 2, j]
                           + b[0] * J[li, 3, j] + b[1] * J[li, 4, j] + b[2] * J[li, 5, j])
        return out

    #: The ray caster of the LiDAR.
    CAST = cast_numba
    #: The padding of a cast into a fixed-size cloud.
    PAD: Callable[..., Any] = pad_numba
    #: The per-link transform of the observations.
    TRANSFORM = transform_numba
    #: The point-to-link distances of the "nearest" selection.
    LINK_DISTANCE: Callable[..., Any] = link_distance_numba
    #: The chain rule of :meth:`~cbfinc.geometry.link_frames.LinkClouds.pullback`.
    PULLBACK: Callable[..., Any] = pullback_numba
else:  # pragma: no cover
    CAST = cast_numpy
    PAD = pad_numpy
    TRANSFORM = transform_numpy
    LINK_DISTANCE = link_distance_numpy
    PULLBACK = pullback_numpy
