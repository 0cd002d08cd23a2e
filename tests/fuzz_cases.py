"""Seed files and hostile variants of them, for tests/test_fuzz.py.

Every seed file is made here with cbfinc's own writers, so a variant differs from a valid file
by exactly the mutation it names. Every random choice comes from a ``random.Random`` seeded by
the caller. A variant is a :class:`Variant`: a description (the reproduction), the files to lay
down (bytes, or a special kind: FIFO, folder, symlink, sparse giant) and whether a correct reader
*must* refuse it (``must_refuse``) or may also accept it (a bit flip inside a number can give
another valid file).
"""

from __future__ import annotations

import gzip
import io
import json
import random
import re
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MAGICIAN_START = "0,0.3,0.2,0"
MAGICIAN_GOAL = "1.5,0.6,0.4,0"
#: The collect settings of the seed dataset (and of its manifest).
COLLECT = {"n_scenes": 2, "samples_per_scene": 6, "rollouts_per_scene": 1, "rollout_steps": 3,
           "fd_step": 0.01}

# special file kinds a Variant can ask for, beside plain bytes
FIFO, FOLDER, MISSING = "fifo", "folder", "missing"
DEV_ZERO, DEV_NULL = "link:/dev/zero", "link:/dev/null"
SPARSE_GIANT = "sparse:5368709120"  # 5 GiB of holes: over every reader's size cap, no disk used


@dataclass
class Variant:
    """One hostile version of a seed file."""

    what: str
    content: bytes | str  # str: written as UTF-8
    must_refuse: bool = True
    special: str | None = None  # FIFO, FOLDER, MISSING, DEV_ZERO, ...: instead of content


# ---------------------------------------------------------------------------- seed files
def build_seeds(root: Path) -> dict[str, Path]:
    """Write one valid file of every format under ``root``; return them by format name."""
    import torch

    from cbfinc.cbf.checkpoint import save_checkpoint
    from cbfinc.cbf.collect import CollectSettings, collect_dataset
    from cbfinc.cbf.networks import StateCbfNet
    from cbfinc.cbf.train import TrainSettings
    from cbfinc.experiments.grading import GenerationSettings, grade_range
    from cbfinc.infra.executor import ExecutorSettings
    from cbfinc.planning import Trajectory
    from cbfinc.planning.problem import ProblemSet, save_problem_set, shipped_problem_set
    from cbfinc.robots import load_robot
    from cbfinc.scene import Box, Scene, save_scene

    root.mkdir(parents=True, exist_ok=True)
    s = {name: root / file for name, file in (
        ("scene", "scene.json"), ("problems", "problems.npz"), ("dataset", "data.npz"),
        ("checkpoint", "model.pt"), ("cloud_checkpoint", "cloud.pt"),
        ("traj_csv", "traj.csv"), ("traj_json", "traj.json"),
        ("rows", "rows.jsonl"), ("candidates", "candidates.jsonl"))}
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # exercises quat_wxyz
    save_scene(Scene((Box([-0.4, -0.4, 0.1], [0.05, 0.05, 0.1]),
                      Box([-0.5, 0.3, 0.1], [0.04, 0.06, 0.08], rotation=turn))), s["scene"])
    shipped = shipped_problem_set("magician", "easy")
    save_problem_set(ProblemSet(shipped.problems[:3], shipped.meta), s["problems"])
    collect_dataset("magician", CollectSettings(**COLLECT), s["dataset"],
                    executor=ExecutorSettings(workers=1), progress=False)
    s["manifest"] = root / "data.npz.shards" / "manifest.json"
    robot = load_robot("magician")
    torch.manual_seed(0)
    net = StateCbfNet(4, (8, 8), q_lower=robot.lower, q_upper=robot.upper)
    save_checkpoint(s["checkpoint"], net, robot_name="magician", n_dof=4,
                    settings_dict=TrainSettings().to_dict(), train_info={"best_epoch": 1})
    from cbfinc.cbf.inputs import CloudInputs

    inputs = CloudInputs(points_per_link=4, sizes={
        "point_hidden": (4, 4), "link_hidden": (4,), "combine_hidden": (4,),
        "head_hidden": (4,)})
    cloud_net = inputs.network(4, robot.lower, robot.upper, 4)
    save_checkpoint(s["cloud_checkpoint"], cloud_net, robot_name="magician", n_dof=4,
                    settings_dict=TrainSettings().to_dict(), train_info={"best_epoch": 1},
                    inputs=inputs)
    traj = Trajectory(np.linspace(0.0, 1.5, 4),
                      np.linspace([0, 0.3, 0.2, 0], [1.5, 0.6, 0.4, 0], 4))
    traj.to_csv(s["traj_csv"])
    traj.to_json(s["traj_json"])
    with gzip.open(REPO / "data" / "table1_rows.jsonl.gz", "rt") as fh:
        rows = [line for line in fh if '"difficulty": "easy"' in line
                and '"robot": "magician"' in line and '"index": 0,' in line]
    s["rows"].write_text("".join(rows))  # one problem, every method x seed: a full report
    grade_range(GenerationSettings(robot="magician"), [0, 1], 0, s["candidates"],
                executor=ExecutorSettings(workers=1), progress=False)
    _more_seeds(root, s, robot)
    return s


