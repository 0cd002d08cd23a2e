"""Many configurations in one compiled call: collision verdicts and clearances of a batch.

:meth:`~cbfinc.geometry.world.CollisionWorld.check_states` and
:meth:`~cbfinc.geometry.world.CollisionWorld.min_distance_batch` answer N configurations at once
(data collection, a user's sweep of a joint grid, a sampler's rejection test). Per state, the
same work as the motion checks' kernels: the compiled kinematics, the sphere and box bounds, and
GJK's certified bounds (:func:`._state_kernels._state_pairs`), or the best-first clearance search
(:func:`._scene_search.min_clearance_numba`). Only a state with a pair that no bound decides
(touching within a micrometre: contact or EPA's depth is coal's) goes back to Python, where coal
answers it as the one-state query would, so every verdict and distance is the one-state query's.
"""

from __future__ import annotations

import numpy as np

from cbfinc.compiled import scene_search as _scene_search
from cbfinc.compiled import state_kernels as _state_kernels

#: True when the kernels are compiled.
USE_NUMBA = _state_kernels.USE_NUMBA and _scene_search.USE_NUMBA

#: Verdicts of :func:`state_verdicts_numba`.
FREE, COLLIDES, ASK_COAL = 0, 1, 2


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.scene_search import ASK_COAL as _SEARCH_ASKS
    from cbfinc.compiled.scene_search import min_clearance_numba
    from cbfinc.compiled.state_kernels import _state_pairs, pair_workspace

    @_jit
    def state_verdicts_numba(X, tx, do_scene, do_self, margin, chain_i, chain_f, body_joint,
                             body_f, box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts,
                             adj):
        """The verdict of each of the (N, n) states ``X`` (times ``tx`` (N,) [s]): returns
        ``verdict`` (N,) — :data:`FREE`, :data:`COLLIDES` (a certain collision: a certified
        depth, or a distance below the margin by more than the slack) or :data:`ASK_COAL` —
        and, for the ASK_COAL states in order, ``counts`` (N, 2) (their pairs, their scene
        pairs) and the pair ids ``pids`` for coal (see
        :func:`._state_kernels.pairs_to_decide_numba`, whose constants these are)."""
        N = X.shape[0]
        per_state = scene_pid.shape[0] + self_i.shape[0]
        # the undecided states' pairs, in a buffer that doubles as needed (rare: near contact)
        P, C, W, have, kept, R3, A3, v3, bc, grown, F, I = pair_workspace(
            chain_i, body_joint, 4 * per_state + 16)
        verdict = np.zeros(N, dtype=np.int64)
        counts = np.zeros((N, 2), dtype=np.int64)
        at = 0
        for i in range(N):
            if kept.shape[0] - at < per_state:
                bigger = np.empty(2 * kept.shape[0] + per_state, dtype=np.int64)
                bigger[:at] = kept[:at]
                kept = bigger
            n, n_scene, hit = _state_pairs(X[i], tx[i], do_scene, do_self, margin, chain_i,
                                           chain_f, body_joint, body_f, box_f, scene_pid,
                                           self_i, self_rsum, geo_i, geo_f, verts, adj, P, C,
                                           W, have, kept, at, R3, A3, v3, bc, grown, F, I)
            if hit:
                verdict[i] = COLLIDES  # its pairs are dropped: no coal call needed
            elif n:
                verdict[i] = ASK_COAL
                counts[i, 0], counts[i, 1] = n, n_scene
                at += n
        kept = kept[:at]
        return verdict, counts, kept

    @_jit
    def min_clearances_numba(X, t, do_scene, do_self, chain_i, chain_f, body_joint, body_f,
                             box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj):
        """min(scene distance, self distance) [m] of each of the (N, n) states ``X`` at time
        ``t`` [s] (:func:`._scene_search.min_clearance_numba`): returns (found (N,) bool,
        distance (N,)); where not found a visited pair touches (coal answers it)."""
        N = X.shape[0]
        found = np.zeros(N, dtype=np.bool_)
        d = np.full(N, np.nan)
        for i in range(N):
            status, c = min_clearance_numba(X[i], t, do_scene, do_self, 0.0, chain_i, chain_f,
                                            body_joint, body_f, box_f, scene_pid, self_i,
                                            self_rsum, geo_i, geo_f, verts, adj)
            if status != _SEARCH_ASKS:
                found[i], d[i] = True, c
        return found, d
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    state_verdicts_numba = min_clearances_numba = None
