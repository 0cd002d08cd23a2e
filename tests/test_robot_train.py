"""``cbfinc robot train``: a set-up robot folder -> problem sets, data, a trained sCBF-INF
registered in the folder, used by ``cbfinc plan --robot FOLDER --planner scbf-rrt``.

The robot is a small synthetic 3-joint arm (collision boxes) written by the test; the sizes
are tiny (a few scenes, a few problems), so the whole pipeline runs once per module in well
under a minute.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.errors import InvalidInputError
from cbfinc.experiments.robot_training import PipelineSizes, train_robot
from cbfinc.files import read_json, write_json
from cbfinc.robots import robot_profile as rp
from cbfinc.robots.robot_profile import load_profile


def _link(name: str, z: float, size: str) -> str:
    """A link drawn as its collision box (a box ``size`` centred ``z`` above its joint)."""
    shape = f'<origin xyz="0 0 {z}"/><geometry><box size="{size}"/></geometry>'
    return f'<link name="{name}"><collision>{shape}</collision><visual>{shape}</visual></link>'


def _joint(name: str, parent: str, child: str, z: float, axis: str, lo: float) -> str:
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="0 0 {z}"/><axis xyz="{axis}"/>'
            f'<limit lower="{-lo}" upper="{lo}" velocity="1.5" effort="1"/></joint>')


# a 3-joint arm of about the Panda's height (the scenes' boxes fill [-0.5, 0.5]² x [0, 1] m)
_URDF = "\n".join([
    '<?xml version="1.0"?>', '<robot name="arm3">',
    _link("base", 0.05, "0.2 0.2 0.1"),
    _link("l1", 0.15, "0.08 0.08 0.2"), _joint("j1", "base", "l1", 0.1, "0 0 1", 2.5),
    _link("l2", 0.2, "0.07 0.07 0.32"), _joint("j2", "l1", "l2", 0.3, "0 1 0", 1.8),
    _link("l3", 0.17, "0.06 0.06 0.26"), _joint("j3", "l2", "l3", 0.4, "0 1 0", 2.2),
    '<link name="tool"/>',
    '<joint name="jt" type="fixed"><parent link="l3"/><child link="tool"/>'
    '<origin xyz="0 0 0.32"/></joint>', "</robot>"])
# tiny sizes; small batches so that the few samples still give enough Adam steps
SIZES = PipelineSizes(n_easy=3, n_hard=3, scenes=6, samples_per_scene=300,
                      rollouts_per_scene=2, heldout_scenes=2, epochs=30, batch_size=32)


def _setup(tmp: Path) -> Path:
    """A robot folder of the synthetic arm, its problem-set thresholds tuned to it (an arm
    this small solves most problems in a few hundred checks)."""
    from cbfinc.robots.setup import setup_robot

    (tmp / "arm3.urdf").write_text(_URDF)
    folder = tmp / "arm3"
    setup_robot(tmp / "arm3.urdf", False, out=folder, samples=300, seed=0)
    prof = read_json(folder / "profile.json", "profile")
    prof["problem_sets"] = {"effort_thresholds": [150, 3000], "bitstar_max_checks": 3000}
    write_json(folder / "profile.json", prof)
    return folder


def _forget_folders(mp: pytest.MonkeyPatch) -> None:
    """An empty registry of robot folders (undone by ``mp``): a test's copy of the folder
    holds the same robot name, which the registry refuses from a second folder."""
    mp.setattr(rp, "_LOADED", {})
    mp.setenv(rp.FOLDERS_ENV, "")  # not delenv: that undoes nothing where it was unset


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(folder, result, lines said) of one full pipeline run."""
    folder = _setup(tmp_path_factory.mktemp("robot_train"))
    lines: list[str] = []
    with pytest.MonkeyPatch.context() as mp:
        _forget_folders(mp)
        result = train_robot(folder, sizes=SIZES, workers=1, progress=False, say=lines.append)
    return folder, result, lines


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch):
    _forget_folders(monkeypatch)


