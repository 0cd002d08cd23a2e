"""Helpers shared by tests/test_observations.py and tests/test_link_frames.py."""

from __future__ import annotations

import math

import numpy as np

from cbfinc.scene import Box, Scene


def rot(axis, angle):
    """(3, 3) rotation by ``angle`` [rad] about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    S = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * S + (1 - math.cos(angle)) * S @ S


def scene_with_floor():
    """Two boxes (one yawed) above the floor, within reach of both arms."""
    return Scene((Box(center=(0.4, 0.1, 0.3), half_extents=(0.1, 0.2, 0.15),
                      rotation=rot((0, 0, 1), 0.4)),
                  Box(center=(-0.2, 0.4, 0.6), half_extents=(0.05, 0.05, 0.1))), floor=True)


def fd_features(obs, q, lc, delta=1e-6):
    """(L, M, 6, n) central differences of the transform, the world cloud held fixed."""
    cols = []
    for j in range(len(q)):
        e = np.zeros(len(q))
        e[j] = delta
        F = []
        for qq in (q + e, q - e):
            R, o, _ = obs.links.frames(qq)
            F.append(obs.links.transform(R, o, lc.cloud, lc.indices))
        cols.append((F[0] - F[1]) / (2 * delta))
    return np.stack(cols, axis=-1)


def skew_stack(x):
    """(..., 3, 3) [x]× of (..., 3)."""
    S = np.zeros((*x.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -x[..., 2], x[..., 1], -x[..., 0]
    return S - np.swapaxes(S, -1, -2)
