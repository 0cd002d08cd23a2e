"""Bad inputs found by the long fuzz run (tests/test_fuzz.py, ``-m slow``), each reproduced here
in the default test run: every one was accepted silently, or refused with a stray warning or
after files had been made.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict

import numpy as np
import pytest

from cbfinc import files
from cbfinc.cbf.collect import MANIFEST, CollectSettings, _check_manifest, collect_dataset
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.methods import get_profile
from cbfinc.planning.problem import load_problem_set, save_problem_set
from cbfinc.robots import load_robot
from cbfinc.scene.io import scene_from_dict


def test_a_number_that_overflows_a_float_is_refused() -> None:
    with pytest.raises(FileFormatError, match="out of a float's range"):
        files.loads_json('{"time_limit": 1e400}', "checkpoint")
    assert files.loads_json('{"time_limit": 1e308}', "checkpoint") == {"time_limit": 1e308}


def test_collect_manifest_with_true_for_an_integer_is_another_collection(tmp_path) -> None:
    settings = CollectSettings(n_scenes=2, samples_per_scene=6, rollouts_per_scene=1)
    manifest = {"robot": "magician", "settings": asdict(settings)}
    _check_manifest(tmp_path, "magician", settings)  # writes the manifest: accepted
    manifest["settings"]["rollouts_per_scene"] = True  # == 1 in Python, not in the file
    (tmp_path / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(InvalidInputError, match="another collection"):
        _check_manifest(tmp_path, "magician", settings)


def test_collect_into_a_fifo_is_refused_before_any_file_is_made(tmp_path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InvalidInputError, match="regular file"):
        collect_dataset("magician", CollectSettings(n_scenes=1, samples_per_scene=2), fifo,
                        progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo"]


def test_problem_set_with_uint64_beyond_int64_is_refused(tmp_path) -> None:
    path = save_problem_set(get_profile(load_robot("magician")).problem_set("easy"),
                            tmp_path / "ok.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["effort"] = np.full(arrays["effort"].shape, 2**64 - 1, dtype=np.uint64)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(FileFormatError, match="above 2\\*\\*63 - 1"):
        load_problem_set(bad)


def test_a_huge_quaternion_is_refused_without_a_numpy_warning() -> None:
    box = {"center": [0.3, 0.0, 0.2], "half_extents": [0.05, 0.05, 0.05],
           "quat_wxyz": [1.0, 0.0, 0.0, 1e308]}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would fail the test
        with pytest.raises((InvalidInputError, FileFormatError), match="unit quaternion"):
            scene_from_dict({"format": "cbfinc.scene", "version": 1, "boxes": [box],
                             "floor": True})


# ---------------------------------------------------------------------------- entry points added
# found by tests/test_fuzz_entry_points.py (robot setup, --srdf, demo --controller, the safety
# filter, the batch checks, the round primitives)
_ARM = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.2"/></geometry></collision></link>
  <link name="l1"><collision><origin xyz="0 0 0.1"/><geometry><box size="0.1 0.1 0.1"/>
  </geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="1"/></joint>
</robot>
"""


@pytest.fixture
def arm(tmp_path):
    p = tmp_path / "arm.urdf"
    p.write_text(_ARM)
    return p


def _sparse(path, size=5 * 2**30):
    with open(path, "wb") as fh:
        fh.truncate(size)
    return path


def test_a_giant_urdf_is_refused_before_pinocchio_reads_it(tmp_path) -> None:
    from cbfinc.robots import Robot

    with pytest.raises(FileFormatError, match="over the limit"):
        Robot.from_urdf(_sparse(tmp_path / "big.urdf"))  # was: read to its end (a hang)


def test_a_giant_srdf_is_refused_not_a_memory_error(arm, tmp_path) -> None:
    from cbfinc.robots import Robot

    with pytest.raises(FileFormatError, match="over the limit"):
        Robot.from_urdf(arm, _sparse(tmp_path / "big.srdf"))


@pytest.mark.parametrize("pair, match", [
    ('<disable_collisions link1="base" reason="Never"/>', "two different links"),
    ('<disable_collisions link1="base" link2="base"/>', "two different links"),
    ('<disable_collisions link1="base" link2="nolink"/>', "does not have: nolink"),
])
def test_an_srdf_pair_that_names_no_pair_of_links_is_refused(arm, tmp_path, pair, match) -> None:
    """Both SRDF readers (the planners' and robot setup's) refuse it; both once skipped it."""
    from cbfinc.errors import RobotModelError
    from cbfinc.robots import Robot
    from cbfinc.robots.setup import setup_robot

    srdf = tmp_path / "arm.srdf"
    srdf.write_text(f'<?xml version="1.0"?><robot name="arm">{pair}</robot>')
    with pytest.raises(RobotModelError, match=match):
        Robot.from_urdf(arm, srdf)
    with pytest.raises(RobotModelError, match=match):
        setup_robot(arm, srdf, out=tmp_path / "folder", samples=5)
    assert not (tmp_path / "folder").exists()


def test_an_srdf_whose_root_is_not_robot_is_refused_by_the_planners_reader(arm, tmp_path
                                                                            ) -> None:
    from cbfinc.errors import RobotModelError
    from cbfinc.robots import Robot

    srdf = tmp_path / "arm.srdf"
    srdf.write_text('<srdf><disable_collisions link1="base" link2="l1"/></srdf>')
    with pytest.raises(RobotModelError, match="not <robot>"):
        Robot.from_urdf(arm, srdf)


