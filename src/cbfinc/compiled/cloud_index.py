"""A uniform grid over a static point cloud, and each link's K nearest points found on it.

The point-cloud barrier's ``"nearest"`` selection (:meth:`LinkCloudBuilder.select
<cbfinc.geometry.link_frames.LinkCloudBuilder.select>`) gives every link the K candidate slots
with the smallest distance to the link, d(p) = min_s (|p − c_s| − r_s) over the spheres (c_s,
r_s) that cover the link's bodies. The step-by-step path computes d for every candidate and
every sphere (N·S distances per control step, ~7 × 1024 × 20 for the Panda) and partitions.
Here the candidates are sorted once into the cells of a uniform grid (a counting sort: cell
lists, built once per static scene), and each link's query starts from K distinct slots (its last
answer: the link moved little since), whose d bound the K-th nearest distance from above, and
visits the cells in growing Chebyshev rings around the block of cells that overlaps the
spheres' bounding box; every sphere lies in the box, so d(p) is at least p's distance to it:

* a point in ring k or beyond is at least (k − 1)·h from the box (h the cell side): once the
  K-th best is below that, no unvisited point can enter;
* a visited point is skipped unless |p − c_s| < (K-th best so far) + r_s for some sphere
  (squared, with a margin rounding cannot cross); only the others get the exact d, computed
  as the brute-force kernel does
  (:func:`cbfinc.compiled.obs_kernels.link_distance_numba`, the same operations in the same
  order, so the same float).

So the set returned is the brute-force set of the K smallest d (tested against it): exact up to
ties of d at the K-th place, where the brute force's ``argpartition`` picks an arbitrary one
(a tie needs two points at bit-identical distances; duplicate points are LiDAR padding, never
candidates). The slots come sorted by (d, visiting order), not in ``argpartition``'s order,
which only changes the order of sums downstream (round-off). With fewer candidates than K the
selection is all of them, repeated in order of distance, as the brute force does.

A roll-out asks for the same links at nearby configurations: :func:`nearest_tracked` keeps per
link a neighbour list (every slot within the K-th distance + 2·skin at its last rebuild) and
answers from it alone while no sphere of the link has moved by the skin since (then no slot
outside can have come nearer than the K it holds); the same set again.

Pure NumPy + numba (no cbfinc import): the lowest layer of the compiled path.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cbfinc._numba import numba_enabled

USE_NUMBA = numba_enabled()

#: Most cells per candidate point (bounds the grid's memory and build time for any cloud).
CELLS_PER_POINT = 8


class CloudGrid(NamedTuple):
    """Cell lists of a cloud's candidate slots.

    Attributes:
        lower: (3,) the grid's lower corner [m].
        cell: the cell side h [m].
        dims: (3,) int64 cells per axis.
        start: (cells + 1,) int64: cell c holds ``order[start[c]:start[c + 1]]``.
        order: (C,) int64 the candidate slots (indices into the cloud), sorted by cell, in
            their candidate order within a cell.
    """

    lower: np.ndarray
    cell: float
    dims: np.ndarray
    start: np.ndarray
    order: np.ndarray


if USE_NUMBA:
    from cbfinc._numba import cached_njit

    @cached_njit
    def _grid_numba(points, cand):
        C = cand.shape[0]
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for m in range(C):
            for a in range(3):
                x = points[cand[m], a]
                lo[a] = min(lo[a], x)
                hi[a] = max(hi[a], x)
        ext = np.empty(3)
        vol = 1.0
        for a in range(3):
            ext[a] = max(hi[a] - lo[a], 1e-6)
            vol *= ext[a]
        # about one candidate per cell of the bounding box, at most CELLS_PER_POINT·C cells
        h = max((vol / max(C, 1)) ** (1.0 / 3.0), 1e-4)
        dims = np.empty(3, dtype=np.int64)
        while True:
            total = 1
            for a in range(3):
                dims[a] = int(ext[a] / h) + 1
                total *= dims[a]
            if total <= CELLS_PER_POINT * C + 64:
                break
            h *= 1.25
        cell_of = np.empty(C, dtype=np.int64)
        start = np.zeros(total + 1, dtype=np.int64)
        for m in range(C):
            c = 0
            for a in range(3):
                i = min(int((points[cand[m], a] - lo[a]) / h), dims[a] - 1)
                c = c * dims[a] + i
            cell_of[m] = c
            start[c + 1] += 1
        for c in range(total):
            start[c + 1] += start[c]
        fill = start[:-1].copy()
        order = np.empty(C, dtype=np.int64)
        for m in range(C):
            c = cell_of[m]
            order[fill[c]] = cand[m]
            fill[c] += 1
        return lo, h, dims, start, order

    @cached_njit
    def _sphere_distance(points, i, centres, radii, s0, s1):
        """d(p_i) = min over spheres s0..s1 of |p − c_s| − r_s [m], in the brute-force
        kernel's operations and order (see the module docstring)."""
        best = np.inf
        for s in range(s0, s1):
            dx = points[i, 0] - centres[s, 0]
            dy = points[i, 1] - centres[s, 1]
            dz = points[i, 2] - centres[s, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) - radii[s]
            if d < best:
                best = d
        return best

    @cached_njit
    def _offer(d, slot, best_d, best_i, count, K):
        """Insert (d, slot) into the ascending top-K lists holding ``count`` entries; returns
        the new count (a d not below the K-th is not kept)."""
        if count == K and not d < best_d[K - 1]:
            return count
        r = count if count < K else K - 1
        while r > 0 and best_d[r - 1] > d:
            best_d[r] = best_d[r - 1]
            best_i[r] = best_i[r - 1]
            r -= 1
        best_d[r] = d
        best_i[r] = slot
        return count + 1 if count < K else K

    @cached_njit(inline="always")  # called per point
    def _maybe_nearer(points, i, centres, radii, s0, s1, bound):
        """Whether |p_i − c_s| − r_s < ``bound`` may hold for some sphere (squared tests, with
        a margin rounding cannot cross: False proves d(p_i) >= bound)."""
        for s in range(s0, s1):
            t = bound + radii[s]
            if t <= 0.0:
                continue
            dx = points[i, 0] - centres[s, 0]
            dy = points[i, 1] - centres[s, 1]
            dz = points[i, 2] - centres[s, 2]
            if dx * dx + dy * dy + dz * dz < t * t * (1.0 + 1e-9):
                return True
        return False

    @cached_njit
    def _warm_start(points, centres, radii, s0, s1, K, best_d, best_i, stamp, mark):
        """The warm start of a query: stamps the K distinct slots in ``best_i`` with
        ``mark`` (offered), puts their d into ``best_d`` and sorts both by d (insertion: K
        is small); their K-th d bounds the K-th nearest from above."""
        for m in range(K):
            stamp[best_i[m]] = mark
            best_d[m] = _sphere_distance(points, best_i[m], centres, radii, s0, s1)
        for m in range(1, K):
            d, i = best_d[m], best_i[m]
            r = m
            while r > 0 and best_d[r - 1] > d:
                best_d[r] = best_d[r - 1]
                best_i[r] = best_i[r - 1]
                r -= 1
            best_d[r], best_i[r] = d, i

    @cached_njit(inline="always")  # a call per cell cost more than the cell
    def _visit_cell(points, start, order, c, box, centres, radii, s0, s1, best_d, best_i,
                    count, K, stamp, mark):
        """Offer the points of cell ``c`` not offered yet that may be nearer than the K-th best
        (the others cannot enter)."""
        for m in range(start[c], start[c + 1]):
            i = order[m]
            if stamp[i] == mark:
                continue
            stamp[i] = mark
            # d(p) < the K-th best only if |p − c_s| < K-th + r_s for some sphere: squared
            # tests first, the exact d after
            if not _maybe_nearer(points, i, centres, radii, s0, s1, best_d[K - 1]):
                continue
            d = _sphere_distance(points, i, centres, radii, s0, s1)
            count = _offer(d, i, best_d, best_i, count, K)
        return count

    @cached_njit
    def nearest_on_grid(points, lower, h, dims, start, order, centres, radii, s0, s1, K,
                        best_d, best_i, stamp, mark):
        """The K candidate slots nearest the spheres ``s0:s1`` of (S, 3) world ``centres`` and
        (S,) ``radii``, into ``best_i`` (K,) with their d in ``best_d`` (K,), ascending.

        ``best_i`` holds, on entry, K distinct candidate slots (the last query's answer, or
        any): their d bound the K-th nearest from above. Then the cells are visited in rings
        around the block that overlaps the spheres' bounding box, nearest first, until the
        ring's distance from the box exceeds the K-th best, and in them only the points whose
        distance to the box is below the K-th best so far get the exact d (every sphere lies
        in the box: d(p) is at least p's distance to it). ``stamp`` (N,) int64 marks the
        slots offered in this query with ``mark`` (a value no earlier query used)."""
        box = np.empty(6)  # lower corner, upper corner
        box[:3] = np.inf
        box[3:] = -np.inf
        for s in range(s0, s1):
            for a in range(3):
                box[a] = min(box[a], centres[s, a] - radii[s])
                box[3 + a] = max(box[3 + a], centres[s, a] + radii[s])
        # the warm start: the given K slots, each offered once
        _warm_start(points, centres, radii, s0, s1, K, best_d, best_i, stamp, mark)
        count = K
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        reach = 0
        for a in range(3):
            lo[a] = min(max(int(math.floor((box[a] - lower[a]) / h)), 0), dims[a] - 1)
            hi[a] = min(max(int(math.floor((box[3 + a] - lower[a]) / h)), 0), dims[a] - 1)
            reach = max(reach, lo[a], dims[a] - 1 - hi[a])
        nx, ny, nz = dims[0], dims[1], dims[2]
        # rings of cells around the block that overlaps the box, nearest first: a point in
        # ring k or beyond is at least (k − 1)·h from the box
        for k in range(reach + 1):
            if best_d[K - 1] < (k - 1) * h * (1.0 - 1e-12):
                break
            i0, i1 = max(lo[0] - k, 0), min(hi[0] + k, nx - 1)
            j0, j1 = max(lo[1] - k, 0), min(hi[1] + k, ny - 1)
            m0, m1 = max(lo[2] - k, 0), min(hi[2] + k, nz - 1)
            for i in range(i0, i1 + 1):
                edge_i = i == lo[0] - k or i == hi[0] + k
                for j in range(j0, j1 + 1):
                    if k == 0 or edge_i or j == lo[1] - k or j == hi[1] + k:
                        for m in range(m0, m1 + 1):  # a face of the ring: the whole column
                            count = _visit_cell(points, start, order, (i * ny + j) * nz + m,
                                                box, centres, radii, s0, s1, best_d, best_i,
                                                count, K, stamp, mark)
                    else:  # inside: the ring's two cells of the column
                        for m in (lo[2] - k, hi[2] + k):
                            if 0 <= m < nz:
                                count = _visit_cell(points, start, order,
                                                    (i * ny + j) * nz + m, box, centres,
                                                    radii, s0, s1, best_d, best_i, count, K,
                                                    stamp, mark)
        return count

    @cached_njit
    def nearest_slots(points, lower, h, dims, start, order, centres, radii, s0, s1, K, out,
                      best_d, stamp):
        """``out`` (K,) int64: the selection of :meth:`LinkCloudBuilder.select` for one link
        (spheres ``s0:s1``): the K nearest candidates, or, with C <= K candidates, all of them
        repeated in order of distance (ties in candidate order, as the stable sort).
        ``out`` holds K distinct candidate slots on entry (the warm start of
        :func:`nearest_on_grid`: the link's last answer); ``best_d`` (K,) float64 scratch;
        ``stamp`` (N + 1,) int64 scratch, zero at first: its last entry counts the queries."""
        C = order.shape[0]
        if C > K:
            mark = stamp[-1] + 1
            stamp[-1] = mark
            nearest_on_grid(points, lower, h, dims, start, order, centres, radii, s0, s1, K,
                            best_d, out, stamp, mark)
            return
        d = np.empty(C)
        slots = np.sort(order)  # candidate order: the cloud's slot order
        for m in range(C):
            d[m] = _sphere_distance(points, slots[m], centres, radii, s0, s1)
        rank = np.argsort(d, kind="mergesort")
        for m in range(K):
            out[m] = slots[rank[m % C]]

    @cached_njit
    def nearest_tracked(points, lower, h, dims, start, order, centres, radii, s0, s1, K, out,
                        best_d, stamp, near, built, skin):
        """:func:`nearest_slots` for a link followed from call to call, with a neighbour list
        (a "Verlet list"): ``near`` (CAP + 1,) int64 holds its count then the slots with
        d < T = (K-th d) + 2·skin at the last rebuild, when the link's spheres were at
        ``built`` (S_l, 3). While no sphere has moved ``skin`` [m] since, every d changed by
        less than skin, so a slot outside the list is still farther than the K the list held:
        the K nearest of the list are the K nearest of the cloud. Otherwise (or with no list,
        count -1) the list is rebuilt from the grid in one pass that also finds the K nearest
        (no list when it would not fit); ``skin`` 0: the grid query of :func:`nearest_slots`
        alone. ``out`` holds K distinct candidate slots on entry (the link's last answer)."""
        C = order.shape[0]
        S = s1 - s0
        if C > K and near[0] >= K:
            moved = 0.0
            for s in range(S):
                dx = centres[s0 + s, 0] - built[s, 0]
                dy = centres[s0 + s, 1] - built[s, 1]
                dz = centres[s0 + s, 2] - built[s, 2]
                moved = max(moved, dx * dx + dy * dy + dz * dz)
            if math.sqrt(moved) < skin * (1.0 - 1e-9):
                count = 0
                for m in range(1, near[0] + 1):
                    i = near[m]
                    if count == K and not _maybe_nearer(points, i, centres, radii, s0, s1,
                                                        best_d[K - 1]):
                        continue
                    count = _offer(_sphere_distance(points, i, centres, radii, s0, s1), i,
                                   best_d, out, count, K)
                return
        if C <= K or skin <= 0.0:  # skin 0: no lists
            nearest_slots(points, lower, h, dims, start, order, centres, radii, s0, s1, K, out,
                          best_d, stamp)
            return
        # rebuild, in one pass: the K slots in ``out`` (distinct) bound the K-th d from above,
        # by u; every slot with d < T = max(u, 0) + 2·skin lies in the cells that overlap the
        # spheres' box grown by T, and goes into the list (a superset of the slots within the
        # true K-th d + 2·skin, which is all the argument above needs) and is offered to the K
        # best (the warm start's slots once: they are stamped)
        mark = stamp[-1] + 1
        stamp[-1] = mark
        _warm_start(points, centres, radii, s0, s1, K, best_d, out, stamp, mark)
        T = max(best_d[K - 1], 0.0) + 2.0 * skin
        cap = near.shape[0] - 1
        n = 0
        for m in range(K):  # the warm start's slots with d < T (all, unless far)
            if best_d[m] < T and n < cap:
                n += 1
                near[n] = out[m]
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for a in range(3):
            b_lo, b_hi = np.inf, -np.inf
            for s in range(s0, s1):
                b_lo = min(b_lo, centres[s, a] - radii[s])
                b_hi = max(b_hi, centres[s, a] + radii[s])
            lo[a] = min(max(int(math.floor((b_lo - T - lower[a]) / h)), 0), dims[a] - 1)
            hi[a] = min(max(int(math.floor((b_hi + T - lower[a]) / h)), 0), dims[a] - 1)
        ny, nz = dims[1], dims[2]
        count = K
        fits = True
        for ci in range(lo[0], hi[0] + 1):
            for cj in range(lo[1], hi[1] + 1):
                for ck in range(lo[2], hi[2] + 1):
                    c = (ci * ny + cj) * nz + ck
                    for m in range(start[c], start[c + 1]):
                        i = order[m]
                        if stamp[i] == mark:
                            continue
                        if not _maybe_nearer(points, i, centres, radii, s0, s1, T):
                            continue
                        d = _sphere_distance(points, i, centres, radii, s0, s1)
                        if d < T:
                            if n < cap:
                                n += 1
                                near[n] = i
                            else:
                                fits = False
                            count = _offer(d, i, best_d, out, count, K)
        near[0] = n if fits else -1  # too many: no list until the next rebuild
        for s in range(S):
            for a in range(3):
                built[s, a] = centres[s0 + s, a]

    def build_grid(points: np.ndarray, cand: np.ndarray) -> CloudGrid:
        """The :class:`CloudGrid` of the candidate slots ``cand`` (C,) of (N, 3) ``points``
        [m] (C >= 1)."""
        lo, h, dims, start, order = _grid_numba(np.ascontiguousarray(points, dtype=np.float64),
                                                np.ascontiguousarray(cand, dtype=np.int64))
        return CloudGrid(lo, float(h), dims, start, order)
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    # numba off: the names exist (USE_NUMBA is False) but there is nothing to call
    build_grid = nearest_slots = nearest_on_grid = nearest_tracked = None  # type: ignore[assignment]
