"""Barrier slices (Fig. 5 left): the grid, the truth maps, h of a barrier, and ``bench slices``."""

from __future__ import annotations

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cbfinc.cli import main  # noqa: E402
from cbfinc.control.barrier import SphereBarrier  # noqa: E402
from cbfinc.errors import InvalidInputError  # noqa: E402
from cbfinc.experiments.barrier_slices import (  # noqa: E402
    BOUNDARY,
    SAFE,
    UNSAFE,
    BarrierSlice,
    BarrierSource,
    NoBarrierError,
    check_joints,
    compute_slice,
    method_barrier,
    slice_configurations,
)
from cbfinc.geometry import CollisionWorld  # noqa: E402
from cbfinc.planning.problem import shipped_problem_set  # noqa: E402
from cbfinc.robots import load_robot  # noqa: E402


@pytest.fixture(scope="module")
def magician():
    return load_robot("magician")


@pytest.fixture(scope="module")
def problem():
    return shipped_problem_set("magician", "hard")[0]


@pytest.fixture(scope="module")
def scbf_slice(magician, problem) -> BarrierSlice:
    return compute_slice(magician, problem.scene, problem.start, (1, 2), resolution=13,
                         methods=("scbf-rrt",))


def test_grid_shapes_and_configurations(magician, problem, scbf_slice) -> None:
    sl = scbf_slice
    assert sl.joints == (1, 2)
    assert sl.joint_names == magician.joint_names[1:3]
    assert sl.x.shape == sl.y.shape == (13,)
    assert sl.x[0] == magician.lower[1] and sl.x[-1] == magician.upper[1]
    assert sl.y[0] == magician.lower[2] and sl.y[-1] == magician.upper[2]
    for arr in (sl.distance, sl.self_collision, sl.h["scbf-rrt"], sl.truth):
        assert arr.shape == (13, 13)
    assert np.isfinite(sl.h["scbf-rrt"]).all()
    Q = slice_configurations(problem.start, (1, 2), sl.x, sl.y)
    assert Q.shape == (13, 13, 4)
    assert np.array_equal(Q[4, 7, [0, 3]], problem.start[[0, 3]])
    assert Q[4, 7, 1] == sl.x[7] and Q[4, 7, 2] == sl.y[4]


def test_slice_is_deterministic(magician, problem, scbf_slice) -> None:
    again = compute_slice(magician, problem.scene, problem.start, (1, 2), resolution=13)
    for key, arr in scbf_slice.arrays().items():
        assert np.array_equal(arr, again.arrays()[key], equal_nan=True), key
    assert scbf_slice.agreement("scbf-rrt") == again.agreement("scbf-rrt")


def test_truth_maps_agree_with_the_world(magician, problem, scbf_slice) -> None:
    world = CollisionWorld(magician, problem.scene)
    Q = slice_configurations(problem.start, (1, 2), scbf_slice.x, scbf_slice.y)
    rng = np.random.default_rng(0)
    for a, b in rng.integers(0, 13, size=(12, 2)):
        # the same pair and query; GJK warm starts may move the last bit
        assert scbf_slice.distance[a, b] == pytest.approx(world.distance(Q[a, b]), abs=1e-12)
        assert scbf_slice.self_collision[a, b] == world.in_self_collision(Q[a, b])
    assert scbf_slice.truth[scbf_slice.distance < 0].tolist() == [UNSAFE] * int(
        (scbf_slice.distance < 0).sum())


def test_batched_h_equals_value_and_grad(magician, problem, scbf_slice) -> None:
    world = CollisionWorld(magician, problem.scene)
    src = method_barrier("scbf-rrt", magician, world)
    Q = slice_configurations(problem.start, (1, 2), scbf_slice.x, scbf_slice.y)
    for a, b in [(0, 0), (3, 9), (12, 12), (6, 2)]:
        h, _ = src.barrier.value_and_grad(Q[a, b], src.observe(Q[a, b], 0.0))
        assert scbf_slice.h["scbf-rrt"][a, b] == pytest.approx(h, abs=1e-12)


