"""The distance queries of :class:`~cbfinc.geometry.world.CollisionWorld`: the best-first exact
search (coal, or one compiled call), clearances with witness points and gradients, and the
all-pairs references the tests compare them with.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from cbfinc.compiled import scene_search as _scene_search
from cbfinc.compiled import state_kernels as _state_kernels
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.clearance import Clearance, _clearance
from cbfinc.geometry.world_state import WorldState

_INF = math.inf


class WorldDistances(WorldState):
    """The distance part of :class:`~cbfinc.geometry.world.CollisionWorld`."""

    # ------------------------------------------------------------------ exact search
    def _search(self, n: int, T: float, lb: np.ndarray, pids: np.ndarray, cand_pid: np.ndarray,
                cand_lb: np.ndarray):
        """Exact minimum over pairs visited in increasing bound order; (distance, pair id,
        coal result), or (inf, -1, None) if no pair has a finite bound.

        ``lb``: every pair's bound, ``pids``: their pair ids; ``cand_pid[:n]``/``cand_lb[:n]``:
        the pairs with bound <= T sorted by (bound, slot), from a kernel. Only pairs whose bound
        is below the best distance found can matter, so the search stops at the first bound >=
        best. T is an upper bound on the minimum, so the list is complete unless coal's best
        distance ends above T (within GJK's tolerance); then the pairs with T < bound < best
        follow, in the order a full sort would have visited them.
        """
        gm, gd = self._gm, self._gd
        compute = pin.computeDistance
        best, best_pid, best_res = _INF, -1, None
        for pid, bound in zip(cand_pid[:n].tolist(), cand_lb[:n].tolist(), strict=True):
            if bound >= best:
                return best, best_pid, best_res
            res = compute(gm, gd, pid)
            d = res.min_distance
            if d < best:
                best, best_pid, best_res = d, pid, res
        if best > T:
            rest = np.flatnonzero((lb > T) & (lb < best))
            rest = rest[np.argsort(lb[rest], kind="stable")]
            for pid, bound in zip(pids[rest].tolist(), lb[rest].tolist(), strict=True):
                if bound >= best:
                    break
                res = compute(gm, gd, pid)
                d = res.min_distance
                if d < best:
                    best, best_pid, best_res = d, pid, res
        return best, best_pid, best_res

    def distance(self, q: np.ndarray, t: float | None = None) -> float:
        """Minimum signed distance [m] from the robot at (n,) q to the scene (boxes + floor)."""
        q = self._checked_q(q)
        if self._n_cols == 0:
            return _INF
        d = self._compiled_clearance(q, t, True, False)
        if d is None:
            P = self._place(q, t, False)
            n, T = self._k_scene(P, self._body_f, self._body_joint, self._box_f,
                                 self._scene_pid, self._lb, self._cand_pid, self._cand_lb)
            d = self._search(n, T, self._lb, self._scene_pid, self._cand_pid, self._cand_lb)[0]
        self._remember_scene_distance(q, d)
        return d

    def _compiled_clearance(self, q: np.ndarray, t: float | None, scene: bool,
                            self_pairs: bool) -> float | None:
        """The least distance [m] at (n,) q over the scene pairs (if ``scene``) and the self
        pairs (if ``self_pairs``), inf if none, from one compiled search
        (:func:`._scene_search.min_clearance_numba`: GJK on the same shapes); None where coal
        must answer (no compiled kernels, or a visited pair in contact or penetrating: EPA's
        depth is coal's)."""
        consts = self._world_constants
        if consts is None:
            return None
        if t is not None and t != self._t:
            self.set_time(t)
        status, d = _scene_search.min_clearance_numba(
            q, self._t, scene and self._n_cols > 0, self_pairs and len(self._self_pid) > 0,
            0.0, *consts)
        return d if status == _scene_search.FOUND else None

    def _remember_scene_distance(self, q: np.ndarray, d: float) -> None:
        """Keep the last scene distance: a motion check of the state a controller has just
        observed (the usual order in a roll-out) then needs only the self distance."""
        self._memo = (q.tobytes(), self._t, d)

    def recalled_scene_distance(self, q: np.ndarray, t: float | None = None) -> float | None:
        """The scene distance [m] of the last :meth:`distance` or :meth:`clearance` query if it
        was at (n,) ``q`` (bit for bit) and time ``t`` (None: any), else None. A roll-out's
        motion check uses it as the certificate its observation already computed."""
        memo = self._memo
        if memo is not None and (t is None or t == memo[1]) and memo[1] == self._t \
                and memo[0] == q.tobytes():
            return memo[2]
        return None

    def clearance(self, q: np.ndarray, t: float | None = None, *, gradient: bool = True
                  ) -> Clearance:
        """The closest robot-scene pair at (n,) q, with witness points, normal and ∂d/∂q.

        Searched in one compiled call (GJK, :mod:`._scene_search`) where the kernels apply and
        every pair it visits is apart; with coal otherwise (contact, penetration). Both give
        the same answer to GJK's tolerance (~1e-9 m).
        """
        q = self._checked_q(q)
        if self._n_cols == 0:
            raise InvalidInputError("the scene has no obstacles and no floor: no clearance")
        consts = self._search_constants
        if consts is not None:
            if t is not None and t != self._t:
                self.set_time(t)
            out = np.empty(10 + self._n_dof)
            status, pid, body, _ = _scene_search.scene_clearance_numba(q, self._t, *consts, out)
            if status == _scene_search.FOUND:
                d = float(out[0])
                self._remember_scene_distance(q, d)
                return _clearance(d, body, self._links[body], self._pid_other[pid], False,
                                  out[1:4], out[4:7], out[7:10],
                                  out[10:] if gradient else None)
        # with the compiled gradient the kinematics suffice; pinocchio's Jacobians otherwise
        P = self._place(q, t, gradient and self._batch is None)
        n, T = self._k_scene(P, self._body_f, self._body_joint, self._box_f, self._scene_pid,
                             self._lb, self._cand_pid, self._cand_lb)
        d, pid, res = self._search(n, T, self._lb, self._scene_pid, self._cand_pid,
                                   self._cand_lb)
        if res is None:
            raise InvalidInputError("no robot body is checked against any obstacle")
        body = self._pid_body[pid]
        # getNearestPoint1/2 return fresh arrays; ``normal`` is a view into the result, which
        # the next query of this pair overwrites: negating it copies it. coal's normal points
        # from the robot to the obstacle.
        p_robot = res.getNearestPoint1()
        normal = -res.normal
        grad = self._normal_gradient(self._body_joint_list[body], p_robot, normal, P) \
            if gradient else None
        self._remember_scene_distance(q, d)
        return _clearance(d, body, self._links[body], self._pid_other[pid], False, p_robot,
                          res.getNearestPoint2(), normal, grad)

    def _normal_gradient(self, joint: int, point: np.ndarray, normal: np.ndarray,
                         P: np.ndarray) -> np.ndarray:
        """nᵀ J_p (n,) for a point on ``joint``; ``P``: the (J, 12) joint poses. Compiled from
        the poses where the chain kernel is in use, else from pinocchio's Jacobian (after
        ``computeJointJacobians`` ran).

        With v_p = v_j + ω × r (r = p − o_j): n·v_p = n·v_j + (r × n)·ω, so the gradient is
        one product of the 6-vector [n; r × n] with the joint's 6×n world-aligned Jacobian.
        """
        if joint == 0:
            return np.zeros(self._n_dof)
        if self._batch is not None:  # compiled (see _state_kernels.normal_gradient_numba)
            return _state_kernels.normal_gradient_numba(P, self._batch.chain_i,
                                                        self._batch.chain_f,
                                                        joint, point, normal, self._n_dof)
        J = pin.getJointJacobian(self._model, self._data, joint, pin.LOCAL_WORLD_ALIGNED)
        p0, p1, p2 = point.tolist()
        o0, o1, o2 = P[joint, 9:12].tolist()
        r0, r1, r2 = p0 - o0, p1 - o1, p2 - o2
        n0, n1, n2 = normal.tolist()
        w = np.array([n0, n1, n2, r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0])
        return w @ J

    def self_distance(self, q: np.ndarray) -> float:
        """Minimum signed distance [m] between robot bodies that may collide (inf if none)."""
        q = self._checked_q(q)
        if len(self._self_pid) == 0:
            return _INF
        compiled = self._compiled_clearance(q, None, False, True)
        if compiled is not None:
            return compiled
        P = self._place(q, None, False)
        n, T = self._self_candidates(P)
        return self._search(n, T, self._self_lb, self._self_pid, self._self_cand_pid,
                            self._self_cand_lb)[0]

    def self_clearance(self, q: np.ndarray, *, gradient: bool = True) -> Clearance | None:
        """The closest pair of robot bodies at (n,) q; None if the robot has no self pairs."""
        q = self._checked_q(q)
        if len(self._self_pid) == 0:
            return None
        P = self._place(q, None, gradient and self._batch is None)
        n, T = self._self_candidates(P)
        d, pid, res = self._search(n, T, self._self_lb, self._self_pid, self._self_cand_pid,
                                   self._self_cand_lb)
        a, b = self._pid_body[pid], self._pid_other[pid]
        pa, pb = res.getNearestPoint1(), res.getNearestPoint2()
        normal = -res.normal
        grad = None
        if gradient:
            grad = (self._normal_gradient(self._body_joint_list[a], pa, normal, P)
                    - self._normal_gradient(self._body_joint_list[b], pb, normal, P))
        return _clearance(d, a, self._links[a], b, True, pa, pb, normal, grad)

    def min_distance(self, q: np.ndarray, t: float | None = None) -> float:
        """min(scene distance, self distance) [m]: the clearance that certifies motion."""
        q = self._checked_q(q)
        recalled = self.recalled_scene_distance(q, t)
        # one search over the scene and self pairs: it does not leave the scene distance
        # itself, so nothing new is remembered
        compiled = self._compiled_clearance(q, t, recalled is None, True)
        if compiled is not None:
            return compiled if recalled is None else min(recalled, compiled)
        return self._coal_min_distance(q, t, recalled)

    def _coal_min_distance(self, q: np.ndarray, t: float | None, recalled: float | None
                           ) -> float:
        """:meth:`min_distance` by coal's search at (n,) q (``recalled``: the remembered
        scene distance, or None: searched, and remembered)."""
        P = self._place(q, t, False)
        best = _INF
        if recalled is not None:
            best = recalled
        elif self._n_cols:
            n, T = self._scene_candidates(P)
            best = self._search(n, T, self._lb, self._scene_pid, self._cand_pid,
                                self._cand_lb)[0]
            self._remember_scene_distance(q, best)
        if len(self._self_pid):
            n, T = self._self_candidates(P)
            best = min(best, self._search(n, T, self._self_lb, self._self_pid,
                                          self._self_cand_pid, self._self_cand_lb)[0])
        return best

    def note_scene_distance(self, q: np.ndarray, t: float, d: float) -> None:
        """Leave the world as a scene query at (n,) q and time t [s] that found the distance
        d [m] would: boxes placed at t, d remembered (:meth:`recalled_scene_distance`). For
        compiled code that ran the search itself (the fused roll-out's observations)."""
        self.set_time(t)
        self._remember_scene_distance(q, d)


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
