"""Zero-copy access to pinocchio's joint poses (the hot path of every distance query)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

#: size of pinocchio's SE3 (3x3 rotation stored column by column, then the translation)
_SE3_DOUBLES = 12


def joint_pose_view(data: pin.Data, n_joints: int) -> np.ndarray | None:
    """A read-only (J, 12) NumPy view of ``data.oMi`` in place, or None if its layout differs.

    pinocchio keeps the joint poses in one ``std::vector<SE3>``, sized when the data is created;
    each SE3 is a column-major 3x3 rotation followed by the translation, and the bindings'
    ``rotation``/``translation`` arrays point into that memory. One view over the vector
    therefore always shows the current poses without any copy (reading the SE3 objects through
    the bindings costs ~0.75 µs per joint). The layout is checked here, address by address,
    and :class:`CollisionWorld` also compares the view with the poses after two kinematics
    calls; on any mismatch it copies the poses on every query instead. The view is only valid
    while ``data`` lives and must not be written to.
    """
    try:
        oMi = data.oMi
        if len(oMi) != n_joints or n_joints == 0:
            return None
        R0 = oMi[0].rotation
        base = R0.__array_interface__["data"][0]
        stride = (oMi[1].rotation.__array_interface__["data"][0] - base) if n_joints > 1 \
            else 8 * _SE3_DOUBLES
        if stride < 8 * _SE3_DOUBLES or stride % 8:
            return None
        for j in range(n_joints):
            M = oMi[j]
            R, t = M.rotation, M.translation
            if (R.dtype != np.float64 or t.dtype != np.float64 or R.strides != (8, 24)
                    or t.strides != (8,)
                    or R.__array_interface__["data"][0] != base + stride * j
                    or t.__array_interface__["data"][0] != base + stride * j + 72):
                return None
        view = np.lib.stride_tricks.as_strided(R0, shape=(n_joints, _SE3_DOUBLES),
                                               strides=(stride, 8), writeable=False)
    except Exception:  # pragma: no cover - an unexpected binding: copy the poses instead
        return None
    return view
