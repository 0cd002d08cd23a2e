"""Conservative sphere covers of a robot's convex collision bodies.

Each collision body (a convex hull, a box, a cylinder, a sphere or a capsule, see
:class:`cbfinc.robots.robot.CollisionBody`) is covered by a few spheres whose union contains it,
so that a configuration whose spheres are free of the obstacles has free hulls too. The covers
are built once per robot object (:func:`robot_sphere_cover`, cached in memory; build times in
docs/performance.md) and are deterministic: the build's only sample points are a fixed, seeded set.

The scheme (:func:`cover_polytope`) and why it is conservative
-------------------------------------------------------------
A convex polytope P = conv(V) is cut recursively by planes into convex pieces Q_1..Q_S, and
piece Q_i gets the sphere centred at c_i with radius r_i = max over the vertices v of Q_i of
|v − c_i| (plus 1e-9 m for rounding).

1. *The pieces cover P.* A plane n·x = t splits a piece Q into Q⁻ = Q ∩ {n·x ≤ t} and
   Q⁺ = Q ∩ {n·x ≥ t}; every point of Q lies in one of the two closed half-spaces, so
   Q = Q⁻ ∪ Q⁺, and by induction P = Q_1 ∪ … ∪ Q_S.
2. *Each piece's vertices are known exactly.* With Q = conv(W), the set
   W⁻ = {w ∈ W : n·w ≤ t} ∪ {the point where the segment [a, b] meets the plane, for every
   a ∈ W with n·a < t and b ∈ W with n·b > t} lies in Q⁻ (each point is a convex combination of
   points of Q and satisfies n·x ≤ t), and it contains every vertex of Q⁻ (a vertex of Q⁻ is
   either a vertex of Q in the half-space or where an edge of Q crosses the plane; an edge is
   one of the segments [a, b]). Hence Q⁻ = conv(W⁻) (likewise Q⁺). Pruning W⁻ to its hull
   vertices (qhull) keeps conv(W⁻) unchanged; where qhull fails (a flat piece) all points are kept.
3. *Each sphere contains its piece.* A ball is convex and holds every vertex of Q_i, so it holds
   conv(vertices) = Q_i. With 1., the union of the balls contains P.

Which piece to cut and where only changes the slack, never the conservativeness: the piece whose
ball has the most volume outside P is cut next, through the middle of its extent across whichever
of its three principal axes leaves the two children's balls the least volume outside P (measured
on 256 fixed points of the unit ball). The centre c_i is the near-minimal enclosing ball's
(Bădoiu–Clarkson iterations); r_i is then exact for that centre, whatever their accuracy.

Primitives: a box is its 8 corners' polytope; a cylinder is replaced by the 16-gon prism that
circumscribes it (it contains the cylinder: its inscribed circle is the cylinder's); a sphere is
its own cover (exact); a capsule (segment ⊕ ball of radius r) is covered by k balls centred at
evenly spaced points of its segment, spacing d, each of radius √(r² + d²/4): a capsule point x at
distance ≤ r from its nearest segment point p, with x − p ⟂ the axis when p is inside the segment,
is within √(r² + d²/4) of the centre nearest to p (|p − s| ≤ d/2 along the axis); when p is an
end, that end is a centre and |x − p| ≤ r.

The slack (:func:`estimate_slack`) is the volume of the union outside the body, estimated by a
seeded Monte Carlo over the union's bounding box, and reported with the body's exact volume.
"""

from __future__ import annotations

import heapq
import weakref
from dataclasses import dataclass

import coal
import numpy as np

from cbfinc.errors import InvalidInputError
from cbfinc.robots.robot import CollisionBody, Robot

#: Rounding margin added to every radius [m]: the cut points are computed in floating point.
RADIUS_MARGIN = 1e-9

#: Default sizing of a body's cover: one sphere per SPACING of its bounding-sphere diameter,
#: between MIN_SPHERES and MAX_SPHERES (a Panda link: 16-32; a finger pad: 2-3).
SPACING = 0.01
MIN_SPHERES = 2
MAX_SPHERES = 32

#: Sides of the prism that stands in for a cylinder.
CYLINDER_SIDES = 16


