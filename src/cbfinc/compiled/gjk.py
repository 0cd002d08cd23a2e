"""Distance between two convex shapes by GJK, compiled: the robot's bodies against boxes.

coal answers every exact query of :class:`~cbfinc.geometry.world.CollisionWorld`, but each
call from Python costs ~3-4 µs of bindings and result objects, and a learned roll-out asks ~5
of them per control step. This module is the same algorithm (Gilbert-Johnson-Keerthi on the
Minkowski difference, van den Bergen's termination) in ``numba``, so that a compiled caller
can run the whole closest-pair search in one call. It covers what the robots are made of: a
point set's hull (a mesh's convex hull, or a box's eight corners), cylinders, spheres and
capsules, against an oriented box, cylinder, sphere or capsule of the scene.

What it answers, and what it leaves to coal:

* separated shapes: the distance (to :data:`TOLERANCE`), the witness points and the unit
  normal, and a *certified lower bound* on the distance (a separating plane: every point of
  the Minkowski difference lies beyond it), which callers use to prove separation;
* touching or overlapping shapes (the origin inside the Minkowski difference, or the distance
  below :data:`CONTACT`): status :data:`OVERLAP`, and the caller asks coal (EPA's
  penetration depth is not reproduced here).

Shapes are given by a kind (:data:`POINTS`, :data:`BOX`, :data:`CYLINDER`, :data:`SPHERE`,
:data:`CAPSULE`), three parameters (:func:`shape_constants`) and, for point sets, a slice of a
vertex array in the shape's own frame, and placed by their world pose, all loaded into two
work arrays that the caller keeps (:func:`scratch`, :func:`set_body`, :func:`set_box`).
tests/test_gjk.py compares distances, witness points and lower bounds with coal's.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc._numba import numba_enabled

#: True when the kernels are compiled.
USE_NUMBA = numba_enabled()

#: Shape kinds (see :func:`shape_constants`).
POINTS, CYLINDER, SPHERE, CAPSULE, BOX = 0, 1, 2, 3, 4

#: Result status of :func:`gjk_distance`: separated (distance to :data:`TOLERANCE`); touching
#: or overlapping; separated by at least the caller's ``stop_above`` (no distance computed).
SEPARATED, OVERLAP, ABOVE = 0, 1, 2

#: Absolute tolerance on the distance [m]: GJK stops when its upper bound (the distance to the
#: current simplex) and its lower bound (the separating plane) are this close.
TOLERANCE = 1e-10

#: Distances below this [m] are reported as :data:`OVERLAP` (coal decides contact).
CONTACT = 1e-7

#: Iteration cap (polytopes converge exactly in a few tens of iterations; curved shapes
#: converge linearly and reach TOLERANCE well within it).
MAX_ITERATIONS = 200


def shape_constants(shape) -> tuple[int, np.ndarray, np.ndarray, list[list[int]]] | None:
    """(kind, parameters (3,), (P, 3) vertices in the shape frame, each vertex's neighbours on
    the hull) of a coal shape, or None for a shape this module does not model. Parameters: a
    box's half extents; (radius, half length, 0) of a cylinder or capsule; (radius, 0, 0) of a
    sphere; zeros for a hull."""
    import coal

    none = np.zeros((0, 3))
    if isinstance(shape, coal.ConvexBase):
        points = np.array(shape.points(), dtype=float).reshape(-1, 3)
        return (POINTS, np.zeros(3), points,
                [[int(j) for j in shape.neighbors(i)] for i in range(len(points))])
    if isinstance(shape, coal.Box):
        return BOX, np.asarray(shape.halfSide, dtype=float).copy(), none, []
    if isinstance(shape, coal.Cylinder):
        return CYLINDER, np.array([shape.radius, shape.halfLength, 0.0]), none, []
    if isinstance(shape, coal.Sphere):
        return SPHERE, np.array([shape.radius, 0.0, 0.0]), none, []
    if isinstance(shape, coal.Capsule):
        return CAPSULE, np.array([shape.radius, shape.halfLength, 0.0]), none, []
    return None


def pack_shapes(shapes: list) -> tuple[np.ndarray, ...] | None:
    """Coal shapes as the kernels' arrays, or None if one is not modelled (:func:`shape_constants`).

    Returns ``(kinds (S,) int64, params (S, 3), spans (S, 8) int64, verts (V, 3), adj)``:
    shape i's vertices are ``verts[spans[i, 0]:spans[i, 1]]`` and ``spans[i, 2:8]`` its
    support vertices along +x, -x, +y, -y, +z, -z of its frame (the starts of
    :func:`start_vertex`; -1 for a shape without vertices); ``adj`` is the vertex graph of
    every point set in one int64 array, CSR form with global indices: the neighbours of vertex
    v are ``adj[adj[v]:adj[v + 1]]``.
    """
    found = [shape_constants(s) for s in shapes]
    parts = [p for p in found if p is not None]
    if len(parts) < len(found):
        return None
    kinds = np.array([p[0] for p in parts], dtype=np.int64).reshape(-1)
    params = np.array([p[1] for p in parts], dtype=float).reshape(-1, 3)
    spans = np.full((len(parts), 8), -1, dtype=np.int64)
    rows: list[np.ndarray] = []
    graph: list[list[int]] = []
    base = 0
    for i, (_, _, points, neighbours) in enumerate(parts):
        spans[i, 0:2] = base, base + len(points)
        if len(points):
            for a in range(3):
                spans[i, 2 + 2 * a] = base + int(np.argmax(points[:, a]))
                spans[i, 3 + 2 * a] = base + int(np.argmin(points[:, a]))
        rows.append(points)
        graph.extend([base + j for j in nb] for nb in neighbours)
        base += len(points)
    verts = np.ascontiguousarray(np.concatenate(rows) if base else np.zeros((1, 3)))
    head = len(graph) + 1
    offsets = np.cumsum([0] + [len(nb) for nb in graph]) + head
    adj = np.concatenate([offsets, [j for nb in graph for j in nb]]).astype(np.int64)
    return kinds, params, spans, verts, adj


# Layout of the work arrays of :func:`gjk_distance` (one float array ``F`` (FLOAT_ROWS, 3) and
# one int array ``I`` (INT_SIZE,)): a call passes four arrays (F, I, verts, adj), because each
# array argument of a call between compiled functions costs ~20 ns (measured: a box-box query
# took 0.5 µs with 14 array arguments, 0.2 µs inlined).
#: Rows of ``F``: the simplex (Minkowski points 0-3, points on shape a 4-7, on shape b 8-11),
#: scratch weights (column 0 of 12-15), the simplex weights (16).
SIMPLEX, ON_A, ON_B, SCRATCH, WEIGHTS = 0, 4, 8, 12, 16
#: Rows of ``F`` per shape s (0: a, 1: b): parameters PRM + s, rotation rows ROT + 4 s ...
#: ROT + 4 s + 2, translation ROT + 4 s + 3.
PRM, ROT = 17, 19
#: Rows of ``F`` receiving the witness points on a and on b.
WITNESS_A, WITNESS_B = 27, 28
FLOAT_ROWS = 29
#: ``I[9 s : 9 s + 9]``: shape s's kind, vertex span (2) and axis start vertices (6);
#: ``I[18:22]``: scratch.
SHAPE_INTS, IDX = 9, 18
INT_SIZE = 22


def scratch() -> tuple[np.ndarray, np.ndarray]:
    """The work arrays of :func:`gjk_distance`: ``F`` (FLOAT_ROWS, 3) floats, ``I`` (INT_SIZE,)
    ints."""
    return np.zeros((FLOAT_ROWS, 3)), np.full(INT_SIZE, -1, dtype=np.int64)


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit

    # The kernels index the work arrays instead of slicing them: an array view in numba
    # updates a reference count, which costs more than the arithmetic of an iteration.

    @_jit
    def set_body(F, I, s, geo_i, geo_f, b, P, j):
        """Load robot body ``b`` (rows of :func:`._state_kernels.pack_geometry`'s ``geo_i``,
        ``geo_f``) on joint ``j`` (poses ``P`` (J, 12)) as shape ``s`` (0: a, 1: b)."""
        base = SHAPE_INTS * s
        for c in range(SHAPE_INTS):
            I[base + c] = geo_i[b, c]
        for c in range(3):
            F[PRM + s, c] = geo_f[b, c]
        rot = ROT + 4 * s
        # geometry frame in the world: R = R_j R_g, t = t_j + R_j t_g (rotations column by
        # column in P and geo_f)
        for r in range(3):
            for c in range(3):
                F[rot + r, c] = (P[j, r] * geo_f[b, 3 + 3 * c] + P[j, 3 + r] * geo_f[b, 4 + 3 * c]
                                 + P[j, 6 + r] * geo_f[b, 5 + 3 * c])
            F[rot + 3, r] = (P[j, 9 + r] + P[j, r] * geo_f[b, 12] + P[j, 3 + r] * geo_f[b, 13]
                             + P[j, 6 + r] * geo_f[b, 14])

    @_jit
    def set_box(F, I, s, box_f, k, t):
        """Load scene obstacle ``k`` (a row of :func:`._state_kernels.pack_constants`'s
        ``box_f``: centre at t = 0, velocity, rotation column by column, bounding half extents,
        kind and parameters: a box, cylinder, sphere or capsule) at time ``t`` [s] as shape
        ``s``."""
        base = SHAPE_INTS * s
        I[base] = int(box_f[k, 18])
        for c in range(1, SHAPE_INTS):
            I[base + c] = -1
        rot = ROT + 4 * s
        for r in range(3):
            F[PRM + s, r] = box_f[k, 19 + r]
            for c in range(3):
                F[rot + r, c] = box_f[k, 6 + 3 * c + r]
            F[rot + 3, r] = box_f[k, r] + box_f[k, 3 + r] * t

    @_jit
    def support(F, I, s, verts, adj, dx, dy, dz, hint):
        """The point of shape ``s`` farthest along the world direction (dx, dy, dz): returns
        (x, y, z) [m] and the vertex it is (a point set) or -1.

        A point set is searched by hill climbing on its hull's vertex graph (``adj``, see
        :func:`pack_shapes`) from vertex ``hint`` (outside the shape's span: the axis start
        vertex nearest the direction): on a convex polytope a vertex no neighbour improves on
        is a maximum (coal's support does the same).
        """
        rot = ROT + 4 * s
        lx = F[rot, 0] * dx + F[rot + 1, 0] * dy + F[rot + 2, 0] * dz
        ly = F[rot, 1] * dx + F[rot + 1, 1] * dy + F[rot + 2, 1] * dz
        lz = F[rot, 2] * dx + F[rot + 1, 2] * dy + F[rot + 2, 2] * dz
        base = SHAPE_INTS * s
        kind = I[base]
        p = PRM + s
        sx = sy = sz = 0.0
        at = -1
        if kind == POINTS:
            v0, v1 = I[base + 1], I[base + 2]
            at = hint
            if not v0 <= at < v1:
                # the axis start vertex: +x, -x, +y, -y, +z, -z, whichever is nearest
                ax, sign = 0, lx
                if abs(ly) > abs(sign):
                    ax, sign = 1, ly
                if abs(lz) > abs(sign):
                    ax, sign = 2, lz
                at = I[base + 3 + 2 * ax + (0 if sign >= 0.0 else 1)]
            best = verts[at, 0] * lx + verts[at, 1] * ly + verts[at, 2] * lz
            moved = True
            while moved:
                moved = False
                for e in range(adj[at], adj[at + 1]):
                    j = adj[e]
                    v = verts[j, 0] * lx + verts[j, 1] * ly + verts[j, 2] * lz
                    if v > best:
                        best, at, moved = v, j, True
            sx, sy, sz = verts[at, 0], verts[at, 1], verts[at, 2]
        elif kind == BOX:
            sx = F[p, 0] if lx >= 0.0 else -F[p, 0]
            sy = F[p, 1] if ly >= 0.0 else -F[p, 1]
            sz = F[p, 2] if lz >= 0.0 else -F[p, 2]
        elif kind == CYLINDER:
            rho = math.sqrt(lx * lx + ly * ly)
            if rho > 0.0:
                sx, sy = F[p, 0] * lx / rho, F[p, 0] * ly / rho
            sz = F[p, 1] if lz >= 0.0 else -F[p, 1]
        else:  # a sphere or a capsule: a point or a segment on z, grown by the radius
            if kind == CAPSULE:
                sz = F[p, 1] if lz >= 0.0 else -F[p, 1]
            norm = math.sqrt(lx * lx + ly * ly + lz * lz)
            if norm > 0.0:
                sx += F[p, 0] * lx / norm
                sy += F[p, 0] * ly / norm
                sz += F[p, 0] * lz / norm
        return (F[rot, 0] * sx + F[rot, 1] * sy + F[rot, 2] * sz + F[rot + 3, 0],
                F[rot + 1, 0] * sx + F[rot + 1, 1] * sy + F[rot + 1, 2] * sz + F[rot + 3, 1],
                F[rot + 2, 0] * sx + F[rot + 2, 1] * sy + F[rot + 2, 2] * sz + F[rot + 3, 2],
                at)

    @_jit
    def _closest_on_triangle(S, a, b, c):
        """Closest point to the origin on the triangle of simplex rows a, b, c of ``S``, as
        its barycentric weights (Ericson, Real-Time Collision Detection, 5.1.5)."""
        abx, aby, abz = S[b, 0] - S[a, 0], S[b, 1] - S[a, 1], S[b, 2] - S[a, 2]
        acx, acy, acz = S[c, 0] - S[a, 0], S[c, 1] - S[a, 1], S[c, 2] - S[a, 2]
        d1 = -(abx * S[a, 0] + aby * S[a, 1] + abz * S[a, 2])
        d2 = -(acx * S[a, 0] + acy * S[a, 1] + acz * S[a, 2])
        if d1 <= 0.0 and d2 <= 0.0:
            return 1.0, 0.0, 0.0
        d3 = -(abx * S[b, 0] + aby * S[b, 1] + abz * S[b, 2])
        d4 = -(acx * S[b, 0] + acy * S[b, 1] + acz * S[b, 2])
        if d3 >= 0.0 and d4 <= d3:
            return 0.0, 1.0, 0.0
        # each edge region only where the edge has a length (a repeated vertex makes d1 = d3 =
        # 0 and 0 / 0 here; numba raises on a division by zero)
        vc = d1 * d4 - d3 * d2
        if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:
            v = d1 / (d1 - d3)
            return 1.0 - v, v, 0.0
        d5 = -(abx * S[c, 0] + aby * S[c, 1] + abz * S[c, 2])
        d6 = -(acx * S[c, 0] + acy * S[c, 1] + acz * S[c, 2])
        if d6 >= 0.0 and d5 <= d6:
            return 0.0, 0.0, 1.0
        vb = d5 * d2 - d1 * d6
        if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
            w = d2 / (d2 - d6)
            return 1.0 - w, 0.0, w
        va = d3 * d6 - d5 * d4
        if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            return 0.0, 1.0 - w, w
        den = va + vb + vc
        if not den > 0.0:  # a degenerate triangle (round-off): its first vertex
            return 1.0, 0.0, 0.0
        v, w = vb / den, vc / den
        return 1.0 - v - w, v, w

    @_jit
    def _reduce(F, I, m):
        """Replace the simplex (``F`` rows SIMPLEX, ON_A, ON_B: m vertices) by the smallest
        face holding its closest point to the origin, moved to the front, with its vertices'
        weights in row WEIGHTS. Returns (new m, inside): inside means the origin is in the
        tetrahedron."""
        if m == 2:
            ex, ey, ez = F[1, 0] - F[0, 0], F[1, 1] - F[0, 1], F[1, 2] - F[0, 2]
            den = ex * ex + ey * ey + ez * ez
            t = 0.0
            if den > 0.0:
                t = -(F[0, 0] * ex + F[0, 1] * ey + F[0, 2] * ez) / den
            t = min(max(t, 0.0), 1.0)
            I[IDX], I[IDX + 1] = 0, 1
            F[WEIGHTS, 0], F[WEIGHTS, 1] = 1.0 - t, t
            k = 2
        elif m == 3:
            F[WEIGHTS, 0], F[WEIGHTS, 1], F[WEIGHTS, 2] = _closest_on_triangle(F, 0, 1, 2)
            I[IDX], I[IDX + 1], I[IDX + 2] = 0, 1, 2
            k = 3
        else:
            # the faces the origin lies outside of (every face of a flat tetrahedron): the
            # closest of their closest points
            best = math.inf
            found = False
            for f in range(4):
                a, b, c = (f + 1) % 4, (f + 2) % 4, (f + 3) % 4
                ux, uy, uz = F[b, 0] - F[a, 0], F[b, 1] - F[a, 1], F[b, 2] - F[a, 2]
                vx, vy, vz = F[c, 0] - F[a, 0], F[c, 1] - F[a, 1], F[c, 2] - F[a, 2]
                nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
                fx, fy, fz = F[f, 0] - F[a, 0], F[f, 1] - F[a, 1], F[f, 2] - F[a, 2]
                s_origin = -(nx * F[a, 0] + ny * F[a, 1] + nz * F[a, 2])
                s_other = nx * fx + ny * fy + nz * fz
                scale = math.sqrt((nx * nx + ny * ny + nz * nz) * (fx * fx + fy * fy + fz * fz))
                flat = abs(s_other) <= 1e-12 * scale
                if not flat and s_origin * s_other >= 0.0:
                    continue  # the origin is on the inner side of this face
                found = True
                l0, l1, l2 = _closest_on_triangle(F, a, b, c)
                x = l0 * F[a, 0] + l1 * F[b, 0] + l2 * F[c, 0]
                y = l0 * F[a, 1] + l1 * F[b, 1] + l2 * F[c, 1]
                z = l0 * F[a, 2] + l1 * F[b, 2] + l2 * F[c, 2]
                d2 = x * x + y * y + z * z
                if d2 < best:
                    best = d2
                    I[IDX], I[IDX + 1], I[IDX + 2] = a, b, c
                    F[WEIGHTS, 0], F[WEIGHTS, 1], F[WEIGHTS, 2] = l0, l1, l2
            if not found:
                return 4, True
            k = 3
        # the vertices with positive weight (their rows in I[IDX:], weights in column 0 of
        # the SCRATCH rows)
        n = 0
        for i in range(k):
            if F[WEIGHTS, i] > 0.0:
                I[IDX + n] = I[IDX + i]
                F[SCRATCH + n, 0] = F[WEIGHTS, i]
                n += 1
        if n == 0:  # round-off: keep the first vertex
            F[SCRATCH, 0] = 1.0
            n = 1
        # rows increase except where a tetrahedron's face wraps past row 3: sort them (with
        # their weights) so that the moves to the front never overwrite a row still to move
        for i in range(1, n):
            j, w = I[IDX + i], F[SCRATCH + i, 0]
            r = i
            while r > 0 and I[IDX + r - 1] > j:
                I[IDX + r], F[SCRATCH + r, 0] = I[IDX + r - 1], F[SCRATCH + r - 1, 0]
                r -= 1
            I[IDX + r], F[SCRATCH + r, 0] = j, w
        for i in range(n):
            j = I[IDX + i]
            if j != i:
                for r in range(3):
                    F[i, r] = F[j, r]
                    F[ON_A + i, r] = F[ON_A + j, r]
                    F[ON_B + i, r] = F[ON_B + j, r]
            F[WEIGHTS, i] = F[SCRATCH + i, 0]
        return n, False

    @_jit
    def _depth_in_tetrahedron(F):
        """The distance from the origin to the nearest face plane of the simplex tetrahedron
        (rows 0-3 of ``F``) that contains it [m]: the tetrahedron lies in the Minkowski
        difference, so the shapes must move at least this far apart (0 if it is flat)."""
        depth = math.inf
        for f in range(4):
            a, b, c = (f + 1) % 4, (f + 2) % 4, (f + 3) % 4
            ux, uy, uz = F[b, 0] - F[a, 0], F[b, 1] - F[a, 1], F[b, 2] - F[a, 2]
            vx, vy, vz = F[c, 0] - F[a, 0], F[c, 1] - F[a, 1], F[c, 2] - F[a, 2]
            nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
            if not norm > 0.0:
                return 0.0
            depth = min(depth, abs(nx * F[a, 0] + ny * F[a, 1] + nz * F[a, 2]) / norm)
        return depth

    @_jit
    def gjk_distance(F, I, verts, adj, stop_above):
        """Distance between the shapes loaded as a and b (:func:`set_body`, :func:`set_box`;
        ``verts`` and ``adj``: the vertices and vertex graph of :func:`pack_shapes`), or the
        proof that it is at least ``stop_above`` [m] (``math.inf``: always the distance).

        Returns (status, distance, lower bound) [m]: status :data:`SEPARATED` with the witness
        points in rows WITNESS_A (on a) and WITNESS_B (on b) of ``F``, or :data:`OVERLAP`
        (touching or penetrating, within :data:`CONTACT`: ask coal for the depth). The lower
        bound is certified (the gap of a separating plane, 0 when none was found) for either
        status. With :data:`OVERLAP` the distance is <= 0: minus a certified lower bound on
        the penetration depth (the origin's distance to the nearest face of a tetrahedron of
        the Minkowski difference that holds it; 0 when GJK stopped at contact).
        Status :data:`ABOVE`: a separating plane with a positive gap >= ``stop_above`` was
        found (the lower bound returned; distance: GJK's current upper bound, no witness
        points), so the search stopped there. A caller that only needs "is it farther than
        x?" (a certificate, or a closest-pair search that already holds a pair at x) gets the
        same answer as from the full distance, in fewer iterations.
        Each support search starts from the previous one's vertex (the first from an axis
        start vertex), so that a query depends on its own arguments only.
        """
        ta, tb = ROT + 3, ROT + 7
        # first direction: between the shape frames' origins
        dx, dy, dz = F[ta, 0] - F[tb, 0], F[ta, 1] - F[tb, 1], F[ta, 2] - F[tb, 2]
        if dx == 0.0 and dy == 0.0 and dz == 0.0:
            dx = 1.0
        ax, ay, az, ha = support(F, I, 0, verts, adj, -dx, -dy, -dz, -1)
        bx, by, bz, hb = support(F, I, 1, verts, adj, dx, dy, dz, -1)
        F[ON_A, 0], F[ON_A, 1], F[ON_A, 2] = ax, ay, az
        F[ON_B, 0], F[ON_B, 1], F[ON_B, 2] = bx, by, bz
        vx, vy, vz = ax - bx, ay - by, az - bz
        F[0, 0], F[0, 1], F[0, 2] = vx, vy, vz
        F[WEIGHTS, 0] = 1.0
        m = 1
        vv = vx * vx + vy * vy + vz * vz
        lower = 0.0
        for _ in range(MAX_ITERATIONS):
            if vv <= CONTACT * CONTACT:
                return OVERLAP, math.sqrt(vv), lower
            ax, ay, az, ha = support(F, I, 0, verts, adj, -vx, -vy, -vz, ha)
            bx, by, bz, hb = support(F, I, 1, verts, adj, vx, vy, vz, hb)
            wx, wy, wz = ax - bx, ay - by, az - bz
            vw = vx * wx + vy * wy + vz * wz
            norm = math.sqrt(vv)
            if vw > 0.0:
                lower = max(lower, vw / norm)
                if lower >= stop_above:
                    return ABOVE, norm, lower
            if vv - vw <= TOLERANCE * norm:
                break  # the upper and lower bounds along v meet
            F[ON_A + m, 0], F[ON_A + m, 1], F[ON_A + m, 2] = ax, ay, az
            F[ON_B + m, 0], F[ON_B + m, 1], F[ON_B + m, 2] = bx, by, bz
            F[m, 0], F[m, 1], F[m, 2] = wx, wy, wz
            m += 1
            m, inside = _reduce(F, I, m)
            if inside:
                return OVERLAP, -_depth_in_tetrahedron(F), lower
            nx = ny = nz = 0.0
            for i in range(m):
                nx += F[WEIGHTS, i] * F[i, 0]
                ny += F[WEIGHTS, i] * F[i, 1]
                nz += F[WEIGHTS, i] * F[i, 2]
            nvv = nx * nx + ny * ny + nz * nz
            if nvv >= vv:
                vv = nvv
                break  # no progress left at double precision
            vx, vy, vz, vv = nx, ny, nz, nvv
        if vv <= CONTACT * CONTACT:
            return OVERLAP, math.sqrt(vv), lower
        for r in range(3):
            F[WITNESS_A, r] = 0.0
            F[WITNESS_B, r] = 0.0
        for i in range(m):
            for r in range(3):
                F[WITNESS_A, r] += F[WEIGHTS, i] * F[ON_A + i, r]
                F[WITNESS_B, r] += F[WEIGHTS, i] * F[ON_B + i, r]
        return SEPARATED, math.sqrt(vv), lower
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    gjk_distance = None
