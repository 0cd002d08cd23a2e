"""The viewer and the replay page draw cylinders, spheres and capsules (their surface meshes),
and move the moving ones; a scene of boxes only gives the page data it gave before."""

from __future__ import annotations

import base64
import math

import numpy as np
import pytest
from test_view import _not_blank, _pixels, browser  # noqa: F401 (the Chromium fixture)

from cbfinc.geometry import CollisionWorld
from cbfinc.planning.problem import shipped_problem
from cbfinc.scene import Box, Capsule, Cylinder, Scene, Sphere
from cbfinc.view.recording import record_still
from cbfinc.view.replay import replay_data, write_replay

S2 = math.sqrt(0.5)


def _scene(moving: bool = False) -> Scene:
    v = [0.0, -0.1, 0.0] if moving else [0.0, 0.0, 0.0]
    return Scene((Box([0.3, 0.3, 0.1], [0.03, 0.03, 0.1]),), True, (
        Cylinder([0.25, -0.1, 0.1], 0.04, 0.2, velocity=v), Sphere([0.0, 0.3, 0.15], 0.06),
        Capsule.from_quat([-0.15, -0.25, 0.1], [S2, S2, 0, 0], radius=0.03, length=0.15)))


def _record(robot, scene):
    pr = shipped_problem("magician", "easy", 0)
    return record_still(robot, CollisionWorld(robot, scene), [pr.start, pr.goal], title="shapes")


def test_replay_data_holds_each_primitive_mesh(magician_robot) -> None:
    scene = _scene()
    data = replay_data(magician_robot, scene, _record(magician_robot, scene))
    assert [s["kind"] for s in data["shapes"]] == ["cylinder", "sphere", "capsule"]
    for s, shape in zip(data["shapes"], scene.shapes, strict=True):
        v = np.frombuffer(base64.b64decode(s["v"]), "<f4").reshape(-1, 3).astype(float)
        f = np.frombuffer(base64.b64decode(s["f"]), "<u2").reshape(-1, 3)
        assert f.max() < len(v) and len(f) > 50
        world = shape.center + v @ shape.rotation.T  # placed as the page places it
        assert np.abs(shape.signed_distance(world)).max() < 1e-6  # float32 vertices
        assert s["center"] == shape.center.tolist() and s["vel"] == shape.velocity.tolist()
    # boxes only: no "shapes" key, the data of before
    boxes = Scene(scene.boxes, True)
    assert "shapes" not in replay_data(magician_robot, boxes, _record(magician_robot, boxes))


def test_viewer_draws_and_moves_the_primitives(magician_robot) -> None:
    pytest.importorskip("viser")
    from cbfinc.view.viewer import PlanViewer

    scene = _scene(moving=True)
    viewer = PlanViewer(magician_robot, scene, _record(magician_robot, scene), port=0,
                        autoplay=False)
    try:
        assert len(viewer._shapes) == 3
        viewer.set_time(1.0)
        np.testing.assert_allclose(viewer._shapes[0].position, [0.25, -0.2, 0.1])
        np.testing.assert_allclose(viewer._shapes[1].position, [0.0, 0.3, 0.15])
        np.testing.assert_allclose(viewer._shapes[2].wxyz, scene.shapes[2].quat_wxyz)
    finally:
        viewer.close()


def test_plot_path_draws_the_primitives(magician_robot) -> None:
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    from cbfinc.view.figures import plot_path

    scene = _scene()
    pr = shipped_problem("magician", "easy", 0)
    fig = plot_path(magician_robot, scene, np.stack([pr.start, pr.goal]))
    ax = fig.axes[0]
    assert len(ax.collections) == len(scene)  # a box, and one surface per primitive
    assert [t.get_text() for t in ax.texts] == ["0", "1", "2", "3"]


def test_replay_page_draws_the_primitives_in_chromium(browser, magician_robot,  # noqa: F811
                                                      tmp_path) -> None:
    """The same still recording with and without the primitives: the page draws each (its
    count is in window.__replay) and the pictures differ where they stand."""
    shots = []
    for name, scene in (("with", _scene(moving=True)), ("without", Scene(_scene().boxes))):
        path = tmp_path / f"{name}.html"
        write_replay(path, magician_robot, scene, _record(magician_robot, scene))
        page = browser.new_page(viewport={"width": 800, "height": 600})
        errors: list[str] = []
        page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
        page.goto(path.as_uri())
        page.wait_for_function("window.__replay && window.__replay.frames > 5", timeout=30_000)
        assert page.evaluate("window.__replay.shapes") == len(scene.shapes)
        page.evaluate("window.__replay.setTime(0)")
        n = page.evaluate("window.__replay.frames")
        page.wait_for_function(f"window.__replay.frames > {n + 2}")
        shots.append(_pixels(page.locator("#cbfinc-canvas").screenshot()))
        assert not errors, errors
        page.close()
    assert all(_not_blank(s) for s in shots)
    assert (np.abs(shots[0] - shots[1]).max(axis=2) > 30).mean() > 0.002


def test_plan_command_with_a_v2_scene_file_writes_it_back_and_draws_it(tmp_path, capsys) -> None:
    import json

    from cbfinc.cli import main
    from cbfinc.robots import load_robot
    from cbfinc.scene import load_scene, save_scene

    robot = load_robot("panda")
    scene = Scene((), True, (Cylinder([0.5, 0.35, 0.4], 0.04, 0.8),
                             Sphere([0.45, -0.35, 0.6], 0.08)))
    save_scene(scene, tmp_path / "shapes.json")
    world = CollisionWorld(robot, scene)
    rng = np.random.default_rng(0)
    free = [q for q in robot.sample_uniform(rng, 300) if world.min_distance(q) > 0.02]
    start, goal = (",".join(f"{x:.6f}" for x in q) for q in free[:2])
    out = tmp_path / "out"
    assert main(["plan", "--robot", "panda", "--scene", str(tmp_path / "shapes.json"),
                 "--start", start, "--goal", goal, "--planner", "rrtc-line", "--out-dir",
                 str(out), "--no-figures"]) == 0, capsys.readouterr().err
    assert load_scene(out / "scene.json") == scene
    assert json.loads((out / "scene.json").read_text())["version"] == 2
    page = (out / "replay.html").read_text()
    assert '"shapes":[{"kind":"cylinder"' in page
