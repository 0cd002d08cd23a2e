"""The MotionBenchMaker Panda (``load_robot("mbm-panda")``): its shipped files, limits and
collision model, and which methods plan with it."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cbfinc.errors import InvalidInputError
from cbfinc.methods.planner import plan
from cbfinc.robots import ROBOT_NAMES, load_robot
from cbfinc.robots.mbm_panda import MBM_PANDA_DIR
from cbfinc.scene import Box, Scene

#: The MBM Panda's "ready" pose (its SRDF's group state).
READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@pytest.fixture(scope="module")
def mbm():
    return load_robot("mbm-panda")


def _urdf_limits() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, velocity) of the seven revolute joints, read from the shipped URDF."""
    root = ET.parse(MBM_PANDA_DIR / "panda.urdf").getroot()
    rows = [(float(j.find("limit").get("lower")), float(j.find("limit").get("upper")),
             float(j.find("limit").get("velocity")))
            for j in root.iter("joint") if j.get("type") == "revolute"]
    return tuple(np.array(c) for c in zip(*rows, strict=True))


def test_shipped_files_and_provenance() -> None:
    for name in ("panda.urdf", "panda.srdf", "PROVENANCE.md"):
        assert (MBM_PANDA_DIR / name).is_file()
    meshes = sorted(p.name for p in (MBM_PANDA_DIR / "meshes" / "collision").glob("*.obj"))
    assert meshes == ["finger.obj", "hand.obj"] + [f"link{i}.obj" for i in range(8)]
    text = (MBM_PANDA_DIR / "PROVENANCE.md").read_text()
    assert "Apache" in text and "KavrakiLab/vamp" in text and "MotionBenchMaker" in text


def test_loads_by_name_with_the_urdf_limits(mbm) -> None:
    assert "mbm-panda" in ROBOT_NAMES
    assert load_robot("MBM-Panda").name == "mbm-panda"  # names are case-insensitive
    lower, upper, velocity = _urdf_limits()
    assert mbm.n_dof == 7 and mbm.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    np.testing.assert_array_equal(mbm.lower, lower)
    np.testing.assert_array_equal(mbm.upper, upper)
    np.testing.assert_array_equal(mbm.u_max, velocity)
    assert mbm.a_max is not None and np.all(mbm.a_max > 0)
    # the fixed fingers are bodies of their own, on the last joint
    assert {"panda_hand", "panda_leftfinger", "panda_rightfinger"} <= set(mbm.link_names)
    assert len(mbm.bodies) == 11
    # it is not the built-in Panda: joint 4's upper limit is beyond the datasheet's -0.0698
    assert mbm.upper[3] == pytest.approx(0.0873) and load_robot("panda").upper[3] < 0.0


def test_srdf_pairs_are_not_checked(mbm) -> None:
    root = ET.parse(MBM_PANDA_DIR / "panda.srdf").getroot()
    disabled = {frozenset((e.get("link1"), e.get("link2")))
                for e in root.iter("disable_collisions")}
    checked = {frozenset((mbm.bodies[i].link, mbm.bodies[k].link)) for i, k in mbm.self_pairs}
    assert checked and not checked & disabled


def test_ready_pose_is_free_and_a_straight_line_planner_plans(mbm) -> None:
    from cbfinc.geometry import CollisionWorld

    wall = Scene([Box.from_quat([0.55, 0.0, 0.45], [0.05, 0.25, 0.25])], floor=False)
    assert not CollisionWorld(mbm, wall).in_collision(READY)
    goal = READY.copy()
    goal[0] = 1.5
    res = plan(mbm, wall, READY, goal, method="rrtc-line", seed=0, time_limit=10.0,
               validator="discrete")
    assert res.success and np.allclose(res.path.states[-1], goal)


@pytest.mark.parametrize("method", ["scbf-rrtc", "scbf-rrt", "hcbf-rrt"])
def test_learned_and_panda_only_methods_refuse_it_in_one_line(mbm, method: str) -> None:
    goal = READY.copy()
    goal[0] = 1.0
    with pytest.raises(InvalidInputError, match="mbm-panda"):
        plan(mbm, Scene(floor=False), READY, goal, method=method, time_limit=1.0)
