"""Every reader and writer of cbfinc answers bad files with one clean error line (issue 6).

One fixture per file kind (scene, trajectory CSV/JSON, problem set, dataset, checkpoint) and the
same hostile inputs for each: JSON nested 100,000 deep, integers beyond Python's 4300-digit
limit, ``version: true`` / ``1.0``, a FIFO or ``/dev/zero`` instead of a file, broken ``.npz``
archives, and special files as write targets.
"""

from __future__ import annotations

import io
import json
import os
import stat
import threading
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cbfinc.cbf.dataset import SAFE, CbfDataset
from cbfinc.errors import CbfincError, FileFormatError, InvalidInputError
from cbfinc.planning.problem import Problem, ProblemSet, load_problem_set, save_problem_set
from cbfinc.planning.trajectory import Trajectory
from cbfinc.scene import Box, Scene, load_scene, save_scene

DEEP = "[" * 100_000 + "]" * 100_000
HUGE_INT = "7" * 5000


def _clean(exc: BaseException, path: Path | str) -> str:
    """The message of a clean error: a CbfincError, one line, naming the file."""
    assert isinstance(exc, CbfincError), repr(exc)
    message = str(exc)
    assert "\n" not in message, message
    assert str(path) in message, message
    return message


# ------------------------------------------------------------------------------ fixtures
def _problem_set() -> ProblemSet:
    scene = Scene((Box([0.3, 0.0, 0.5], [0.05, 0.05, 0.1]),), floor=True)
    p = Problem(robot="magician", scene=scene, start=np.zeros(4), goal=np.full(4, 0.1),
                problem_id="magician-easy-0", effort=3, difficulty="easy", seed=1)
    return ProblemSet((p,), {"note": "test"})


def _dataset() -> CbfDataset:
    n = 6
    return CbfDataset(
        q=np.zeros((n, 2)), obs=np.ones((n, 1)), obs_grad=np.zeros((n, 2)),
        label=np.full(n, SAFE), scene_id=np.arange(n) % 2, source=np.zeros(n, int),
        meta={"robot": "magician", "n_dof": 2, "safe_clearance": 0.05, "fd_step": None,
              "seed": 0},
    )


def _rewrite_npz_meta(path: Path, out: Path, edit: Callable[[str], str]) -> Path:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["meta"] = np.array(edit(str(arrays["meta"][()])))
    with open(out, "wb") as fh:
        np.savez(fh, **arrays)
    return out


def _rewrite_checkpoint_meta(path: Path, out: Path, edit: Callable[[str], str]) -> Path:
    import torch

    payload = torch.load(path, weights_only=True)
    payload["meta"] = edit(payload["meta"])
    torch.save(payload, out)
    return out


def _checkpoint(tmp_path: Path) -> Path:
    from cbfinc.cbf.checkpoint import save_checkpoint
    from cbfinc.cbf.networks import StateCbfNet

    return save_checkpoint(tmp_path / "good.pt", StateCbfNet(2, (4,)), robot_name="magician",
                           n_dof=2, settings_dict={}, train_info={})


def _load_checkpoint(path: Path) -> Any:
    from cbfinc.cbf.checkpoint import load_checkpoint

    return load_checkpoint(path)


def _meta_file(kind: str, tmp_path: Path, edit: Callable[[str], str]) -> tuple[Path, Callable]:
    """A file of ``kind`` whose JSON text (or JSON metadata) went through ``edit``."""
    out = tmp_path / f"bad-{kind}"
    if kind == "scene":
        good = tmp_path / "good.json"
        save_scene(_problem_set()[0].scene, good)
        out.write_text(edit(good.read_text()))
        return out, load_scene
    if kind == "trajectory":
        good = tmp_path / "good.json"
        Trajectory([0.0, 1.0], [[0.0], [1.0]]).to_json(good)
        out.write_text(edit(good.read_text()))
        return out, Trajectory.from_json
    if kind == "problems":
        good = save_problem_set(_problem_set(), tmp_path / "good.npz")
        return _rewrite_npz_meta(good, out, edit), load_problem_set
    if kind == "dataset":
        good = _dataset().save(tmp_path / "good.npz")
        return _rewrite_npz_meta(good, out, edit), CbfDataset.load
    assert kind == "checkpoint"
    return _rewrite_checkpoint_meta(_checkpoint(tmp_path), out, edit), _load_checkpoint


