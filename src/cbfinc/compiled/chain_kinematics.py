"""Forward kinematics of a revolute / prismatic chain, compiled: the joint poses of one state.

The chain is the arrays of :func:`cbfinc.compiled.state_kernels.chain_constants` (``parent``,
``idx_q``, ``kind``, ``axis``, ``placement``); the poses are written in pinocchio's layout of
``data.oMi`` (J, 12): the rotation column by column, then the translation (see
:mod:`cbfinc.compiled.bound_kernels`), equal to pinocchio's to round-off (~1e-15 m; tests
compare them). Every many-state, scene-search and certified kernel starts from these poses.
"""

from __future__ import annotations

import math

import numpy as np

from cbfinc._numba import numba_enabled

#: True when the kernels are compiled (numba installed and not disabled by ``CBFINC_KERNELS``).
USE_NUMBA = numba_enabled()

#: Joint kinds of the chain's ``kind`` array (the kernel's test is ``kind == REVOLUTE``).
REVOLUTE, PRISMATIC = 0, 1


if USE_NUMBA:

    from cbfinc._numba import cached_njit as _jit

    @_jit
    def joint_poses_numba(q, parent, idx_q, kind, axis, placement, P):
        """Fills ``P`` (J, 12) with the joint poses at (n,) ``q`` (pinocchio's layout)."""
        _joint_poses(q, parent, idx_q, kind, axis, placement, P, np.empty((3, 3)),
                     np.empty(3), np.empty((3, 3)))

    @_jit
    def world_axis(P, chain_f, i):
        """Joint i's axis in the world, (ax, ay, az): its rotation in the poses ``P`` (J, 12)
        applied to its local axis ``chain_f[i, :3]`` (the Jacobians' column direction)."""
        lx, ly, lz = chain_f[i, 0], chain_f[i, 1], chain_f[i, 2]
        ax = P[i, 0] * lx + P[i, 3] * ly + P[i, 6] * lz
        ay = P[i, 1] * lx + P[i, 4] * ly + P[i, 7] * lz
        az = P[i, 2] * lx + P[i, 5] * ly + P[i, 8] * lz
        return ax, ay, az

    @_jit
    def _joint_poses(q, parent, idx_q, kind, axis, placement, P, R, t, A):
        """:func:`joint_poses_numba` with scratch arrays ``R``, ``A`` (3, 3) and ``t`` (3,)
        (allocations inside the loop would cost more than the arithmetic)."""
        for a in range(12):
            P[0, a] = placement[0, a]
        for j in range(1, parent.shape[0]):
            p = parent[j]
            # M = M_parent * placement_j: R = R_p R_l, t = t_p + R_p t_l
            for r in range(3):
                for c in range(3):
                    R[r, c] = (P[p, r] * placement[j, 3 * c] + P[p, 3 + r] * placement[j, 3 * c + 1]
                               + P[p, 6 + r] * placement[j, 3 * c + 2])
            for r in range(3):
                t[r] = (P[p, 9 + r] + P[p, r] * placement[j, 9] + P[p, 3 + r] * placement[j, 10]
                        + P[p, 6 + r] * placement[j, 11])
            x = q[idx_q[j]]
            ax, ay, az = axis[j, 0], axis[j, 1], axis[j, 2]
            if kind[j] == 0:
                # then the rotation about the axis (Rodrigues): R <- R (cI + s[a]x + (1-c)aaT)
                c, s = math.cos(x), math.sin(x)  # type: ignore[assignment]  # c: was a loop int
                v = 1.0 - c
                A[0, 0], A[0, 1], A[0, 2] = (c + v * ax * ax, v * ax * ay - s * az,
                                             v * ax * az + s * ay)
                A[1, 0], A[1, 1], A[1, 2] = (v * ay * ax + s * az, c + v * ay * ay,
                                             v * ay * az - s * ax)
                A[2, 0], A[2, 1], A[2, 2] = (v * az * ax - s * ay, v * az * ay + s * ax,
                                             c + v * az * az)
                for r in range(3):
                    r0, r1, r2 = R[r, 0], R[r, 1], R[r, 2]
                    for cc in range(3):
                        P[j, 3 * cc + r] = r0 * A[0, cc] + r1 * A[1, cc] + r2 * A[2, cc]
                    P[j, 9 + r] = t[r]
            else:
                # or the translation along it: t <- t + R a x
                for r in range(3):
                    for cc in range(3):
                        P[j, 3 * cc + r] = R[r, cc]
                    P[j, 9 + r] = t[r] + (R[r, 0] * ax + R[r, 1] * ay + R[r, 2] * az) * x
