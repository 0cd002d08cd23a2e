"""The MotionBenchMaker importer: ``cbfinc problems import mbm`` and the scene problem folders.

The expected geometry is computed independently of the importer: rotations from MBM's own
Euler angles (extrinsic x-y-z, scipy) and from its scalar-last quaternion (scipy reads xyzw).
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.mbm import posable, read_mbm, shipped_mbm_path
from cbfinc.experiments.scene_problems import load_scene_problems
from cbfinc.robots import load_robot
from cbfinc.scene import Cylinder, Sphere, load_scene

FAMILIES = ("bookshelf_small", "bookshelf_tall", "bookshelf_thin", "box", "cage", "table_pick",
            "table_under_pick")


@pytest.fixture(scope="module")
def raw() -> dict:
    return json.loads(shipped_mbm_path().read_text())


@pytest.fixture(scope="module")
def mbm():
    return load_robot("mbm-panda")


def _small(raw: dict, per_family: int = 2, sphere: bool = True) -> dict:
    """The first ``per_family`` problems of each family; with ``sphere``, the first problem
    gets a sphere (the development set has none), tilted so that its quaternion is general."""
    out = {k: v for k, v in raw.items() if k != "problems"}
    out["problems"] = {f: copy.deepcopy(ps[:per_family]) for f, ps in raw["problems"].items()}
    if sphere:
        q = Rotation.from_euler("xyz", [0.3, -0.2, 1.1])
        out["problems"]["box"][0]["sphere"].append({
            "name": "ball", "radius": 0.07, "position": [0.1, -0.9, 1.3],
            "orientation_euler_xyz": [0.3, -0.2, 1.1],
            "orientation_quat_xyzw": q.as_quat().tolist()})
    return out


def _import(tmp_path: Path, data: dict, *extra: str) -> Path:
    src = tmp_path / "mbm.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "imported"
    assert main(["problems", "import", "mbm", str(src), "--out", str(out), *extra]) == 0
    return out


def test_shipped_set_has_the_seven_families_of_fifty(raw) -> None:
    ps = read_mbm()
    assert ps.robot == "mbm-panda" and len(ps) == 350
    assert sorted(ps.families) == list(FAMILIES) == sorted(raw["problems"])
    assert all(sum(p.family == f for p in ps) == 50 for f in FAMILIES)
    invalid = [p.problem_id for p in ps if not p.valid]
    assert invalid == [f"{f}-{p['index']}" for f, items in raw["problems"].items()
                       for p in items if not p["valid"]]


def test_imported_geometry_matches_the_json(tmp_path, raw, capsys) -> None:
    data = _small(raw)
    out = _import(tmp_path, data)
    assert "14 problems" in capsys.readouterr().out
    ps = load_scene_problems(out)
    assert ps.robot == "mbm-panda" and ps.joints == tuple(raw["joints"])
    assert len(ps) == 14
    n_checked = {"box": 0, "cylinder": 0, "sphere": 0}
    for p in ps:
        src = data["problems"][p.family][[q["index"] for q in
                                          data["problems"][p.family]].index(p.index)]
        assert p.valid is src["valid"] and p.index == src["index"]
        np.testing.assert_array_equal(p.start, src["start"])
        assert len(p.goals) == len(src["goals"])
        np.testing.assert_array_equal(p.goal, src["goals"][0])
        # the scene file on its own says the same
        assert load_scene(out / "scenes" / f"{p.problem_id}.json") == p.scene
        assert p.scene.floor is False
        assert len(p.scene.boxes) == len(src["box"])
        cylinders = [s for s in p.scene.shapes if isinstance(s, Cylinder)]
        spheres = [s for s in p.scene.shapes if isinstance(s, Sphere)]
        assert len(cylinders) == len(src["cylinder"]) and len(spheres) == len(src["sphere"])
        assert len(p.scene.shapes) == len(cylinders) + len(spheres)
        pairs = ([("box", b, o) for b, o in zip(p.scene.boxes, src["box"], strict=True)]
                 + [("cylinder", c, o) for c, o in zip(cylinders, src["cylinder"], strict=True)]
                 + [("sphere", s, o) for s, o in zip(spheres, src["sphere"], strict=True)])
        for kind, solid, o in pairs:
            np.testing.assert_array_equal(solid.center, o["position"])
            for R in (Rotation.from_euler("xyz", o["orientation_euler_xyz"]).as_matrix(),
                      Rotation.from_quat(o["orientation_quat_xyzw"]).as_matrix()):
                np.testing.assert_allclose(solid.rotation, R, atol=1e-9)
            if kind == "box":
                np.testing.assert_array_equal(solid.half_extents, o["half_extents"])
            else:
                assert solid.radius == o["radius"]
            if kind == "cylinder":  # MBM's length is the full height along the local z
                assert solid.length == o["length"] and solid.half_length == o["length"] / 2
                top = solid.center + solid.rotation[:, 2] * (o["length"] / 2)
                axis = solid.rotation[:, 2]
                assert solid.contains(np.array([top - 1e-6 * axis, top + 1e-6 * axis])
                                      ).tolist() == [True, False]
            n_checked[kind] += 1
    assert all(n > 0 for n in n_checked.values()), n_checked


def test_first_problems_of_every_family_are_posable_with_the_mbm_robot(mbm) -> None:
    ps = read_mbm().select(per_family=3)
    assert len(ps) == 21
    assert posable(ps, mbm) == [(True, True)] * 21


def test_import_check_counts_posable_problems(tmp_path, raw, capsys) -> None:
    _import(tmp_path, _small(raw, 1, sphere=False), "--check")
    out = capsys.readouterr().out
    assert "collision-free and within the limits of mbm-panda: 7/7" in out


def test_select_keeps_file_order_and_refuses_unknown_families() -> None:
    ps = read_mbm()
    sub = ps.select(["cage", "box"], per_family=2)
    assert [p.problem_id for p in sub] == [p.problem_id for p in ps
                                           if p.family in ("cage", "box")
                                           and p.index <= 2]
    with pytest.raises(InvalidInputError, match="families: must be some of"):
        ps.select(["shelf"])


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["problems"]["cage"][0]["box"][0].update(half_extents=[0.1, -0.2, 0.1]),
     r"problems\.cage\[0\]\.box\[0\]: half_extents\[1\]: must be > 0"),
    (lambda d: d["problems"]["box"][0]["cylinder"][0].pop("length"),
     r"problems\.box\[0\]\.cylinder\[0\]: misses length"),
    (lambda d: d["problems"]["cage"][1].update(start=[0.0] * 6),
     r"problems\.cage\[1\]\.start: must be 7 finite numbers"),
    (lambda d: d["problems"]["cage"][0]["box"][1].update(orientation_quat_xyzw=[0, 0, 0, 0]),
     r"problems\.cage\[0\]\.box\[1\]: quat_wxyz"),
    (lambda d: d["problems"]["cage"][0].update(valid="yes"),
     r"problems\.cage\[0\]\.valid: must be true or false"),
])
def test_a_bad_mbm_file_is_one_line_naming_the_field(tmp_path, raw, capsys, edit, match) -> None:
    data = _small(raw, 2, sphere=False)
    edit(data)
    src = tmp_path / "bad.json"
    src.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match=match):
        read_mbm(src)
    assert main(["problems", "import", "mbm", str(src), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cbfinc: error: ")
    assert not (tmp_path / "o").exists()


def test_import_refuses_a_full_folder_and_another_robot(tmp_path, raw, capsys) -> None:
    src = tmp_path / "mbm.json"
    src.write_text(json.dumps(_small(raw, 1, sphere=False)))
    full = tmp_path / "full"
    full.mkdir()
    (full / "mine.txt").write_text("keep")
    assert main(["problems", "import", "mbm", str(src), "--out", str(full)]) == 2
    assert "must be a new or empty folder" in capsys.readouterr().err
    assert sorted(p.name for p in full.iterdir()) == ["mine.txt"]
    assert main(["problems", "import", "mbm", str(src), "--out", str(tmp_path / "m"),
                 "--robot", "magician"]) == 2
    assert "are not robot 'magician'" in capsys.readouterr().err


def test_a_bad_problem_folder_names_the_field(tmp_path, raw) -> None:
    out = _import(tmp_path, _small(raw, 1, sphere=False))
    index = json.loads((out / "problems.json").read_text())
    index["problems"][2]["scene"] = "../elsewhere.json"
    (out / "problems.json").write_text(json.dumps(index))
    with pytest.raises(FileFormatError, match=r"problems\[2\]\.scene: must be a relative path"):
        load_scene_problems(out)
    index["problems"][2]["scene"] = index["problems"][1]["scene"]
    index["problems"][2]["goals"] = []
    (out / "problems.json").write_text(json.dumps(index))
    with pytest.raises(FileFormatError, match=r"problems\[2\]\.goals: must be a non-empty"):
        load_scene_problems(out / "problems.json")
    index["version"] = True
    (out / "problems.json").write_text(json.dumps(index))
    with pytest.raises(FileFormatError, match="version: must be 1"):
        load_scene_problems(out)
