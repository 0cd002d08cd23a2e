"""Robot folders: the shipped Panda / Magician / MBM Panda folders, the typed profile reader and
its refusals, ``--robot FOLDER`` on the command line, and that no per-robot table is left."""

from __future__ import annotations

import ast
import json
import multiprocessing as mp
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from test_robot_setup import CHAIN

from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.robots import load_robot, robot_names
from cbfinc.robots import robot_profile as rp
from cbfinc.robots.robot_profile import (
    FOLDERS_DIR,
    SHIPPED_ROBOTS,
    load_profile,
    profile_of,
    shipped_profile,
)
from cbfinc.robots.setup import setup_robot

SRC = Path(__file__).resolve().parents[1] / "src" / "cbfinc"


@pytest.fixture
def chain_folder(tmp_path, monkeypatch) -> Path:
    """A folder made by ``robot setup`` from the synthetic chain of test_robot_setup (its
    registration is undone after the test)."""
    monkeypatch.setattr(rp, "_LOADED", {})
    monkeypatch.setenv(rp.FOLDERS_ENV, "")  # setenv: undone even where it was unset
    urdf = tmp_path / "src" / "chain.urdf"
    urdf.parent.mkdir()
    urdf.write_text(CHAIN)
    setup_robot(urdf, out=tmp_path / "chain", samples=200, seed=0)
    return tmp_path / "chain"


def _edit(folder: Path, change) -> Path:
    obj = json.loads((folder / "profile.json").read_text())
    change(obj)
    (folder / "profile.json").write_text(json.dumps(obj))
    return folder


