"""A user's URDF robot: its SRDF found or named (--srdf), links fixed to the world exempt from
the floor, and degenerate inputs refused with one line (exit 2, nothing half-written).

The robots here are small synthetic URDFs written by the tests; the UR5 of example-robot-data
(the issue's reproducer) is used where it is installed and skipped with a reason where not.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.errors import RobotModelError
from cbfinc.robots import load_robot
from cbfinc.robots.srdf_lookup import find_srdf

# A 2-joint arm (each link drawn as its collision box): a base box that dips 1 cm into the
# floor (z in [-0.01, 0.05]), a plate fixed to the base by a fixed joint (also in the floor),
# and two moving links. ``{overlap}`` is the
# z offset of link2's box: 0.05 makes it overlap link1's box at every configuration (adjacent
# links whose hulls touch at the joint), 0.3 keeps the two apart.
_URDF = """<?xml version="1.0"?>
<robot name="toy">
  <link name="base"><collision><origin xyz="0 0 0.02"/>
    <geometry><box size="0.2 0.2 0.06"/></geometry></collision>
    <visual><origin xyz="0 0 0.02"/><geometry><box size="0.2 0.2 0.06"/></geometry></visual></link>
  <link name="plate"><collision><origin xyz="0.2 0 0.0"/>
    <geometry><box size="0.1 0.1 0.04"/></geometry></collision>
    <visual><origin xyz="0.2 0 0.0"/><geometry><box size="0.1 0.1 0.04"/></geometry></visual></link>
  <joint name="plate_fixed" type="fixed"><parent link="base"/><child link="plate"/></joint>
  <link name="link1"><collision><origin xyz="0 0 0.15"/>
    <geometry><box size="0.08 0.08 0.3"/></geometry></collision>
    <visual><origin xyz="0 0 0.15"/><geometry><box size="0.08 0.08 0.3"/></geometry></visual></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.06"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
  <link name="link2"><collision><origin xyz="0 0 {overlap}"/>
    <geometry><box size="0.08 0.08 0.3"/></geometry></collision>
    <visual><origin xyz="0 0 {overlap}"/>
    <geometry><box size="0.08 0.08 0.3"/></geometry></visual></link>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" velocity="1" effort="1"/></joint>
</robot>
"""
_SRDF = """<?xml version="1.0"?>
<robot name="toy">
  <disable_collisions link1="link1" link2="link2" reason="Adjacent"/>
  <disable_collisions link1="base" link2="link1" reason="Adjacent"/>
