"""The observation the point-cloud CBF consumes, and its exact Lie derivative (NumPy, no torch).

**Gradient contract.** The observation provides, for each link ℓ (the links of the robot's
revolute joints, in joint order), the points ``local[ℓ]`` (K, 6) = (p', n') with p' = Rᵀ(p − o),
n' = Rᵀn, where (R, o) is the world pose of the link frame, and that same frame's body Jacobian
``J_ℓ`` (6, n) with rows [v'; ω']: v' = Rᵀ ∂o/∂q and ω' = Rᵀ ω (the frame origin's velocity and
the angular velocity, both expressed in the link frame: pinocchio's ``LOCAL`` convention,
``getJointJacobian(..., LOCAL)`` for a joint frame, ``getFrameJacobian(..., LOCAL)`` for a link
frame; the columns of joints downstream of ℓ are zero). With the world points (p, n)
held fixed (the paper's assumption: the scene changes slowly between control steps),
dR/dq_j = [ω_j]× R gives::

    ∂p'/∂q_j = −ω'_j × p' − v'_j        ∂n'/∂q_j = −ω'_j × n'

so, with g_p = ∂h/∂p', g_n = ∂h/∂n' and a·(b × c) = b·(c × a),

    dh/dq = ∂h/∂q − Σ_ℓ J_ℓᵀ w_ℓ,    w_ℓ = [Σ_k g_p,k ;  Σ_k (p'_k × g_p,k + n'_k × g_n,k)]  (6,)

The observation thus hands over (L, 6, n) numbers instead of the (L, K, 6, n) tensor of a
generic ∂local/∂q, and the network's side costs O(M) cross products (M = the points the max-pool
selected) and one (6L)·n product.

Any object with the attributes ``local``, ``body_jacobians`` and ``mask`` of :class:`LinkClouds`
is accepted where a :class:`LinkClouds` is expected, so an observation module can return its own
type without importing cbfinc.cbf.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cbfinc import _checks
from cbfinc.errors import InvalidInputError

#: The paper's finite-difference step for the numeric Lie derivative [rad].
FD_STEP = 1.0 / 60.0
LIE_MODES = ("exact", "numeric")
#: Width of a point: p' (3) and n' (3).
POINT_DIM = 6


@dataclass(frozen=True)
class LinkClouds:
    """One observation in link frames, as the network and its Lie derivative consume it.

    Attributes:
        local: (L, K, 6) points (p' [m], n') in each link's frame.
        body_jacobians: (L, 6, n) body Jacobian of each link frame, rows [v' [m/rad];
            ω' [1/rad]] in that frame (module docstring); None if only values are needed
            (the numeric Lie derivative).
        mask: (L, K) bool, True for real points, False for padding; None = all real.
    """

    local: np.ndarray
    body_jacobians: np.ndarray | None = None
    mask: np.ndarray | None = None


# Column indices for both cross products at once: (x × g)_i = x_I g_J − x_J g_I, for x = p'
# (columns 0–2) and n' (3–5). Gathers beat np.cross (~20 µs of overhead a call) 2–3×.
_CROSS_I = np.array([1, 2, 0, 4, 5, 3])
_CROSS_J = np.array([2, 0, 1, 5, 3, 4])


def link_wrenches(points: np.ndarray, grads: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(L, 6) wrenches [Σ g_p; Σ (p' × g_p + n' × g_n)] per link.

    Args:
        points, grads: (M, 6) points and their gradients, grouped by link (link ℓ's rows are
            ``starts[ℓ]`` up to ``starts[ℓ + 1]``; every link has at least one row).
        starts: (L,) first row of each link.
    """
    cross = points[:, _CROSS_I] * grads[:, _CROSS_J] - points[:, _CROSS_J] * grads[:, _CROSS_I]
    rows = np.empty((points.shape[0], 6), dtype=cross.dtype)
    rows[:, :3] = grads[:, :3]
    rows[:, 3:] = cross[:, :3] + cross[:, 3:]
    return np.add.reduceat(rows, starts, axis=0)


def check_jacobians(body_jacobians: Any, n_links: int, n: int) -> np.ndarray:
    jac = _checks.array(body_jacobians, "body_jacobians", 3, n)
    if jac.shape[:2] != (n_links, 6):
        raise InvalidInputError(
            f"body_jacobians: must have shape ({n_links}, 6, {n}), got {jac.shape}"
        )
    return jac


def lie_derivative(local: np.ndarray, dh_dq_direct: np.ndarray, dh_dlocal: np.ndarray,
                   body_jacobians: np.ndarray) -> np.ndarray:
    """Total dh/dq of h(q, local(q)) for fixed world points (module docstring: the formula).

    Args:
        local: (L, K, 6) points in link frames.
        dh_dq_direct: (n,) ∂h/∂q at fixed ``local`` [1/rad].
        dh_dlocal: (L, K, 6) ∂h/∂local.
        body_jacobians: (L, 6, n) link body Jacobians, rows [v'; ω'] in the link frame.
    Returns:
        (n,) dh/dq [1/rad].
    """
    dq = _checks.array(dh_dq_direct, "dh_dq_direct", 1)
    loc = _checks.array(local, "local", 3, POINT_DIM)
    grad = _checks.array(dh_dlocal, "dh_dlocal", 3, POINT_DIM)
    if grad.shape != loc.shape:
        raise InvalidInputError(f"dh_dlocal: must have shape {loc.shape}, got {grad.shape}")
    L = loc.shape[0]
    jac = check_jacobians(body_jacobians, L, dq.shape[0])
    K = loc.shape[1]
    wrench = link_wrenches(loc.reshape(-1, 6), grad.reshape(-1, 6), np.arange(L) * K)
    return dq - wrench.reshape(-1) @ jac.reshape(6 * L, -1)
