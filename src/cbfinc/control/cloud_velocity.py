"""Velocities of moving obstacles estimated from consecutive point-cloud frames (a LiDAR's).

A LiDAR returns positions and normals, no velocities; the CBF condition's obstacle term
∂h/∂o·ȯ needs the velocity of every point. :class:`CloudVelocityTracker` estimates it per
obstacle, frame by frame:

1. **Cluster** the frame's points: voxels of ``cell`` metres, occupied voxels joined when they
   touch (26-neighbourhood; connected components). Floor hits (on z = 0, normal +z) are left
   out: the floor does not move.
2. **Associate** each cluster with the nearest track of the previous frame (centroid distance
   below ``gate``; greedy, nearest pairs first). A cluster without one starts a new track at
   velocity 0 (the reset on association failure); a track without a cluster is dropped.
3. **Measure** the cluster's displacement Δ since the track's last frame by point-to-plane
   registration: each point p_i is paired with the nearest point p_j of the track's last frame
   whose normal agrees (n_i·n_j > ``normal_agreement``) and which is within ``pair_gate``; the
   pair says n_j·Δ ≈ n_j·(p_i − p_j). Only the motion *along the surface normals* is observed:
   a sensor on the moving arm slides its hits along a face (which a centroid difference reads
   as motion), and that sliding changes no n_j·(p_i − p_j). The unobserved directions (one
   face seen: the two in its plane) are left to the prior.
4. **Filter** the velocity v of the track with a Kalman filter in information form: v is a
   random walk (process noise ``process_noise`` (m/s)²/s per axis), each frame's pairs are
   measurements n_j·Δt·v = n_j·(p_i − p_j) + e with e of standard deviation ``point_noise`` [m];
   a new track starts at v = 0 with covariance ``prior_speed``² I (boxes are slow).
5. **Assign** each point its cluster's velocity (0 for floor hits, invalid slots and clusters
   of one frame).

Units: metres, seconds; points in one fixed frame (the world frame) at every call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from cbfinc import _checks
from cbfinc.errors import InvalidInputError

#: The 13 voxel offsets of one half of the 26-neighbourhood (the other half is their negation).
_HALF_NEIGHBOURS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1)
                             for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)], dtype=np.int64)


@dataclass(frozen=True)
class CloudVelocitySettings:
    """The tracker's parameters (module docstring; units m, s).

    Attributes:
        cell: voxel edge of the clustering [m].
        gate: largest centroid distance of a cluster to its track between frames [m].
        pair_gate: largest distance of a point to its partner in the previous frame [m].
        normal_agreement: smallest n_i·n_j of a point pair.
        point_noise: standard deviation of one point-to-plane residual [m].
        process_noise: velocity random-walk intensity [(m/s)²/s] per axis.
        prior_speed: standard deviation of a new track's velocity per axis [m/s].
        floor_height: points at z below this with an upward normal are floor hits [m].
    """

    cell: float = 0.08
    gate: float = 0.1
    pair_gate: float = 0.1
    normal_agreement: float = 0.9
    point_noise: float = 0.003
    process_noise: float = 0.001
    prior_speed: float = 0.05
    floor_height: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("cell", "gate", "pair_gate", "point_noise", "process_noise",
                     "prior_speed", "floor_height"):
            object.__setattr__(self, name, _checks.positive(getattr(self, name), name))
        object.__setattr__(self, "normal_agreement", _checks.in_range(
            self.normal_agreement, "normal_agreement", -1.0, 1.0))


def cluster_points(points: np.ndarray, cell: float) -> np.ndarray:
    """(N,) cluster label of each of the (N, 3) ``points`` [m]: connected components of the
    occupied voxels of edge ``cell`` [m] under the 26-neighbourhood; labels 0..C−1 in the
    order of each cluster's smallest voxel code."""
    if not len(points):
        return np.zeros(0, dtype=np.int64)
    keys = np.floor(points / cell).astype(np.int64)
    lo = keys.min(axis=0) - 1  # offset so that every neighbour's code stays positive
    span = keys.max(axis=0) - lo + 2
    stride = np.array([span[1] * span[2], span[2], 1])
    codes, first, inverse = np.unique((keys - lo) @ stride, return_index=True,
                                      return_inverse=True)
    voxels = keys[first] - lo
    m = len(codes)
    rows, cols = [], []
    for off in _HALF_NEIGHBOURS:
        target = (voxels + off) @ stride
        pos = np.minimum(np.searchsorted(codes, target), m - 1)
        hit = codes[pos] == target
        rows.append(np.nonzero(hit)[0])
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    # components by min-label propagation with pointer jumping (a few vectorised rounds)
    label = np.arange(m)
    while True:
        low = np.minimum(label[r], label[c])
        new = label.copy()
        np.minimum.at(new, r, low)
        np.minimum.at(new, c, low)
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    _, voxel_label = np.unique(label, return_inverse=True)
    return voxel_label.reshape(-1)[inverse.reshape(-1)].astype(np.int64)