# ----------------------------------------------------------------------- the shipped folders
@pytest.mark.parametrize("name", SHIPPED_ROBOTS)
def test_a_shipped_folder_loads_the_robot_its_name_does(name):
    by_name, by_folder = load_robot(name), load_robot(FOLDERS_DIR / name)
    p = shipped_profile(name)
    assert by_folder.name == by_name.name == p.name
    assert np.array_equal(by_folder.u_max, by_name.u_max)
    assert np.array_equal(by_name.u_max, np.array(p.velocity))
    assert np.array_equal(by_name.lower, np.array(p.lower))
    assert np.array_equal(by_name.a_max, np.array(p.acceleration))
    assert [by_name.bodies[i].link for i in by_name.floor_exempt] == list(p.floor_exempt_links)
    assert by_name.model.existFrame(p.tool_link)
    # the LiDARs sit on the links of joints n and n // 2 + 1 (cbfinc.geometry.lidar's rule)
    n, model = by_name.n_dof, by_name.model
    rule = [next(f.name for f in model.frames if f.parentJoint == j and f.type == pin.BODY)
            for j in (n, n // 2 + 1)]
    assert list(p.lidar_links) == rule
    for path in p.models.values():
        assert (p.folder / path).resolve().is_file()


def test_the_shipped_profiles_hold_the_benchmark_numbers():
    panda, magician = shipped_profile("panda"), shipped_profile("magician")
    # the paper's node limits, the problem-set split of docs/problems.md
    assert (panda.max_explored, magician.max_explored) == (500, 200)
    assert panda.effort_thresholds == (600, 6000) and magician.effort_thresholds == (150, 3000)
    assert (panda.robust_steer, magician.robust_steer) == ("lqr-near-goal", "line-first")
    assert panda.locked_joints == {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}
    assert magician.tool_offset == (0.0, 0.0, -0.12) and "shelf" in magician.not_fitting
    assert panda.problem_set_path("easy").is_file()
    assert shipped_profile("mbm-panda").models == {}


# ------------------------------------------------------------------- a setup-made folder
def test_a_setup_folder_round_trips(chain_folder):
    p = load_profile(chain_folder)
    assert (p.name, p.version, p.joint_names) == ("chain", 2, ("j1", "j2", "j3"))
    assert p.tool_link == "tip" and p.floor_exempt_links == ("base", "l1", "l2", "post")
    robot = load_robot(chain_folder)
    assert robot.name == "chain" and np.array_equal(robot.u_max, [2.0, 2.0, 2.0])
    # registered: known by name in this process and the processes it starts
    assert profile_of("chain") is not None and "chain" in robot_names()
    assert str(chain_folder) in rp.os.environ[rp.FOLDERS_ENV]
    assert load_robot("chain").n_dof == 3
    # an edited value is what the robot gets
    _edit(chain_folder, lambda o: o["joints"][0].update(velocity=0.5))
    assert load_robot(chain_folder).u_max[0] == 0.5


def _name_in_child(name: str) -> int:
    from cbfinc.robots import load_robot

    return load_robot(name).n_dof


def test_a_spawned_worker_finds_the_folder_by_name(chain_folder):
    load_robot(chain_folder)
    with mp.get_context("spawn").Pool(1) as pool:
        assert pool.apply(_name_in_child, ("chain",)) == 3


# ------------------------------------------------------------------------ the refusals
BAD = {
    "no node": (lambda o: o["planner"].update(max_explored=0), "planner.max_explored"),
    "alpha": (lambda o: o["planner"].update(cbf_alpha=-1.0), "planner.cbf_alpha: must be > 0"),
    "velocity": (lambda o: o["joints"][1].update(velocity=0), "joints\\[1\\].velocity"),
    "limits": (lambda o: o["joints"][0].update(lower=4.0), "lower must be < upper"),
    "split": (lambda o: o["problem_sets"].update(effort_thresholds=[700, 600]), "E1 must be"),
    "budget": (lambda o: o["problem_sets"].update(bitstar_max_checks=10), "must be >= E2"),
    "steer": (lambda o: o["planner"].update(robust_steer="fast"), "planner.robust_steer"),
    "slice": (lambda o: o.update(slice_joints=[0, 7]), "slice_joints\\[1\\]"),
    "model": (lambda o: o.update(models={"scbf_model": "/etc/x.pt"}), "models.scbf_model"),
    "version": (lambda o: o.update(version=3), "version must be one of 1, 2"),
    "missing": (lambda o: o.pop("tool_frame"), "tool_frame: is missing"),
    "offset": (lambda o: o["tool_frame"].update(offset=[0, 0]), "tool_frame.offset"),
    "nan": (lambda o: o["planner"].update(goal_tolerance="0.2"), "planner.goal_tolerance"),
    "joints": (lambda o: o["joints"][2].update(name="jx"), "not the URDF's planned joints"),
    "joint limit": (lambda o: o["joints"][2].update(upper=3.0), "differ from the URDF's"),
}


@pytest.mark.parametrize("case", BAD)
def test_the_reader_refuses_a_bad_profile(case, chain_folder):
    change, message = BAD[case]
    _edit(chain_folder, change)
    with pytest.raises(FileFormatError, match=message):
        load_robot(chain_folder)


def test_a_folder_named_like_a_shipped_robot_is_refused(chain_folder):
    _edit(chain_folder, lambda o: o.update(name="panda"))
    with pytest.raises(InvalidInputError, match="is a shipped robot's"):
        load_robot(chain_folder)


@pytest.mark.parametrize("case", ["no profile", "bad value", "urdf to bench"])
def test_a_bad_folder_is_one_line_and_exit_2(case, chain_folder, tmp_path, capsys):
    if case == "no profile":
        (chain_folder / "profile.json").unlink()
        argv = ["plan", "--robot", str(chain_folder), "--problem", "easy:0"]
    elif case == "bad value":
        _edit(chain_folder, lambda o: o["planner"].update(max_explored=-3))
        argv = ["problems", "generate", "--robot", str(chain_folder), "--out", str(tmp_path)]
    else:
        argv = ["bench", "table1", "--robots", str(chain_folder / "robot.urdf"),
                "--out", str(tmp_path / "t1")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("cbfinc: error:")
    assert {"no profile": "no profile.json", "bad value": "planner.max_explored",
            "urdf to bench": "cbfinc robot setup"}[case] in err


# ----------------------------------------------------------------------- the commands
def test_plan_with_a_setup_folder(chain_folder, tmp_path, capsys):
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps({"format": "cbfinc.scene", "version": 1, "floor": True, "boxes": [
        {"center": [-1.0, 0.0, 0.5], "half_extents": [0.1, 0.1, 0.1],
         "quat_wxyz": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0]}]}))
    for planner in ("rrtc-line", "rrt"):
        out = tmp_path / planner
        assert main(["plan", "--robot", str(chain_folder), "--scene", str(scene),
                     "--start", "0,0,0", "--goal", "1.5,0.5,0.5", "--planner", planner,
                     "--out-dir", str(out), "--no-figures", "--no-replay"]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["robot"] == "chain" and summary["success"] is True
        assert summary["robot_folder"] == str(chain_folder)
    assert "solved" in capsys.readouterr().out


def test_problems_generate_and_collect_with_a_setup_folder(chain_folder, tmp_path, monkeypatch,
                                                           capsys):
    monkeypatch.chdir(tmp_path)  # the effort figure goes to docs/figures of the current folder
    out = chain_folder / "problems"
    assert main(["problems", "generate", "--robot", str(chain_folder), "--n-easy", "1",
                 "--n-hard", "0", "--workers", "1", "--out", str(out)]) == 0
    # the folder's profile names problems/ as its problem folder: plan finds the set
    assert (out / "chain_easy.npz").is_file()
    assert main(["plan", "--robot", str(chain_folder), "--problem", "easy:0", "--planner",
                 "rrtc-line", "--out-dir", str(tmp_path / "p"), "--no-figures",
                 "--no-replay"]) == 0
    data = tmp_path / "d.npz"
    assert main(["collect", "--robot", str(chain_folder), "--out", str(data), "--scenes", "1",
                 "--samples-per-scene", "40", "--rollouts-per-scene", "1",
                 "--rollout-steps", "5", "--quiet", "--workers", "1"]) == 0
    assert data.is_file()


# ----------------------------------------------------------------- no per-robot table left
#: The dictionaries keyed by a robot name that may stay, and why.
ALLOWED_KEYED = {
    # the paper's published Table I numbers, keyed (robot, set, method): data about the paper
    "experiments/table1_report.py",
    # the names of the built-in loaders (their values are in their folders' profiles)
    "robots/__init__.py",
}


def _robot_keyed(tree: ast.AST) -> list[int]:
    """Lines of dict literals with a robot name among their keys (or tuple keys), and of
    comparisons of a value with a robot name (``x == "magician"``)."""
    names = set(SHIPPED_ROBOTS)

    def is_name(node):
        if isinstance(node, ast.Constant):
            return node.value in names
        return isinstance(node, ast.Tuple) and any(is_name(e) for e in node.elts)

    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict) and any(k is not None and is_name(k) for k in node.keys):
            lines.append(node.lineno)
        if isinstance(node, ast.Compare) and any(
                isinstance(op, (ast.Eq, ast.NotEq)) for op in node.ops) and any(
                is_name(c) for c in [node.left, *node.comparators]):
            lines.append(node.lineno)
    return lines


def test_the_scan_finds_the_tables_it_replaced():
    old = ('MAX_EXPLORED = {"magician": 200, "panda": 500}\n'
           'if robot_name == "magician":\n    pass\n'
           'PAPER = {("panda", "easy"): 1}\n')
    assert _robot_keyed(ast.parse(old)) == [1, 2, 4]


def test_no_table_keyed_by_robot_name_is_left():
    found = {}
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel in ALLOWED_KEYED:
            continue
        lines = _robot_keyed(ast.parse(path.read_text(), str(path)))
        if lines:
            found[rel] = lines
    assert not found, f"tables keyed by robot name (move them into the profiles): {found}"


def test_the_lidars_sit_on_the_profiles_mounts(chain_folder):
    from cbfinc.geometry.lidar import LidarObservation
    from cbfinc.scene import Scene

    robot = load_robot(chain_folder)  # mounts l3 and tip (fixed to l3): both moved by j3
    assert LidarObservation(robot, Scene(())).sensor_joints == (3, 3)
    for name in ("panda", "magician"):
        r = load_robot(name)  # the authors' joints n and n // 2 + 1
        assert LidarObservation(r, Scene(())).sensor_joints == (r.n_dof, r.n_dof // 2 + 1)
    _edit(chain_folder, lambda o: o["lidar_mounts"].update(links=["post", "l3"]))
    with pytest.raises(InvalidInputError, match="fixed to the world"):
        LidarObservation(load_robot(chain_folder), Scene(()))
