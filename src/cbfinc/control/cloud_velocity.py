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

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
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


@dataclass
class _Track:
    """One obstacle followed over frames: its last points, normals, centroid, and the
    velocity estimate v (3,) [m/s] with its covariance P (3, 3)."""

    points: np.ndarray
    normals: np.ndarray
    centroid: np.ndarray
    v: np.ndarray
    P: np.ndarray
    frames: int = 1
    tree: cKDTree = field(init=False)

    def __post_init__(self) -> None:
        self.tree = cKDTree(self.points)


def cluster_points(points: np.ndarray, cell: float) -> np.ndarray:
    """(N,) cluster label of each of the (N, 3) ``points`` [m]: connected components of the
    occupied voxels of edge ``cell`` [m] under the 26-neighbourhood; labels 0..C−1."""
    if not len(points):
        return np.zeros(0, dtype=np.int64)
    keys = np.floor(points / cell).astype(np.int64)
    voxels, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    m = len(voxels)
    # one integer per voxel (offset so that neighbours stay positive), sorted for searchsorted
    lo = voxels.min(axis=0) - 1
    span = voxels.max(axis=0) - lo + 2
    code = ((voxels - lo) * np.array([span[1] * span[2], span[2], 1])).sum(axis=1)
    order = np.argsort(code)
    sorted_code = code[order]
    rows, cols = [np.arange(m)], [np.arange(m)]
    for off in _HALF_NEIGHBOURS:
        target = ((voxels + off - lo) * np.array([span[1] * span[2], span[2], 1])).sum(axis=1)
        pos = np.minimum(np.searchsorted(sorted_code, target), m - 1)
        hit = sorted_code[pos] == target
        rows.append(np.nonzero(hit)[0])
        cols.append(order[pos[hit]])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(m, m))
    _, voxel_label = connected_components(graph, directed=False)
    return voxel_label[inverse].astype(np.int64)


class CloudVelocityTracker:
    """Per-point velocities of a point cloud from its consecutive frames (module docstring).

    Call :meth:`update` once per frame, times increasing; :meth:`reset` between roll-outs.
    """

    def __init__(self, settings: CloudVelocitySettings | None = None) -> None:
        if settings is None:
            settings = CloudVelocitySettings()
        elif not isinstance(settings, CloudVelocitySettings):
            raise InvalidInputError(f"settings: must be a CloudVelocitySettings, got "
                                    f"{type(settings).__name__}")
        self.settings = settings
        self._tracks: list[_Track] = []
        self._t: float | None = None

    def reset(self) -> None:
        """Forget every track (a new roll-out)."""
        self._tracks = []
        self._t = None

    @property
    def tracks(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(centroid (3,) [m], velocity (3,) [m/s]) of every current track."""
        return [(tr.centroid.copy(), tr.v.copy()) for tr in self._tracks]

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
        dt = None if self._t is None or not t > self._t else t - self._t
        if dt is None:
            self._tracks = []
        self._t = float(t)
        idx = np.nonzero(mask)[0]
        if not len(idx):
            self._tracks = []
            return velocities
        pts, nrm = points[idx], normals[idx]
        labels = cluster_points(pts, s.cell)
        n_clusters = int(labels.max()) + 1
        members = [np.nonzero(labels == c)[0] for c in range(n_clusters)]
        centroids = np.array([pts[m].mean(axis=0) for m in members])
        matched = self._associate(centroids) if dt is not None else {}
        tracks: list[_Track] = []
        for c, m in enumerate(members):
            old = matched.get(c)
            if old is None:  # a new obstacle, or the association failed: start at rest
                tr = _Track(pts[m], nrm[m], centroids[c], np.zeros(3),
                            np.eye(3) * s.prior_speed ** 2)
            else:
                assert dt is not None  # associations are made only with a previous frame
                v, P = self._filtered(old, pts[m], nrm[m], dt)
                tr = _Track(pts[m], nrm[m], centroids[c], v, P, old.frames + 1)
                velocities[idx[m]] = v
            tracks.append(tr)
        self._tracks = tracks
        return velocities

    def _associate(self, centroids: np.ndarray) -> dict[int, _Track]:
        """cluster index -> previous track, nearest centroid pairs first, within the gate."""
        if not self._tracks:
            return {}
        old = np.array([tr.centroid for tr in self._tracks])
        dist = np.linalg.norm(centroids[:, None, :] - old[None, :, :], axis=2)
        out: dict[int, _Track] = {}
        used: set[int] = set()
        for flat in np.argsort(dist, axis=None):
            c, k = divmod(int(flat), len(old))
            if dist[c, k] > self.settings.gate:
                break
            if c in out or k in used:
                continue
            out[c] = self._tracks[k]
            used.add(k)
        return out

    def _filtered(self, track: _Track, pts: np.ndarray, nrm: np.ndarray, dt: float
                  ) -> tuple[np.ndarray, np.ndarray]:
        """The track's (v, P) after the predict step over ``dt`` [s] and the point-to-plane
        measurement of this frame's (M, 3) ``pts`` and ``nrm``."""
        s = self.settings
        P = track.P + np.eye(3) * (s.process_noise * dt)
        dist, j = track.tree.query(pts, distance_upper_bound=s.pair_gate)
        ok = np.isfinite(dist)
        j = j[ok]
        n_old = track.normals[j]
        ok_normal = np.einsum("ij,ij->i", nrm[ok], n_old) > s.normal_agreement
        n_old = n_old[ok_normal]
        if not len(n_old):
            return track.v.copy(), P
        residual = np.einsum("ij,ij->i", n_old, pts[ok][ok_normal] - track.points[j[ok_normal]])
        # information form: Λ = P⁻¹ + Σ (Δt/σ)² n nᵀ, Λ v = P⁻¹ v̂ + Σ (Δt/σ²) n r
        w = dt / s.point_noise ** 2
        prior_info = np.linalg.inv(P)
        info = prior_info + (dt * w) * (n_old.T @ n_old)
        vec = prior_info @ track.v + w * (n_old.T @ residual)
        P_new = np.linalg.inv(info)
        return P_new @ vec, P_new
