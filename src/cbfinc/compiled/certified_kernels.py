"""The certified motion check of one straight segment in one compiled call.

:meth:`MotionValidator.segment_valid <cbfinc.geometry.motion.MotionValidator.segment_valid>`
with the certified method is conservative advancement: at a state with clearance c (scene
distance − margin, or self distance, the smaller) the next state may be as far as c over the
reach bound of the segment (``sweep``, m per unit of the segment parameter s). In Python each
clearance query costs a call into the compiled searches plus ~10 µs of bookkeeping, and a
roll-out piece needs ~5-7 of them; here the whole loop runs in ``numba`` on the searches of
:mod:`.scene_search` (GJK on the same shapes as coal).

Identical to the Python loop, which it replaces wherever numba runs: the same operations in the
same order (the sweep summed joint by joint, the states ``q0 + s·Δq``), and the clearance of
:meth:`CollisionWorld.min_distance <cbfinc.geometry.world.CollisionWorld.min_distance>`'s
compiled searches. One difference by design: where a visited pair touches or penetrates
(GJK's :data:`.gjk.OVERLAP`, within 1e-7 m) the Python loop asks coal for the depth, but any
such state has a clearance below ``contact_tolerance`` and is a collision whatever the depth,
so the kernel answers "collision" at once (callers hand the segment to Python when the
tolerance is not above :data:`.gjk.CONTACT`).
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc.compiled import gjk as _gjk
from cbfinc.compiled import scene_search as _scene_search

#: True when the kernel is compiled.
USE_NUMBA = _scene_search.USE_NUMBA

#: Outcomes of :func:`certified_segment_numba`.
COLLIDES, FREE = 0, 1


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit
    from cbfinc.compiled.scene_search import ASK_COAL, min_clearance_numba

    @_jit
    def _clearance(q, t, margin, scene_known, scene_d, chain_i, chain_f, body_joint, body_f,
                   box_f, scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj):
        """min(scene distance − margin, self distance) at (n,) q, time t [s] (the scene part
        ``scene_d`` when ``scene_known``), by one search over both; -inf where a visited pair
        touches or penetrates."""
        status, c = min_clearance_numba(q, t, not scene_known, True, margin, chain_i, chain_f,
                                        body_joint, body_f, box_f, scene_pid, self_i,
                                        self_rsum, geo_i, geo_f, verts, adj)
        if status == ASK_COAL:
            return -math.inf
        if scene_known:
            return min(scene_d - margin, c)
        return c

    @_jit
    def certified_segment_numba(q0, q1, t0, t1, reach, v_max, tol, margin, scene_known,
                                scene_d0, chain_i, chain_f, body_joint, body_f, box_f,
                                scene_pid, self_i, self_rsum, geo_i, geo_f, verts, adj):
        """Whether the straight motion (n,) q0 → q1, times t0 → t1 [s], is certified free:
        returns (:data:`FREE` or :data:`COLLIDES`, clearance queries made).

        ``reach`` (n,) [m/rad] and ``v_max`` [m/s]: the sweep bound; ``tol``: the contact
        tolerance [m] (> :data:`.gjk.CONTACT`); ``margin`` [m] of the scene;
        ``scene_known``: ``scene_d0`` is q0's scene distance (the observation's). Then the
        world's constants (the first twelve of :func:`.state_kernels.pack_constants`).
        """
        n = q0.shape[0]
        dq = np.empty(n)
        sweep = 0.0
        for i in range(n):
            dq[i] = q1[i] - q0[i]
        for i in range(n):  # summed joint by joint, as the Python loop does
            sweep += reach[i] * abs(dq[i])
        sweep += v_max * abs(t1 - t0)
        q = np.empty(n)
        s = 0.0
        checks = 0
        while True:
            for i in range(n):
                q[i] = q0[i] + s * dq[i]
            t = t0 + s * (t1 - t0)
            checks += 1
            c = _clearance(q, t, margin, scene_known and s == 0.0, scene_d0, chain_i,
                           chain_f, body_joint, body_f, box_f, scene_pid, self_i, self_rsum,
                           geo_i, geo_f, verts, adj)
            if c < tol:
                return COLLIDES, checks
            # every remaining state keeps a clearance >= c - (1 - s)·sweep: when that is still
            # >= tol the rest of the segment, end state included, is certified without a check
            if s >= 1.0 or c - (1.0 - s) * sweep >= tol:
                return FREE, checks
            s = min(1.0, s + c / sweep)
else:  # pragma: no cover - exercised with CBFINC_KERNELS=numpy
    certified_segment_numba = None


def applies(contact_tolerance: float) -> bool:
    """Whether the kernel may decide a segment checked with this contact tolerance [m]: it
    calls every touching pair a collision, right only when the tolerance exceeds GJK's
    contact distance."""
    return USE_NUMBA and contact_tolerance > _gjk.CONTACT
