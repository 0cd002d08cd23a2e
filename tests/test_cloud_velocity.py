"""control/cloud_velocity.py: per-point velocities of moving boxes from consecutive frames.

Synthetic frames: the visible faces of boxes translating at constant velocity, sampled where
a moving sensor's rays would hit them (a grid shifted by a random offset every frame, so hits
slide over the faces as a LiDAR's on a moving arm do).
"""

from __future__ import annotations

import numpy as np
import pytest

from cbfinc.control.cloud_velocity import (
    CloudVelocitySettings,
    CloudVelocityTracker,
    cluster_points,
)
from cbfinc.errors import InvalidInputError

DT = 1.0 / 30.0


def _faces(center, half, faces, rng, spacing=0.03):
    """Points and outward normals on the ``faces`` (axis, sign) of an axis-aligned box, on a
    grid of ``spacing`` [m] shifted at random (sliding hits)."""
    pts, nrm = [], []
    for axis, sign in faces:
        a, b = [k for k in range(3) if k != axis]
        offset = rng.uniform(0, spacing, 2)
        ua = np.arange(-half[a] + offset[0], half[a], spacing)
        ub = np.arange(-half[b] + offset[1], half[b], spacing)
        A, B = np.meshgrid(ua, ub, indexing="ij")
        p = np.zeros((A.size, 3))
        p[:, a], p[:, b] = A.ravel(), B.ravel()
        p[:, axis] = sign * half[axis]
        n = np.zeros_like(p)
        n[:, axis] = sign
        pts.append(p + center)
        nrm.append(n)
    return np.concatenate(pts), np.concatenate(nrm)


THREE_FACES = ((0, -1), (1, -1), (2, 1))


def _frames(boxes, steps, seed=0, faces=THREE_FACES):
    """Yield (t, points, normals, labels) for ``boxes`` [(center, half, velocity)]."""
    rng = np.random.default_rng(seed)
    for k in range(steps):
        t = k * DT
        parts = [_faces(np.asarray(c) + np.asarray(v) * t, np.asarray(h), faces, rng)
                 for c, h, v in boxes]
        labels = np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(parts)])
        yield (t, np.concatenate([p for p, _ in parts]), np.concatenate([n for _, n in parts]),
               labels)


BOXES = [((0.5, 0.2, 0.3), (0.08, 0.06, 0.1), (0.03, 0.0, 0.0)),
         ((0.2, -0.4, 0.2), (0.1, 0.1, 0.05), (0.0, -0.03, 0.02)),
         ((-0.3, 0.3, 0.4), (0.07, 0.07, 0.07), (0.0, 0.0, 0.0))]


def test_clusters_are_the_boxes():
    for _, pts, _, labels in _frames(BOXES, 1):
        got = cluster_points(pts, 0.04)
        assert got.max() + 1 == len(BOXES)
        for i in range(len(BOXES)):  # one cluster per box, and no cluster spans two
            assert len(np.unique(got[labels == i])) == 1
        assert len({int(got[labels == i][0]) for i in range(len(BOXES))}) == len(BOXES)


def test_estimate_converges_to_the_true_velocity():
    tracker = CloudVelocityTracker()
    frames = list(_frames(BOXES, 20))
    for t, pts, nrm, _ in frames:
        vel = tracker.update(pts, nrm, t)
    labels = frames[-1][3]
    for i, (_, _, v) in enumerate(BOXES):
        err = np.abs(vel[labels == i] - np.asarray(v)).max()
        assert err < 0.003, (i, vel[labels == i][0], v)


def test_the_first_frame_and_a_static_box_with_sliding_hits_give_no_motion():
    tracker = CloudVelocityTracker()
    box = [((0.4, 0.0, 0.3), (0.1, 0.1, 0.1), (0.0, 0.0, 0.0))]
    speeds = []
    for t, pts, nrm, _ in _frames(box, 15, seed=3):
        speeds.append(np.linalg.norm(tracker.update(pts, nrm, t), axis=1).max())
    assert speeds[0] == 0.0
    assert max(speeds) < 0.002  # a centroid difference of the sliding hits reads ~0.3 m/s


def test_one_face_observes_only_its_normal_component():
    tracker = CloudVelocityTracker()
    box = [((0.4, 0.0, 0.3), (0.1, 0.1, 0.1), (0.02, 0.02, 0.0))]
    for t, pts, nrm, _ in _frames(box, 25, faces=((0, -1),)):
        vel = tracker.update(pts, nrm, t)
    assert vel[:, 0] == pytest.approx(0.02, abs=0.002)  # along the face's normal
    assert np.abs(vel[:, 1]).max() < 0.005  # in its plane: unobserved, left near the prior 0


def test_association_failure_and_time_reset_restart_the_track():
    tracker = CloudVelocityTracker(CloudVelocitySettings(gate=0.05))
    box = [((0.4, 0.0, 0.3), (0.1, 0.1, 0.1), (0.03, 0.0, 0.0))]
    frames = list(_frames(box, 12))
    for t, pts, nrm, _ in frames:
        vel = tracker.update(pts, nrm, t)
    assert vel[:, 0].min() > 0.02
    t, pts, nrm, _ = frames[-1]
    jumped = tracker.update(pts + [0.2, 0.0, 0.0], nrm, t + DT)  # beyond the gate: new track
    assert np.all(jumped == 0.0)
    tracker.update(pts, nrm, t + 2 * DT)
    assert np.all(tracker.update(pts, nrm, 0.0) == 0.0)  # time went back: a new roll-out


def test_floor_hits_and_invalid_slots_get_no_velocity():
    tracker = CloudVelocityTracker()
    box = [((0.4, 0.0, 0.3), (0.1, 0.1, 0.1), (0.03, 0.0, 0.0))]
    floor = np.column_stack([np.linspace(-0.5, 0.5, 20), np.zeros(20), np.zeros(20)])
    up = np.tile([0.0, 0.0, 1.0], (20, 1))
    for t, pts, nrm, _ in _frames(box, 10):
        p, n = np.concatenate([pts, floor]), np.concatenate([nrm, up])
        valid = np.ones(len(p), dtype=bool)
        valid[0] = False
        vel = tracker.update(p, n, t, valid)
    assert np.all(vel[-20:] == 0.0) and np.all(vel[0] == 0.0)
    assert vel[1:-20, 0].min() > 0.02


def test_bad_settings_are_refused():
    with pytest.raises(InvalidInputError, match="cell: must be"):
        CloudVelocitySettings(cell=0.0)
    with pytest.raises(InvalidInputError, match="settings: must be a CloudVelocitySettings"):
        CloudVelocityTracker("fast")
