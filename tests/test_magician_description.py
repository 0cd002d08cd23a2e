"""Tests of the generated Dobot Magician URDF/SRDF (cbfinc.robots.magician_description)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from cbfinc.errors import InvalidInputError
from cbfinc.robots.magician_description import (
    DEFAULT_SRDF_PATH,
    DEFAULT_URDF_PATH,
    JOINT_NAMES,
    LINK_NAMES,
    magician_srdf,
    magician_urdf,
    write_default_files,
)

BASE, LINK1, LINK2, LINK3, LINK4 = LINK_NAMES

# Pairs that must remain checked after the SRDF filter (they can collide within the limits).
ENABLED_PAIRS = {
    frozenset((BASE, LINK4)),
    frozenset((LINK1, LINK3)),
}

# Pairs disabled as "Never", with the unscaled lower bound on their distance proved in the SRDF.
NEVER_PAIRS = {
    frozenset((BASE, LINK2)): 0.138 - math.hypot(0.01, 0.02) - 0.058,
    frozenset((BASE, LINK3)): 0.135 - math.hypot(0.01, 0.02) - 0.079 * math.sqrt(2.0),
    frozenset((LINK1, LINK4)): 0.147 - 0.015 - math.hypot(0.1, 0.08),
    frozenset((LINK2, LINK4)): 0.147 - 0.015 - math.hypot(0.01, 0.02),
}


def _load(scale: float = 2.0, srdf: bool = True):
    """Model, data, collision model and geometry data of the Magician at ``scale``."""
    urdf = magician_urdf(scale)
    model = pin.buildModelFromXML(urdf)
    geom = pin.buildGeomFromUrdfString(model, urdf, pin.COLLISION)
    geom.addAllCollisionPairs()
    if srdf:
        pin.removeCollisionPairsFromXML(model, geom, magician_srdf(), False)
    return model, model.createData(), geom, pin.GeometryData(geom)


def _pair_links(geom) -> list[frozenset[str]]:
    """Link names of each collision pair, in pair order (geometry objects are '<link>_0')."""
    names = [obj.name.rsplit("_", 1)[0] for obj in geom.geometryObjects]
    return [frozenset((names[p.first], names[p.second])) for p in geom.collisionPairs]


def _colliding(model, data, geom, gdata, q) -> set[frozenset[str]]:
    """Set of link pairs in collision at ``q`` (rad) among the model's active pairs."""
    pin.computeCollisions(model, data, geom, gdata, np.asarray(q, dtype=float), False)
    links = _pair_links(geom)
    return {links[k] for k, r in enumerate(gdata.collisionResults) if r.isCollision()}


def _wrist(model, data, q) -> np.ndarray:
    """World position (m) of the joint-4 origin (wrist) at ``q``."""
    pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
    return data.oMi[model.getJointId("magician_joint4")].translation.copy()


def test_model_structure_limits_and_velocity() -> None:
    model, _, geom, _ = _load()
    assert model.nq == 4 and model.nv == 4
    assert list(model.names)[1:] == list(JOINT_NAMES)
    for link in LINK_NAMES:
        assert model.existFrame(link)
    assert [o.name for o in geom.geometryObjects] == [f"{n}_0" for n in LINK_NAMES]
    np.testing.assert_allclose(model.lowerPositionLimit, [-math.pi, 0.0, 0.0, -math.pi])
    np.testing.assert_allclose(
        model.upperPositionLimit, [math.pi, math.pi / 2, math.pi / 2, math.pi]
    )
    np.testing.assert_allclose(model.velocityLimit, [3.15] * 4)
    # The base link is fixed to the world (universe), not moved by any joint.
    assert geom.geometryObjects[0].parentJoint == 0


def test_every_link_has_matching_visual_collision_and_inertial() -> None:
    root = ET.fromstring(magician_urdf(2.0))
    links = root.findall("link")
    assert [link.get("name") for link in links] == list(LINK_NAMES)
    for link in links:
        col, vis = link.find("collision"), link.find("visual")
        assert col is not None and vis is not None and link.find("inertial") is not None
        assert ET.tostring(col.find("origin")) == ET.tostring(vis.find("origin"))
        assert ET.tostring(col.find("geometry")) == ET.tostring(vis.find("geometry"))
        shape = col.find("geometry")[0].tag
        assert shape in {"box", "cylinder"}, f"{link.get('name')} uses {shape}"
    for joint in root.findall("joint"):
        assert joint.get("type") == "revolute"
        assert float(joint.find("limit").get("velocity")) == 3.15


