"""Oriented boxes around the robot's bodies, compiled: world placement and separating axes.

Each body carries a box enclosing its hull in its joint's frame (``body_f[b, 5:20]``:
:func:`cbfinc.compiled.state_kernels.body_boxes`). These kernels place it in the world from the
joint poses and test two boxes by the 15 axes of the separating-axis test: whether they are
apart by more than a gap (the many-state check's bound), or a lower bound on their distance
(the scene search's lazy tightening of the sphere bounds).
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc._numba import numba_enabled

#: True when the kernels are compiled (numba installed and not disabled by ``CBFINC_KERNELS``).
USE_NUMBA = numba_enabled()


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit

    @_jit
    def _body_box_world(P, j, box_l, out):
        """World centre (out[0:3]) and axes (out[3:12], column by column) of a body's box."""
        for r in range(3):
            out[r] = (P[j, r] * box_l[0] + P[j, 3 + r] * box_l[1] + P[j, 6 + r] * box_l[2]
                      + P[j, 9 + r])
            for c in range(3):
                out[3 + 3 * c + r] = (P[j, r] * box_l[3 + 3 * c] + P[j, 3 + r] * box_l[4 + 3 * c]
                                      + P[j, 6 + r] * box_l[5 + 3 * c])

    @_jit
    def _boxes_separated(ca, Ua, ea, cb, Ub, eb, gap, R, AR, t):
        """Whether two oriented boxes are apart by more than ``gap`` along one of the 15 axes
        of the separating-axis test (centres c, axes U[:, i], half extents e); ``R``, ``AR``
        (3, 3) and ``t`` (3,): scratch."""
        for i in range(3):
            for k in range(3):
                R[i, k] = Ua[0, i] * Ub[0, k] + Ua[1, i] * Ub[1, k] + Ua[2, i] * Ub[2, k]
                # the epsilon keeps the cross axes of near-parallel edges conservative
                AR[i, k] = abs(R[i, k]) + 1e-9
        d0, d1, d2 = cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2]
        for i in range(3):
            t[i] = d0 * Ua[0, i] + d1 * Ua[1, i] + d2 * Ua[2, i]
        for i in range(3):
            if abs(t[i]) > ea[i] + eb[0] * AR[i, 0] + eb[1] * AR[i, 1] + eb[2] * AR[i, 2] + gap:
                return True
        for k in range(3):
            if abs(t[0] * R[0, k] + t[1] * R[1, k] + t[2] * R[2, k]) > (
                    ea[0] * AR[0, k] + ea[1] * AR[1, k] + ea[2] * AR[2, k] + eb[k] + gap):
                return True
        for i in range(3):
            i1, i2 = (i + 1) % 3, (i + 2) % 3
            for k in range(3):
                k1, k2 = (k + 1) % 3, (k + 2) % 3
                ra = ea[i1] * AR[i2, k] + ea[i2] * AR[i1, k]
                rb = eb[k1] * AR[i, k2] + eb[k2] * AR[i, k1]
                if abs(t[i2] * R[i1, k] - t[i1] * R[i2, k]) > ra + rb + gap:
                    return True
        return False

    @_jit
    def boxes_gap(ca, Ua, ea, cb, Ub, eb):
        """A lower bound on the distance between two oriented boxes (centres c, axes U[:, i],
        half extents e) [m]: the largest gap between their projections on the 15 axes of the
        separating-axis test, each over the axis' length (negative when no axis separates)."""
        R = np.empty((3, 3))
        AR = np.empty((3, 3))
        for i in range(3):
            for k in range(3):
                R[i, k] = Ua[0, i] * Ub[0, k] + Ua[1, i] * Ub[1, k] + Ua[2, i] * Ub[2, k]
                AR[i, k] = abs(R[i, k]) + 1e-9  # conservative for near-parallel edges
        d0, d1, d2 = cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2]
        t0 = d0 * Ua[0, 0] + d1 * Ua[1, 0] + d2 * Ua[2, 0]
        t1 = d0 * Ua[0, 1] + d1 * Ua[1, 1] + d2 * Ua[2, 1]
        t2 = d0 * Ua[0, 2] + d1 * Ua[1, 2] + d2 * Ua[2, 2]
        t = (t0, t1, t2)
        best = -math.inf
        for i in range(3):
            gap = abs(t[i]) - (ea[i] + eb[0] * AR[i, 0] + eb[1] * AR[i, 1] + eb[2] * AR[i, 2])
            best = max(best, gap)
        for k in range(3):
            gap = abs(t0 * R[0, k] + t1 * R[1, k] + t2 * R[2, k]) - (
                ea[0] * AR[0, k] + ea[1] * AR[1, k] + ea[2] * AR[2, k] + eb[k])
            best = max(best, gap)
        for i in range(3):
            i1, i2 = (i + 1) % 3, (i + 2) % 3
            for k in range(3):
                length2 = 1.0 - R[i, k] * R[i, k]
                if length2 < 1e-12:
                    continue  # (near-)parallel edges: their cross axis is not defined
                k1, k2 = (k + 1) % 3, (k + 2) % 3
                ra = ea[i1] * AR[i2, k] + ea[i2] * AR[i1, k]
                rb = eb[k1] * AR[i, k2] + eb[k2] * AR[i, k1]
                gap = abs(t[i2] * R[i1, k] - t[i1] * R[i2, k]) - (ra + rb)
                best = max(best, gap / math.sqrt(length2))
        return best