@dataclass(frozen=True)
class BodyCover:
    """The spheres covering one collision body, in its joint's frame.

    Attributes:
        body: the body's name (``CollisionBody.name``).
        link: the URDF link it belongs to.
        joint: pinocchio joint index the spheres move with.
        centers: (S, 3) sphere centres in the joint frame [m].
        radii: (S,) sphere radii [m].
        body_volume: the body's exact volume [m³] (hull, box, cylinder, sphere or capsule).
    """

    body: str
    link: str
    joint: int
    centers: np.ndarray
    radii: np.ndarray
    body_volume: float


@dataclass(frozen=True)
class RobotSphereCover:
    """Every collision body's cover, in the robot's body order, plus flat arrays for kernels.

    Attributes:
        bodies: one :class:`BodyCover` per ``robot.bodies`` entry.
        centers: (N, 3) all sphere centres, body after body, in their joint frames [m].
        radii: (N,) their radii [m].
        body_index: (N,) index of the body each sphere covers.
        joint: (N,) pinocchio joint index each sphere moves with.
        body_start: (B + 1,) body i's spheres are ``centers[body_start[i]:body_start[i + 1]]``.
        bound_centers: (B, 3) per body, the centre of a ball holding all its spheres (the body's
            bounding-sphere centre), in its joint frame [m]: a check tests it first.
        bound_radii: (B,) that ball's radius [m] (≥ the body's bounding sphere's: the cover's
            balls may reach past it).
    """

    bodies: tuple[BodyCover, ...]
    centers: np.ndarray
    radii: np.ndarray
    body_index: np.ndarray
    joint: np.ndarray
    body_start: np.ndarray
    bound_centers: np.ndarray
    bound_radii: np.ndarray