def test_wrist_at_zero_configuration() -> None:
    s = 2.0
    model, data, _, _ = _load(s)
    np.testing.assert_allclose(
        _wrist(model, data, np.zeros(4)),
        [0.147 * s, 0.0, (0.024 + 0.114 + 0.135) * s],
        atol=1e-12,
    )


def test_joint_conventions() -> None:
    """q2 tilts the rear arm forward, q3 raises the forearm, q1 yaws about z (unscaled)."""
    model, data, _, _ = _load(1.0)
    # q2 = pi/2: rear arm horizontal forward, forearm (q3 = 0) then points straight down.
    np.testing.assert_allclose(
        _wrist(model, data, [0, math.pi / 2, 0, 0]), [0.135, 0, 0.138 - 0.147], atol=1e-12
    )
    # q3 = pi/2 at q2 = 0: forearm points straight up from the elbow.
    np.testing.assert_allclose(
        _wrist(model, data, [0, 0, math.pi / 2, 0]), [0, 0, 0.273 + 0.147], atol=1e-12
    )
    # q2 = q3 = pi/2: rear arm and forearm both horizontal forward, at shoulder height.
    np.testing.assert_allclose(
        _wrist(model, data, [0, math.pi / 2, math.pi / 2, 0]), [0.282, 0, 0.138], atol=1e-12
    )
    # q2 = q3: the forearm stays horizontal, as with the real parallelogram.
    np.testing.assert_allclose(
        _wrist(model, data, [0, 0.6, 0.6, 0]),
        [0.135 * math.sin(0.6) + 0.147, 0, 0.138 + 0.135 * math.cos(0.6)],
        atol=1e-12,
    )
    np.testing.assert_allclose(
        _wrist(model, data, [math.pi / 2, 0, 0, 0]), [0, 0.147, 0.273], atol=1e-12
    )
    # Forearm (joint-3 frame x axis) tilts down from the horizontal by q2 - q3; the end-effector
    # axis (wrist frame z) is vertical exactly when q2 = q3.
    for q2, q3 in [(0.0, 0.0), (1.2, 0.3), (0.2, 1.5), (math.pi / 2, 0.0), (0.0, math.pi / 2)]:
        _wrist(model, data, [0.0, q2, q3, 0.0])
        tilt = q2 - q3
        np.testing.assert_allclose(
            data.oMi[model.getJointId("magician_joint3")].rotation[:, 0],
            [math.cos(tilt), 0.0, -math.sin(tilt)],
            atol=1e-12,
        )
        np.testing.assert_allclose(
            data.oMi[model.getJointId("magician_joint4")].rotation[:, 2],
            [math.sin(tilt), 0.0, math.cos(tilt)],
            atol=1e-12,
        )
    # Joint 4 only spins the end effector about the wrist axis.
    np.testing.assert_allclose(
        _wrist(model, data, [0.3, 0.4, 0.5, 2.0]),
        _wrist(model, data, [0.3, 0.4, 0.5, 0.0]),
        atol=1e-12,
    )


@pytest.mark.parametrize("scale", [0.5, 1.0, 3.7])
def test_kinematics_scale_linearly(scale: float) -> None:
    ref_model, ref_data, _, _ = _load(1.0, srdf=False)
    model, data, _, _ = _load(scale, srdf=False)
    rng = np.random.default_rng(1)
    for q in [
        np.zeros(4),
        *rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, (5, 4)),
    ]:
        np.testing.assert_allclose(
            _wrist(model, data, q), scale * _wrist(ref_model, ref_data, q), atol=1e-12
        )
        for j in range(1, model.njoints):
            np.testing.assert_allclose(data.oMi[j].rotation, ref_data.oMi[j].rotation, atol=1e-12)


def test_srdf_leaves_intended_pairs() -> None:
    model, _, geom, _ = _load(2.0, srdf=False)
    assert len(geom.collisionPairs) == 10
    pin.removeCollisionPairsFromXML(model, geom, magician_srdf(), False)
    assert set(_pair_links(geom)) == ENABLED_PAIRS
    assert len(geom.collisionPairs) == len(ENABLED_PAIRS)


