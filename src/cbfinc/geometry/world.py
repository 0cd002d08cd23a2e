"""Exact signed distances and collision checks between a robot and a scene of boxes and a floor.

:class:`CollisionWorld` puts the robot's convex bodies and the scene's obstacles into one pinocchio
``GeometryModel`` and answers queries with coal's GJK/EPA on the pairs that matter.

Why it is fast: an all-pairs coal call for the Panda (17 bodies × 9 obstacles) takes ~136 µs, most
of it on pairs that are far apart. Each body has a bounding sphere (see
:class:`cbfinc.robots.robot.CollisionBody`); the signed distance from that sphere to a box or the
floor is a *lower bound* on the body's signed distance (a convex body inside a sphere is never
closer, nor deeper, than the sphere). Pairs are evaluated exactly in increasing order of their
bound, and the search stops as soon as the next bound exceeds the best exact distance found. The
answer is therefore identical to the all-pairs minimum (tests check this on random configurations).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from cbfinc.errors import InvalidInputError
from cbfinc.robots.robot import Robot

#: ``Clearance.obstacle`` value for the floor.
FLOOR = -1


@dataclass(frozen=True)
class Clearance:
    """The closest pair between the robot and the scene (or between two robot bodies).

    Attributes:
        distance: signed distance [m]; negative when penetrating.
        body: index of the robot body (into ``robot.bodies``) holding the witness ``p_robot``.
        link: that body's link name.
        obstacle: box index in the scene, :data:`FLOOR` for the floor; for a self pair, the
            index of the other robot body.
        is_self: True for a robot-robot pair.
        p_robot: (3,) witness point on the robot body, world frame [m].
        p_other: (3,) witness point on the obstacle (or the other body), world frame [m].
        normal: (3,) unit vector along which moving the robot point increases the distance;
            ``p_robot − p_other = distance · normal`` (so it points from ``p_other`` to
            ``p_robot`` when separated, and the other way when penetrating).
        grad_q: (n,) gradient of ``distance`` with respect to q [m/rad]: nᵀ J(p_robot), minus
            nᵀ J(p_other) for a self pair; None when not requested.
    """

    distance: float
    body: int
    link: str
    obstacle: int
    is_self: bool
    p_robot: np.ndarray
    p_other: np.ndarray
    normal: np.ndarray
    grad_q: np.ndarray | None


@dataclass(frozen=True)
class ClearanceBatch:
    """Scene clearances of N configurations (see :meth:`CollisionWorld.clearance_batch`).

    Attributes:
        distance: (N,) signed distances [m].
        grad_q: (N, n) gradients [m/rad].
        body: (N,) robot body index of each witness.
        obstacle: (N,) obstacle index (:data:`FLOOR` for the floor).
    """

    distance: np.ndarray
    grad_q: np.ndarray
    body: np.ndarray
    obstacle: np.ndarray


class CollisionWorld:
    """A robot and a scene, ready for many distance and collision queries.

    Args:
        robot: the robot.
        scene: the scene (boxes, optional floor at z = 0, optional constant box velocities).
        t: the scene time [s] at which boxes are placed; change it with :meth:`set_time` or the
            ``t`` argument of each query.

    The object caches pinocchio data; it is not safe to share one instance between threads.
    """

    def __init__(self, robot: Robot, scene, t: float = 0.0) -> None:
        self.robot = robot
        self.scene = scene
        self._model = robot.model
        self._data = robot.model.createData()
        n_bodies = len(robot.bodies)
        gm = pin.GeometryModel()
        for b in robot.bodies:
            gm.addGeometryObject(
                pin.GeometryObject(b.name, b.joint, pin.SE3(b.placement), b.shape)
            )
        self._n_boxes = len(scene.boxes)
        self._box_half = np.array(scene.half_extents, dtype=float).reshape(-1, 3)
        self._box_rot = np.array(scene.rotations, dtype=float).reshape(-1, 3, 3)
        self._box_c0 = np.array(scene.centers, dtype=float).reshape(-1, 3)
        self._box_vel = np.array(scene.velocities, dtype=float).reshape(-1, 3)
        self._moving = bool(np.any(self._box_vel != 0.0))
        self._box_geom = []
        for k in range(self._n_boxes):
            shape = coal.Box(*(2.0 * self._box_half[k]))
            gid = gm.addGeometryObject(
                pin.GeometryObject(
                    f"box{k}", 0, pin.SE3(self._box_rot[k], self._box_c0[k]), shape
                )
            )
            self._box_geom.append(gid)
        self._has_floor = bool(scene.floor)
        floor_gid = -1
        if self._has_floor:
            floor_gid = gm.addGeometryObject(
                pin.GeometryObject(
                    "floor", 0, pin.SE3.Identity(), coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
                )
            )
        # scene pairs: (body, obstacle column); column n_boxes is the floor
        n_cols = self._n_boxes + (1 if self._has_floor else 0)
        self._scene_pair = -np.ones((n_bodies, n_cols), dtype=int)
        for i in range(n_bodies):
            for k in range(n_cols):
                if k == self._n_boxes:
                    if i in robot.floor_exempt:
                        continue
                    gid = floor_gid
                else:
                    gid = self._box_geom[k]
                gm.addCollisionPair(pin.CollisionPair(i, gid))
                self._scene_pair[i, k] = len(gm.collisionPairs) - 1
        self._self_pair_index = np.array(
            [len(gm.collisionPairs) + m for m in range(len(robot.self_pairs))], dtype=int
        )
        for a, b in robot.self_pairs:
            gm.addCollisionPair(pin.CollisionPair(int(a), int(b)))
        self._gm = gm
        self._gd = pin.GeometryData(gm)
        # A tight GJK tolerance: with coal's default (1e-6 relative) and pinocchio's warm start
        # from the previous query, distances depended on call history by ~1e-6 m and one
        # stale guess hid a 4 mm self-overlap; 1e-9 fixes both at no measurable cost.
        for req in self._gd.distanceRequests:
            req.enable_signed_distance = True
            req.gjk_tolerance = 1e-9
        for req in self._gd.collisionRequests:
            req.gjk_tolerance = 1e-9
        self._body_joint = np.array([b.joint for b in robot.bodies], dtype=int)
        self._body_center = np.array([b.sphere_center for b in robot.bodies])
        self._body_radius = np.array([b.sphere_radius for b in robot.bodies])
        self._body_center_h = np.vstack([self._body_center.T, np.ones(n_bodies)])  # (4, B)
        self._center_rows = 4 * self._body_joint[None, :] + np.arange(3)[:, None]  # (3, B)
        self._center_cols = np.broadcast_to(np.arange(n_bodies), (3, n_bodies))
        self._floor_ok = np.ones(n_bodies, dtype=bool)
        self._floor_ok[list(robot.floor_exempt)] = False
        self._self_a = robot.self_pairs[:, 0].copy()
        self._self_b = robot.self_pairs[:, 1].copy()
        self._self_rsum = self._body_radius[self._self_a] + self._body_radius[self._self_b]
        self._pairs_flat = self._scene_pair.ravel()
        self._n_cols = n_cols
        # stacked rotations (3, 3K): centres @ stack gives box-frame coordinates for all boxes
        # component-major: column a*K + k is axis a of box k
        self._box_rot_stack = self._box_rot.transpose(1, 2, 0).reshape(3, -1)
        self._floor_inf = np.where(self._floor_ok, 0.0, np.inf)
        self._body_radius_col = self._body_radius[:, None]
        self._box_half_flat = self._box_half.T.ravel()
        self._t = None
        self._box_c = self._box_c0.copy()
        self._update_box_offsets()
        self.set_time(t)

    def _update_box_offsets(self) -> None:
        """Box centres in their own frames, (3K,): subtracted after the stacked rotation."""
        self._box_offset = np.einsum("ki,kij->kj", self._box_c, self._box_rot).T.ravel()

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Scene time [s] at which the boxes are currently placed."""
        return self._t

    def set_time(self, t: float) -> None:
        """Place moving boxes at their position at time ``t`` [s] (no-op for a static scene)."""
        if t == self._t:
            return
        self._t = t
        if not self._moving:
            return
        self._box_c = self._box_c0 + self._box_vel * t
        self._update_box_offsets()
        for k, gid in enumerate(self._box_geom):
            self._gm.geometryObjects[gid].placement = pin.SE3(self._box_rot[k], self._box_c[k])

    def _place(self, q: np.ndarray, t: float | None, jacobians: bool) -> np.ndarray:
        """Run kinematics for q, place the geometry, return (B, 3) world sphere centres."""
        if t is not None and t != self._t:
            self.set_time(t)
        if jacobians:
            pin.computeJointJacobians(self._model, self._data, q)
        else:
            pin.forwardKinematics(self._model, self._data, q)
        pin.updateGeometryPlacements(self._model, self._data, self._gm, self._gd)
        # reading pinocchio's SE3 objects costs ~0.75 µs each: read each joint once
        # (4·J, 4) stacked joint poses; concatenate is the cheapest way to stack them
        H = np.concatenate([M.homogeneous for M in self._data.oMi.tolist()])
        # every body centre through every joint pose in one product, then pick each body's own
        all_c = H @ self._body_center_h
        return all_c[self._center_rows, self._center_cols].T

    def _scene_bounds(self, centers: np.ndarray) -> np.ndarray:
        """(B * n_cols,) lower bounds on every body-obstacle signed distance (inf: not a pair).

        The bound of a body and a box is the signed distance from the body's bounding sphere to
        the box: (point-to-box signed distance of the centre) − radius. All boxes are handled by
        one matrix product with the stacked box rotations, laid out component-major ([x of every
        box | y ... | z ...]) so that the per-axis work is on slices: at this size the fixed cost
        of each NumPy call, not the arithmetic, dominates, and reductions are the dearest calls.
        """
        K = self._n_boxes
        if K:
            e = np.abs(centers @ self._box_rot_stack - self._box_offset)
            e -= self._box_half_flat
            ex, ey, ez = e[:, :K], e[:, K : 2 * K], e[:, 2 * K :]
            p = np.maximum(e, 0.0)
            p *= p
            box_lb = np.sqrt(p[:, :K] + p[:, K : 2 * K] + p[:, 2 * K :])
            box_lb += np.minimum(np.maximum(np.maximum(ex, ey), ez), 0.0)
            if self._has_floor:
                lb = np.concatenate((box_lb, self._floor_mask_z(centers)), axis=1)
            else:
                lb = box_lb
        else:
            lb = self._floor_mask_z(centers)
        lb -= self._body_radius_col
        return lb.ravel()

    def _floor_mask_z(self, centers: np.ndarray) -> np.ndarray:
        """(B, 1) centre heights (the sphere-floor bound before the radius), inf where exempt."""
        return (centers[:, 2] + self._floor_inf)[:, None]

    # ------------------------------------------------------------------ exact search
    def _best_pair(self, bounds: np.ndarray, pair_ids: np.ndarray, stop_below: float = -np.inf):
        """Exact minimum over pairs visited in increasing bound order; (distance, slot, result).

        Stops early once the best distance falls below ``stop_below`` (collision checks need
        only a yes/no).
        """
        gm, gd = self._gm, self._gd
        # Evaluate the pair with the smallest bound first; only pairs whose bound is below the
        # distance found can matter, and there are usually a handful of them, so only those are
        # sorted (sorting and listing all ~150 bounds costs more than the coal calls).
        first = int(bounds.argmin())
        best_res = pin.computeDistance(gm, gd, int(pair_ids[first]))
        best, best_slot = best_res.min_distance, first
        if best < stop_below:
            return best, best_slot, best_res
        cand = np.flatnonzero(bounds < best)
        if len(cand) > 1:
            cand = cand[np.argsort(bounds[cand])]
        for slot, pid, bound in zip(cand.tolist(), pair_ids[cand].tolist(),
                                    bounds[cand].tolist(), strict=True):
            if bound >= best:
                break
            if slot == first:
                continue
            res = pin.computeDistance(gm, gd, pid)
            d = res.min_distance
            if d < best:
                best, best_slot, best_res = d, slot, res
                if best < stop_below:
                    break
        return best, best_slot, best_res

    def distance(self, q: np.ndarray, t: float | None = None) -> float:
        """Minimum signed distance [m] from the robot at (n,) q to the scene (boxes + floor)."""
        if self._n_cols == 0:
            return np.inf
        bounds = self._scene_bounds(self._place(q, t, jacobians=False))
        return self._best_pair(bounds, self._pairs_flat)[0]

    def clearance(self, q: np.ndarray, t: float | None = None, *, gradient: bool = True
                  ) -> Clearance:
        """The closest robot-scene pair at (n,) q, with witness points, normal and ∂d/∂q."""
        if self._n_cols == 0:
            raise InvalidInputError("the scene has no obstacles and no floor: no clearance")
        centers = self._place(q, t, jacobians=gradient)
        bounds = self._scene_bounds(centers)
        d, slot, res = self._best_pair(bounds, self._pairs_flat)
        body, col = divmod(slot, self._n_cols)
        p_robot = np.array(res.getNearestPoint1())
        p_other = np.array(res.getNearestPoint2())
        normal = -np.array(res.normal)  # coal's normal points from the robot to the obstacle
        grad = self._normal_gradient(int(self._body_joint[body]), p_robot, normal) if gradient \
            else None
        return Clearance(
            distance=float(d),
            body=int(body),
            link=self.robot.bodies[body].link,
            obstacle=FLOOR if col == self._n_boxes else int(col),
            is_self=False,
            p_robot=p_robot,
            p_other=p_other,
            normal=normal,
            grad_q=grad,
        )

    def _normal_gradient(self, joint: int, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """nᵀ J_p (n,) for a point on ``joint`` after ``computeJointJacobians`` ran.

        With v_p = v_j + ω × r (r = p − o_j): n·v_p = n·v_j + (r × n)·ω, so the gradient is
        one product of the 6-vector [n; r × n] with the joint's 6×n world-aligned Jacobian.
        """
        if joint == 0:
            return np.zeros(self.robot.n_dof)
        J = pin.getJointJacobian(self._model, self._data, joint, pin.LOCAL_WORLD_ALIGNED)
        r = point - self._data.oMi[joint].translation
        r0, r1, r2 = r.tolist()
        n0, n1, n2 = normal.tolist()
        w = np.array([n0, n1, n2, r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0])
        return w @ J

    def _self_bounds(self, centers: np.ndarray) -> np.ndarray:
        diff = centers[self._self_a] - centers[self._self_b]
        return np.sqrt(np.einsum("pi,pi->p", diff, diff)) - self._self_rsum

    def self_distance(self, q: np.ndarray) -> float:
        """Minimum signed distance [m] between robot bodies that may collide (inf if none)."""
        if len(self._self_a) == 0:
            return np.inf
        centers = self._place(q, None, jacobians=False)
        return self._best_pair(self._self_bounds(centers), self._self_pair_index)[0]

    def self_clearance(self, q: np.ndarray, *, gradient: bool = True) -> Clearance | None:
        """The closest pair of robot bodies at (n,) q; None if the robot has no self pairs."""
        if len(self._self_a) == 0:
            return None
        centers = self._place(q, None, jacobians=gradient)
        d, slot, res = self._best_pair(self._self_bounds(centers), self._self_pair_index)
        a, b = int(self._self_a[slot]), int(self._self_b[slot])
        pa, pb = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
        normal = -np.array(res.normal)
        grad = None
        if gradient:
            grad = (self._normal_gradient(int(self._body_joint[a]), pa, normal)
                    - self._normal_gradient(int(self._body_joint[b]), pb, normal))
        return Clearance(float(d), a, self.robot.bodies[a].link, b, True, pa, pb, normal, grad)

    def min_distance(self, q: np.ndarray, t: float | None = None) -> float:
        """min(scene distance, self distance) [m]: the clearance that certifies motion."""
        centers = self._place(q, t, jacobians=False)
        best = np.inf
        if self._n_cols:
            best = self._best_pair(self._scene_bounds(centers), self._pairs_flat)[0]
        if len(self._self_a):
            sb = self._self_bounds(centers)
            best = min(best, self._best_pair(sb, self._self_pair_index)[0])
        return best

    # ------------------------------------------------------------------ boolean checks
    def _any_hit(self, bounds: np.ndarray, pair_ids: np.ndarray, margin: float) -> bool:
        """Whether any pair has distance < margin (margin 0: coal's exact collision test)."""
        for slot in np.flatnonzero(bounds < margin):
            pid = int(pair_ids[slot])
            if margin == 0.0:
                if pin.computeCollision(self._gm, self._gd, pid):
                    return True
            elif pin.computeDistance(self._gm, self._gd, pid).min_distance < margin:
                return True
        return False

    def in_collision(self, q: np.ndarray, t: float | None = None, *, margin: float = 0.0,
                     self_collision: bool = True) -> bool:
        """Whether the robot at (n,) q is closer than ``margin`` [m] to the scene or self-collides.

        ``margin`` applies to the scene only; self-collision means actual contact.
        """
        centers = self._place(q, t, jacobians=False)
        if self._n_cols and self._any_hit(self._scene_bounds(centers), self._pairs_flat, margin):
            return True
        return bool(
            self_collision
            and len(self._self_a)
            and self._any_hit(self._self_bounds(centers), self._self_pair_index, 0.0)
        )

    def in_self_collision(self, q: np.ndarray) -> bool:
        """Whether two robot bodies that may collide are in contact at (n,) q."""
        if len(self._self_a) == 0:
            return False
        centers = self._place(q, None, jacobians=False)
        return self._any_hit(self._self_bounds(centers), self._self_pair_index, 0.0)

    # ------------------------------------------------------------------ batched forms
    def clearance_batch(self, Q: np.ndarray, t: float | None = None) -> ClearanceBatch:
        """Scene clearance of (N, n) configurations: distances (N,) and gradients (N, n)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.robot.n_dof)
        N = len(Q)
        dist = np.empty(N)
        grad = np.empty((N, self.robot.n_dof))
        body = np.empty(N, dtype=int)
        obst = np.empty(N, dtype=int)
        for i, q in enumerate(Q):
            c = self.clearance(q, t)
            dist[i], grad[i], body[i], obst[i] = c.distance, c.grad_q, c.body, c.obstacle
        return ClearanceBatch(dist, grad, body, obst)

    def distance_batch(self, Q: np.ndarray, t: float | None = None) -> np.ndarray:
        """(N,) scene signed distances of (N, n) configurations [m]."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.robot.n_dof)
        return np.array([self.distance(q, t) for q in Q])

    def in_collision_batch(self, Q: np.ndarray, t: float | None = None, *, margin: float = 0.0
                           ) -> np.ndarray:
        """(N,) collision flags of (N, n) configurations (see :meth:`in_collision`)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.robot.n_dof)
        return np.array([self.in_collision(q, t, margin=margin) for q in Q], dtype=bool)

    # ------------------------------------------------------------------ references (tests)
    def distance_all_pairs(self, q: np.ndarray, t: float | None = None) -> float:
        """Reference: scene distance from every body-obstacle pair, no culling (slow)."""
        self._place(q, t, jacobians=False)
        pids = self._pairs_flat[self._pairs_flat >= 0]
        return min(pin.computeDistance(self._gm, self._gd, int(p)).min_distance for p in pids)

    def self_distance_all_pairs(self, q: np.ndarray) -> float:
        """Reference: self distance from every enabled pair, no culling (slow)."""
        self._place(q, None, jacobians=False)
        return min(
            (pin.computeDistance(self._gm, self._gd, int(p)).min_distance
             for p in self._self_pair_index),
            default=np.inf,
        )