# ------------------------------------------------------------------ one polytope
def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The vertices W of conv(points) and (E, 2) index pairs into W that include every edge of
    the hull (the edges of qhull's triangulated facets). Where qhull cannot build a hull (a flat
    or tiny piece) all points come back with all pairs: extra points of the piece and extra
    segments between them never lose conservativeness (module docstring, step 2)."""
    from scipy.spatial import ConvexHull, QhullError  # 0.25 s to import: only where built

    def every_pair(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i, k = np.triu_indices(len(W), 1)
        return W, np.stack([i, k], axis=1)

    if len(points) <= 4:
        return every_pair(np.unique(points, axis=0))
    try:
        hull = ConvexHull(points)
    except QhullError:
        return every_pair(np.unique(points, axis=0))
    keep = np.sort(hull.vertices)
    remap = np.full(len(points), -1)
    remap[keep] = np.arange(len(keep))
    tri = remap[hull.simplices]
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    return points[keep], edges


def _cut(W: np.ndarray, E: np.ndarray, n: np.ndarray, t: float
         ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """conv(W) ∩ {n·x ≤ t} and conv(W) ∩ {n·x ≥ t}, each as :func:`_hull`'s (vertices, edges)
    (see the module's proof, step 2; ``E`` holds every edge of conv(W))."""
    s = W @ n - t
    a, b = s[E[:, 0]], s[E[:, 1]]
    crossing = (a < 0.0) & (b > 0.0) | (a > 0.0) & (b < 0.0)
    ea, eb = E[crossing, 0], E[crossing, 1]
    lam = (s[ea] / (s[ea] - s[eb]))[:, None]
    cross = W[ea] + lam * (W[eb] - W[ea])
    below = _hull(np.concatenate([W[s <= 0.0], cross]))
    above = _hull(np.concatenate([W[s >= 0.0], cross]))
    return below, above


def _ball(W: np.ndarray, iterations: int = 60) -> tuple[np.ndarray, float]:
    """A ball holding every point of (P, 3) ``W``: centre near the minimal enclosing ball's
    (Bădoiu–Clarkson: step towards the farthest point by 1/(k+1)), radius exact for it."""
    c = 0.5 * (W.min(axis=0) + W.max(axis=0))
    for k in range(1, iterations + 1):
        far = W[np.argmax(np.einsum("ij,ij->i", W - c, W - c))]
        c = c + (far - c) / (k + 1)
    # the bounding-box centre can beat the iterate on a few points: keep the smaller ball
    c_box = 0.5 * (W.min(axis=0) + W.max(axis=0))
    r = float(np.sqrt(np.max(np.einsum("ij,ij->i", W - c, W - c))))
    r_box = float(np.sqrt(np.max(np.einsum("ij,ij->i", W - c_box, W - c_box))))
    if r_box < r:
        c, r = c_box, r_box
    return c, r + RADIUS_MARGIN


def _quick_ball(W: np.ndarray) -> tuple[np.ndarray, float]:
    """The bounding-box-centred ball holding ``W`` (to compare cuts): centre, radius [m]."""
    c = 0.5 * (W.min(axis=0) + W.max(axis=0))
    return c, float(np.sqrt(np.max(np.einsum("ij,ij->i", W - c, W - c))))


#: Fixed points uniform in the unit ball (seeded: the build is deterministic) that measure how
#: much of a ball lies outside the polytope, to choose which piece to cut and where.
_UNIT_BALL = np.random.default_rng(0).normal(size=(256, 3))
_UNIT_BALL *= (np.random.default_rng(1).uniform(size=(256, 1)) ** (1 / 3)
               / np.linalg.norm(_UNIT_BALL, axis=1, keepdims=True))


class _Outside:
    """∝ the volume of a ball outside the polytope {x : Ax + d <= 0}: r³ × the fraction of
    :data:`_UNIT_BALL` that lands outside (a proxy of the cover's slack)."""

    def __init__(self, W: np.ndarray) -> None:
        from scipy.spatial import ConvexHull, QhullError

        try:
            eq = ConvexHull(W).equations
        except QhullError:  # a flat polytope: every ball is all outside it
            eq = np.zeros((1, 4))
            eq[0, 3] = 1.0
        self.A = np.ascontiguousarray(eq[:, :3].T)
        self.d = eq[:, 3]

    def __call__(self, c: np.ndarray, r: float) -> float:
        # only the facets the ball reaches past can put a point of it outside
        near = c @ self.A + self.d + r > 0.0
        if not near.any():
            return 0.0
        X = c + r * _UNIT_BALL
        return r ** 3 * float(np.mean(np.any(X @ self.A[:, near] + self.d[near] > 0.0, axis=1)))


def _best_cut(W: np.ndarray, E: np.ndarray, outside: _Outside
              ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Cut conv(W) through the middle of its extent along one of its principal axes: the axis
    whose two children's (bounding-box-centred) balls leave the least volume outside the
    polytope; both children as (W, E)."""
    _, _, axes = np.linalg.svd(W - W.mean(axis=0), full_matrices=False)
    best = None
    for n in axes:
        p = W @ n
        below, above = _cut(W, E, n, float(0.5 * (p.min() + p.max())))
        if len(below[0]) == 0 or len(above[0]) == 0:
            continue
        cost = outside(*_quick_ball(below[0])) + outside(*_quick_ball(above[0]))
        if best is None or cost < best[0]:
            best = (cost, below, above)
    if best is None:  # a single point: nothing to cut
        raise ValueError("piece cannot be cut")
    return best[1], best[2]


def cover_polytope(vertices: np.ndarray, n_spheres: int) -> tuple[np.ndarray, np.ndarray]:
    """Spheres whose union contains conv(``vertices``) (the module docstring has the proof).

    Args:
        vertices: (V, 3) points whose convex hull is the body [m] (interior points allowed).
        n_spheres: how many spheres (≥ 1); fewer come back only when a piece cannot be cut.

    Returns:
        centers (S, 3) [m] and radii (S,) [m], the ball reaching farthest outside first.
    """
    V = np.asarray(vertices, dtype=float).reshape(-1, 3)
    if len(V) == 0 or not np.all(np.isfinite(V)):
        raise InvalidInputError(f"vertices: need finite (V, 3) points, got shape {V.shape}")
    if n_spheres < 1:
        raise InvalidInputError(f"n_spheres: must be >= 1, got {n_spheres}")
    W, E = _hull(V)
    outside = _Outside(W)
    c, r = _ball(W)
    # max-heap on the ball's volume outside the polytope (ties broken by insertion order:
    # deterministic); each piece: (-outside, order, centre, radius, vertices, edges)
    heap = [(-outside(c, r), 0, c, r, W, E)]
    counter = 1
    done: list[tuple] = []
    while heap and len(heap) + len(done) < n_spheres:
        piece = heapq.heappop(heap)
        try:
            children = _best_cut(piece[4], piece[5], outside)
        except ValueError:
            done.append(piece)
            continue
        for Wc, Ec in children:
            cc, rr = _ball(Wc)
            heapq.heappush(heap, (-outside(cc, rr), counter, cc, rr, Wc, Ec))
            counter += 1
    pieces = sorted(heap + done, key=lambda p: (p[0], p[1]))
    centers = np.array([p[2] for p in pieces])
    radii = np.array([p[3] for p in pieces])
    return centers, radii


# ------------------------------------------------------------------ bodies
def default_sphere_count(radius: float) -> int:
    """Spheres for a body whose bounding sphere has ``radius`` [m]: one per :data:`SPACING` of
    its diameter, clipped to [:data:`MIN_SPHERES`, :data:`MAX_SPHERES`]."""
    return int(np.clip(np.ceil(2.0 * radius / SPACING), MIN_SPHERES, MAX_SPHERES))


def _placed(body: CollisionBody, local: np.ndarray) -> np.ndarray:
    """(P, 3) shape-frame points in the body's joint frame."""
    M = body.placement
    return local @ M[:3, :3].T + M[:3, 3]


def _prism(radius: float, half_length: float) -> np.ndarray:
    """(2·CYLINDER_SIDES, 3) vertices of the prism circumscribing a z-axis cylinder."""
    ang = 2.0 * np.pi * np.arange(CYLINDER_SIDES) / CYLINDER_SIDES
    R = radius / np.cos(np.pi / CYLINDER_SIDES)  # the polygon's inscribed circle is the disc's
    ring = np.stack([R * np.cos(ang), R * np.sin(ang)], axis=1)
    return np.concatenate([np.c_[ring, np.full(CYLINDER_SIDES, z)] for z in
                           (-half_length, half_length)])


def body_volume(body: CollisionBody) -> float:
    """The exact volume of a collision body [m³]."""
    s = body.shape
    if isinstance(s, coal.Box):
        return float(np.prod(2.0 * np.asarray(s.halfSide, dtype=float)))
    if isinstance(s, coal.Cylinder):
        return float(np.pi * s.radius ** 2 * 2.0 * s.halfLength)
    if isinstance(s, coal.Sphere):
        return float(4.0 / 3.0 * np.pi * s.radius ** 3)
    if isinstance(s, coal.Capsule):
        return float(np.pi * s.radius ** 2 * 2.0 * s.halfLength + 4.0 / 3.0 * np.pi * s.radius ** 3)
    from scipy.spatial import ConvexHull

    return float(ConvexHull(body.points).volume)


def inside_body(body: CollisionBody, X: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """(P,) whether each of (P, 3) joint-frame points ``X`` [m] lies in the body (within
    ``tol`` [m])."""
    M = body.placement
    L = (X - M[:3, 3]) @ M[:3, :3]  # into the shape frame
    s = body.shape
    if isinstance(s, coal.Box):
        return np.all(np.abs(L) <= np.asarray(s.halfSide, dtype=float) + tol, axis=1)
    if isinstance(s, coal.Cylinder):
        return ((np.hypot(L[:, 0], L[:, 1]) <= s.radius + tol)
                & (np.abs(L[:, 2]) <= s.halfLength + tol))
    if isinstance(s, coal.Sphere):
        return np.linalg.norm(L, axis=1) <= s.radius + tol
    if isinstance(s, coal.Capsule):
        z = np.clip(L[:, 2], -s.halfLength, s.halfLength)
        return np.linalg.norm(L - np.c_[np.zeros((len(L), 2)), z], axis=1) <= s.radius + tol
    from scipy.spatial import ConvexHull

    eq = ConvexHull(body.points).equations  # outward normals: n·x + d <= 0 inside
    return np.all(X @ eq[:, :3].T + eq[:, 3] <= tol, axis=1)


def cover_body(body: CollisionBody, n_spheres: int | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (S, 3), radii (S,), joint frame [m]) whose union contains ``body``.

    Args:
        body: the collision body.
        n_spheres: how many (default :func:`default_sphere_count` of its bounding sphere).
    """
    n = default_sphere_count(body.sphere_radius) if n_spheres is None else int(n_spheres)
    s = body.shape
    if isinstance(s, coal.Sphere):  # exact
        return _placed(body, np.zeros((1, 3))), np.array([s.radius + RADIUS_MARGIN])
    if isinstance(s, coal.Capsule):
        k = max(n, 2)
        z = np.linspace(-s.halfLength, s.halfLength, k)
        d = 2.0 * s.halfLength / (k - 1)
        r = np.sqrt(s.radius ** 2 + 0.25 * d ** 2) + RADIUS_MARGIN
        return _placed(body, np.c_[np.zeros((k, 2)), z]), np.full(k, r)
    if isinstance(s, coal.Cylinder):
        return cover_polytope(_placed(body, _prism(s.radius, s.halfLength)), n)
    # a hull's points, or a box's 8 corners (CollisionBody.points)
    return cover_polytope(body.points, n)


def estimate_slack(body: CollisionBody, centers: np.ndarray, radii: np.ndarray, *,
                   samples: int = 200_000, seed: int = 0) -> tuple[float, float]:
    """The volume of the union of the balls outside ``body`` [m³], by Monte Carlo.

    ``samples`` points uniform in the union's bounding box (seeded: the same figure every run);
    the estimate's standard error is about box volume·√(p(1 − p)/samples).

    Returns:
        (slack volume [m³], its standard error [m³]).
    """
    rng = np.random.default_rng(seed)
    lo = (centers - radii[:, None]).min(axis=0)
    hi = (centers + radii[:, None]).max(axis=0)
    X = rng.uniform(lo, hi, size=(samples, 3))
    in_union = np.zeros(samples, dtype=bool)
    for c, r in zip(centers, radii, strict=True):
        in_union |= np.einsum("ij,ij->i", X - c, X - c) <= r * r
    extra = in_union & ~inside_body(body, X)
    box = float(np.prod(hi - lo))
    p = float(extra.mean())
    return box * p, box * float(np.sqrt(p * (1.0 - p) / samples))


# ------------------------------------------------------------------ robots
# The default cover per robot object: built once (deterministic), reused by every check.
_COVERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def build_robot_sphere_cover(robot: Robot, n_spheres: int | None = None) -> RobotSphereCover:
    """Cover every collision body of ``robot`` (``n_spheres`` each, default by size)."""
    covers = []
    for b in robot.bodies:
        c, r = cover_body(b, n_spheres)
        for a in (c, r):
            a.flags.writeable = False
        covers.append(BodyCover(b.name, b.link, b.joint, c, r, body_volume(b)))
    centers = np.ascontiguousarray(np.concatenate([c.centers for c in covers]))
    radii = np.ascontiguousarray(np.concatenate([c.radii for c in covers]))
    index = np.concatenate([np.full(len(c.radii), i, dtype=np.int64)
                            for i, c in enumerate(covers)])
    joint = np.concatenate([np.full(len(c.radii), c.joint, dtype=np.int64) for c in covers])
    start = np.concatenate([[0], np.cumsum([len(c.radii) for c in covers])]).astype(np.int64)
    bound_c = np.array([b.sphere_center for b in robot.bodies], dtype=float)
    bound_r = np.array([float(np.max(np.linalg.norm(c.centers - bc, axis=1) + c.radii))
                        for c, bc in zip(covers, bound_c, strict=True)])
    for a in (centers, radii, index, joint, start, bound_c, bound_r):
        a.flags.writeable = False
    return RobotSphereCover(tuple(covers), centers, radii, index, joint, start, bound_c,
                            bound_r)


def robot_sphere_cover(robot: Robot) -> RobotSphereCover:
    """The default sphere cover of ``robot``, built on first use and kept with the robot object."""
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot: must be a Robot, got {type(robot).__name__}")
    if robot not in _COVERS:
        _COVERS[robot] = build_robot_sphere_cover(robot)
    return _COVERS[robot]
