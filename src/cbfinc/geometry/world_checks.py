"""The boolean checks of :class:`~cbfinc.geometry.world.CollisionWorld`: one state, many states
of a motion (one compiled call finds the pairs coal must decide), and the batch state checks
(:meth:`WorldChecks.check_states`, :meth:`WorldChecks.min_distance_batch`: N configurations in one
compiled call).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from cbfinc._checks import real
from cbfinc.compiled import batch_kernels as _batch_kernels
from cbfinc.compiled import state_kernels as _state_kernels
from cbfinc.compiled.bound_kernels import hit_flags_numpy
from cbfinc.compiled.piece_kernels import examined_states
from cbfinc.errors import InvalidInputError
from cbfinc.geometry.clearance import ClearanceBatch
from cbfinc.geometry.world_state import WorldState

_INF = math.inf


class WorldChecks(WorldState):
    """The collision-check part of :class:`~cbfinc.geometry.world.CollisionWorld`."""

    # ------------------------------------------------------------------ boolean checks
    def _any_hit(self, P: np.ndarray, margin: float, scene: bool, self_pairs: bool) -> bool:
        """Whether a scene pair (if ``scene``) has distance < margin or a self pair (if
        ``self_pairs``) is in contact, after the kinematics (not the geometry placements) for
        the query ran. Pairs are tried in slot order, scene first; margin 0: coal's exact
        collision test."""
        n, n_all = self._k_hit(P, self._body_f, self._body_joint, self._box_f,
                               self._scene_pid if scene else self._no_pid, margin, self._self_ab,
                               self._self_rsum, self._self_pid, self_pairs, self._hit_pid)
        if n_all == 0:
            return False  # no bound is small enough: the geometry need not even be placed
        pin.updateGeometryPlacements(self._model, self._data, self._gm, self._gd)
        return self._coal_verdict(self._hit_pid[:n_all].tolist(), n, margin)

    def _coal_verdict(self, pids: list[int], n: int, margin: float) -> bool:
        """Whether one of the pairs ``pids`` hits, with the geometry placed: the first ``n``
        are scene pairs (distance < margin; contact for margin 0), the rest self pairs
        (contact)."""
        gm, gd = self._gm, self._gd
        collide = pin.computeCollision
        if margin == 0.0:
            for pid in pids[:n]:
                if collide(gm, gd, pid):
                    return True
        else:
            compute = pin.computeDistance
            for pid in pids[:n]:
                if compute(gm, gd, pid).min_distance < margin:
                    return True
        return any(collide(gm, gd, pid) for pid in pids[n:])

    def in_collision(self, q: np.ndarray, t: float | None = None, *, margin: float = 0.0,
                     self_collision: bool = True, scene: bool = True) -> bool:
        """Whether the robot at (n,) q is closer than ``margin`` [m] to the scene or self-collides.

        ``margin`` applies to the scene only; self-collision means actual contact.
        ``scene=False`` / ``self_collision=False`` leave out the scene / the self pairs (for a
        caller that has proved them free otherwise).
        """
        q = self._checked_q(q)
        # one state: pinocchio's kinematics and the sphere bounds are cheaper than a call of
        # the many-state kernel of first_collision (same verdict either way)
        P = self._place(q, t, False, geometry=False)
        return self._any_hit(P, float(margin), bool(scene) and self._n_cols > 0,
                             bool(self_collision))

    def bounds_undecided(self, Q: np.ndarray) -> np.ndarray:
        """(N,) False where the sphere bounds alone prove :meth:`in_collision` (margin 0,
        scene and self) of the (N, n) configurations ``Q`` at the current scene time "free":
        no pair's bound is small enough for the test to ask coal; True where it would ask.

        The bounds are :meth:`in_collision`'s, bit for bit
        (:func:`cbfinc.compiled.bound_kernels.hit_flags_numpy`: NumPy, all states in one pass
        after pinocchio's kinematics of each), so a state flagged False is one whose
        :meth:`in_collision` is False without a coal call.
        """
        Q = self._checked_batch(Q)
        Ps = np.empty((len(Q), self._model.njoints, 12))  # (N, J, 12) joint poses
        for i, q in enumerate(Q):
            Ps[i] = self._place(q, None, False, geometry=False)
        return hit_flags_numpy(Ps, self._body_f, self._body_joint, self._box_f,
                               self._scene_pid if self._n_cols > 0 else self._no_pid, 0.0,
                               self._self_ab, self._self_rsum, self._self_pid, True)

    def first_collision(self, states: np.ndarray, times: np.ndarray, *, margin: float = 0.0,
                        sweep: np.ndarray | None = None, scene_free: float = -_INF,
                        scene: bool = True, self_collision: bool = True) -> int:
        """Index of the first of (M, n) ``states`` (times (M,) [s]) that :meth:`in_collision`
        reports, M if none: the verdicts of M calls, stopping at the first collision.

        ``sweep`` (M,) and ``scene_free`` [m]: a caller's certificate — where ``sweep[i] <=
        scene_free`` the scene part of state i is taken as proved free and not examined.

        With numba, one compiled call finds, for every state, the pairs that no bound
        separates (see :mod:`._state_kernels`), and coal is asked about those only, state
        after state; else the states are checked one by one. The verdicts are the same.
        """
        M = len(states)
        margin = float(margin)
        scene = bool(scene) and self._n_cols > 0
        self_collision = bool(self_collision) and len(self._self_pid) > 0
        proved = np.zeros(M, dtype=bool) if sweep is None else sweep <= scene_free
        if self._batch is None:
            for i in range(M):
                if self.in_collision(states[i], float(times[i]), margin=margin,
                                     scene=scene and not proved[i],
                                     self_collision=self_collision):
                    return i
            return M
        counts, pids = _state_kernels.pairs_to_decide_numba(
            states, times, proved, scene, self_collision, margin, *self._batch)
        return self._decide(states, times, counts, pids, margin)

    def _decide(self, states: np.ndarray, times: np.ndarray, counts: np.ndarray,
                pids: np.ndarray, margin: float) -> int:
        """coal's verdicts, state after state, on the pairs a kernel left undecided (``counts``
        (M, 2), ``pids``: see :func:`._state_kernels.pairs_to_decide_numba`); the index of the
        first state that hits, M if none."""
        M = len(counts)
        if not len(pids):
            return M  # every pair of every state separated by a bound
        ends = np.cumsum(counts[:, 0]).tolist()
        n_scene = counts[:, 1].tolist()
        pid_list = pids.tolist()
        start = 0
        for i, end in enumerate(ends):
            if end > start:
                # coal decides, on pinocchio's kinematics of state i
                self._place(states[i], float(times[i]), False)
                if self._coal_verdict(pid_list[start:end], n_scene[i], margin):
                    return i
            start = end
        return M

    def piece_first_collision(self, states: np.ndarray, times: np.ndarray, resolution: float,
                              reach: np.ndarray, v_max: float, *, margin: float = 0.0,
                              scene_free: float = -_INF
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The discrete check of one straight roll-out piece ((T, n) ``states``, times (T,)):
        the states it examines (:func:`._piece_kernels.examined_states` with ``resolution``
        [rad], ``reach`` (n,) [m/rad], ``v_max`` [m/s]) and the first of them in collision.

        Returns (X (M, n), step_of (M,), sweep (M,), i): the examined states, the sim step
        each belongs to, their sweeps [m], and the index of the first colliding one (M if
        none), as :meth:`first_collision` of X with ``scene_free`` would give; with numba
        both in one compiled call.
        """
        margin = float(margin)
        if self._batch is not None:
            ok, X, tx, step_of, sweep, counts, pids = _state_kernels.piece_pairs_numba(
                states, times, resolution, reach, v_max, scene_free, self._n_cols > 0,
                len(self._self_pid) > 0, margin, *self._batch)
            if ok:
                return X, step_of, sweep, self._decide(X, tx, counts, pids, margin)
        X, tx, step_of, sweep = examined_states(states, times, resolution, reach, v_max)
        i = self.first_collision(X, tx, margin=margin, sweep=sweep, scene_free=scene_free)
        return X, step_of, sweep, i

    def in_self_collision(self, q: np.ndarray) -> bool:
        """Whether two robot bodies that may collide are in contact at (n,) q."""
        q = self._checked_q(q)
        if len(self._self_pid) == 0:
            return False
        P = self._place(q, None, False, geometry=False)
        return self._any_hit(P, 0.0, False, True)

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
        """(N,) collision flags of (N, n) configurations (see :meth:`in_collision`): the
        negation of :meth:`check_states`."""
        return ~self.check_states(Q, t, margin=margin)

    # ------------------------------------------------------------------ many states at once
    def check_states(self, Q: np.ndarray, t: float | None = None, *, margin: float = 0.0,
                     self_collision: bool = True, scene: bool = True) -> np.ndarray:
        """(N,) True where each of the (N, n) configurations ``Q`` is free: the negation of
        :meth:`in_collision`'s verdict, state by state (closer than ``margin`` [m] to the scene,
        or self-contact), at scene time ``t`` [s] (None: the current time).

        One compiled call (:func:`._batch_kernels.state_verdicts_numba`) decides every state
        whose pairs the bounds and GJK's certified bounds settle; coal decides the pairs of the
        others (touching within a micrometre), as :meth:`in_collision` would. Without the
        compiled kernels, :meth:`in_collision` per state.
        """
        Q = self._checked_batch(Q)
        margin = real(margin, "margin", " [m]")
        for flag, name in ((self_collision, "self_collision"), (scene, "scene")):
            if not isinstance(flag, bool | np.bool_):  # bool("no") is True
                raise InvalidInputError(f"{name}: must be true or false, got {flag!r}")
        scene = bool(scene) and self._n_cols > 0
        self_collision = bool(self_collision) and len(self._self_pid) > 0
        if t is not None and t != self._t:
            self.set_time(t)
        if self._batch is None or not _batch_kernels.USE_NUMBA:
            return np.array([not self.in_collision(q, None, margin=margin, scene=scene,
                                                   self_collision=self_collision) for q in Q],
                            dtype=bool)
        tx = np.full(len(Q), float(self._t))
        verdict, counts, pids = _batch_kernels.state_verdicts_numba(
            Q, tx, scene, self_collision, margin, *self._batch)
        free = verdict == _batch_kernels.FREE
        if not len(pids):
            return free  # every state decided in the kernel
        ask = np.flatnonzero(verdict == _batch_kernels.ASK_COAL)
        pid_list = pids.tolist()
        start = 0
        for i, n, n_scene in zip(ask.tolist(), counts[ask, 0].tolist(), counts[ask, 1].tolist(),
                                 strict=True):
            self._place(Q[i], None, False)  # coal decides, on pinocchio's kinematics of state i
            free[i] = not self._coal_verdict(pid_list[start:start + n], n_scene, margin)
            start += n
        return free

    def min_distance_batch(self, Q: np.ndarray, t: float | None = None) -> np.ndarray:
        """(N,) :meth:`min_distance` [m] (scene and self) of each of the (N, n)
        configurations ``Q`` at time ``t`` [s], from one compiled search per state
        (:func:`._batch_kernels.min_clearances_numba`); coal answers the states where a
        visited pair touches or penetrates."""
        Q = self._checked_batch(Q)
        if t is not None and t != self._t:
            self.set_time(t)
        consts = self._world_constants
        if consts is None or not _batch_kernels.USE_NUMBA:
            return np.array([self.min_distance(q) for q in Q])
        found, d = _batch_kernels.min_clearances_numba(
            Q, float(self._t), self._n_cols > 0, len(self._self_pid) > 0, *consts)
        for i in np.flatnonzero(~found).tolist():  # a pair touches: coal's depth
            q = Q[i]
            d[i] = self._coal_min_distance(q, None, self.recalled_scene_distance(q))
        return d