#: Shipped magician models copied as seeds of the policy and actor readers.
SHIPPED_SEEDS = {"policy": "magician_sil.pt", "cloud_policy": "magician_oil.pt",
                 "actor": "magician_srl.pt", "cloud_actor": "magician_orl.pt"}


def _more_seeds(root: Path, s: dict[str, Path], robot: Any) -> None:
    """The seeds of the readers the first fuzz suite missed: a demonstration set, a viewer
    recording, the shipped policy and actor checkpoints."""
    import shutil

    from cbfinc.geometry import CollisionWorld
    from cbfinc.imitation.demos import DemoDataset
    from cbfinc.planning.problem import shipped_problem
    from cbfinc.view.recording import record_still, save_recording

    rng = np.random.default_rng(0)
    n, k = robot.n_dof, 8
    DemoDataset(q=rng.uniform(robot.lower, robot.upper, (k, n)),
                q_goal=rng.uniform(robot.lower, robot.upper, (k, n)), obs=np.full(k, 0.1),
                obs_grad=np.zeros((k, n)), u=np.zeros((k, n)),
                scene_id=np.repeat(np.arange(2, dtype=np.int32), k // 2),
                source=np.zeros(k, np.int8),
                meta={"format": "cbfinc.ildata", "version": 1, "robot": "magician", "n_dof": n,
                      "u_max": robot.u_max.tolist(), "settings": {"seed": 0}}
                ).save(root / "demos.npz")
    s["demos"] = root / "demos.npz"
    p = shipped_problem("magician", "easy", 0)
    rec = record_still(robot, CollisionWorld(robot, p.scene), [p.start, p.goal], title="t")
    save_recording(root / "view.npz", rec)
    s["recording"] = root / "view.npz"
    for name, file in SHIPPED_SEEDS.items():
        s[name] = root / file
        shutil.copyfile(REPO / "src" / "cbfinc" / "models" / file, s[name])


# ---------------------------------------------------------------------------- hostile values
#: Raw JSON texts that no strict reader may take: json.dumps cannot write them.
RAW_REFUSED = {
    "NaN": "NaN", "Infinity": "Infinity", "-Infinity": "-Infinity",
    "1e400 (inf once read)": "1e400", "a 5000-digit integer": "9" * 5000,
    "nesting 100000 deep": "[" * 100000 + "]" * 100000,
}
#: Values of every JSON type, and edge values of each.
TYPED_VALUES: list[tuple[str, Any]] = [
    ("true", True), ("false", False), ("null", None), ("0", 0), ("-1", -1), ("1.5", 1.5),
    ("1.0", 1.0), ("2**64", 2**64), ("-2**63-1", -2**63 - 1), ("1e308", 1e308), ('"x"', "x"),
    ('""', ""), ('"1"', "1"), ("[]", []), ("{}", {}), ("[[]]", [[]]),
]
#: Big values, given to top-level fields only (thousands of variants stay small in memory).
BIG_VALUES: list[tuple[str, Any]] = [("a 1 MB string", "x" * 2**20),
                                     ("100000 zeros", [0] * 100000)]


def _json_class(v: Any) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "int"
    if isinstance(v, float):  # 0.0 is a float field's value, not an integer
        return "float"
    return {str: "str", list: "list", dict: "dict", type(None): "null"}[type(v)]


def _wrong_type(seed_value: Any, value: Any) -> bool:
    """Whether ``value`` cannot stand where the format has ``seed_value``'s type."""
    have, want = _json_class(value), _json_class(seed_value)
    if want == "float":  # an integer is a number too
        return have not in ("float", "int")
    if want == "int" and isinstance(value, float):
        return not value.is_integer()  # 4.0 for 4 is arguable; 1.5 is not
    return have != want


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Paths to every dict entry and to the first and last item of every list."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append((*prefix, k))
            out.extend(_paths(v, (*prefix, k)))
    elif isinstance(obj, list) and obj:
        for i in sorted({0, len(obj) - 1}):
            out.append((*prefix, i))
            out.extend(_paths(obj[i], (*prefix, i)))
    return out


def _get(obj: Any, path: tuple) -> Any:
    for k in path:
        obj = obj[k]
    return obj


def _dumps_with(obj: Any, path: tuple, raw: str | None, value: Any = None, *,
                delete: bool = False, extra_key: bool = False) -> str:
    """``obj`` as JSON with the node at ``path`` replaced by ``value`` (or the raw text
    ``raw``), deleted, or given an extra key."""
    import copy

    doc = copy.deepcopy(obj)
    parent = _get(doc, path[:-1]) if path else None
    marker = "\x00RAW\x00"
    if delete:
        del parent[path[-1]]
    elif extra_key:
        target = _get(doc, path)
        target["unexpected_key"] = 1
    elif path:
        parent[path[-1]] = marker if raw is not None else value
    else:
        doc = marker if raw is not None else value
    text = json.dumps(doc)
    return text.replace(json.dumps(marker), raw) if raw is not None else text


def json_variants(doc: Any, checked: set[str] | None, rng: random.Random, *,
                  optional: frozenset[str] = frozenset()) -> list[Variant]:
    """Field-level variants of a JSON document: every field given every hostile value.

    Args:
        doc: the decoded seed document.
        checked: top-level fields a reader validates (type changes must be refused); None:
            every field is checked (a strict format such as the scene).
        optional: names of fields the format documents as optional (anywhere in the
            document): deleting one need not be refused.
    """
    out = []
    for path in [(), *_paths(doc)]:
        name = "".join(f"[{k!r}]" for k in path) or "the document"
        field_checked = checked is None or (bool(path) and path[0] in checked) or not path
        seed_value = _get(doc, path)
        for label, raw in RAW_REFUSED.items():
            out.append(Variant(f"{name} = {label}", _dumps_with(doc, path, raw)))
        for label, value in TYPED_VALUES + (BIG_VALUES if len(path) <= 1 else []):
            if value == seed_value and type(value) is type(seed_value):
                continue
            refuse = field_checked and _wrong_type(seed_value, value)
            out.append(Variant(f"{name} = {label}", _dumps_with(doc, path, None, value),
                               must_refuse=refuse))
        if path and isinstance(path[-1], str):
            out.append(Variant(f"{name} deleted", _dumps_with(doc, path, None, delete=True),
                               must_refuse=field_checked and path[-1] not in optional))
        if isinstance(seed_value, dict):
            out.append(Variant(f"{name} with an extra key",
                               _dumps_with(doc, path, None, extra_key=True), must_refuse=False))
    if isinstance(doc, dict) and doc:
        key = next(iter(doc))
        text = json.dumps(doc)
        dup = text[:-1] + f", {json.dumps(key)}: {json.dumps(doc[key])}}}"
        out.append(Variant(f"key {key!r} twice", dup))
    rng.shuffle(out)
    return out


# ---------------------------------------------------------------------------- byte mutations
def byte_variants(data: bytes, rng: random.Random, n: int, *, text: bool,
                  empty_ok: bool = False) -> list[Variant]:
    """``n`` random byte-level damages of ``data``; none must be refused but the plain ones
    (empty file, non-UTF-8 text), since a flipped digit can leave a valid file. ``empty_ok``:
    an empty file is a valid (empty) document, as an append-only log is."""
    out = [Variant("empty file", b"", must_refuse=not empty_ok),
           Variant("a NUL byte file", b"\x00"),
           Variant("cut to its first byte", data[:1])]
    if text:
        out.append(Variant("non-UTF-8 byte inserted at 0", b"\xff" + data))
        out.append(Variant("a UTF-8 BOM in front", b"\xef\xbb\xbf" + data, must_refuse=False))
    for _ in range(n):
        op = rng.choice(("truncate", "flip", "insert", "delete", "duplicate", "garbage"))
        at = rng.randrange(len(data))
        if op == "truncate":
            new = data[:at]
        elif op == "flip":
            bit = rng.randrange(8)
            new = data[:at] + bytes([data[at] ^ (1 << bit)]) + data[at + 1:]
            op = f"flip bit {bit} of byte"
        elif op == "insert":
            chunk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
            new = data[:at] + chunk + data[at:]
            op = f"insert {chunk.hex()} at"
        elif op == "delete":
            k = rng.randint(1, 64)
            new = data[:at] + data[at + k:]
            op = f"delete {k} bytes at"
        elif op == "duplicate":
            k = rng.randint(1, 256)
            new = data[:at] + data[at:at + k] * 2 + data[at + k:]
            op = f"duplicate {k} bytes at"
        else:
            k = rng.randint(1, 32)
            new = data[:at] + bytes(rng.randrange(256) for _ in range(k)) + data[at + k:]
            op = f"overwrite {k} random bytes at"
        out.append(Variant(f"{op} {at}", new, must_refuse=False))
    return out


def special_variants(*, missing_ok: bool = False, empty_ok: bool = False) -> list[Variant]:
    """The path is no regular file: a FIFO (would block), a folder, a device, a giant."""
    return [
        Variant("a FIFO", b"", special=FIFO), Variant("a folder", b"", special=FOLDER),
        Variant("a symlink to /dev/zero", b"", special=DEV_ZERO),
        Variant("a symlink to /dev/null", b"", must_refuse=not empty_ok, special=DEV_NULL),
        Variant("a sparse 5 GiB file", b"", special=SPARSE_GIANT),
        Variant("no such file", b"", must_refuse=not missing_ok, special=MISSING),
    ]


# ---------------------------------------------------------------------------- .npz and .pt
def _npz_bytes(arrays: dict[str, Any], members: list[tuple[str, bytes]] | None = None) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    if members:
        with zipfile.ZipFile(buf, "a") as zf, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a duplicate member name is the point
            for name, raw in members:
                zf.writestr(name, raw)
    return buf.getvalue()


def _npy_claiming(shape: tuple[int, ...]) -> bytes:
    """An .npy member whose header declares ``shape`` but that holds 8 bytes of data."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buf.getvalue() + b"\x00" * 8


def npz_variants(path: Path, checked_meta: set[str] | None, rng: random.Random,
                 *, required: set[str], nan_ok: frozenset[str] = frozenset()) -> list[Variant]:
    """Array-level variants of a .npz (each array dropped, retyped, reshaped, given NaN...),
    then field-level variants of its JSON ``meta`` array. ``nan_ok``: arrays in which the
    format allows nan (a recording's h where the method has none)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    out = []

    def vary(what: str, must_refuse: bool = True, members=None, **changes: Any) -> None:
        new = {k: v for k, v in {**arrays, **changes}.items() if v is not None}
        out.append(Variant(what, _npz_bytes(new, members), must_refuse=must_refuse))

    for name, arr in arrays.items():
        if name == "meta":
            continue
        vary(f"array {name!r} dropped", must_refuse=name in required, **{name: None})
        if arr.dtype.kind not in "US":  # a text array as text is the array itself
            vary(f"array {name!r} as text", **{name: arr.astype(str)})
        vary(f"array {name!r} as Python objects (pickle)",
             **{name: np.array(list(arr.reshape(-1)) + [None], dtype=object)})
        vary(f"array {name!r} with one more axis", **{name: arr[..., None]})
        vary(f"array {name!r} emptied", must_refuse=False, **{name: arr[:0]})
        vary(f"array {name!r} one row short", must_refuse=len(arr) > 0 and name in required,
             **{name: arr[:-1]})
        if arr.dtype.kind == "f":
            for bad in (np.nan, np.inf, -np.inf) if arr.size else ():
                new = arr.copy()
                new.reshape(-1)[rng.randrange(new.size)] = bad
                vary(f"array {name!r} with {bad} at one entry",
                     must_refuse=name not in nan_ok or not np.isnan(bad), **{name: new})
            vary(f"array {name!r} as float32", must_refuse=False, **{name: arr.astype(np.float32)})
        if arr.dtype.kind in "iu":
            vary(f"array {name!r} as float", **{name: arr.astype(float) + 0.5})
            vary(f"array {name!r} as uint64 2**64-1",
                 **{name: np.full(arr.shape, 2**64 - 1, dtype=np.uint64)})
        out.append(Variant(f"array {name!r} declaring shape (10**12,)", _npz_bytes(
            {k: v for k, v in arrays.items() if k != name}, [(f"{name}.npy",
                                                               _npy_claiming((10**12,)))])))
    first = next(iter(arrays))
    out.append(Variant(f"array {first!r} stored twice",
                       _npz_bytes(arrays, [(f"{first}.npy", _npy_claiming((1,)))])))
    vary("an extra array", must_refuse=False, extra_array=np.zeros(3))
    if "meta" in arrays:
        meta = json.loads(str(arrays["meta"]))
        vary("meta as an integer array", meta=np.arange(3))
        for v in json_variants(meta, checked_meta, rng):
            vary(f"meta{v.what.removeprefix('the document')}", must_refuse=v.must_refuse,
                 meta=np.array(v.content))
    rng.shuffle(out)
    return out


def checkpoint_variants(path: Path, rng: random.Random,
                        kind_keys: frozenset[str] = frozenset({"hidden"})) -> list[Variant]:
    """Payload-level variants of a checkpoint: meta fields (``kind_keys``: the keys of its
    kind, checked too), tensors dropped or reshaped."""
    import torch

    payload = torch.load(path, weights_only=True)
    out = []

    def save(what: str, obj: Any, must_refuse: bool = True) -> None:
        buf = io.BytesIO()
        torch.save(obj, buf)
        out.append(Variant(what, buf.getvalue(), must_refuse=must_refuse))

    meta = json.loads(payload["meta"])
    checked = {"format", "version", "kind", "robot", "n_dof", "q_lower", "q_upper", *kind_keys}
    for v in json_variants(meta, checked, rng):
        save(f"meta{v.what.removeprefix('the document')}", {**payload, "meta": v.content},
             v.must_refuse)
    save("meta as a dict, not a JSON string", {**payload, "meta": meta})
    save("payload without 'meta'", {"state_dict": payload["state_dict"]})
    save("payload with an extra key", {**payload, "x": 1})
    save("payload is a list", [payload["state_dict"]])
    for name, t in payload["state_dict"].items():
        sd = dict(payload["state_dict"])
        save(f"tensor {name!r} dropped", {**payload, "state_dict": {
            k: v for k, v in sd.items() if k != name}})
        save(f"tensor {name!r} with one more row",
             {**payload, "state_dict": {**sd, name: torch.cat([t, t[:1]]) if t.ndim else t[None]}})
        save(f"tensor {name!r} as an int", {**payload, "state_dict": {**sd, name: 3}})
        save(f"tensor {name!r} full of NaN", {**payload, "state_dict": {
            **sd, name: torch.full_like(t, float("nan"))}}, must_refuse=False)
    rng.shuffle(out)
    return out


# ---------------------------------------------------------------------------- text formats
def csv_variants(data: bytes, rng: random.Random) -> list[Variant]:
    """Cell- and line-level variants of a trajectory CSV."""
    lines = data.decode().splitlines()
    out = [Variant("header only", lines[0] + "\n"),
           Variant("header dropped", "\n".join(lines[1:]) + "\n"),
           Variant("header renamed", "\n".join(["x," + lines[0][2:], *lines[1:]]) + "\n"),
           Variant("a row repeated (time not increasing)",
                   "\n".join([*lines, lines[-1]]) + "\n", must_refuse=False),
           Variant("rows reversed (time decreasing)", "\n".join([lines[0], *lines[:0:-1]]) + "\n"),
           Variant("a row with one more cell", "\n".join([*lines[:2], lines[2] + ",0", *lines[3:]])
                   + "\n"),
           Variant("a row with one cell less", "\n".join(
               [*lines[:2], lines[2].rsplit(",", 1)[0], *lines[3:]]) + "\n"),
           Variant("CRLF line ends", "\r\n".join(lines) + "\r\n", must_refuse=False),
           Variant("a 1 MB line", "\n".join([*lines, "0," * 2**19 + "0"]) + "\n")]
    # float() takes "١" (an Arabic-Indic one): lenient, not wrong
    for cell, refuse in (("nan", True), ("inf", True), ("-inf", True), ("", True), ("x", True),
                         ("1e400", True), ("9" * 5000, True), ("0x10", True), ("١", False),
                         ("True", True), ("1_0", False)):
        row, col = rng.randrange(1, len(lines)), rng.randrange(len(lines[1].split(",")))
        cells = lines[row].split(",")
        cells[col] = cell
        new = [*lines[:row], ",".join(cells), *lines[row + 1:]]
        out.append(Variant(f"row {row} cell {col} = {cell[:20]!r}", "\n".join(new) + "\n",
                           must_refuse=refuse))
    rng.shuffle(out)
    return out


def jsonl_variants(data: bytes, checked: set[str], rng: random.Random, *,
                   header_checked: set[str] | None = None) -> list[Variant]:
    """Line-level and field-level variants of a JSONL log (the first line's fields)."""
    lines = data.decode().splitlines()
    out = [Variant("a torn last line", "\n".join(lines) + "\n" + lines[-1][:10],
                   must_refuse=False),
           Variant("a line that is not JSON", "\n".join([lines[0], "{oops", *lines[1:]]) + "\n"),
           Variant("a line that is a list", "\n".join([lines[0], "[1, 2]", *lines[1:]]) + "\n"),
           Variant("a blank line", "\n".join([lines[0], "", *lines[1:]]) + "\n",
                   must_refuse=False),
           Variant("every line twice", "\n".join(lines + lines) + "\n", must_refuse=False)]
    for which, fields in ((0, header_checked if header_checked is not None else checked),
                          (len(lines) - 1, checked)):
        for v in json_variants(json.loads(lines[which]), fields, rng):
            new = [*lines[:which], v.content, *lines[which + 1:]]
            out.append(Variant(f"line {which + 1}: {v.what}", "\n".join(new) + "\n",
                               must_refuse=v.must_refuse))
    rng.shuffle(out)
    return out


# ---------------------------------------------------------------------------- resealed checkpoints
def _reseal(payload: dict[str, Any], meta: Any, state: dict[str, Any] | None = None) -> bytes:
    """A torch file of ``state`` (default the payload's) and ``meta`` with both checksums
    recomputed: what a reader sees from someone who edits a checkpoint on purpose."""
    import torch

    from cbfinc.cbf.checkpoint import meta_sha256, tensors_sha256

    state = dict(payload["state_dict"]) if state is None else state
    if isinstance(meta, dict):
        meta = dict(meta)
        meta["tensors_sha256"] = tensors_sha256(state)
        meta["meta_sha256"] = meta_sha256(meta)
    buf = io.BytesIO()
    torch.save({"state_dict": state, "meta": json.dumps(meta, allow_nan=True)}, buf)
    return buf.getvalue()


def resealed_checkpoint_variants(path: Path, rng: random.Random, checked: set[str],
                                 optional: frozenset[str] = frozenset()) -> list[Variant]:
    """Meta-field and tensor variants of a checkpoint whose checksums are recomputed, so that
    only the reader's range and type checks stand between them and a planner. ``checked``:
    the top-level meta fields whose type the reader must check."""
    import torch

    payload = torch.load(path, weights_only=True)
    meta = json.loads(payload["meta"])
    out = []
    for v in json_variants(meta, checked, rng, optional=optional):
        try:  # NaN and 1e400 decode (the digest takes them); the digit limit and deep nesting
            doc = json.loads(v.content)  # cannot be resealed: the plain variants cover them
        except (ValueError, RecursionError):
            continue
        if not isinstance(doc, dict):
            continue
        if any(k in v.what for k in ("'tensors_sha256'", "'meta_sha256'")):
            continue  # resealing rewrites them
        # resealed, only a checked field must be refused (a NaN loss in "train" is fine)
        top = re.match(r"\['([^']*)'\]", v.what)
        out.append(Variant(f"resealed: meta{v.what.removeprefix('the document')}",
                           _reseal(payload, doc),
                           must_refuse=v.must_refuse and top is not None
                           and top.group(1) in checked))
    if "inputs" in meta:
        for key, value in (("n_points", 10**9), ("points_per_link", 10**9),
                           ("n_points", 0), ("cloud_seed", -1)):
            doc = json.loads(payload["meta"])
            doc["inputs"][key] = value
            out.append(Variant(f"resealed: meta inputs.{key} = {value}", _reseal(payload, doc)))
    n = meta["n_dof"]
    for key, value in (("q_lower", [float("nan")] * n), ("q_upper", [float("inf")] * n),
                       ("q_lower", [5.0] * n), ("n_dof", 10**9), ("hidden", [10**9])):
        if key in meta:
            out.append(Variant(f"resealed: meta {key} = {str(value)[:30]}",
                               _reseal(payload, {**meta, key: value})))
    sd = dict(payload["state_dict"])
    name, t = next(iter(sd.items()))
    for what, new in (("as int32", t.to(torch.int32)), ("as float64", t.double()),
                      ("full of NaN", torch.full_like(t, float("nan"))),
                      ("with one more row", torch.cat([t, t[:1]]) if t.ndim else t[None]),
                      ("of 10**7 zeros", torch.zeros(10**7))):
        out.append(Variant(f"resealed: tensor {name!r} {what}",
                           _reseal(payload, meta, {**sd, name: new})))
    out.append(Variant("resealed: every tensor as int32", _reseal(
        payload, meta, {k: v.to(torch.int32) for k, v in sd.items()})))
    rng.shuffle(out)
    return out


# ---------------------------------------------------------------------------- library arguments
#: Hostile values of a joint vector (4 joints: the magician), in the worker's JSON encoding
#: (``{"$complex": [re, im]}``, ``{"$object": [...]}``, ``{"$array": [...], "dtype": ...}``).
#: Every one must be refused.
Q_ARGS: list[tuple[str, Any]] = [
    ("nan", [float("nan")] * 4), ("inf", [float("inf"), 0, 0, 0]),
    ("-inf", [0, 0, float("-inf"), 0]),
    ("1e308", [1e308, 0, 0, 0]), ("1e200", [0, 1e200, 0, 0]), ("3 joints", [0, 0, 0]),
    ("5 joints", [0] * 5), ("empty", []), ("a string", "0,0,0,0"), ("None", None),
    ("a dict", {"q": 1}), ("nested", [[0, 0, 0, 0]]),
    ("complex", {"$complex": [[0, 0.3, 0.2, 0], [1, 0, 0, 0]]}),
    ("object array of dicts", {"$object": [{}, 1, 2, 3]}),
    ("text array", {"$array": ["0", "0.3", "0.2", "0"], "dtype": "U"}),
    ("bool array", {"$array": [True, False, True, False], "dtype": "bool"}),
    ("a 10**6-entry list", [0.0] * 10**6),
]
#: Hostile values of a scalar argument (a seed, a time step, a count).
SCALAR_ARGS: list[tuple[str, Any]] = [
    ("nan", float("nan")), ("inf", float("inf")), ("-1", -1), ("0", 0), ("1e-12", 1e-12),
    ("1e-300", 1e-300), ("2**64", 2**64), ("-2**63", -2**63), ("1.5", 1.5), ("true", True),
    ("None", None), ('"1"', "1"), ("[]", []), ("[-1]", [-1]), ("{}", {}),
    ("complex", {"$complex": [1, 1]}),
]


# ---------------------------------------------------------------------------- entry points added
# (robot setup, --srdf, the MBM importer and bench, demo --controller, SafetyFilter, the batch
# checks, scene files v2 with round primitives, the mbm-panda robot)
def _joint(name: str, kind: str, parent: str, child: str, xyz: str, axis: str = "0 0 1") -> str:
    limit = ('<limit lower="-3.14159" upper="3.14159" velocity="2.0" effort="1"/>'
             if kind != "fixed" else "")
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>{limit}</joint>')


def _link(name: str, size: str, xyz: str) -> str:
    return (f'<link name="{name}"><collision><origin xyz="{xyz}"/><geometry><box size="{size}"/>'
            "</geometry></collision></link>")


#: A 3-joint arm (tests/test_robot_setup.py's chain without its post): a URDF seed.
ARM_URDF = f"""<?xml version="1.0"?>
<robot name="arm">
  {_link("base", "0.2 0.2 0.2", "0 0 0.1")}
  {_link("l1", "0.1 0.1 0.1", "0 0 0.1")}
  {_link("l2", "0.05 0.05 0.05", "0 0 0.1")}
  {_link("l3", "0.05 0.05 0.05", "0 0 0.3")}
  <link name="tip"/>
  {_joint("j1", "revolute", "base", "l1", "0 0 0.2")}
  {_joint("j2", "revolute", "l1", "l2", "0 0 0.2", "0 1 0")}
  {_joint("j3", "revolute", "l2", "l3", "0 0 0.2", "0 1 0")}
  {_joint("tip_fix", "fixed", "l3", "tip", "0 0 0.35")}
</robot>
"""
#: The arm's start and goal (collision-free, in its limits).
ARM_START, ARM_GOAL = "0,0,0", "0.5,0.3,-0.3"
MBM_START = "0,-0.785,0,-2.356,0,1.571,0.785"
MBM_GOAL = "0.3,-0.5,0,-2.0,0,1.571,0.785"


def build_entry_seeds(root: Path, s: dict[str, Path]) -> None:
    """Add to ``s`` the seeds of the entry points added after the first two campaigns: a
    scene v2 (a box, a cylinder, a sphere, a capsule), a URDF and the SRDF ``robot setup``
    writes for it, a small MotionBenchMaker file, its imported folder, the rows ``bench mbm``
    writes for it, and the shipped panda state barrier (another robot's checkpoint)."""
    import copy

    from cbfinc.experiments.mbm import shipped_mbm_path
    from cbfinc.experiments.mbm_bench import MbmSettings, run_mbm
    from cbfinc.infra.executor import ExecutorSettings
    from cbfinc.robots.setup import setup_robot
    from cbfinc.scene import Box, Capsule, Cylinder, Scene, Sphere, save_scene

    tilt = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    save_scene(Scene((Box([-0.4, -0.4, 0.1], [0.05, 0.05, 0.1]),),
                     shapes=(Cylinder([0.5, 0.4, 0.3], radius=0.05, length=0.3),
                             Sphere([-0.5, 0.4, 0.3], radius=0.06, velocity=[0.0, 0.0, 0.01]),
                             Capsule([0.4, -0.5, 0.3], radius=0.04, length=0.2,
                                     rotation=tilt))), root / "scene2.json")
    s["scene_v2"] = root / "scene2.json"
    s["urdf"] = root / "arm.urdf"
    s["urdf"].write_text(ARM_URDF)
    setup_robot(s["urdf"], False, out=root / "arm_folder", samples=50, seed=0)
    s["srdf"] = root / "arm.srdf"  # beside the URDF: also what --srdf left out finds
    s["srdf"].write_bytes((root / "arm_folder" / "robot.srdf").read_bytes())
    raw = json.loads(shipped_mbm_path().read_text())
    small = {k: v for k, v in raw.items() if k != "problems"}
    small["problems"] = {f: copy.deepcopy(raw["problems"][f][:1]) for f in ("box", "table_pick")}
    s["mbm"] = root / "mbm.json"
    s["mbm"].write_text(json.dumps(small))
    from cbfinc.cli import main

    assert main(["problems", "import", "mbm", str(s["mbm"]), "--out", str(root / "mbm_set")]) == 0
    s["mbm_index"] = root / "mbm_set" / "problems.json"
    scenes = sorted((root / "mbm_set" / "scenes").iterdir())
    s["mbm_scene"] = scenes[0]
    run_mbm(MbmSettings(methods=("rrtc-line",), time_limit=1.0, per_family=1,
                        families=("box",), postprocess=False), root / "mbm_bench",
            source=root / "mbm_set", progress=False, executor=ExecutorSettings(workers=1))
    s["mbm_rows"] = root / "mbm_bench" / "rows.jsonl"
    s["panda_scbf"] = REPO / "src" / "cbfinc" / "models" / "panda_scbf.pt"


def xml_variants(text: str, rng: random.Random, links: tuple[str, ...], *,
                 links_known: bool = True) -> list[Variant]:
    """Variants of an SRDF: malformed XML, entity bombs, another root, pairs of links that do
    not exist, attributes missing; ``links``: the robot's links; ``links_known``: the reader
    knows them (else a pair of unknown links may be accepted)."""
    head, _, body = text.partition("<robot")
    bomb = ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">'
            + "".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">'
                      for p, c in zip("abcdefgh", "bcdefghi", strict=True))
            + ']><robot name="arm">&i;</robot>')
    pair = '<disable_collisions link1="{}" link2="{}" reason="Never"/>'
    close = text.rindex("</robot>")

    def with_pair(a: str, b: str) -> str:
        return text[:close] + pair.format(a, b) + text[close:]

    out = [Variant("not XML", "this is not XML"), Variant("a tag left open", text[:close]),
           Variant("an entity bomb (10**9 letters)", bomb),
           Variant("an external entity", '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM '
                   '"file:///etc/passwd">]><robot name="arm">&x;</robot>'),
           Variant("root <srdf> instead of <robot>", head + "<srdf" + body.replace(
               "</robot>", "</srdf>")),
           Variant("a pair of a link that does not exist", with_pair(links[0], "nolink"),
                   must_refuse=links_known),
           Variant("a pair of two links that do not exist", with_pair("ghost1", "ghost2"),
                   must_refuse=links_known),
           Variant("a link paired with itself", with_pair(links[0], links[0])),
           Variant("a pair without link2", text[:close] + f'<disable_collisions link1='
                   f'"{links[0]}" reason="Never"/>' + text[close:]),
           Variant("a pair with empty names", with_pair("", "")),
           Variant("no pairs at all", '<?xml version="1.0"?><robot name="arm"/>',
                   must_refuse=False),
           Variant("another robot's name", text.replace('name="arm"', 'name="other"', 1),
                   must_refuse=False),
           Variant("a group element kept", text[:close] + '<group name="g"><chain base_link='
                   f'"{links[0]}" tip_link="{links[-1]}"/></group>' + text[close:],
                   must_refuse=False)]
    rng.shuffle(out)
    return out


