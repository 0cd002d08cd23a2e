"""``cbfinc robot setup``: the self-collision matrix, the choices, the folder it writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.errors import FileFormatError
from cbfinc.robots import Robot
from cbfinc.robots.profile import PROFILE_FORMAT, PROFILE_VERSION, read_profile
from cbfinc.robots.setup import setup_robot

UR5 = (Path("/work/main/.venv/lib/python3.11/site-packages/cmeel.prefix/share/"
            "example-robot-data/robots/ur_description/urdf/ur5_joint_limited_robot.urdf"))


def _box(size: str, xyz: str) -> str:
    return (f'<collision><origin xyz="{xyz}"/><geometry><box size="{size}"/></geometry>'
            "</collision>")


def _joint(name: str, kind: str, parent: str, child: str, xyz: str, axis: str = "0 0 1") -> str:
    limit = ('<limit lower="-3.14159" upper="3.14159" velocity="2.0" effort="1"/>'
             if kind != "fixed" else "")
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>{limit}</joint>')


#: A chain whose matrix is known by construction (see test_the_matrix_finds_exactly_...):
#: ``base`` (a 0.2 m box at the origin) and ``post`` (an 0.8 m box fixed to it, centred 1 m
#: out along x at 0.5 m height);
#: ``l1`` and ``l2`` turn about z through the origin with boxes on that axis inside ``base``
#: (so base-l2 touch whatever the angles); ``l3`` turns about y at 0.5 m height with a box
#: 1 m from that axis: it sweeps a circle that passes through ``post`` and nothing else;
#: ``tip`` (no geometry) is fixed to ``l3``.
CHAIN = f"""<?xml version="1.0"?>
<robot name="chain">
  <link name="base">{_box("0.2 0.2 0.2", "0 0 0.1")}</link>
  <link name="post">{_box("0.8 0.8 0.8", "0 0 0")}</link>
  <link name="l1">{_box("0.1 0.1 0.1", "0 0 0.1")}</link>
  <link name="l2">{_box("0.05 0.05 0.05", "0 0 0.1")}</link>
  <link name="l3">{_box("0.05 0.05 0.05", "0 0 1.0")}</link>
  <link name="tip"/>
  {_joint("post_fix", "fixed", "base", "post", "1.0 0 0.5")}
  {_joint("j1", "revolute", "base", "l1", "0 0 0")}
  {_joint("j2", "revolute", "l1", "l2", "0 0 0")}
  {_joint("j3", "revolute", "l2", "l3", "0 0 0.5", "0 1 0")}
  {_joint("tip_fix", "fixed", "l3", "tip", "0 0 1.0")}