KINDS = ["scene", "trajectory", "problems", "dataset", "checkpoint"]


def _add_key(value: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        head, _, _tail = text.rstrip().rpartition("}")
        return f'{head}, "extra": {value}}}'
    return edit


# ------------------------------------------------------------------------------ JSON
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(("value", "match"), [(DEEP, "nested"), (HUGE_INT, "digit")])
def test_deep_json_and_huge_integers_are_refused(kind, value, match, tmp_path):
    path, load = _meta_file(kind, tmp_path, _add_key(value))
    with pytest.raises(FileFormatError, match=match) as err:
        load(path)
    _clean(err.value, path)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("version", ["true", "float"])
def test_version_must_be_the_exact_integer(kind, version, tmp_path):
    def edit(text: str) -> str:
        meta = json.loads(text)
        meta["version"] = True if version == "true" else float(meta["version"])
        return json.dumps(meta)

    path, load = _meta_file(kind, tmp_path, edit)
    with pytest.raises(FileFormatError, match="version") as err:
        load(path)
    _clean(err.value, path)


# ------------------------------------------------------------------------------ special files
def _returns_within(fn: Callable[[], Any], seconds: float) -> BaseException | None:
    """Run ``fn`` in a daemon thread; fail if it blocks; return what it raised."""
    box: list[BaseException | None] = []

    def target() -> None:
        try:
            fn()
            box.append(None)
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert box, f"the reader blocked for more than {seconds} s"
    return box[0]


READERS: dict[str, Callable[[Any], Any]] = {
    "scene": load_scene,
    "trajectory-json": Trajectory.from_json,
    "trajectory-csv": Trajectory.from_csv,
    "problems": load_problem_set,
    "dataset": CbfDataset.load,
    "checkpoint": _load_checkpoint,
}


@pytest.mark.parametrize("reader", sorted(READERS))
def test_fifo_and_dev_zero_are_refused_without_blocking(reader, tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero")):
        exc = _returns_within(lambda p=path: READERS[reader](p), 10.0)
        assert isinstance(exc, FileFormatError), repr(exc)
        assert "regular file" in _clean(exc, path)


# ------------------------------------------------------------------------------ trajectories
@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"t,q1\n0.0,\xff\xfe\n", "UTF-8"),
        (b"t,q1\n0.0," + b"1" * 10_000_000 + b"\n", "characters"),
        (b"t,q1\n0.0," + HUGE_INT.encode() + b"\n", "characters"),
        (b"t,q1\n0.0,\"1\n2\"\n", "line 2"),
    ],
)
def test_trajectory_csv_rejects_hostile_content(content, match, tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes(content)
    with pytest.raises(FileFormatError, match=match) as err:
        Trajectory.from_csv(path)
    _clean(err.value, path)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b'{"format": "cbfinc.trajectory", "version": 1, "times": [0.0], '
         b'"states": [[\xff]]}', "UTF-8"),
        (b'{"format": "cbfinc.trajectory", "version": 1, "times": [0.0], "states": [['
         + HUGE_INT.encode() + b"]]}", "digit"),
        (DEEP.encode(), "nested"),
        (b'{"format": "cbfinc.trajectory", "version": 1, "times": [0.0], "states": [[1e999]]}',
         "out of a float's range"),
    ],
)
def test_trajectory_json_rejects_hostile_content(content, match, tmp_path):
    path = tmp_path / "t.json"
    path.write_bytes(content)
    with pytest.raises(FileFormatError, match=match) as err:
        Trajectory.from_json(path)
    _clean(err.value, path)


def test_trajectory_round_trips_still_exact(tmp_path):
    traj = Trajectory([0.0, 0.1, 1 / 3], [[0.1, -2.0], [0.2, 1e-300], [np.pi, 3.0]])
    traj.to_csv(tmp_path / "t.csv")
    traj.to_json(tmp_path / "t.json")
    assert Trajectory.from_csv(tmp_path / "t.csv").equals(traj)
    assert Trajectory.from_json(tmp_path / "t.json").equals(traj)


# ------------------------------------------------------------------------------ .npz archives
def _plain_npy(tmp_path: Path) -> Path:
    p = tmp_path / "x.npy"
    np.save(p, np.zeros(3))
    return p


