"""The bad inputs of issue 22, each reproduced, each answered the documented way.

A command answers a bad input with exit status 2 and exactly one stderr line starting
``cbfinc: error:`` (docs/formats.md, "Exit codes"); a library call raises one of the project's
own errors (:mod:`cbfinc.errors`) with a one-line message. Nothing may hang: the viewer's
commands run in a thread that must finish within :data:`TIMEOUT`.
"""

from __future__ import annotations

import gzip
import json
import os
import socket
import threading
from pathlib import Path

import numpy as np
import pytest

from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError

ROOT = Path(__file__).resolve().parents[1]
#: Longest a refused command may take [s] (a hang is a failure, not a stuck test run).
TIMEOUT = 60.0
VIEW = ["view", "--robot", "magician", "--problem", "easy:0", "--no-browser", "--duration", "0"]


def _cli(argv: list[str], capsys) -> tuple[int, list[str]]:
    """(exit status, stderr lines) of ``cbfinc ARGV``, run in a thread given :data:`TIMEOUT`."""
    result: list[int] = []
    worker = threading.Thread(target=lambda: result.append(main(argv)), daemon=True)
    worker.start()
    worker.join(TIMEOUT)
    assert result, f"cbfinc {argv} did not finish within {TIMEOUT:g} s"
    return result[0], capsys.readouterr().err.strip().splitlines()