@pytest.mark.parametrize("extra", [["--srdf", "x.srdf"], ["--problem", "bogus"]])
def test_demo_controller_refuses_the_options_it_would_ignore(tmp_path, capsys, extra) -> None:
    from cbfinc.cli import main

    out = tmp_path / "dc"
    assert main(["demo", "--controller", "--robot", "magician", "--out-dir", str(out),
                 *extra]) == 2
    assert capsys.readouterr().err.startswith(f"cbfinc: error: {extra[0]}: ")
    assert not out.exists()


@pytest.mark.parametrize("value", ["1", np.complex128(1 + 1j), True])
def test_a_primitive_dimension_must_be_a_real_number(value) -> None:
    from cbfinc.scene import Capsule, Cylinder, Sphere

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # complex once gave numpy's ComplexWarning
        for make in (lambda: Cylinder([0.3, 0, 0.2], radius=value, length=0.2),
                     lambda: Sphere([0.3, 0, 0.2], radius=value),
                     lambda: Capsule([0.3, 0, 0.2], radius=0.05, length=value)):
            with pytest.raises(InvalidInputError, match="must be a number"):
                make()


@pytest.fixture(scope="module")
def magician_world():
    from cbfinc.geometry import CollisionWorld
    from cbfinc.planning.problem import shipped_problem

    p = shipped_problem("magician", "easy", 0)
    return CollisionWorld(load_robot("magician"), p.scene), p


def test_the_safety_filter_sensor_refuses_another_robots_world(magician_world) -> None:
    import cbfinc
    from cbfinc.geometry import CollisionWorld

    _, p = magician_world
    sf = cbfinc.SafetyFilter("magician", "pointcloud")
    with pytest.raises(InvalidInputError, match="robot 'panda'"):
        sf.sensor(CollisionWorld(load_robot("panda"), p.scene))


@pytest.mark.parametrize("t", [[], float("nan"), float("inf"), 1 + 1j, "1", None])
def test_a_time_the_world_cannot_take_is_one_clear_error(magician_world, t) -> None:
    world, p = magician_world
    calls = [lambda: world.check_states(p.start[None], t),
             lambda: world.min_distance_batch(p.start[None], t),
             lambda: world.distance(p.start, t), lambda: world.clearance(p.start, t)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for call in calls:
            if t is None:  # None: the current time, accepted
                call()
                continue
            with pytest.raises(InvalidInputError, match=r"^t: must be"):
                call()


@pytest.mark.parametrize("margin", [[], 1 + 1j, float("nan"), None, "0.1"])
def test_a_margin_the_batch_check_cannot_take_is_one_clear_error(magician_world, margin
                                                                 ) -> None:
    world, p = magician_world
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InvalidInputError, match="^margin: must be"):
            world.check_states(p.start[None], margin=margin)


@pytest.mark.parametrize("flag", ["self_collision", "scene"])
def test_a_batch_check_flag_must_be_a_bool(magician_world, flag) -> None:
    world, p = magician_world
    with pytest.raises(InvalidInputError, match=f"^{flag}: must be true or false"):
        world.check_states(p.start[None], **{flag: "no"})  # bool("no") is True: was taken


def test_a_complex_centre_is_refused_without_a_numpy_warning() -> None:
    from cbfinc.scene import Box, Sphere

    centre = np.array([0.3, 0.0, 0.2]) + 1j
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # was: ComplexWarning, and the imaginary part dropped
        for make in (lambda: Sphere(centre, radius=0.05),
                     lambda: Box(centre, [0.05, 0.05, 0.05])):
            with pytest.raises(InvalidInputError, match="real numbers"):
                make()


def test_the_safety_filter_refuses_a_huge_angle_and_takes_a_huge_command_quietly(
        magician_world) -> None:
    import cbfinc

    _, p = magician_world
    sf = cbfinc.SafetyFilter("magician", "pointcloud")
    cloud = sf.sensor(p.scene).observe(p.start)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # was: numpy's overflow warnings
        with pytest.raises(InvalidInputError, match="^q: must be joint values"):
            sf.filter(np.array([1e308, 0.0, 0.0, 0.0]), np.zeros(4), cloud)
        state = cbfinc.SafetyFilter("magician", "state")
        u, _ = state.filter(p.start, np.array([1e308, 0.0, 0.0, 0.0]), p.scene)
    assert np.all(np.abs(u) <= load_robot("magician").u_max + 1e-12)  # clipped to the box


@pytest.mark.parametrize("old, new, match", [
    ('<box size="0.1 0.1 0.1"/>', '<box size="nan 0.1 0.1"/>', "could not load URDF"),
    ('<box size="0.1 0.1 0.1"/>', '<box size="-0.1 0.1 0.1"/>', "finite positive size"),
    ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', "has axis '0 0 0'"),
    ('lower="-3" upper="3"', 'lower="1" upper="-1"', "lower <= upper"),
    ('<origin xyz="0 0 0.2"/>', '<origin xyz="1e300 0 0.2"/>', "beyond"),
    ('<parent link="base"/>', '<parent link="l1"/>', "URDF"),
])
def test_a_urdf_the_loader_would_misread_is_refused(tmp_path, capfd, old, new, match) -> None:
    """Each was loaded: a NaN box left out (urdfdom printed an error and went on), a
    negative one, a zero axis made the x axis, reversed limits, a 1e300 m origin, a cycle."""
    from cbfinc.errors import RobotModelError
    from cbfinc.robots import Robot

    assert old in _ARM
    p = tmp_path / "arm.urdf"
    p.write_text(_ARM.replace(old, new, 1))
    with pytest.raises(RobotModelError, match=match):
        Robot.from_urdf(p)
    assert capfd.readouterr().err == ""  # urdfdom's C++ lines are in the message instead