def _corrupt_deflate(good: Path, tmp_path: Path) -> Path:
    """``good`` re-packed with deflate, then a stretch of one member's stream zeroed."""
    out = tmp_path / "corrupt.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, src.read(info.filename) + bytes(range(256)) * 40)
    raw = bytearray(out.read_bytes())
    with zipfile.ZipFile(out) as zf:
        info = zf.infolist()[0]
    start = info.header_offset + 30 + len(info.filename) + 20
    raw[start:start + 40] = b"\xff" * 40
    out.write_bytes(bytes(raw))
    return out


def _huge_shape(good: Path, tmp_path: Path) -> Path:
    """``good`` with its first array's header declaring a (10^12, 10^6) shape."""
    out = tmp_path / "huge.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w") as dst:
        for i, info in enumerate(src.infolist()):
            data = src.read(info.filename)
            if i == 0:
                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    buf, {"descr": "<f8", "fortran_order": False, "shape": (10**12, 10**6)})
                data = buf.getvalue() + b"\0" * 64
            dst.writestr(info.filename, data)
    return out


@pytest.mark.parametrize("kind", ["problems", "dataset"])
@pytest.mark.parametrize("damage", ["npy", "deflate", "shape"])
def test_broken_npz_archives_are_refused(kind, damage, tmp_path):
    if kind == "problems":
        good, load = save_problem_set(_problem_set(), tmp_path / "good.npz"), load_problem_set
    else:
        good, load = _dataset().save(tmp_path / "good.npz"), CbfDataset.load
    path = {"npy": lambda: _plain_npy(tmp_path),
            "deflate": lambda: _corrupt_deflate(good, tmp_path),
            "shape": lambda: _huge_shape(good, tmp_path)}[damage]()
    with pytest.raises(FileFormatError) as err:
        load(path)
    _clean(err.value, path)


# ------------------------------------------------------------------------------ writers
def _writers(tmp_path: Path) -> dict[str, Callable[[Path], Any]]:
    from cbfinc.cbf.checkpoint import save_checkpoint
    from cbfinc.cbf.networks import StateCbfNet
    from cbfinc.view.figures import plot_clearance, save_figure

    traj = Trajectory([0.0, 1.0], [[0.0], [1.0]])
    return {
        "scene": lambda p: save_scene(Scene(()), p),
        "trajectory-csv": traj.to_csv,
        "trajectory-json": traj.to_json,
        "problems": lambda p: save_problem_set(_problem_set(), p),
        "dataset": lambda p: _dataset().save(p),
        "checkpoint": lambda p: save_checkpoint(p, StateCbfNet(2, (4,)), robot_name="m",
                                                n_dof=2, settings_dict={}, train_info={}),
        "figure": lambda p: save_figure(plot_clearance(np.arange(2.0), {"a": np.ones(2)}), p),
    }


@pytest.mark.parametrize("writer", ["scene", "trajectory-csv", "trajectory-json", "problems",
                                    "dataset", "checkpoint", "figure"])
def test_writers_refuse_special_targets(writer, tmp_path):
    write = _writers(tmp_path)[writer]
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InvalidInputError, match="a FIFO"):
        write(fifo)
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    folder = tmp_path / "folder"
    folder.mkdir()
    with pytest.raises(InvalidInputError, match="a folder"):
        write(folder)
    assert folder.is_dir()
    regular = tmp_path / "regular"
    write(regular)
    assert regular.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "folder", "regular"]


def test_cli_scene_out_refuses_a_fifo(tmp_path, capsys):
    from cbfinc.cli import main

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    code = main(["problems", "show", "--robot", "magician", "--difficulty", "easy",
                 "--index", "3", "--scene-out", str(fifo)])
    assert code != 0
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    assert "FIFO" in capsys.readouterr().err


def test_writers_never_write_what_readers_refuse():
    # NaN metadata would be written as a bare NaN token, which the strict readers refuse
    with pytest.raises(InvalidInputError, match="meta: must be strict JSON"):
        ProblemSet(_problem_set().problems, {"wall_time_s": float("nan")})
    data = _dataset()
    with pytest.raises(InvalidInputError, match="meta: must be strict JSON"):
        CbfDataset(data.q, data.obs, data.obs_grad, data.label, data.scene_id, data.source,
                   meta={**data.meta, "extra": float("inf")})