</robot>
"""
_SCENE = {"format": "cbfinc.scene", "version": 1, "floor": True,
          "boxes": [{"center": [0.6, 0.6, 0.3], "half_extents": [0.05, 0.05, 0.05],
                     "quat_wxyz": [1, 0, 0, 0]}]}

_UR5 = None
try:
    from cbfinc.robots.robot import _package_share_dirs

    for _d in _package_share_dirs():
        _p = Path(_d) / "example-robot-data/robots/ur_description/urdf/ur5_joint_limited_robot.urdf"
        if _p.is_file():
            _UR5 = _p
except ImportError:  # pragma: no cover
    pass
needs_ur5 = pytest.mark.skipif(_UR5 is None, reason="example-robot-data's UR5 is not installed")


def _write_robot(folder: Path, *, overlap: bool, srdf: str | None = None,
                 stem: str = "toy") -> Path:
    """Write ``folder/urdf/<stem>.urdf`` (and an SRDF at ``folder/<srdf>`` if given)."""
    urdf = folder / "urdf" / f"{stem}.urdf"
    urdf.parent.mkdir(parents=True, exist_ok=True)
    urdf.write_text(_URDF.format(overlap=0.05 if overlap else 0.3))
    if srdf is not None:
        p = folder / srdf
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(_SRDF)
    return urdf


# ------------------------------------------------------------------ the SRDF beside the URDF
def test_find_srdf_same_stem_beside_then_ros_srdf_folder(tmp_path):
    urdf = _write_robot(tmp_path, overlap=False)
    assert find_srdf(urdf) is None
    (tmp_path / "srdf").mkdir()
    (tmp_path / "srdf" / "other.srdf").write_text(_SRDF)  # another stem: never guessed
    assert find_srdf(urdf) is None
    (tmp_path / "srdf" / "toy.srdf").write_text(_SRDF)
    assert find_srdf(urdf) == tmp_path / "srdf" / "toy.srdf"
    (urdf.parent / "toy.srdf").write_text(_SRDF)  # beside wins over ../srdf/
    assert find_srdf(urdf) == urdf.parent / "toy.srdf"


def test_load_robot_reads_the_srdf_found_unless_told_none(tmp_path):
    urdf = _write_robot(tmp_path, overlap=True, srdf="srdf/toy.srdf")
    found = load_robot(str(urdf))
    none = load_robot(str(urdf), srdf=None)
    pair_links = {frozenset((found.bodies[a].link, found.bodies[b].link))
                  for a, b in found.self_pairs}
    assert frozenset(("link1", "link2")) not in pair_links
    assert len(none.self_pairs) == len(found.self_pairs) + 2


# ------------------------------------------------------------------ the floor exemption
def test_links_whose_height_never_changes_are_exempt_from_the_floor(tmp_path):
    from cbfinc.geometry.world import CollisionWorld
    from cbfinc.scene import Scene

    robot = load_robot(str(_write_robot(tmp_path, overlap=False)))
    exempt = {robot.bodies[i].link for i in robot.floor_exempt}
    # the root, the link fixed to it and link1 (j1 turns about z); not link2 (j2 about y)
    assert exempt == {"base", "plate", "link1"}
    tilted = tmp_path / "tilted.urdf"  # j1 about x: link1's height changes, so it is checked
    tilted.write_text(_URDF.format(overlap=0.3).replace(
        '<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>'))
    assert {load_robot(str(tilted)).bodies[i].link
            for i in load_robot(str(tilted)).floor_exempt} == {"base", "plate"}
    world = CollisionWorld(robot, Scene((), floor=True))
    q = np.zeros(2)
    assert world.distance(q) > 0  # the base and plate dip into the floor, yet q is free


def test_shipped_robots_floor_pairs_unchanged():
    # the floor-exempt links the two benchmark robots always had: their rows stay identical
    for name, links in (("panda", {"panda_link0", "panda_link1"}),
                        ("magician", {"magician_base", "magician_link1"})):
        robot = load_robot(name)
        assert {robot.bodies[i].link for i in robot.floor_exempt} == links
        assert robot.floor_exempt == tuple(i for i, b in enumerate(robot.bodies)
                                           if b.link in links)


# ------------------------------------------------------------------ the default configuration
def test_default_configuration_self_collision_names_the_pair(tmp_path):
    from cbfinc.geometry.robot_checks import check_default_configuration

    urdf = _write_robot(tmp_path, overlap=True)
    with pytest.raises(RobotModelError, match=r"links link1 and link2.*--srdf"):
        check_default_configuration(load_robot(str(urdf)))
    check_default_configuration(load_robot(str(urdf), srdf=str(_write_srdf(tmp_path))))


def _write_srdf(folder: Path) -> Path:
    p = folder / "given.srdf"
    p.write_text(_SRDF)
    return p


# ------------------------------------------------------------------ the command line
def _plan_args(urdf: Path, scene: Path, out: Path, *extra: str) -> list[str]:
    return ["plan", "--robot", str(urdf), "--scene", str(scene), "--start", "0,0",
            "--goal", "1,0.5", "--planner", "rrtc-line", "--out-dir", str(out), *extra]


def _scene_file(tmp_path: Path) -> Path:
    p = tmp_path / "s.json"
    p.write_text(json.dumps(_SCENE))
    return p


def test_cli_srdf_with_a_builtin_robot_is_one_error(capsys, tmp_path):
    rc = main(["plan", "--robot", "panda", "--srdf", str(_write_srdf(tmp_path)),
               "--problem", "easy:0"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--srdf" in err and "built-in" in err


def test_cli_plan_refuses_a_self_colliding_urdf_and_takes_srdf(capsys, tmp_path):
    urdf = _write_robot(tmp_path, overlap=True)
    scene = _scene_file(tmp_path)
    rc = main(_plan_args(urdf, scene, tmp_path / "out"))
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert "links link1 and link2" in err and "--srdf" in err
    assert not (tmp_path / "out").exists()
    rc = main(_plan_args(urdf, scene, tmp_path / "out", "--srdf", str(_write_srdf(tmp_path))))
    assert rc == 0, capsys.readouterr().err


def test_cli_plan_announces_the_srdf_found(capsys, tmp_path):
    urdf = _write_robot(tmp_path, overlap=True, srdf="srdf/toy.srdf")
    rc = main(_plan_args(urdf, _scene_file(tmp_path), tmp_path / "out"))
    err = capsys.readouterr().err
    assert rc == 0, err
    lines = [ln for ln in err.splitlines() if "SRDF" in ln]
    assert len(lines) == 1 and str(tmp_path / "srdf" / "toy.srdf") in lines[0]


def _collect_args(urdf: Path, out: Path, *extra: str) -> list[str]:
    # 2 x 500 drawn, 2 x 250 kept (the safe half is never filled): MIN_CHECKED_SAMPLES
    return ["collect", "--robot", str(urdf), "--out", str(out), "--scenes", "2",
            "--samples-per-scene", "500", "--rollouts-per-scene", "0", "--workers", "1",
            "--quiet", *extra]


def test_cli_collect_refuses_a_self_colliding_urdf_before_any_work(capsys, tmp_path):
    urdf = _write_robot(tmp_path, overlap=True)
    out = tmp_path / "d.npz"
    rc = main(_collect_args(urdf, out))
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "links link1 and link2" in err, err
    assert not out.exists() and not out.with_name("d.npz.shards").exists()


def test_cli_collect_refuses_one_label_data_and_writes_nothing(capsys, tmp_path):
    # j1 at the floor, about y, with link1's box centred on it: the box reaches below the
    # floor whatever j1 does, so every sample is unsafe (the issue's silent all-unsafe data)
    urdf = tmp_path / "urdf" / "deep.urdf"
    urdf.parent.mkdir(parents=True)
    urdf.write_text(_URDF.format(overlap=0.3).replace(
        '<origin xyz="0 0 0.15"/>', '<origin xyz="0 0 0.0"/>').replace(
        '<origin xyz="0 0 0.06"/><axis xyz="0 0 1"/>',
        '<origin xyz="0 0 0.0"/><axis xyz="0 1 0"/>'))
    out = tmp_path / "d.npz"
    out.write_bytes(b"previous")
    rc = main(_collect_args(urdf, out, "--srdf", str(_write_srdf(tmp_path))))
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1, err
    assert re.search(r"100\.0 % of the \d+ samples are labelled unsafe", err)
    assert "floor" in err
    assert "--srdf" in err and "scene" in err
    assert out.read_bytes() == b"previous"  # the previous file is left as it was
    assert not out.with_name("d.npz.shards").exists()


# ------------------------------------------------------------------ the issue's UR5
@needs_ur5
def test_ur5_floor_exempt_links_are_its_base_and_shoulder():
    robot = load_robot(str(_UR5))
    assert {robot.bodies[i].link for i in robot.floor_exempt} == {"base_link", "shoulder_link"}


@needs_ur5
def test_ur5_plan_of_the_issue_works_with_its_srdf(capsys, tmp_path):
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps({**_SCENE, "boxes": [
        {"center": [0.5, 0.4, 0.3], "half_extents": [0.05, 0.05, 0.05],
         "quat_wxyz": [1, 0, 0, 0]}]}))
    rc = main(["plan", "--robot", str(_UR5), "--scene", str(scene),
               "--start", "0,-1.2,1.2,0,0,0", "--goal", "1,-1.2,1.2,0,0,0",
               "--planner", "rrtc-line", "--out-dir", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "ur5_joint_limited_robot.srdf" in err  # found in ../srdf/ and said so


def test_label_share_rule():
    from cbfinc.cbf.collect import label_share_problem
    from cbfinc.cbf.dataset import BOUNDARY, SAFE, UNSAFE

    def labels(safe: int, unsafe: int, boundary: int, times: int = 10) -> np.ndarray:
        return np.repeat([SAFE] * safe + [UNSAFE] * unsafe + [BOUNDARY] * boundary, times)

    assert label_share_problem(labels(50, 30, 20)) is None
    assert label_share_problem(labels(5, 90, 5)) is None  # 90 % one label, 5 % safe: kept
    assert "96.0 % of the 1000 samples are labelled safe" in label_share_problem(
        labels(96, 2, 2))
    assert "96.0 % of the 1000 samples are labelled unsafe" in label_share_problem(
        labels(2, 96, 2))
    # the UR5 next to the floor: no sample clear of it by the safe clearance
    msg = label_share_problem(labels(0, 71, 29))
    assert msg.startswith("only 0.0 % of the 1000 samples are labelled safe") and "floor" in msg
    assert label_share_problem(labels(0, 0, 0)) == "no samples were collected"
    assert label_share_problem(labels(0, 71, 29, times=4)) is None  # 400 samples: unchecked


@needs_ur5
def test_ur5_collect_of_the_issue_is_refused_not_written(capsys, tmp_path):
    # the issue: exit 0 with a useless dataset; the UR5's upper arm passes the shoulder within
    # the 5 cm safe clearance of the floor, so no sample is safe: refused, nothing written
    out = tmp_path / "ur5.npz"
    rc = main(["collect", "--robot", str(_UR5), "--scenes", "2", "--out", str(out),
               "--workers", "1", "--quiet"])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 2 and "SRDF" in err[0], err
    assert re.search(r"only \d+\.\d % of the \d+ samples are labelled safe", err[1])
    assert "check the floor" in err[1]
    assert not out.exists() and not out.with_name("ur5.npz.shards").exists()