def _refused(argv: list[str], capsys, *, match: str = "") -> str:
    """The one error line of a refused command (exit status 2)."""
    code, err = _cli(argv, capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith("cbfinc: error: "), (code, err)
    assert match in err[0], err[0]
    return err[0]


# ---------------------------------------------------------------------------- the viewer
@pytest.mark.parametrize("option, value", [
    ("--port", "99999"), ("--port", "-1"), ("--port", "٣"), ("--port", "1_0"),
    ("--port", "65536"), ("--seed", "٣"), ("--seed", "1_0"), ("--seed", "-1"),
    ("--host", ""), ("--host", " "), ("--duration", "-1"), ("--duration", "1e300"),
])
def test_view_refuses_a_bad_option_value_before_any_thread(option, value, capsys) -> None:
    before = threading.active_count()
    _refused([*VIEW, option, value], capsys, match=option)
    assert threading.active_count() == before  # no server thread was started (nor left)


@pytest.mark.parametrize("host", ["bogus.invalid", "8.8.8.8", "", "x" * 300, "a\x00b"])
def test_view_address_that_is_not_this_machine_is_refused(host) -> None:
    from cbfinc.view.viewer import check_address

    with pytest.raises(InvalidInputError, match="--host"):
        check_address(host, 0)


def test_view_port_in_use_is_refused_not_moved(capsys) -> None:
    from cbfinc.view.viewer import check_address

    check_address("127.0.0.1", 0)  # a free port of this machine is fine
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(InvalidInputError, match="--port"):
            check_address("127.0.0.1", port)


@pytest.mark.parametrize("host", ["bogus.invalid", "8.8.8.8"])
def test_view_command_with_a_foreign_host_exits_2_without_hanging(host, capsys) -> None:
    _refused([*VIEW, "--host", host, "--port", "0"], capsys, match="--host")


def _first_row() -> dict:
    with gzip.open(ROOT / "data" / "table1_rows.jsonl.gz", "rt") as f:
        return json.loads(f.readline())


def _row_line(change: dict) -> str:
    return json.dumps({**_first_row(), **change})


#: Lines that neither ``view --row`` nor ``bench table1 --report-only`` may take.
BAD_ROW_LINES = {
    "a list": "[1,2]",
    "nested 100000 deep": "[" * 100000 + "]" * 100000,
    "success 'yes'": _row_line({"success": "yes"}),
    "version 2": _row_line({"version": 2}),
    "planning_time NaN": _row_line({"planning_time": 1.0}).replace(
        '"planning_time": 1.0', '"planning_time": NaN'),
    "a robot of no such name": _row_line({"robot": "ur5"}),
}


@pytest.mark.parametrize("what", [*BAD_ROW_LINES, "invalid UTF-8"])
def test_view_row_uses_the_table1_reader(what, tmp_path, capsys) -> None:
    from cbfinc.experiments.table1_rows import read_rows

    rows = tmp_path / "rows.jsonl"
    if what == "invalid UTF-8":
        rows.write_bytes(b'{"format": "cbfinc.table1_row", "x": "\xff\xfe"}\n')
    else:
        rows.write_text(BAD_ROW_LINES[what] + "\n")
    with pytest.raises(FileFormatError):
        read_rows(rows)
    _refused(["view", "--row", f"{rows}:1", "--no-browser", "--duration", "0"], capsys,
             match=f"{rows}: line 1")


@pytest.mark.parametrize("kind", ["fifo", "/dev/zero", "folder", "missing", "gzip bomb"])
def test_view_row_file_that_is_not_a_regular_file_is_refused(kind, tmp_path, capsys) -> None:
    path = tmp_path / ("rows.jsonl.gz" if kind == "gzip bomb" else "rows.jsonl")
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "/dev/zero":
        path.symlink_to("/dev/zero")
    elif kind == "folder":
        path.mkdir()
    elif kind == "gzip bomb":  # 1 MB on disk, over the 1 GiB cap once decompressed
        import zlib

        comp = zlib.compressobj(9, zlib.DEFLATED, 31)
        chunk = b"\n" * 2**24
        path.write_bytes(b"".join(comp.compress(chunk) for _ in range(65)) + comp.flush())
    _refused(["view", "--row", f"{path}:1", "--no-browser", "--duration", "0"], capsys,
             match="rows file")


@pytest.mark.parametrize("spec", ["{f}:²", "{f}:" + "9" * 5000, "{f}:0", "{f}:-1", "{f}",
                                  "{f}:3"])
def test_view_row_line_number_is_checked(spec, tmp_path, capsys) -> None:
    rows = tmp_path / "rows.jsonl"
    rows.write_text(json.dumps(_first_row()) + "\n")
    _refused(["view", "--row", spec.format(f=rows), "--no-browser", "--duration", "0"], capsys,
             match="--row" if spec != "{f}:3" else "no line 3")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A magician easy:0 rrt-line run folder written by ``cbfinc plan``."""
    out = tmp_path_factory.mktemp("run") / "magician"
    assert main(["plan", "--robot", "magician", "--problem", "easy:0", "--planner", "rrt-line",
                 "--out-dir", str(out), "--no-figures", "--no-postprocess"]) == 0
    return out


@pytest.mark.parametrize("summary, match", [
    ([1], "must be a JSON object"), ({"robot": "panda"}, "robot"), ({"robot": 3}, "robot"),
    ({"robot": "ur5"}, "robot")])
def test_view_run_dir_with_a_bad_summary_is_refused(summary, match, run_dir, tmp_path,
                                                    capsys) -> None:
    import shutil

    folder = tmp_path / "run"
    shutil.copytree(run_dir, folder)
    (folder / "summary.json").write_text(json.dumps(summary))
    _refused(["view", str(folder), "--no-browser", "--duration", "0"], capsys, match=match)


def _recording_arrays(run_dir: Path) -> dict[str, np.ndarray]:
    with np.load(run_dir / "view.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("damage", ["inf state", "nan clearance", "extra array",
                                    "short times", "times as text", "parent out of range",
                                    "meta as numbers", "goal with one joint less",
                                    "no title", "inf h"])
def test_load_recording_checks_every_array(damage, run_dir, tmp_path) -> None:
    from cbfinc.view.recording import load_recording

    arrays = _recording_arrays(run_dir)
    load_recording(run_dir / "view.npz")  # the undamaged file reads
    if damage == "inf state":
        arrays["states"][1, 0] = np.inf
    elif damage == "nan clearance":
        arrays["clearance"][0] = np.nan
    elif damage == "extra array":
        arrays["x"] = np.zeros(3)
    elif damage == "short times":
        arrays["times"] = arrays["times"][:-1]
    elif damage == "times as text":
        arrays["times"] = arrays["times"].astype(str)
    elif damage == "parent out of range":
        arrays["tree_states"] = np.zeros((2, 4))
        arrays["tree_parent"] = np.array([-1, 7])
    elif damage == "meta as numbers":
        arrays["meta"] = np.arange(3)
    elif damage == "no title":
        meta = json.loads(str(arrays["meta"]))
        del meta["title"]
        arrays["meta"] = np.array(json.dumps(meta))
    elif damage == "inf h":  # nan is "no value" there; inf is damage
        arrays["h"][0] = np.inf
    else:
        arrays["goal"] = np.zeros(3)
    bad = tmp_path / "view.npz"
    np.savez(bad, **arrays)
    with pytest.raises(FileFormatError) as err:
        load_recording(bad)
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------------------- integers, seeds
@pytest.mark.parametrize("value", ["٣", "1_0", "²", "0,٣", "x", "-1", "9" * 5000, ""])
def test_bench_seeds_are_plain_ascii_integers(value, tmp_path, capsys) -> None:
    _refused(["bench", "table1", "--seeds", value, "--limit", "1", "--out", str(tmp_path / "t")],
             capsys, match="--seeds")
    assert not (tmp_path / "t" / "rows.jsonl").exists()


def test_train_rl_seed_beyond_numpy_range_exits_2(tmp_path, capsys) -> None:
    pytest.importorskip("stable_baselines3")
    _refused(["train-rl", "--robot", "magician", "--seed", "999999999999999999", "--timesteps",
              "10", "--out", str(tmp_path / "rl.pt"), "--log-dir", str(tmp_path / "logs")],
             capsys, match="seed: must be an integer in [0, 4294967295]")
    assert not (tmp_path / "rl.pt").exists()


def test_bench_controller_huge_horizon_exits_2(tmp_path, capsys) -> None:
    _refused(["bench", "controller", "--horizon", "999999999999999999", "--out",
              str(tmp_path / "bc")], capsys, match="horizon: must be an integer in [1, 1000000]")


def test_problems_generate_unknown_robot_has_the_prefix(tmp_path, capsys) -> None:
    _refused(["problems", "generate", "--robot", "ur5", "--out", str(tmp_path / "p")], capsys,
             match="ur5")


@pytest.mark.parametrize("target", ["null-link", "afile", "afile/sub"])
def test_problems_generate_checks_out_before_any_grading(target, tmp_path, monkeypatch,
                                                         capsys) -> None:
    (tmp_path / "null-link").symlink_to("/dev/null")
    (tmp_path / "afile").write_text("x")
    monkeypatch.chdir(tmp_path)
    _refused(["problems", "generate", "--robot", "magician", "--n-easy", "1", "--n-hard", "1",
              "--workers", "1", "--out", str(tmp_path / target)], capsys, match="--out")
    assert not (tmp_path / "runs").exists()  # no candidates file left behind
    assert os.readlink(tmp_path / "null-link") == "/dev/null"


def _demo_arrays(u_max) -> dict[str, np.ndarray]:
    n, k = 4, 3
    meta = {"format": "cbfinc.ildata", "version": 1, "robot": "magician", "n_dof": n,
            "u_max": u_max, "settings": {"seed": 0}}
    return {"q": np.zeros((k, n)), "q_goal": np.zeros((k, n)), "obs": np.full(k, 0.1),
            "obs_grad": np.zeros((k, n)), "u": np.zeros((k, n)),
            "scene_id": np.zeros(k, np.int32), "source": np.zeros(k, np.int8),
            "meta": np.array(json.dumps(meta))}


@pytest.mark.parametrize("u_max", ["abc", None, [1.0, "x", 1.0, 1.0], {"a": 1}, 1.0,
                                   [1.0, "1", 1.0, 1.0], [1.0, False, 1.0, 1.0]])
def test_il_train_demos_with_a_bad_u_max_exit_2(u_max, tmp_path, capsys) -> None:
    from cbfinc.imitation.demos import DemoDataset

    data = tmp_path / "demos.npz"
    np.savez(data, **_demo_arrays(u_max))
    with pytest.raises(FileFormatError, match="u_max"):
        DemoDataset.load(data)
    _refused(["il", "train", "--robot", "magician", "--data", str(data), "--out",
              str(tmp_path / "il.pt"), "--max-epochs", "1", "--quiet"], capsys, match="u_max")
    assert not (tmp_path / "il.pt").exists()


# ---------------------------------------------------------------------------- checkpoints
MODELS = ROOT / "src" / "cbfinc" / "models"
#: planner -> the shipped magician checkpoint it reads.
PLANNER_MODELS = {"scbf-rrt": "magician_scbf.pt", "ocbf-rrt": "magician_ocbf.pt",
                  "sil-rrt": "magician_sil.pt", "oil-rrt": "magician_oil.pt",
                  "srl-rrt": "magician_srl.pt", "orl-rrt": "magician_orl.pt"}


def _resealed(src: Path, out: Path, *, meta_change=None, state_change=None) -> Path:
    """``src`` with its meta and/or tensors edited, both checksums recomputed: a file whose
    digests are right and whose content is hostile."""
    import torch

    from cbfinc.cbf.checkpoint import meta_sha256, tensors_sha256

    payload = torch.load(src, weights_only=True)
    meta, state = json.loads(payload["meta"]), dict(payload["state_dict"])
    if state_change is not None:
        state = state_change(state)
    if meta_change is not None:
        meta_change(meta)
    meta["tensors_sha256"] = tensors_sha256(state)
    meta["meta_sha256"] = meta_sha256(meta)
    torch.save({"state_dict": state, "meta": json.dumps(meta, allow_nan=True)}, out)
    return out


def _load(planner: str, path: Path):
    from cbfinc.robots import load_robot

    robot = load_robot("magician")
    if planner in ("scbf-rrt", "ocbf-rrt"):
        from cbfinc.cbf.checkpoint import load_checkpoint

        return load_checkpoint(path, robot=robot)
    if planner in ("sil-rrt", "oil-rrt"):
        from cbfinc.imitation.checkpoint import load_policy

        return load_policy(path, robot=robot)
    if planner == "srl-rrt":
        from cbfinc.rl.actor import load_actor

        return load_actor(path, robot)
    from cbfinc.rl.cloud_actor import load_cloud_actor

    return load_cloud_actor(path, robot)


def _set(key: str, value):
    def change(meta: dict) -> None:
        meta[key] = value
    return change


def _set_points(meta: dict) -> None:
    meta["inputs"]["n_points"] = 10**9


def _as_int32(state: dict) -> dict:
    return {k: v.to(dtype=__import__("torch").int32) for k, v in state.items()}


DAMAGES = {  # name -> (planners it applies to, meta change, state change)
    "q_lower = [nan]*4": (tuple(PLANNER_MODELS), _set("q_lower", [float("nan")] * 4), None),
    "int32 tensors": (tuple(PLANNER_MODELS), None, _as_int32),
    "n_dof = 10**9": (tuple(PLANNER_MODELS), _set("n_dof", 10**9), None),
    "inputs.n_points = 10**9": (("ocbf-rrt", "oil-rrt", "orl-rrt"), _set_points, None),
    "hidden = [10**9]": (("scbf-rrt", "sil-rrt", "srl-rrt"), _set("hidden", [10**9]), None),
}
CHECKPOINT_CASES = [(p, d) for d, (planners, _, _) in DAMAGES.items() for p in planners]


@pytest.mark.parametrize("planner, damage", CHECKPOINT_CASES)
def test_every_checkpoint_reader_refuses_a_resealed_hostile_file(planner, damage,
                                                                 tmp_path) -> None:
    _, meta_change, state_change = DAMAGES[damage]
    src = MODELS / PLANNER_MODELS[planner]
    _load(planner, src)  # the shipped file reads
    bad = _resealed(src, tmp_path / "m.pt", meta_change=meta_change, state_change=state_change)
    with pytest.raises(FileFormatError) as err:
        _load(planner, bad)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("planner", ["ocbf-rrt", "oil-rrt", "orl-rrt", "srl-rrt"])
def test_plan_with_a_resealed_hostile_model_exits_2(planner, tmp_path, capsys) -> None:
    damage = "q_lower = [nan]*4" if planner == "srl-rrt" else "inputs.n_points = 10**9"
    _, meta_change, _ = DAMAGES[damage]
    bad = _resealed(MODELS / PLANNER_MODELS[planner], tmp_path / "m.pt", meta_change=meta_change)
    _refused(["plan", "--robot", "magician", "--problem", "easy:0", "--planner", planner,
              "--model", str(bad), "--max-nodes", "5", "--out-dir", str(tmp_path / "out")],
             capsys, match=str(bad))


def test_a_raw_pickle_as_model_gives_one_stderr_line(tmp_path) -> None:
    # in a fresh process: pytest records warnings instead of printing them, and torch's
    # warning about the pickle protocol is what once added two lines
    import pickle
    import subprocess
    import sys

    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps({"state_dict": {}, "meta": "{}"}, protocol=4))
    argv = ["plan", "--robot", "magician", "--problem", "easy:0", "--planner", "scbf-rrt",
            "--model", str(raw), "--max-nodes", "5", "--out-dir", str(tmp_path / "out")]
    proc = subprocess.run([sys.executable, "-c", "import sys; from cbfinc.cli import main; "
                           f"sys.exit(main({argv!r}))"], capture_output=True, text=True,
                          timeout=TIMEOUT, env={**os.environ, "PYTHONWARNINGS": "default"})
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1 and err[0].startswith("cbfinc: error: "), err


# ---------------------------------------------------------------------------- library calls
@pytest.fixture(scope="module")
def magician_problem():
    from cbfinc.planning.problem import shipped_problem

    return shipped_problem("magician", "easy", 0)


def _one_line_error(call, error=InvalidInputError) -> str:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning instead of the error is a failure
        with pytest.raises(error) as err:
            call()
    assert str(err.value) and "\n" not in str(err.value), str(err.value)
    return str(err.value)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e308])
@pytest.mark.parametrize("query", ["clearance", "distance", "in_collision"])
def test_world_queries_refuse_non_finite_joint_values(bad, query, magician_robot,
                                                      magician_problem) -> None:
    from cbfinc.geometry import CollisionWorld

    world = CollisionWorld(magician_robot, magician_problem.scene)
    getattr(world, query)(np.zeros(4))  # a fine q answers
    _one_line_error(lambda: getattr(world, query)(np.full(4, bad)))
    q = np.zeros(4)
    q[2] = bad
    _one_line_error(lambda: getattr(world, query)(list(q)))  # the slow path too


@pytest.mark.parametrize("robot, scene", [("ur5", "scene"), ("magician", "scene"),
                                          ("robot", None), ("robot", 3), (None, "scene")])
def test_collision_world_refuses_wrong_argument_types(robot, scene, magician_robot,
                                                      magician_problem) -> None:
    from cbfinc.geometry import CollisionWorld

    r = magician_robot if robot == "robot" else robot
    s = magician_problem.scene if scene == "scene" else scene
    _one_line_error(lambda: CollisionWorld(r, s))


def _start_variants(start: np.ndarray) -> dict:
    return {"complex": start + 1j, "object array of dicts": np.array([{}, 1, 2, 3],
                                                                     dtype=object),
            "nan": np.full(4, np.nan), "text array": start.astype(str),
            "a 100000-entry object array": np.array([{}] * 100000, dtype=object)}


@pytest.mark.parametrize("what", ["complex", "object array of dicts", "nan", "text array",
                                  "a 100000-entry object array"])
def test_plan_refuses_a_bad_start_on_one_line(what, magician_robot, magician_problem) -> None:
    from cbfinc import plan

    p = magician_problem
    start = _start_variants(np.asarray(p.start, float))[what]
    message = _one_line_error(lambda: plan(magician_robot, p.scene, start, p.goal,
                                           method="rrt-line", max_explored=5))
    assert len(message) < 2000


@pytest.mark.parametrize("kwargs", [
    {"seed": -1}, {"seed": 2**64}, {"seed": 1.5}, {"seed": []}, {"seed": [0, -1]},
    {"seed": True}, {"seed": None}, {"scene": None}, {"scene": "scene.json"},
    {"artefacts": {"x": 1}}, {"artefacts": [1]}, {"robot": 3},
    {"method": "scbf-rrt", "artefacts": {}}, {"world of": "panda"},
])
def test_plan_refuses_bad_argument_types(kwargs, magician_robot, magician_problem,
                                         panda_robot) -> None:
    from cbfinc import plan
    from cbfinc.geometry import CollisionWorld

    p = magician_problem
    kw = dict(kwargs)
    scene = kw.pop("scene", p.scene)
    robot = kw.pop("robot", magician_robot)
    if kw.pop("world of", None):
        from cbfinc.planning.problem import shipped_problem

        scene = CollisionWorld(panda_robot, shipped_problem("panda", "easy", 0).scene)
    kw.setdefault("method", "rrt-line")
    _one_line_error(lambda: plan(robot, scene, p.start, p.goal, max_explored=5, **kw))


def test_resample_refuses_a_tiny_step_before_allocating() -> None:
    from cbfinc.planning.trajectory import Trajectory

    traj = Trajectory(np.array([0.0, 1.0]), np.zeros((2, 4)))
    assert len(traj.resample(0.25).times) == 5
    _one_line_error(lambda: traj.resample(1e-12))


@pytest.mark.parametrize("target", ["/proc/self/status", "/proc/self/new.csv"])
def test_trajectory_to_csv_into_an_unwritable_place_is_one_line(target) -> None:
    from cbfinc.planning.trajectory import Trajectory

    traj = Trajectory(np.array([0.0, 1.0]), np.zeros((2, 4)))
    _one_line_error(lambda: traj.to_csv(target))


# ---------------------------------------------------------------------------- scene primitives
_CYLINDER = {"kind": "cylinder", "center": [0.4, 0.0, 0.3], "quat_wxyz": [1.0, 0.0, 0.0, 0.0],
             "radius": 0.05, "length": 0.2, "velocity": [0.0, 0.0, 0.0]}


@pytest.mark.parametrize("change, field", [
    ({"radius": -0.05}, "shapes[0].radius"), ({"radius": 0.0}, "shapes[0].radius"),
    ({"radius": float("nan")}, "shapes[0].radius"), ({"length": float("inf")}, "shapes[0].length"),
    ({"length": -1.0}, "shapes[0].length"), ({"radius": "0.1"}, "shapes[0].radius"),
    ({"radius": True}, "shapes[0].radius"), ({"radius": 1e3}, "shapes[0].radius"),
    ({"kind": "torus"}, "shapes[0].kind"), ({"kind": 3}, "shapes[0].kind"),
    ({"kind": None}, "shapes[0].kind"), ({"center": [0.0, float("nan"), 0.0]}, "center[1]"),
    ({"quat_wxyz": [0.0, 0.0, 0.0, 0.0]}, "quat_wxyz"), ({"colour": "red"}, "unknown key"),
    ({"half_extents": [0.1, 0.1, 0.1]}, "unknown key"),
])
def test_scene_file_with_a_bad_primitive_is_refused(change, field, tmp_path) -> None:
    from cbfinc.scene import load_scene

    shape = {**_CYLINDER, **change}
    data = {"format": "cbfinc.scene", "version": 2, "floor": True, "boxes": [],
            "shapes": [shape]}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))  # NaN and Infinity tokens: the reader names the field
    message = _one_line_error(lambda: load_scene(path), FileFormatError)
    assert field in message, message


@pytest.mark.parametrize("data, field", [
    ({"version": 1, "shapes": [_CYLINDER]}, "unknown key 'shapes'"),   # v1 has no primitives
    ({"version": 2}, "shapes: missing required field"),
    ({"version": 2, "shapes": {"kind": "sphere"}}, "shapes: must be an array"),
    ({"version": 2, "shapes": [{"center": [0, 0, 0]}]}, "shapes[0].kind"),
    ({"version": 2, "shapes": [{"kind": "sphere", "center": [0, 0, 0],
                                "quat_wxyz": [1, 0, 0, 0]}]}, "shapes[0].radius"),
    ({"version": 3, "shapes": []}, "unsupported version 3"),
])
def test_scene_file_shapes_field_is_checked(data, field, tmp_path) -> None:
    from cbfinc.scene import load_scene

    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"format": "cbfinc.scene", "floor": True, "boxes": [], **data}))
    message = _one_line_error(lambda: load_scene(path), FileFormatError)
    assert field in message, message


@pytest.mark.parametrize("build", [
    lambda p: p.Sphere([0, 0, 0], -1.0), lambda p: p.Sphere([0, 0, 0], float("nan")),
    lambda p: p.Cylinder([0, 0, 0], 0.1, 0.0), lambda p: p.Capsule([0, 0, 0], "a", 0.1),
    lambda p: p.Cylinder([0, 0, float("inf")], 0.1, 0.1),
    lambda p: p.Sphere([0, 0, 0], 0.1, velocity=[1e9, 0, 0]),
    lambda p: p.Capsule.from_quat([0, 0, 0], [1, 0, 0, 0], radius=0.1),
    lambda p: p.Sphere.from_quat([0, 0, 0], [2, 0, 0, 0], radius=0.1),
])
def test_scene_primitive_constructors_refuse_bad_values(build) -> None:
    from cbfinc.scene import primitives

    _one_line_error(lambda: build(primitives))


def test_scene_refuses_a_box_among_its_shapes() -> None:
    from cbfinc.scene import Box, Scene, Sphere

    box = Box([0.0, 0.0, 0.0], [0.1, 0.1, 0.1])
    _one_line_error(lambda: Scene((), True, (box,)))
    _one_line_error(lambda: Scene((), True, Sphere([0, 0, 0], 0.1)))


def test_plan_with_a_scene_file_of_a_negative_radius_exits_2(tmp_path, capsys) -> None:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"format": "cbfinc.scene", "version": 2, "floor": True,
                                "boxes": [], "shapes": [{**_CYLINDER, "radius": -0.1}]}))
    _refused(["plan", "--robot", "magician", "--scene", str(path), "--start", "0,0,0,0",
              "--goal", "0.1,0.1,0.1,0", "--planner", "rrt-line"], capsys,
             match="shapes[0].radius")