def test_every_stage_runs_and_the_model_is_registered(trained):
    folder, result, lines = trained
    assert [s.status for s in result.stages] == ["done"] * 6
    for rel in ("problems/arm3_easy.npz", "problems/arm3_hard.npz", "work/train.npz",
                "work/heldout.npz", "models/scbf.pt", "models/scbf_eval.json"):
        assert (folder / rel).is_file(), rel
    prof = read_json(folder / "profile.json", "profile")
    assert prof["models"] == {"scbf_model": "models/scbf.pt"}
    # registered in the v2 schema, where the typed reader looks for the sets
    assert prof["version"] == 2
    assert prof["problem_sets"] == {"folder": "problems", "effort_thresholds": [150, 3000],
                                    "bitstar_max_checks": 3000, "seed": 0}
    typed = load_profile(folder)
    assert typed.problem_seed == 0 and typed.models == {"scbf_model": "models/scbf.pt"}
    for d in ("easy", "hard"):
        assert typed.problem_set_path(d) == folder / "problems" / f"arm3_{d}.npz"
    # the held-out data are other scenes than the training data
    train = np.load(folder / "work/train.npz")
    held = np.load(folder / "work/heldout.npz")
    assert not np.array_equal(train["q"][:10], held["q"][:10])
    rates = result.heldout["rates"]
    assert result.heldout["scenes"] == 2 and result.heldout["n_samples"] > 500
    # the CBF conditions hold on most unseen samples after even this short a training
    assert min(rates["safe"], rates["unsafe"], rates["descent"]) > 0.8, rates
    assert any("held-out satisfaction" in ln and "descent" in ln for ln in lines)


def test_the_profile_gives_the_planners_the_folders_model_and_sets(trained):
    from cbfinc.methods.profiles import get_profile
    from cbfinc.robots import load_robot

    folder, _, _ = trained
    robot = load_robot(str(folder))
    prof = get_profile(robot)
    assert prof.model_path("scbf_model") == folder / "models" / "scbf.pt"
    assert prof.effort_thresholds == (150, 3000)
    hard = prof.problem_set("hard")
    assert len(hard) == 3 and hard.robot == "arm3"


def test_a_plan_with_the_trained_model_passes_the_dense_recheck(trained):
    import cbfinc
    from cbfinc.geometry import CollisionWorld
    from cbfinc.geometry.motion import dense_recheck
    from cbfinc.methods.profiles import get_profile
    from cbfinc.robots import load_robot

    folder, _, _ = trained
    robot = load_robot(str(folder))
    solved = 0
    for p in get_profile(robot).problem_set("easy"):
        world = CollisionWorld(robot, p.scene)
        res = cbfinc.plan(robot, world, p.start, p.goal, method="scbf-rrt", seed=0)
        if res.success:
            solved += 1
            assert res.path is not None
            # the learned steer's path, states 5 mrad apart, by the exact collision test
            assert dense_recheck(world, res.path.states, res.path.times, step=0.005)
    assert solved >= 2