class CloudVelocityTracker:
    """Per-point velocities of a point cloud from its consecutive frames (module docstring).

    Call :meth:`update` once per frame, times increasing; :meth:`reset` between roll-outs.
    The state is the previous frame's tracks: centroids (T, 3) [m], velocities (T, 3) [m/s],
    covariances (T, 3, 3), and its points, normals and track of each point.
    """

    def __init__(self, settings: CloudVelocitySettings | None = None) -> None:
        if settings is None:
            settings = CloudVelocitySettings()
        elif not isinstance(settings, CloudVelocitySettings):
            raise InvalidInputError(f"settings: must be a CloudVelocitySettings, got "
                                    f"{type(settings).__name__}")
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        """Forget every track (a new roll-out)."""
        self._t: float | None = None
        self._centroids = np.zeros((0, 3))
        self._v = np.zeros((0, 3))
        self._P = np.zeros((0, 3, 3))
        self._points = np.zeros((0, 3))
        self._normals = np.zeros((0, 3))
        self._track_of_point = np.zeros(0, dtype=np.int64)
        self._tree: cKDTree | None = None

    @property
    def tracks(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(centroid (3,) [m], velocity (3,) [m/s]) of every current track."""
        return [(c.copy(), v.copy()) for c, v in zip(self._centroids, self._v, strict=True)]

    def update(self, points: np.ndarray, normals: np.ndarray, t: float,
               valid: np.ndarray | None = None) -> np.ndarray:
        """The (N, 3) velocity [m/s] of each of the (N, 3) ``points`` [m] (outward unit
        ``normals``) seen at time ``t`` [s]; ``valid`` (N,) bool marks real hits (None: all).

        A frame at a time not after the previous one resets the tracker (a new roll-out).
        """
        s = self.settings
        points = np.asarray(points, dtype=np.float64)
        normals = np.asarray(normals, dtype=np.float64)
        n = len(points)
        mask = np.ones(n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool).copy()
        mask &= ~((points[:, 2] < s.floor_height) & (normals[:, 2] > 0.99))  # floor hits
        velocities = np.zeros((n, 3))
        dt = None if self._t is None or not t > self._t else float(t) - self._t
        if dt is None:
            self.reset()
        self._t = float(t)
        idx = np.nonzero(mask)[0]
        pts, nrm = points[idx], normals[idx]
        labels = cluster_points(pts, s.cell)
        n_clusters = int(labels.max()) + 1 if len(labels) else 0
        counts = np.bincount(labels, minlength=n_clusters).astype(np.float64)
        centroids = np.column_stack([np.bincount(labels, pts[:, a], n_clusters)
                                     for a in range(3)]).reshape(-1, 3) / counts[:, None] \
            if n_clusters else np.zeros((0, 3))
        match = (self._associate(centroids) if dt is not None
                 else np.full(n_clusters, -1, dtype=np.int64))
        # new tracks (no match: a new obstacle or a failed association) start at rest
        v = np.zeros((n_clusters, 3))
        P = np.broadcast_to(np.eye(3) * s.prior_speed ** 2, (n_clusters, 3, 3)).copy()
        old = match >= 0
        if old.any():
            assert dt is not None  # matches are made only with a previous frame
            v[old], P[old] = self._filtered(match, labels, pts, nrm, dt)
            velocities[idx] = np.where(old[labels][:, None], v[labels], 0.0)
        self._centroids, self._v, self._P = centroids, v, P
        self._points, self._normals, self._track_of_point = pts, nrm, labels
        self._tree = cKDTree(pts) if len(pts) else None
        return velocities

    def _associate(self, centroids: np.ndarray) -> np.ndarray:
        """(C,) the previous track of each cluster (−1: none): nearest centroid pairs first,
        each track at most once, within the gate."""
        match = np.full(len(centroids), -1, dtype=np.int64)
        n_old = len(self._centroids)
        if not n_old or not len(centroids):
            return match
        k = min(4, n_old)
        dist, j = cKDTree(self._centroids).query(centroids, k=k,
                                                 distance_upper_bound=self.settings.gate)
        # k = 1 gives (C,) arrays: one shape for both cases
        dist = np.asarray(dist).reshape(len(centroids), k)
        j = np.asarray(j).reshape(len(centroids), k)
        c_idx = np.repeat(np.arange(len(centroids)), k)
        dist, j = dist.ravel(), j.ravel()
        ok = np.isfinite(dist)
        used = np.zeros(n_old, dtype=bool)
        for flat in np.nonzero(ok)[0][np.argsort(dist[ok], kind="stable")]:
            c, tr = int(c_idx[flat]), int(j[flat])
            if match[c] < 0 and not used[tr]:
                match[c] = tr
                used[tr] = True
        return match

    def _filtered(self, match: np.ndarray, labels: np.ndarray, pts: np.ndarray,
                  nrm: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(v, P) of the matched clusters (those with ``match`` >= 0, in order): the predict
        step over ``dt`` [s], then the point-to-plane pairs of this frame's points with the
        previous frame's nearest point of the same track and normal."""
        s = self.settings
        assert self._tree is not None  # a matched track had points
        old = np.nonzero(match >= 0)[0]
        track = match[old]
        P_prior = self._P[track] + np.eye(3) * (s.process_noise * dt)
        v_prior = self._v[track]
        dist, j = self._tree.query(pts, distance_upper_bound=s.pair_gate)
        ok = np.isfinite(dist)
        j = np.where(ok, j, 0)
        n_old = self._normals[j]
        ok &= self._track_of_point[j] == match[labels]
        ok &= np.einsum("ij,ij->i", nrm, n_old) > s.normal_agreement
        # per cluster: Σ n nᵀ and Σ n r over its pairs, r = n·(p_i − p_j)
        r = np.einsum("ij,ij->i", n_old, pts - self._points[j])
        lab, n_ok, r_ok = labels[ok], n_old[ok], r[ok]
        info = np.zeros((len(match), 3, 3))
        np.add.at(info, lab, n_ok[:, :, None] * n_ok[:, None, :])
        rhs = np.zeros((len(match), 3))
        np.add.at(rhs, lab, n_ok * r_ok[:, None])
        # information form: Λ = P⁻¹ + (Δt²/σ²) Σ n nᵀ, Λ v = P⁻¹ v̂ + (Δt/σ²) Σ n r
        w = dt / s.point_noise ** 2
        prior_info = np.linalg.inv(P_prior)
        P_new = np.linalg.inv(prior_info + (dt * w) * info[old])
        vec = np.einsum("kij,kj->ki", prior_info, v_prior) + w * rhs[old]
        return np.einsum("kij,kj->ki", P_new, vec), P_new