def urdf_variants(text: str, rng: random.Random) -> list[Variant]:
    """Variants of a URDF: malformed XML, no links, a joint of a missing link, NaN and huge
    limits and origins, a cycle, two roots, an unknown joint type, a mesh outside."""
    def sub(old: str, new: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)

    lim = 'lower="-3.14159" upper="3.14159"'
    out = [Variant("not XML", "<robot"), Variant("root <srdf>", sub("<robot", "<srdf")
                                                 .replace("</robot>", "</srdf>")),
           Variant("no links", '<?xml version="1.0"?><robot name="arm"/>'),
           Variant("a joint whose child does not exist", sub('child link="l3"',
                                                             'child link="ghost"')),
           Variant("a joint whose parent does not exist", sub('parent link="l2"',
                                                              'parent link="ghost"')),
           Variant("a cycle", sub('parent link="base"', 'parent link="l3"')),
           Variant("a link twice", sub("<link name=\"tip\"/>", '<link name="tip"/><link name='
                                       '"tip"/>')),
           Variant("lower limit NaN", sub(lim, 'lower="nan" upper="3.14159"')),
           Variant("upper limit inf", sub(lim, 'lower="-3.14159" upper="inf"')),
           Variant("lower above upper", sub(lim, 'lower="1" upper="-1"')),
           Variant("velocity limit 0", sub('velocity="2.0"', 'velocity="0"')),
           Variant("velocity limit NaN", sub('velocity="2.0"', 'velocity="nan"')),
           Variant("velocity limit negative", sub('velocity="2.0"', 'velocity="-2"')),
           Variant("an origin of NaN", sub('origin xyz="0 0 0.2"', 'origin xyz="nan 0 0.2"')),
           Variant("an origin of 1e300", sub('origin xyz="0 0 0.2"',
                                             'origin xyz="1e300 0 0.2"')),
           Variant("an axis of zeros", sub('axis xyz="0 0 1"', 'axis xyz="0 0 0"')),
           Variant("a box of negative size", sub('size="0.1 0.1 0.1"', 'size="-0.1 0.1 0.1"')),
           Variant("a box of NaN size", sub('size="0.1 0.1 0.1"', 'size="nan 0.1 0.1"')),
           Variant("an unknown joint type", sub('type="revolute"', 'type="teleport"')),
           Variant("a mesh that does not exist", sub('<box size="0.1 0.1 0.1"/>',
                                                     '<mesh filename="missing.stl"/>'),
                   must_refuse=False),
           Variant("a mesh outside the folder", sub('<box size="0.1 0.1 0.1"/>',
                                                    '<mesh filename="/etc/passwd"/>')),
           Variant("no collision geometry anywhere", re.sub(r"<collision>.*?</collision>", "",
                                                            text), must_refuse=False),
           Variant("an entity bomb", '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaa'
                   'a">' + "".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">'
                                   for p, c in zip("abcdefgh", "bcdefghi", strict=True))
                   + ']><robot name="arm">&i;</robot>')]
    rng.shuffle(out)
    return out