def test_the_cli_plans_with_the_folder(trained, tmp_path, capsys):
    folder, _, _ = trained
    out = tmp_path / "plan"
    rc = main(["plan", "--robot", str(folder), "--planner", "scbf-rrt", "--problem", "easy:0",
               "--no-postprocess", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot"] == "arm3" and summary["method"] == "scbf-rrt"
    assert summary["success"] is True


def test_a_rerun_skips_every_stage_and_changes_nothing(trained, capsys):
    folder, _, _ = trained
    before = {p: p.read_bytes() for p in (folder / "models").iterdir()}
    rc = main(["robot", "train", str(folder), "--quiet", "--workers", "1"])
    # the CLI's default sizes differ from the test's: the finished problem sets are refused
    assert rc == 2
    assert "made with other settings" in capsys.readouterr().err
    res = train_robot(folder, sizes=SIZES, workers=1, progress=False, say=lambda s: None)
    assert [s.status for s in res.stages] == ["skipped"] * 6
    assert {p: p.read_bytes() for p in (folder / "models").iterdir()} == before


def _weights_hash(folder: Path) -> str:
    from cbfinc.cbf.checkpoint import load_checkpoint

    return load_checkpoint(folder / "models" / "scbf.pt").meta["tensors_sha256"]


def test_a_missing_product_is_made_again_and_only_it(trained, tmp_path):
    folder, first, _ = trained
    copy = tmp_path / "arm3"
    shutil.copytree(folder, copy)
    (copy / "models" / "scbf.pt").unlink()
    (copy / "models" / "scbf_eval.json").unlink()
    res = train_robot(copy, sizes=SIZES, workers=1, progress=False, say=lambda s: None)
    assert [s.status for s in res.stages] == ["skipped"] * 3 + ["done", "done", "skipped"]
    # the same seed, data and settings on CPU give the same weights, hence the same rates
    assert res.heldout["rates"] == first.heldout["rates"]
    assert _weights_hash(copy) == _weights_hash(folder)


def test_other_settings_are_refused_not_mixed(trained, tmp_path):
    folder, _, _ = trained
    copy = tmp_path / "arm3"
    shutil.copytree(folder, copy)
    more_epochs = PipelineSizes(**{**SIZES.__dict__, "epochs": SIZES.epochs + 1})
    with pytest.raises(InvalidInputError, match=r"models/scbf.pt .* other settings"):
        train_robot(copy, sizes=more_epochs, workers=1, progress=False, say=lambda s: None)


def test_not_a_robot_folder_is_one_line(tmp_path, capsys):
    assert main(["robot", "train", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a robot folder" in err[0] and "robot setup" in err[0]


# one link turning about a horizontal axis 3 cm above the floor, a sphere round the axis: its
# height never changes, so it is never 5 cm clear of the floor (the UR5's upper arm on the
# floor is such a link: 3.0 cm at most)
_LOW_ARM = """<?xml version="1.0"?>
<robot name="low">
  <link name="base"><collision><origin xyz="0 0 0.01"/>
    <geometry><box size="0.1 0.1 0.02"/></geometry></collision>
    <visual><origin xyz="0 0 0.01"/><geometry><box size="0.1 0.1 0.02"/></geometry></visual>
  </link>
  <link name="l1"><collision><origin xyz="0 0 0.2"/><geometry><sphere radius="0.02"/></geometry>
    </collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.06"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
  <link name="l2"><collision><geometry><sphere radius="0.03"/></geometry></collision></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
</robot>
"""


def test_an_arm_never_clear_of_the_floor_is_refused_before_any_work(tmp_path, capsys):
    from cbfinc.robots.setup import setup_robot

    (tmp_path / "low.urdf").write_text(_LOW_ARM)
    folder = tmp_path / "low"
    setup_robot(tmp_path / "low.urdf", False, out=folder, samples=100)
    assert main(["robot", "train", str(folder), "--quiet", "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the floor is within 3.0 cm in every one" in err[0], err
    assert sorted(p.name for p in folder.iterdir()) == ["profile.json", "robot.srdf",
                                                        "robot.urdf"]


UR5 = Path(__file__).resolve().parents[1] / "examples" / "robots" / "ur5"


def test_the_shipped_ur5_folder_reads_as_robot_train_registers_it():
    """The UR5 folder (trained by `robot train`, shipped without work/) reads through the v2
    reader: its sets where the planners look, its model registered, and its profile exactly
    what the registration stage writes (a rerun would not rewrite it)."""
    from cbfinc.experiments.robot_training import _Pipeline
    from cbfinc.methods.profiles import get_profile
    from cbfinc.robots import load_robot

    prof = load_profile(UR5)
    assert prof.version == 2 and prof.name == "ur5" and prof.problem_seed == 0
    assert prof.models == {"scbf_model": "models/scbf.pt"}
    robot = load_robot(str(UR5))
    bench = get_profile(robot)
    assert bench.model_path("scbf_model") == UR5 / "models" / "scbf.pt"
    assert bench.model_path("scbf_model").is_file()
    assert [len(bench.problem_set(d)) for d in ("easy", "hard")] == [200, 200]
    pipe = _Pipeline(UR5, PipelineSizes(), 0, False, 1, False, lambda s: None)
    assert pipe.registration_complete() is not None


def test_problem_sets_seed_is_range_checked(tmp_path):
    from cbfinc.errors import FileFormatError

    folder = tmp_path / "ur5"
    shutil.copytree(UR5, folder, ignore=shutil.ignore_patterns("*.npz", "*.pt", "meshes"))
    prof = read_json(folder / "profile.json", "profile")
    for bad in (-1, 1.5, "0"):
        prof["problem_sets"]["seed"] = bad
        write_json(folder / "profile.json", prof)
        with pytest.raises(FileFormatError, match=r"problem_sets\.seed: must be an integer"):
            load_profile(folder)


def test_a_shipped_robot_is_not_retrained(capsys):
    from cbfinc.robots.robot_profile import FOLDERS_DIR

    assert main(["robot", "train", str(FOLDERS_DIR / "panda"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "shipped robot 'panda'" in err[0], err