def test_analytic_barrier_zero_contour_is_its_circle(magician, problem) -> None:
    """h = r − ‖(q1, q2) − c‖ (SphereBarrier centred in the slice plane): the h = 0 contour is
    the circle of radius r, to the grid's interpolation error."""
    q0 = np.array(problem.start)
    centre = q0.copy()
    centre[1:3] = (0.8, 0.7)
    radius = 0.4
    src = BarrierSource(SphereBarrier(centre, radius), lambda q, t: None, "disc")
    sl = compute_slice(magician, problem.scene, q0, ("magician_joint2", "magician_joint3"),
                       resolution=81, methods=(), barriers={"disc": src})
    X, Y = np.meshgrid(sl.x, sl.y)
    assert np.allclose(sl.h["disc"], radius - np.hypot(X - 0.8, Y - 0.7))
    fig, ax = plt.subplots()
    segs = ax.contour(X, Y, sl.h["disc"], levels=[0.0]).allsegs[0]
    plt.close(fig)
    pts = np.concatenate(segs)
    step = sl.x[1] - sl.x[0]
    assert len(pts) > 50
    assert np.abs(np.hypot(pts[:, 0] - 0.8, pts[:, 1] - 0.7) - radius).max() < step ** 2
    inside = np.hypot(X - 0.8, Y - 0.7) < radius
    assert np.array_equal(sl.h["disc"] > 0, inside)


def test_agreement_counts_a_known_table() -> None:
    d = np.array([[-0.1, 0.01, 0.2], [0.3, -0.2, 0.04]])
    selfc = np.array([[False, False, False], [True, False, False]])
    h = np.array([[0.5, -0.3, -1.0], [-0.2, -0.1, np.nan]])
    sl = BarrierSlice("toy", (0, 1), ("a", "b"), np.zeros(2), np.arange(3.0), np.arange(2.0),
                      d, selfc, {"m": h}, {"m": "M"}, {})
    assert sl.truth.tolist() == [[UNSAFE, BOUNDARY, SAFE], [UNSAFE, UNSAFE, BOUNDARY]]
    ag = sl.agreement("m")
    assert ag["confusion"] == {"safe": {"pred_safe": 1, "pred_unsafe": 0},
                               "boundary": {"pred_safe": 1, "pred_unsafe": 0},
                               "unsafe": {"pred_safe": 2, "pred_unsafe": 1}}
    assert ag["unsafe_recall"] == pytest.approx(1 / 3)
    assert ag["penetration_recall"] == pytest.approx(1 / 2)
    assert ag["safe_recall"] == 1.0
    assert ag["accuracy"] == pytest.approx(2 / 4)
    assert ag["false_safe"] == pytest.approx(2 / 6)
    assert ag["n_undefined"] == 1
    assert SAFE == 0


def test_any_registry_method_with_a_barrier_works(monkeypatch, magician, problem) -> None:
    """The slice uses only get_method / make_controller / make_observation: a method that is
    not in the registry yet (as ocbf-rrt on this branch) works through the same calls."""
    import types

    import cbfinc.methods as methods

    class Controller:
        barrier = SphereBarrier(np.zeros(4), 1.0)

    seen = []

    def observe(q, t):
        seen.append(q.copy())
        return "obs"

    fake = types.SimpleNamespace(build_controller=object(), observation=object(), label="Fake")
    real = methods.get_method
    monkeypatch.setattr(methods, "get_method",
                        lambda name: fake if name == "fake-rrt" else real(name))
    monkeypatch.setattr(methods, "make_controller", lambda name, robot, settings=None:
                        Controller())
    monkeypatch.setattr(methods, "make_observation", lambda name, world, settings=None:
                        types.SimpleNamespace(observe=observe))
    sl = compute_slice(magician, problem.scene, problem.start, (0, 1), resolution=5,
                       methods=("fake-rrt",))
    assert sl.labels == {"fake-rrt": "Fake"} and len(seen) == 25
    assert np.isfinite(sl.h["fake-rrt"]).all()


def test_methods_without_a_barrier_are_skipped_or_refused(magician, problem) -> None:
    sl = compute_slice(magician, problem.scene, problem.start, (1, 2), resolution=3,
                       methods=("rrt", "scbf-rrt"))
    assert list(sl.h) == ["scbf-rrt"] and "rrt" in sl.skipped
    with pytest.raises(NoBarrierError, match="none has a barrier"):
        compute_slice(magician, problem.scene, problem.start, (1, 2), resolution=3,
                      methods=("rrt",))
    with pytest.raises(InvalidInputError, match="method"):
        compute_slice(magician, problem.scene, problem.start, (1, 2), resolution=3,
                      methods=("nope",))


