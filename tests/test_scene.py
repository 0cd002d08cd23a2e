"""Tests for cbfinc.scene: Box, Scene, the scene generators and the JSON scene format."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cbfinc.scene.io as scene_io
from cbfinc.errors import CbfincError, FileFormatError, InvalidInputError
from cbfinc.scene import (
    Box,
    Scene,
    controller_scene,
    crowds_base,
    footprint_distance_to_z_axis,
    load_scene,
    save_scene,
    scene_from_dict,
    scene_to_dict,
    test_scene,  # imported on purpose: checks that pytest does not collect it as a test
    training_scene,
)


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix (QR of a Gaussian matrix, sign-fixed, det +1)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def brute_force_signed_distance(box: Box, points: np.ndarray, n: int = 120) -> np.ndarray:
    """Reference signed distance from a dense grid of surface samples (error <= grid spacing)."""
    h = box.half_extents
    u = np.linspace(-1.0, 1.0, n)
    samples = []
    for axis, sign in product(range(3), (-1.0, 1.0)):
        a, b = [i for i in range(3) if i != axis]
        ua, ub = np.meshgrid(u * h[a], u * h[b], indexing="ij")
        face = np.zeros((n * n, 3))
        face[:, axis] = sign * h[axis]
        face[:, a] = ua.ravel()
        face[:, b] = ub.ravel()
        samples.append(face)
    surface = box.center + np.concatenate(samples) @ box.rotation.T
    d = np.min(np.linalg.norm(points[:, None, :] - surface[None, :, :], axis=2), axis=1)
    # Sign from an independent inside test: all box-frame coordinates within the half-extents.
    local = np.linalg.solve(box.rotation, (points - box.center).T).T
    inside = np.all(np.abs(local) < h, axis=1)
    return np.where(inside, -d, d)


# ------------------------------------------------------------------------------------------ Box


class TestBoxValidation:
    def test_defaults_and_dtypes(self) -> None:
        b = Box([0, 0, 1], [1, 2, 3])
        assert b.center.dtype == np.float64 and b.half_extents.dtype == np.float64
        np.testing.assert_array_equal(b.rotation, np.eye(3))
        np.testing.assert_array_equal(b.velocity, np.zeros(3))
        np.testing.assert_array_equal(b.quat_wxyz, [1.0, 0.0, 0.0, 0.0])
        assert not b.is_moving

    @pytest.mark.parametrize(
        ("kwargs", "field"),
        [
            ({"center": [0, 0]}, "center"),
            ({"center": [0, np.nan, 0]}, "center[1]"),
            ({"center": ["a", 0, 0]}, "center"),
            ({"half_extents": [0.1, 0.0, 0.1]}, "half_extents[1]"),
            ({"half_extents": [0.1, 0.1, -0.2]}, "half_extents[2]"),
            ({"half_extents": [0.1, np.inf, 0.1]}, "half_extents[1]"),
            ({"rotation": np.eye(2)}, "rotation"),
            ({"rotation": np.eye(3) * 1.01}, "rotation"),
            ({"rotation": np.diag([1.0, 1.0, -1.0])}, "rotation"),
            ({"velocity": [0, 0, 0, 0]}, "velocity"),
            ({"velocity": [0, 0, np.nan]}, "velocity[2]"),
        ],
    )
    def test_rejects_bad_fields(self, kwargs: dict[str, Any], field: str) -> None:
        args = {"center": [0, 0, 0], "half_extents": [0.1, 0.1, 0.1], **kwargs}
        with pytest.raises(InvalidInputError, match=r"^" + field.replace("[", r"\[")):
            Box(**args)

    def test_accepts_nearly_orthonormal_rotation_and_reorthonormalises(self) -> None:
        R = yaw_matrix(0.3) + 3e-7
        b = Box([0, 0, 0], [1, 1, 1], R)
        np.testing.assert_allclose(b.rotation, R, atol=1e-6)
        np.testing.assert_allclose(b.rotation.T @ b.rotation, np.eye(3), atol=1e-15)

    def test_from_quat_validation(self) -> None:
        with pytest.raises(InvalidInputError, match="quat_wxyz"):
            Box.from_quat([0, 0, 0], [1, 1, 1], [0, 0, 0, 0])
        with pytest.raises(InvalidInputError, match="quat_wxyz"):
            Box.from_quat([0, 0, 0], [1, 1, 1], [1, 0, 0, 0.01])
        with pytest.raises(InvalidInputError, match=r"quat_wxyz\[2\]"):
            Box.from_quat([0, 0, 0], [1, 1, 1], [1, 0, np.nan, 0])
        b = Box.from_quat([0, 0, 0], [1, 1, 1], [1 + 1e-8, 0, 0, 0])
        assert abs(np.linalg.norm(b.quat_wxyz) - 1.0) < 1e-15

    def test_from_quat_matches_rotation_matrix(self) -> None:
        yaw = 0.7
        b = Box.from_quat([0, 0, 0], [1, 1, 1], [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
        np.testing.assert_allclose(b.rotation, yaw_matrix(yaw), atol=1e-15)
        # The box x axis (column 0) points along (cos yaw, sin yaw, 0) in the world.
        np.testing.assert_allclose(b.rotation[:, 0], [math.cos(yaw), math.sin(yaw), 0], atol=1e-15)

    def test_immutable(self) -> None:
        src = np.array([0.0, 0.0, 1.0])
        b = Box(src, [1, 1, 1])
        src[0] = 5.0  # the box holds a copy
        assert b.center[0] == 0.0
        for arr in (b.center, b.half_extents, b.rotation, b.velocity, b.quat_wxyz):
            assert not arr.flags.writeable
            with pytest.raises(ValueError):
                arr[0] = 1.0
        with pytest.raises(dataclasses.FrozenInstanceError):
            b.center = np.zeros(3)  # type: ignore[misc]

    def test_equality_and_hash(self) -> None:
        a = Box([0, 0, 0.5], [0.1, 0.2, 0.3], yaw_matrix(0.4), [0.01, 0, 0])
        b = Box([0, 0, 0.5], [0.1, 0.2, 0.3], yaw_matrix(0.4), [0.01, 0, 0])
        assert a == b and a.equals(b) and hash(a) == hash(b)
        assert len({a, b}) == 1
        assert a != Box([0, 0, 0.5], [0.1, 0.2, 0.3])
        assert a != "box"
        assert Box([0.0, 0, 0], [1, 1, 1]) == Box([-0.0, 0, 0], [1, 1, 1])
        assert hash(Box([0.0, 0, 0], [1, 1, 1])) == hash(Box([-0.0, 0, 0], [1, 1, 1]))

    def test_rebuilding_from_own_rotation_is_exact(self) -> None:
        rng = np.random.default_rng(5)
        for _ in range(50):
            b = Box(rng.normal(size=3), [0.1, 0.2, 0.3], random_rotation(rng))
            assert Box(b.center, b.half_extents, b.rotation) == b
            moved = dataclasses.replace(b, velocity=[0.0, 0.0, 1.0])
            np.testing.assert_array_equal(moved.rotation, b.rotation)

    def test_at_moves_centre_only(self) -> None:
        b = Box([0.1, 0.2, 0.3], [0.1, 0.1, 0.1], yaw_matrix(1.0), velocity=[0.03, -0.01, 0.02])
        assert b.is_moving and b.speed == pytest.approx(math.sqrt(0.0014))
        b2 = b.at(2.0)
        np.testing.assert_allclose(b2.center, [0.16, 0.18, 0.34], atol=1e-15)
        np.testing.assert_array_equal(b2.rotation, b.rotation)
        np.testing.assert_array_equal(b2.velocity, b.velocity)
        np.testing.assert_array_equal(b2.half_extents, b.half_extents)
        np.testing.assert_allclose(b.at(-1.0).center, [0.07, 0.21, 0.28], atol=1e-15)
        assert b.at(0) == b
        static = Box([1, 2, 3], [1, 1, 1])
        assert static.at(100.0) == static
        for bad in (math.nan, math.inf, "1", None, True):
            with pytest.raises(InvalidInputError, match="^t:"):
                b.at(bad)  # type: ignore[arg-type]


class TestBoxGeometry:
    def test_corners_axis_aligned(self) -> None:
        b = Box([1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
        expected = {(1 + sx * 0.1, 2 + sy * 0.2, 3 + sz * 0.3) for sx, sy, sz in
                    product((-1, 1), repeat=3)}
        got = {tuple(c) for c in np.round(b.corners(), 12)}
        assert got == {tuple(np.round(e, 12)) for e in expected}

    def test_corners_rotated(self) -> None:
        rng = np.random.default_rng(0)
        b = Box([0.2, -0.1, 0.5], [0.1, 0.2, 0.3], random_rotation(rng))
        c = b.corners()
        assert c.shape == (8, 3)
        np.testing.assert_allclose(c.mean(axis=0), b.center, atol=1e-15)
        np.testing.assert_allclose(b.signed_distance(c), 0.0, atol=1e-15)
        # The longest diagonal is the full space diagonal.
        diag = np.max(np.linalg.norm(c[:, None] - c[None], axis=2))
        assert diag == pytest.approx(2 * np.linalg.norm(b.half_extents))

    def test_signed_distance_axis_aligned_analytic(self) -> None:
        b = Box([1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
        assert b.signed_distance([[1.0, 2.0, 3.0]])[0] == pytest.approx(-0.1)
        pts, expected = [], []
        for axis in range(3):
            for sign in (-1.0, 1.0):
                for d in (0.0, 0.05, 0.5, 2.0):
                    p = b.center.copy()
                    p[axis] += sign * (b.half_extents[axis] + d)
                    pts.append(p)
                    expected.append(d)
        np.testing.assert_allclose(b.signed_distance(np.array(pts)), expected, atol=1e-14)
        # Near a face inside: minus the distance to that face.
        assert b.signed_distance([[1.08, 2.0, 3.0]])[0] == pytest.approx(-0.02)
        # Corner region: Euclidean distance to the corner.
        assert b.signed_distance([[1.4, 2.6, 3.0]])[0] == pytest.approx(0.5)
        assert b.signed_distance([[1.1, 2.2, 3.3]])[0] == pytest.approx(0.0, abs=1e-15)

    def test_signed_distance_rotated_matches_brute_force(self) -> None:
        rng = np.random.default_rng(1)
        b = Box([0.1, -0.2, 0.4], [0.05, 0.15, 0.25], random_rotation(rng))
        pts = b.center + rng.uniform(-0.5, 0.5, size=(200, 3))
        sd = b.signed_distance(pts)
        ref = brute_force_signed_distance(b, pts)
        spacing = 2 * np.max(b.half_extents) / 119
        assert np.all(np.abs(sd - ref) <= spacing)
        np.testing.assert_array_equal(b.contains(pts), sd <= 0)
        assert 0 < np.count_nonzero(sd < 0) < len(pts)  # both cases were exercised

    def test_rotation_invariance(self) -> None:
        rng = np.random.default_rng(2)
        R = random_rotation(rng)
        c = np.array([0.3, 0.1, -0.2])
        aligned = Box(c, [0.1, 0.2, 0.3])
        rotated = Box(c, [0.1, 0.2, 0.3], R)
        local = rng.uniform(-0.6, 0.6, size=(300, 3))
        np.testing.assert_allclose(
            rotated.signed_distance(c + local @ rotated.rotation.T),
            aligned.signed_distance(c + local),
            atol=1e-14,
        )

    def test_contains(self) -> None:
        b = Box([0, 0, 0.5], [0.1, 0.2, 0.3], yaw_matrix(math.pi / 2))
        # After a quarter turn the long (y) side lies along world x.
        pts = [[0.15, 0.0, 0.5], [0.0, 0.15, 0.5], [0.0, 0.0, 0.79], [0.0, 0.0, 0.81]]
        np.testing.assert_array_equal(b.contains(pts), [True, False, True, False])
        assert b.contains(np.zeros((0, 3))).shape == (0,)

    def test_points_validation(self) -> None:
        b = Box([0, 0, 0], [1, 1, 1])
        for bad in ([0, 0, 0], np.zeros((2, 2)), [[0, np.nan, 0]], "abc"):
            with pytest.raises(InvalidInputError, match="^points"):
                b.signed_distance(bad)

    def test_surface_area_and_volume(self) -> None:
        b = Box([0, 0, 0], [0.1, 0.2, 0.3], yaw_matrix(0.3))
        assert b.surface_area == pytest.approx(2 * (0.2 * 0.4 + 0.4 * 0.6 + 0.2 * 0.6))
        assert b.volume == pytest.approx(0.2 * 0.4 * 0.6)


# ---------------------------------------------------------------------------------------- Scene


class TestScene:
    def test_arrays(self) -> None:
        boxes = [
            Box([0, 0, 0.5], [0.1, 0.1, 0.1], velocity=[0.0, 0.03, 0.0]),
            Box([0.3, 0, 0.5], [0.2, 0.1, 0.1], yaw_matrix(0.5)),
        ]
        s = Scene(boxes)  # any iterable is stored as a tuple
        assert isinstance(s.boxes, tuple) and len(s) == 2 and s.floor
        assert s.centers.shape == (2, 3) and s.half_extents.shape == (2, 3)
        assert s.rotations.shape == (2, 3, 3) and s.velocities.shape == (2, 3)
        np.testing.assert_array_equal(s.rotations[1], boxes[1].rotation)
        np.testing.assert_array_equal(s.half_extents[1], [0.2, 0.1, 0.1])
        for arr in (s.centers, s.half_extents, s.rotations, s.velocities):
            assert not arr.flags.writeable
        assert not s.is_static and s.max_speed == pytest.approx(0.03)

    def test_empty(self) -> None:
        s = Scene((), floor=False)
        assert len(s) == 0 and s.is_static and s.max_speed == 0.0
        assert s.centers.shape == (0, 3) and s.rotations.shape == (0, 3, 3)

    def test_at_and_equality(self) -> None:
        s = Scene((Box([0, 0, 0.5], [0.1, 0.1, 0.1], velocity=[0.0, 0.0, 0.03]),))
        later = s.at(10.0)
        np.testing.assert_allclose(later.centers, [[0, 0, 0.8]], atol=1e-15)
        assert later.floor == s.floor
        assert s.at(0.0) == s and hash(s.at(0.0)) == hash(s)
        assert later != s
        assert Scene(s.boxes, floor=False) != s

    def test_validation(self) -> None:
        with pytest.raises(InvalidInputError, match=r"^boxes\[1\]"):
            Scene((Box([0, 0, 0], [1, 1, 1]), "box"))  # type: ignore[arg-type]
        with pytest.raises(InvalidInputError, match="^boxes"):
            Scene(Box([0, 0, 0], [1, 1, 1]))  # type: ignore[arg-type]
        with pytest.raises(InvalidInputError, match="^floor"):
            Scene((), floor="yes")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------- generators


def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def reference_crowds_base(box: Box, clearance: float = 0.1, height: float = 0.3) -> bool:
    """Independent base-crowding check for a yaw-only box (its footprint is a rectangle)."""
    assert np.allclose(box.rotation[2], [0, 0, 1])
    bottom = box.center[2] - box.half_extents[2]
    R2 = box.rotation[:2, :2]
    origin_local = R2.T @ -box.center[:2]
    dist = np.linalg.norm(np.maximum(np.abs(origin_local) - box.half_extents[:2], 0.0))
    return bool(bottom < height and dist < clearance)


class TestGenerators:
    @pytest.mark.parametrize(
        "make",
        [
            training_scene,
            test_scene,
            controller_scene,
            lambda g: controller_scene(g, moving=True),
        ],
    )
    def test_deterministic(self, make: Any) -> None:
        assert make(rng(7)) == make(rng(7))
        assert make(rng(7)) != make(rng(8))

    @pytest.mark.parametrize("make", [training_scene, test_scene, controller_scene])
    def test_rejects_non_generator(self, make: Any) -> None:
        with pytest.raises(InvalidInputError, match="^rng"):
            make(7)

    def test_pytest_does_not_collect_test_scene(self) -> None:
        assert test_scene.__test__ is False  # type: ignore[attr-defined]

    def test_training_distribution(self) -> None:
        for seed in range(20):
            s = training_scene(rng(seed))
            assert len(s) == 4 and s.floor and s.is_static
            np.testing.assert_array_equal(s.half_extents, np.tile([0.05, 0.05, 0.10], (4, 1)))
            assert np.all(s.centers >= [-0.5, -0.5, 0.0]) and np.all(s.centers <= [0.5, 0.5, 1.0])
            # Yaw only: every box keeps its z axis vertical.
            np.testing.assert_allclose(s.rotations[:, :, 2], np.tile([0, 0, 1.0], (4, 1)))
        yaws = [math.atan2(b.rotation[1, 0], b.rotation[0, 0])
                for seed in range(50) for b in training_scene(rng(seed)).boxes]
        assert np.ptp(yaws) > 5.0  # spread over the whole circle

    def test_training_parameters(self) -> None:
        s = training_scene(rng(0), n_boxes=2, half_extents=(0.1, 0.2, 0.3),
                           center_low=(1, 1, 1), center_high=(1, 2, 1), floor=False)
        assert len(s) == 2 and not s.floor
        np.testing.assert_array_equal(s.centers[:, [0, 2]], np.ones((2, 2)))
        assert len(training_scene(rng(0), n_boxes=0)) == 0
        with pytest.raises(InvalidInputError, match="^n_boxes"):
            training_scene(rng(0), n_boxes=-1)
        with pytest.raises(InvalidInputError, match=r"^half_extents\[0\]"):
            training_scene(rng(0), half_extents=(0, 1, 1))
        with pytest.raises(InvalidInputError, match=r"^center_high\[1\]"):
            training_scene(rng(0), center_low=(0, 0, 0), center_high=(1, -1, 1))

    def test_test_scene_distribution_and_base_rule(self) -> None:
        g = rng(123)
        n_thin = []
        for _ in range(200):
            s = test_scene(g)
            assert len(s) == 8 and s.is_static and s.floor
            h = s.half_extents
            assert np.all(h >= 0.05) and np.all(h <= 0.25)
            assert np.all(s.centers >= [-0.5, -0.5, 0.0]) and np.all(s.centers <= [0.5, 0.5, 1.0])
            np.testing.assert_allclose(s.rotations[:, :, 2], np.tile([0, 0, 1.0], (8, 1)))
            for b in s.boxes:
                assert not reference_crowds_base(b)
                assert not crowds_base(b)
            n_thin.extend(np.count_nonzero(h == 0.05, axis=1))
        counts = np.bincount(n_thin, minlength=4)
        # Full boxes, pads and sticks (0, 1, 2 forced extents), about a third each; never 3.
        assert counts[3] == 0
        fractions = counts[:3] / len(n_thin)
        assert np.all(np.abs(fractions - 1 / 3) < 0.06), fractions

    def test_base_rule_is_active(self) -> None:
        # Without the rule some boxes do crowd the base, so the check above is not vacuous.
        g = rng(9)
        unconstrained = [b for _ in range(100) for b in test_scene(g, base_clearance=0.0).boxes]
        crowding = [reference_crowds_base(b) for b in unconstrained]
        assert any(crowding)
        assert crowding == [crowds_base(b) for b in unconstrained]

    def test_test_scene_parameters(self) -> None:
        s = test_scene(rng(0), n_boxes=3, half_extent_range=(0.1, 0.1), thin_half_extent=0.02)
        assert len(s) == 3
        assert set(np.unique(s.half_extents)) <= {0.1, 0.02}
        with pytest.raises(InvalidInputError, match=r"^half_extent_range\[1\]"):
            test_scene(rng(0), half_extent_range=(0.2, 0.1))
        with pytest.raises(InvalidInputError, match="^thin_half_extent"):
            test_scene(rng(0), thin_half_extent=0.0)
        with pytest.raises(InvalidInputError, match="max_attempts"):
            # Every centre on the base column: no box can ever be placed.
            test_scene(rng(0), center_low=(0, 0, 0), center_high=(0, 0, 0), max_attempts=50)

    def test_controller_scene(self) -> None:
        static = controller_scene(rng(3))
        assert len(static) == 6 and static.is_static
        moving = controller_scene(rng(3), moving=True)
        assert not moving.is_static and moving.max_speed == pytest.approx(0.03)
        for i, b in enumerate(moving.boxes):
            expected = np.zeros(3)
            expected[i % 3] = 0.03
            np.testing.assert_array_equal(b.velocity, expected)
            assert not crowds_base(b)
        # Same generator state -> same boxes at t = 0, whether moving or not.
        np.testing.assert_array_equal(moving.centers, static.centers)
        np.testing.assert_array_equal(moving.rotations, static.rotations)
        np.testing.assert_array_equal(moving.half_extents, static.half_extents)
        fast = controller_scene(rng(3), moving=True, speed=0.1, n_boxes=4)
        assert len(fast) == 4 and fast.max_speed == pytest.approx(0.1)
        with pytest.raises(InvalidInputError, match="^speed"):
            controller_scene(rng(3), moving=True, speed=-1.0)

    def test_crowds_base_cases(self) -> None:
        assert crowds_base(Box([0, 0, 0.1], [0.05, 0.05, 0.05]))
        assert not crowds_base(Box([0, 0, 0.5], [0.05, 0.05, 0.1]))  # bottom at 0.4 m
        assert crowds_base(Box([0, 0, 0.5], [0.05, 0.05, 0.25]))  # bottom at 0.25 m
        assert not crowds_base(Box([0.2, 0, 0.1], [0.05, 0.05, 0.05]))  # 0.15 m away
        assert crowds_base(Box([0.2, 0, 0.1], [0.05, 0.05, 0.05]), clearance=0.2)
        # A 45-degree yaw brings the corner of a square 0.2 m box to 0.2 - 0.05 * sqrt(2) m.
        b = Box([0.2, 0.0, 0.1], [0.05, 0.05, 0.05], yaw_matrix(math.pi / 4))
        assert footprint_distance_to_z_axis(b) == pytest.approx(0.2 - 0.05 * math.sqrt(2))

    def test_footprint_distance_general_rotation(self) -> None:
        g = rng(4)
        for _ in range(10):
            b = Box(g.uniform(-0.4, 0.4, 3), g.uniform(0.05, 0.2, 3), random_rotation(g))
            # Reference: distance from the z axis to a dense sampling of the solid box.
            s = g.uniform(-1, 1, size=(20000, 3))
            s = np.concatenate([s, np.sign(s)])  # include the corners
            pts = b.center + (s * b.half_extents) @ b.rotation.T
            ref = np.min(np.linalg.norm(pts[:, :2], axis=1))
            got = footprint_distance_to_z_axis(b)
            assert got <= ref + 1e-12
            assert got == pytest.approx(ref, abs=0.02)


# --------------------------------------------------------------------------------------- format

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-4, 5.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite)
# components within ±5 m/s keep the speed under the 10 m/s limit
slow = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
velocities = st.tuples(slow, slow, slow)
quat = (
    st.tuples(finite, finite, finite, finite)
    .filter(lambda q: np.linalg.norm(q) > 1e-3)
    .map(lambda q: np.asarray(q) / np.linalg.norm(q))
)


@st.composite
def boxes(draw: st.DrawFn) -> Box:
    center = draw(vec3)
    half = draw(st.tuples(positive, positive, positive))
    q = draw(quat)
    vel = draw(st.one_of(st.just((0.0, 0.0, 0.0)), velocities))
    if draw(st.booleans()):
        return Box.from_quat(center, half, q, vel)
    # Built from a rotation matrix, which the file stores as a quaternion.
    return Box(center, half, Box.from_quat(center, half, q).rotation.copy(), vel)


scenes = st.builds(Scene, st.lists(boxes(), max_size=5).map(tuple), st.booleans())


@settings(max_examples=60, deadline=None)
@given(scenes)
def test_json_round_trip_is_exact(scene: Scene) -> None:
    d = scene_to_dict(scene)
    text = scene_io._dumps(d)
    back = scene_from_dict(json.loads(text))
    assert back == scene
    for a, b in zip(back.boxes, scene.boxes, strict=True):
        np.testing.assert_array_equal(a.quat_wxyz, b.quat_wxyz)
    assert scene_to_dict(back) == d
    assert json.loads(text) == d


def test_save_load_round_trip(tmp_path: Path) -> None:
    for seed in range(5):
        for scene in (test_scene(rng(seed)), controller_scene(rng(seed), moving=True)):
            path = tmp_path / "scene.json"
            save_scene(scene, path)
            assert load_scene(path) == scene
            assert load_scene(str(path)) == scene
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.json"]


def test_saved_file_layout(tmp_path: Path) -> None:
    scene = Scene((Box([0.3, -0.2, 0.5], [0.05, 0.05, 0.1]),))
    save_scene(scene, tmp_path / "s.json")
    data = json.loads((tmp_path / "s.json").read_text())
    assert data == {
        "format": "cbfinc.scene",
        "version": 1,
        "floor": True,
        "boxes": [{"center": [0.3, -0.2, 0.5], "half_extents": [0.05, 0.05, 0.1],
                   "quat_wxyz": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0]}],
    }
    save_scene(Scene(()), tmp_path / "empty.json")
    assert load_scene(tmp_path / "empty.json") == Scene(())


def valid_dict() -> dict[str, Any]:
    return scene_to_dict(test_scene(rng(0), n_boxes=3))


def test_velocity_is_optional_and_ints_accepted() -> None:
    d = valid_dict()
    del d["boxes"][0]["velocity"]
    d["boxes"][1]["center"] = [0, 1, 2]
    s = scene_from_dict(d)
    np.testing.assert_array_equal(s.boxes[0].velocity, np.zeros(3))
    np.testing.assert_array_equal(s.boxes[1].center, [0.0, 1.0, 2.0])


def test_slightly_non_unit_quaternion_is_normalised() -> None:
    d = valid_dict()
    d["boxes"][0]["quat_wxyz"] = [1.0 + 5e-7, 0.0, 0.0, 0.0]
    b = scene_from_dict(d).boxes[0]
    assert abs(np.linalg.norm(b.quat_wxyz) - 1.0) < 1e-15
    np.testing.assert_allclose(b.rotation, np.eye(3), atol=1e-15)


def _set(path: str, value: Any) -> Any:
    """A mutation of valid_dict(): set (or, with value=DELETE, delete) a nested field."""
    def apply(d: dict[str, Any]) -> dict[str, Any]:
        keys: list[Any] = [int(k) if k.isdigit() else k for k in path.split("/")]
        obj: Any = d
        for k in keys[:-1]:
            obj = obj[k]
        if value is DELETE:
            del obj[keys[-1]]
        else:
            obj[keys[-1]] = value
        return d
    return apply


DELETE = object()


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_set("format", "cbfinc.robot"), "format: must be 'cbfinc.scene'"),
        (_set("format", DELETE), "format: missing"),
        (_set("version", 3), "version: unsupported version 3"),
        (_set("version", 2), "shapes: missing required field"),
        (_set("version", "1"), "version: must be an integer"),
        (_set("version", True), "version: must be an integer"),
        (_set("version", DELETE), "version: missing"),
        (_set("floor", "yes"), "floor: must be true or false"),
        (_set("floor", DELETE), "floor: missing"),
        (_set("boxes", {}), "boxes: must be an array"),
        (_set("boxes", DELETE), "boxes: missing"),
        (_set("colour", "red"), "<root>: unknown key 'colour'"),
        (_set("boxes/1", [1, 2]), "boxes[1]: must be an object"),
        (_set("boxes/0/colour", "red"), "boxes[0]: unknown key 'colour'"),
        (_set("boxes/0/center", DELETE), "boxes[0].center: missing"),
        (_set("boxes/2/half_extents/1", -0.1), "boxes[2].half_extents[1]: must be > 0, got -0.1"),
        (_set("boxes/0/half_extents/0", 0), "boxes[0].half_extents[0]: must be > 0"),
        (_set("boxes/0/center", [0.0, 0.0]), "boxes[0].center: must have 3 entries, got 2"),
        (_set("boxes/0/center", 1.0), "boxes[0].center: must be an array"),
        (_set("boxes/0/quat_wxyz", [1.0, 0, 0]), "boxes[0].quat_wxyz: must have 4 entries"),
        (_set("boxes/0/velocity", [0, 0, 0, 0]), "boxes[0].velocity: must have 3 entries"),
        (_set("boxes/0/center/1", "0.5"), "boxes[0].center[1]: must be a number"),
        (_set("boxes/0/center/1", None), "boxes[0].center[1]: must be a number"),
        (_set("boxes/1/velocity/0", True), "boxes[1].velocity[0]: must be a number"),
        (_set("boxes/0/center/2", math.nan), "boxes[0].center[2]: must be finite"),
        (_set("boxes/0/half_extents/2", math.inf), "boxes[0].half_extents[2]: must be finite"),
        (_set("boxes/0/velocity/0", 10**400), "boxes[0].velocity[0]: must be finite"),
        (_set("boxes/0/quat_wxyz", [0, 0, 0, 0]), "boxes[0].quat_wxyz: must be a unit"),
        (_set("boxes/0/quat_wxyz", [1, 0, 0, 1]), "boxes[0].quat_wxyz: must be a unit"),
        (_set("boxes/0/quat_wxyz/0", math.nan), "boxes[0].quat_wxyz[0]: must be finite"),
    ],
)
def test_rejections_name_the_field(mutate: Any, message: str, tmp_path: Path) -> None:
    d = mutate(valid_dict())
    with pytest.raises(FileFormatError) as info:
        scene_from_dict(d)
    assert str(info.value).startswith(message), str(info.value)
    # The same problem in a file: the message is prefixed with the file name.
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))  # json writes NaN / Infinity tokens, which load_scene parses
    with pytest.raises(FileFormatError) as info:
        load_scene(path)
    assert str(info.value).startswith(f"{path}: {message}"), str(info.value)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"{not json", "not valid JSON"),
        (b"", "not valid JSON"),
        (b"[1, 2]", "<root>: must be a JSON object"),
        (b"\xff\xfe\x00", "not UTF-8 text"),
        (b'{"format": "cbfinc.scene", "format": "cbfinc.scene"}', "duplicate key 'format'"),
        (b'{"format": "cbfinc.scene", "version": 1, "floor": true, "boxes": [{"center": '
         b'[NaN, 0, 0], "half_extents": [1, 1, 1], "quat_wxyz": [1, 0, 0, 0]}]}',
         "boxes[0].center[0]: must be finite"),
        (b'{"format": "cbfinc.scene", "version": 1, "floor": true, "boxes": [{"center": '
         b'[0, 0, 0], "half_extents": [1, -Infinity, 1], "quat_wxyz": [1, 0, 0, 0]}]}',
         "boxes[0].half_extents[1]: must be finite"),
    ],
)
def test_rejects_bad_files(content: bytes, message: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(FileFormatError, match=r"^" + f"{path}: .*" + re.escape(message)):
        load_scene(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileFormatError, match="no such file"):
        load_scene(tmp_path / "nope.json")


def test_save_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "scene.json"
    old, new = training_scene(rng(0)), training_scene(rng(1))
    save_scene(old, path)
    before = path.read_bytes()

    def broken(*args: Any, **kwargs: Any) -> None:
        raise OSError(28, "No space left on device")

    for name in ("replace", "fsync"):
        with monkeypatch.context() as m:
            m.setattr(scene_io.os, name, broken)
            with pytest.raises(CbfincError, match="cannot write scene file"):
                save_scene(new, path)
        # The old file is untouched and no temporary file is left behind.
        assert path.read_bytes() == before
        assert [p.name for p in tmp_path.iterdir()] == ["scene.json"]
    assert load_scene(path) == old


def test_save_errors(tmp_path: Path) -> None:
    save_scene(Scene(()), tmp_path / "new" / "scene.json")  # folders are created
    assert load_scene(tmp_path / "new" / "scene.json") == Scene(())
    (tmp_path / "new" / "scene.json").unlink()
    (tmp_path / "new").rmdir()
    with pytest.raises(InvalidInputError, match="^scene"):
        save_scene("not a scene", tmp_path / "x.json")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="scene: must be a regular file"):
        save_scene(Scene(()), tmp_path)
    with pytest.raises(InvalidInputError, match="scene: must be a non-empty path"):
        save_scene(Scene(()), "")
    assert list(tmp_path.iterdir()) == []


def test_documented_example_loads() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    section = doc.split("## Scene files (cbfinc.scene v1)", 1)[1]
    example = re.search(r"```json\n(.*?)```", section, re.S)
    assert example is not None
    s = scene_from_dict(json.loads(example.group(1)))
    assert len(s) == 2 and s.floor
    np.testing.assert_allclose(s.boxes[1].rotation, yaw_matrix(math.pi / 4), atol=1e-15)
    np.testing.assert_array_equal(s.boxes[1].velocity, [0.0, 0.03, 0.0])


# --------------------------------------------------------------------------------------- limits
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"center": [0.0, 100.5, 0.0]}, "center[1]: must be in [-100, 100] m, got 100.5"),
        ({"center": [-1e10, 0.0, 0.0]}, "center[0]: must be in [-100, 100] m"),
        ({"half_extents": [0.1, 0.1, 150.0]}, "half_extents[2]: must be <= 100 m, got 150.0"),
        ({"velocity": [1e10, 0.0, 0.0]}, "velocity: must have a speed <= 10 m/s, got 1e+10"),
        ({"velocity": [6.0, 6.0, 6.0]}, "velocity: must have a speed <= 10 m/s"),
    ],
)
def test_box_limits(kwargs: dict[str, Any], message: str) -> None:
    args = {"center": [0.0, 0.0, 0.5], "half_extents": [0.1, 0.1, 0.1],
            "velocity": [0.0, 0.0, 0.0], **kwargs}
    for build in (lambda: Box(args["center"], args["half_extents"], velocity=args["velocity"]),
                  lambda: Box.from_quat(args["center"], args["half_extents"],
                                        velocity=args["velocity"])):
        with pytest.raises(InvalidInputError) as info:
            build()
        assert str(info.value).startswith(message), str(info.value)
    # the limits themselves are accepted, and a moving box may leave the workspace later
    edge = Box([100.0, -100.0, 0.0], [100.0, 100.0, 100.0], velocity=[10.0, 0.0, 0.0])
    assert edge.at(100.0).center[0] == 1100.0


def test_scene_box_count_limit(tmp_path: Path) -> None:
    box = Box([0.5, 0.0, 0.5], [0.05, 0.05, 0.05])
    assert len(Scene((box,) * 256)) == 256
    with pytest.raises(InvalidInputError, match=r"^boxes: must hold at most 256 boxes, got 257$"):
        Scene((box,) * 257)
    d = scene_to_dict(Scene((box,)))
    d["boxes"] = d["boxes"] * 20_000
    path = tmp_path / "many.json"
    path.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match=f"^{re.escape(str(path))}: boxes: must hold at "
                                              "most 256 boxes, got 20000$"):
        load_scene(path)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_set("boxes/1/velocity", [1e10, 0, 0]), "boxes[1].velocity: must have a speed <= 10"),
        (_set("boxes/0/center/2", 1e5), "boxes[0].center[2]: must be in [-100, 100] m"),
        (_set("boxes/2/half_extents/0", 101), "boxes[2].half_extents[0]: must be <= 100 m"),
    ],
)
def test_scene_file_limits_name_the_field(mutate: Any, message: str) -> None:
    with pytest.raises(FileFormatError) as info:
        scene_from_dict(mutate(valid_dict()))
    assert str(info.value).startswith(message), str(info.value)


def test_generators_stay_within_the_limits() -> None:
    for seed in range(20):
        for s in (training_scene(rng(seed)), test_scene(rng(seed)),
                  controller_scene(rng(seed), moving=True)):
            assert len(s) <= 256 and s.max_speed <= 10.0
            assert np.all(np.abs(s.centers) <= 100.0) and np.all(s.half_extents <= 100.0)