</robot>
"""


@pytest.fixture
def chain_urdf(tmp_path) -> Path:
    p = tmp_path / "src" / "chain.urdf"
    p.parent.mkdir()
    p.write_text(CHAIN)
    return p


def test_the_matrix_finds_exactly_the_known_pairs(chain_urdf, tmp_path):
    r = setup_robot(chain_urdf, out=tmp_path / "chain", samples=3000, seed=0)
    m = r.matrix
    key = {("base", "l1"): "Adjacent", ("l1", "l2"): "Adjacent", ("l2", "l3"): "Adjacent",
           ("base", "post"): "Adjacent",  # one rigid body (a fixed joint)
           ("l1", "post"): "Adjacent",    # post is fixed to base, which l1 is joined to
           ("base", "l2"): "Always",
           ("base", "l3"): "Never", ("l1", "l3"): "Never", ("l2", "post"): "Never"}
    assert m.disabled == dict(sorted(key.items()))
    assert m.enabled == [("l3", "post")]  # l3 swings through post in some configurations
    assert (m.count("Adjacent"), m.count("Always"), m.count("Never")) == (5, 1, 3)
    assert m.n_pairs == 10 and m.sampled == 5 and m.samples == 3000


def test_the_matrix_is_seeded_and_an_srdf_pair_is_kept(chain_urdf, tmp_path):
    a = setup_robot(chain_urdf, out=tmp_path / "a", samples=500, seed=3).matrix
    b = setup_robot(chain_urdf, out=tmp_path / "b", samples=500, seed=3).matrix
    assert a.disabled == b.disabled
    srdf = tmp_path / "given.srdf"
    srdf.write_text('<robot name="chain"><group name="arm"/>'
                    '<disable_collisions link1="post" link2="l3" reason="User"/></robot>')
    c = setup_robot(chain_urdf, srdf, out=tmp_path / "c", samples=500)
    assert c.matrix.disabled[("l3", "post")] == "User" and c.matrix.enabled == []
    assert c.matrix.from_srdf == {("l3", "post")} and c.matrix.sampled == 4
    text = (tmp_path / "c" / "robot.srdf").read_text()
    assert '<group name="arm"' in text  # the SRDF's other elements are kept
    assert 'link1="l3" link2="post" reason="User"' in text


def test_an_srdf_beside_the_urdf_is_found(chain_urdf, tmp_path):
    srdf_dir = chain_urdf.parent.parent / "srdf"
    srdf_dir.mkdir()
    (srdf_dir / "chain.srdf").write_text(
        '<robot name="chain"><disable_collisions link1="post" link2="l3"/></robot>')
    r = setup_robot(chain_urdf, out=tmp_path / "f", samples=200)
    assert r.srdf_in == srdf_dir / "chain.srdf" and r.matrix.enabled == []
    assert r.matrix.disabled[("l3", "post")] == "User"  # no reason given, not adjacent
    r = setup_robot(chain_urdf, False, out=tmp_path / "g", samples=200)
    assert r.srdf_in is None and r.matrix.enabled == [("l3", "post")]


def test_floor_exemption_tool_and_mounts(chain_urdf, tmp_path):
    r = setup_robot(chain_urdf, out=tmp_path / "chain", samples=100)
    # the root, the link fixed to it, and the links turned only about vertical axes
    assert r.floor_exempt == ("base", "l1", "l2", "post")
    assert r.tool == "tip" and not r.tool_named  # the leaf at the end of the chain
    # chain length 0 + 0 + 0.5 + 1.0 = 1.5 m: l1 and l2 lie at 0 m, l3 at 0.5 m, tip at 1.5 m;
    # 50 % (0.75 m) is nearest to l3, 85 % (1.275 m) to tip
    assert r.mounts == ("l3", "tip")
    robot = Robot.from_urdf(tmp_path / "chain" / "robot.urdf", tmp_path / "chain" / "robot.srdf",
                            floor_exempt_links=r.floor_exempt)
    assert [robot.bodies[i].link for i in robot.floor_exempt] == ["base", "l1", "l2", "post"]
    named = setup_robot(chain_urdf, out=tmp_path / "n", samples=0, tool="l3",
                        mounts=["l1", "l2"])
    assert named.tool == "l3" and named.mounts == ("l1", "l2") and named.tool_named


def test_the_folder_and_its_profile(chain_urdf, tmp_path):
    out = tmp_path / "chain"
    setup_robot(chain_urdf, out=out, samples=100, seed=5)
    assert sorted(p.name for p in out.iterdir()) == ["profile.json", "robot.srdf", "robot.urdf"]
    prof = read_profile(out / "profile.json")
    assert prof["format"] == PROFILE_FORMAT and prof["version"] == PROFILE_VERSION
    assert prof["name"] == "chain" and prof["urdf"] == "robot.urdf"
    assert [j["name"] for j in prof["joints"]] == ["j1", "j2", "j3"]
    assert prof["joints"][2] == {"name": "j3", "type": "revolute", "lower": -3.14159,
                                 "upper": 3.14159, "velocity": 2.0}
    assert prof["tool_frame"]["link"] == "tip"
    assert prof["floor_exempt_links"] == ["base", "l1", "l2", "post"]
    assert prof["lidar_mounts"]["links"] == ["l3", "tip"]
    assert prof["planner"]["tuned"] is False and prof["planner"]["cbf_alpha"] > 0
    assert prof["self_collision"]["seed"] == 5
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**prof, "version": 3}))
    with pytest.raises(FileFormatError, match="version must be one of 1, 2"):
        read_profile(bad)


def test_meshes_are_copied_and_the_references_rewritten(tmp_path):
    src = tmp_path / "pkg"
    (src / "meshes").mkdir(parents=True)
    # a tetrahedron as ASCII STL
    tris = [("0 0 0", "0.1 0 0", "0 0.1 0"), ("0 0 0", "0 0.1 0", "0 0 0.1"),
            ("0 0 0", "0 0 0.1", "0.1 0 0"), ("0.1 0 0", "0 0.1 0", "0 0 0.1")]
    facets = ["facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {v}\n" for v in tri)
              + "endloop\nendfacet\n" for tri in tris]
    (src / "meshes" / "tet.stl").write_text("solid t\n" + "".join(facets) + "endsolid t\n")
    mesh = '<collision><geometry><mesh filename="meshes/tet.stl"/></geometry></collision>'
    (src / "m.urdf").write_text(
        f'<robot name="m"><link name="a">{mesh}</link><link name="b">{mesh}</link>'
        f'<link name="c">{mesh}</link>'
        f'{_joint("ja", "revolute", "a", "b", "0 0 0.3")}'
        f'{_joint("jb", "revolute", "b", "c", "0 0 0.3")}</robot>')
    r = setup_robot(src / "m.urdf", out=tmp_path / "m", samples=50)
    assert r.meshes_copied == 1
    assert (tmp_path / "m" / "meshes" / "tet.stl").is_file()
    assert 'filename="meshes/tet.stl"' in (tmp_path / "m" / "robot.urdf").read_text()
    (src / "meshes" / "tet.stl").unlink()  # the folder no longer needs the source
    Robot.from_urdf(tmp_path / "m" / "robot.urdf", tmp_path / "m" / "robot.srdf")


def _only_pairs_checked(urdf: Path, links: list[str], keep: list[tuple[str, str]],
                        tmp_path: Path) -> Robot:
    """The robot of ``urdf`` with every link pair disabled but ``keep``."""
    lines = [f'<disable_collisions link1="{a}" link2="{b}"/>'
             for i, a in enumerate(links) for b in links[i + 1:]
             if (a, b) not in keep and (b, a) not in keep]
    srdf = tmp_path / "only.srdf"
    srdf.write_text(f'<robot name="x">{"".join(lines)}</robot>')
    return Robot.from_urdf(urdf, srdf)


@pytest.mark.parametrize("robot_file", ["chain", "ur5"])
def test_the_planners_collision_check_agrees_with_the_matrix(robot_file, chain_urdf, tmp_path):
    """Over the same samples, CollisionWorld (the planners' check, pinocchio's pairs) finds no
    contact of a Never pair and contact of an Always pair in >= 95 % of them."""
    from cbfinc.geometry import CollisionWorld
    from cbfinc.scene import Scene

    urdf = chain_urdf if robot_file == "chain" else UR5
    if not urdf.is_file():
        pytest.skip("example-robot-data's UR5 is not installed")
    n, seed = 400, 7
    m = setup_robot(urdf, False, out=tmp_path / "f", samples=n, seed=seed).matrix
    Q = Robot.from_urdf(urdf).sample_uniform(np.random.default_rng(seed), n)
    for reason in ("Never", "Always"):
        pairs = [k for k, r in m.disabled.items() if r == reason]
        if not pairs:
            continue
        world = CollisionWorld(_only_pairs_checked(urdf, list(m.links), pairs, tmp_path),
                               Scene(boxes=(), floor=False))
        hits = sum(world.in_collision(q) for q in Q)
        assert hits == 0 if reason == "Never" else hits >= 0.95 * n, (reason, hits)
    # and each pair left checked does touch in one of the samples
    for pair in m.enabled:
        world = CollisionWorld(_only_pairs_checked(urdf, list(m.links), [pair], tmp_path),
                               Scene(boxes=(), floor=False))
        assert any(world.in_collision(q) for q in Q), pair


def test_a_self_colliding_zero_configuration_is_reported(tmp_path):
    # two boxes on links joined by a chain of two joints (not adjacent), overlapping at zero
    text = CHAIN.replace(_box("0.05 0.05 0.05", "0 0 1.0"), _box("0.3 0.3 0.3", "0.9 0 0"))
    (tmp_path / "z.urdf").write_text(text)
    r = setup_robot(tmp_path / "z.urdf", out=tmp_path / "z", samples=50)
    assert any("zero configuration self-collides (l3-post)" in note for note in r.notes)


@pytest.mark.parametrize("case", ["missing", "not_urdf", "not_xml", "exists", "tool"])
def test_bad_input_gives_one_line_and_exit_2(case, chain_urdf, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["robot", "setup", str(chain_urdf), "--out", str(out), "--samples", "10", "--quiet"]
    needle = {"missing": "URDF file not found", "not_urdf": "not a URDF",
              "not_xml": "not a URDF", "exists": "exists; pass --force",
              "tool": "is not a link"}[case]
    if case == "missing":
        argv[2] = str(tmp_path / "nope.urdf")
    elif case == "not_urdf":
        (tmp_path / "x.urdf").write_text("<sdf><model/></sdf>")
        argv[2] = str(tmp_path / "x.urdf")
    elif case == "not_xml":
        (tmp_path / "x.urdf").write_text("hello")
        argv[2] = str(tmp_path / "x.urdf")
    elif case == "exists":
        out.mkdir()
        (out / "keep").write_text("mine")
    else:
        argv += ["--tool", "hand"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    if case == "exists":
        assert sorted(p.name for p in out.iterdir()) == ["keep"]  # untouched
        assert main([*argv, "--force"]) == 0
        assert not (out / "keep").exists() and (out / "profile.json").is_file()
    else:
        assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out")] == []


def test_force_never_deletes_the_input_or_a_file(chain_urdf, tmp_path, capsys):
    """--force replaces a robot folder, not the folder that holds the URDF, nor a file."""
    base = ["robot", "setup", str(chain_urdf), "--samples", "10", "--quiet", "--force"]
    assert main([*base, "--out", str(chain_urdf.parent)]) == 2
    assert "which replacing it would delete" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path)]) == 2  # an ancestor of the URDF
    capsys.readouterr()
    assert chain_urdf.is_file()
    (tmp_path / "f").write_text("x")
    assert main([*base, "--out", str(tmp_path / "f")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert (tmp_path / "f").read_text() == "x"


def test_the_command_reports_on_one_screen(chain_urdf, tmp_path, capsys):
    assert main(["robot", "setup", str(chain_urdf), "--out", str(tmp_path / "c"),
                 "--samples", "500", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert len(text.splitlines()) <= 24
    for needle in ("6 links (5 with collision geometry)", "5 joints, 3 moving",
                   "10 link pairs; 5 sampled in 500", "5 Adjacent", "1 Always", "3 Never",
                   "tool frame: tip", "LiDAR mounts: l3, tip",
                   "floor exemptions: base, l1, l2, post",
                   f"wrote {tmp_path / 'c'}"):
        assert needle in text, needle


@pytest.mark.skipif(not UR5.is_file(), reason="example-robot-data's UR5 is not installed")
def test_the_ur5_folder_loads_back_and_its_zero_configuration_is_free(tmp_path):
    from cbfinc.geometry import CollisionWorld
    from cbfinc.scene import Scene

    out = tmp_path / "ur5"
    r = setup_robot(UR5, False, out=out, samples=1000, seed=0)
    assert r.tool == "tool0" and r.floor_exempt == ("base_link", "shoulder_link")
    assert r.mounts == ("forearm_link", "wrist_2_link")
    assert r.meshes_copied == 14  # 7 collision STL + 7 visual DAE
    assert ("forearm_link", "wrist_1_link") in r.matrix.disabled  # adjacent
    robot = Robot.from_urdf(out / "robot.urdf", out / "robot.srdf",
                            floor_exempt_links=r.floor_exempt)
    world = CollisionWorld(robot, Scene(boxes=(), floor=False))
    assert not world.in_collision(np.zeros(robot.n_dof))
    prof = read_profile(out / "profile.json")
    assert [j["velocity"] for j in prof["joints"]] == [3.15, 3.15, 3.15, 3.2, 3.2, 3.2]


def test_the_default_folder_is_named_after_the_robot(chain_urdf, tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["robot", "setup", str(chain_urdf), "--samples", "10", "--quiet"]) == 0
    assert (work / "chain" / "profile.json").is_file()
    assert f"wrote {work / 'chain'}" in capsys.readouterr().out


def test_the_setup_module_still_offers_the_names_of_its_parts():
    """robots/setup.py was split by concept; its names stay importable from it, as the same
    objects as in their new modules."""
    import cbfinc.robots.setup as setup
    from cbfinc.robots import collision_matrix, profile, robot_folder, urdf_tree

    assert set(setup.__all__) >= {"setup_robot", "report", "read_profile", "collision_matrix",
                                  "parse_urdf_tree", "srdf_text", "URDF_NAME"}
    for name in setup.__all__:
        assert hasattr(setup, name), name
    assert setup.read_profile is profile.read_profile
    assert setup.collision_matrix is collision_matrix.collision_matrix
    assert setup.UrdfTree is urdf_tree.UrdfTree
    assert setup.MESH_DIR == robot_folder.MESH_DIR