@pytest.mark.parametrize("joints, needle", [
    ((1, 1), "two different"), ((1, 4), "index 0..3"), ((0, 1, 2), "two joints"),
    (("magician_joint2", "elbow"), "magician_joint1"), ((True, 2), "index"),
])
def test_bad_joints_are_refused(magician, joints, needle) -> None:
    with pytest.raises(InvalidInputError, match=needle):
        check_joints(joints, magician)


def test_bad_resolution_and_q0_are_refused(magician, problem) -> None:
    for res in (1, 1002):
        with pytest.raises(InvalidInputError, match="resolution"):
            compute_slice(magician, problem.scene, problem.start, (1, 2), resolution=res)
    with pytest.raises(InvalidInputError, match="limits"):
        compute_slice(magician, problem.scene, [0.0, 2.0, 0.5, 0.0], (1, 2), resolution=3)


# ------------------------------------------------------------------------------ CLI
@pytest.fixture
def _scratch(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("cbfinc: error: ")
    return err[0]


def test_cli_writes_png_npz_and_json(tmp_path, capsys, _scratch) -> None:
    code = main(["bench", "slices", "--robot", "magician", "--problem", "hard:0",
                 "--joints", "1,2", "--methods", "scbf-rrt,rrt", "--resolution", "7",
                 "--out", str(tmp_path / "s"), "--quiet"])
    captured = capsys.readouterr()
    assert code == 0, captured
    assert "skipped rrt" in captured.err
    names = sorted(p.name for p in (tmp_path / "s").iterdir())
    assert names == ["slices_magician.json", "slices_magician.npz", "slices_magician.png"]
    summary = json.loads((tmp_path / "s" / "slices_magician.json").read_text())
    assert summary["joints"] == [1, 2] and summary["resolution"] == [7, 7]
    assert set(summary["methods"]) == {"scbf-rrt"} and "rrt" in summary["skipped"]
    assert sum(sum(v.values()) for v in summary["methods"]["scbf-rrt"]["confusion"].values()) \
        == 49
    with np.load(tmp_path / "s" / "slices_magician.npz") as z:
        assert z["h_scbf-rrt"].shape == z["distance"].shape == (7, 7)
    assert (tmp_path / "s" / "slices_magician.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_scene_file_and_q(tmp_path, capsys, _scratch, problem) -> None:
    from cbfinc.scene import save_scene

    save_scene(problem.scene, tmp_path / "scene.json")
    q = ",".join(repr(float(v)) for v in problem.start)
    code = main(["bench", "slices", "--robot", "magician", "--scene", str(tmp_path / "scene.json"),
                 "--q", q, "--joints", "magician_joint1,magician_joint2", "--resolution", "4",
                 "--out", "o", "--name", "mine", "--quiet"])
    assert code == 0, capsys.readouterr()
    assert (tmp_path / "o" / "mine.png").is_file()


@pytest.mark.parametrize("extra, needle", [
    (["--joints", "1,1"], "two different"),
    (["--joints", "1,9"], "--joints"),
    (["--joints", "1"], "--joints"),
    (["--resolution", "1"], "--resolution"),
    (["--resolution", "100000"], "--resolution"),
    (["--resolution", "x"], "--resolution"),
    (["--problem", "medium:3"], "--problem"),
    (["--problem", "hard:99999"], "out of range"),
    (["--methods", "nope"], "--methods"),
    (["--methods", "rrt"], "none has a barrier"),
    (["--methods", "hcbf-rrt"], "panda"),
    (["--q", "0,0,0"], "--q"),
    (["--q", "0,5,0.5,0"], "limits"),
    (["--scene", "s.json"], "--q"),
    (["--name", "../x"], "--name"),
])
def test_cli_bad_input_is_one_line_and_writes_nothing(extra, needle, tmp_path, capsys,
                                                       _scratch) -> None:
    code = main(["bench", "slices", "--robot", "magician", "--resolution", "3", "--out", "o",
                 "--quiet", *extra])
    assert code == 2
    assert needle in _error_line(capsys)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