def test_no_self_collision_at_zero() -> None:
    model, data, geom, gdata = _load()
    assert _colliding(model, data, geom, gdata, np.zeros(4)) == set()
    assert not pin.computeCollisions(model, data, geom, gdata, np.zeros(4), True)


def test_end_effector_tilts_into_base() -> None:
    """Rear arm near horizontal, forearm hanging down: the tilted hand enters the base corner."""
    model, data, geom, gdata = _load()
    q = np.array([math.pi / 4, 1.45, 0.0, 0.5])
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)
    assert frozenset((BASE, LINK4)) in _colliding(model, data, geom, gdata, q)
    # The same arm pose along the base's side (q1 = 0) clears it: the base is a square.
    assert _colliding(model, data, geom, gdata, [0.0, 1.45, 0.0, 0.5]) == set()


@pytest.mark.parametrize(
    ("q", "pair"),
    [
        ([math.pi / 4, 1.45, 0.0, 0.5], frozenset((BASE, LINK4))),
        ([0.0, math.pi / 2, 0.0, 0.0], frozenset((BASE, LINK4))),
        ([0.7, 1.04, 0.41, 0.3], frozenset((LINK1, LINK3))),
        ([0.0, 1.05, 0.4, 0.0], frozenset((LINK1, LINK3))),
    ],
)
def test_kept_pairs_can_collide(q: list[float], pair: frozenset[str]) -> None:
    model, data, geom, gdata = _load()
    assert pair in _colliding(model, data, geom, gdata, q)


@pytest.mark.parametrize(
    "q",
    [
        [0.0, 0.0, math.pi / 2, 0.0],  # old witness of link1 / link3 and link1 / link4
        [0.7, 1.0, math.pi / 2, 0.3],  # old witness of link2 / link4
        [0.0, math.pi / 2, math.pi / 6, 0.0],  # old witness of base / link3 and base / link4
    ],
)
def test_arm_no_longer_folds_onto_itself(q: list[float]) -> None:
    """Configurations that folded the forearm back under the opposite elbow sign are free."""
    model, data, geom, gdata = _load()
    assert _colliding(model, data, geom, gdata, q) == set()


@pytest.mark.parametrize("pair", sorted(NEVER_PAIRS, key=sorted), ids=lambda p: "/".join(sorted(p)))
def test_disabled_never_pairs_stay_apart(pair: frozenset[str]) -> None:
    """Each "Never" pair keeps its proved clearance on corner, near-worst and sampled q."""
    s = 2.0
    model, data, geom, gdata = _load(s, srdf=False)
    k = _pair_links(geom).index(pair)
    rng = np.random.default_rng(0)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    corners = [
        np.array([a, b, c, 0.0])
        for a in (lo[0], 0.0, math.pi / 4, hi[0])
        for b in (lo[1], 1.2, hi[1])
        for c in (lo[2], math.atan(0.5), hi[2])
    ]
    for q in [*corners, *rng.uniform(lo, hi, (200, 4))]:
        pin.computeDistances(model, data, geom, gdata, q)
        assert gdata.distanceResults[k].min_distance >= NEVER_PAIRS[pair] * s - 1e-9


def test_self_collision_fraction_is_small() -> None:
    """About 5.4 % of uniform samples collide (89.5 % with the opposite elbow sign)."""
    model, data, geom, gdata = _load()
    rng = np.random.default_rng(0)
    qs = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit, (4000, 4))
    hits = sum(pin.computeCollisions(model, data, geom, gdata, q, True) for q in qs)
    assert 0.03 < hits / len(qs) < 0.08


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf, "2", None, True])
def test_invalid_scale(bad: object) -> None:
    with pytest.raises(InvalidInputError, match="scale"):
        magician_urdf(bad)  # type: ignore[arg-type]


def test_committed_files_match_generator(tmp_path) -> None:
    assert DEFAULT_URDF_PATH.read_text(encoding="utf-8") == magician_urdf()
    assert DEFAULT_SRDF_PATH.read_text(encoding="utf-8") == magician_srdf()
    urdf_path, srdf_path = write_default_files(tmp_path)
    assert urdf_path.read_text(encoding="utf-8") == magician_urdf(2.0)
    assert srdf_path.read_text(encoding="utf-8") == magician_srdf()
    # The committed file loads from disk too, with the same model as the string.
    model, _, _ = pin.buildModelsFromUrdf(str(DEFAULT_URDF_PATH))
    assert model.nq == 4
