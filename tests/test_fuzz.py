"""Hostile input, every reader and every command: a clean answer, no hang, nothing destroyed.

For each case (a damaged seed file, a special path, or a hostile argument) three things must
hold:

(a) a clean outcome: a library reader returns or raises a :class:`cbfinc.errors.CbfincError`
    with a one-line message, never another exception; a command exits 0 (or 1: not solved),
    or exits 2 with exactly one stderr line starting ``cbfinc: error:``. A case that breaks the
    format for sure (``must_refuse``: NaN in a strict JSON file, a wrong type in a checked
    field, a FIFO...) must be refused, not accepted silently.
(b) no hang: a case runs in a worker process (tests/fuzz_worker.py) that is killed after
    ``CASE_TIMEOUT`` seconds.
(c) nothing outside the named output changed: every file that existed before the case (its
    inputs, the seed files, ``src/cbfinc/models``, ``src/cbfinc/data``) has the same kind, size,
    modification time and content afterwards; FIFOs and symlinks stay what they were; new files
    appear only under the case's named outputs.

The default test runs a seeded sample of a few hundred cases; ``-m slow`` runs over 2000. A
failure lists the failing cases grouped by target and cause, with a reproduction each, and keeps
their files under the test's tmp folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import random
import select
import shutil
import stat
import subprocess
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import fuzz_cases as fc
import pytest

CASE_TIMEOUT = 30.0
WORKER_START_TIMEOUT = 180.0
PACKAGE_DIRS = [fc.REPO / "src" / "cbfinc" / "models", fc.REPO / "src" / "cbfinc" / "data"]


@dataclass
class Case:
    """One hostile input and what its run may do."""

    target: str  # a reader name, or "cli <base>"
    what: str  # the mutation: how to rebuild the input
    files: dict[str, fc.Variant]  # path in the case folder -> what lies there
    call: dict[str, Any]  # the worker's request; "{d}" in strings is the case folder
    outputs: list[str] = field(default_factory=list)  # paths in the case folder it may write
    must_refuse: bool = False
    ok_codes: tuple[int, ...] = (0,)
    always: bool = False  # a special path: in every sample


# ---------------------------------------------------------------------------- the cases
READERS = {  # reader -> (seed, file name, variants(seed path, rng))
    # a box's velocity is optional in the scene format (static by default, docs/formats.md)
    "load_scene": ("scene", "scene.json", lambda p, r: fc.json_variants(
        json.loads(p.read_text()), None, r, optional=frozenset({"velocity"}))
        + fc.byte_variants(p.read_bytes(), r, 60, text=True)
        + fc.special_variants()),
    "load_problem_set": ("problems", "problems.npz", lambda p, r: fc.npz_variants(
        p, {"format", "version", "robot", "difficulty", "n_dof", "floor"}, r,
        required={"problem_id", "start", "goal", "effort", "seed", "box_center", "box_half",
                  "box_quat_wxyz", "box_velocity"})
        + fc.byte_variants(p.read_bytes(), r, 60, text=False) + fc.special_variants()),
    "CbfDataset.load": ("dataset", "data.npz", lambda p, r: fc.npz_variants(
        p, {"format", "version", "robot", "n_dof", "safe_clearance", "fd_step", "seed"}, r,
        required={"q", "obs", "obs_grad", "label", "scene_id", "source"})
        + fc.byte_variants(p.read_bytes(), r, 60, text=False) + fc.special_variants()),
    "load_checkpoint": ("checkpoint", "model.pt", lambda p, r: fc.checkpoint_variants(p, r)
                        + fc.byte_variants(p.read_bytes(), r, 60, text=False)
                        + fc.special_variants()),
    "load_checkpoint (point cloud)": ("cloud_checkpoint", "cloud.pt", lambda p, r:
                                      fc.checkpoint_variants(p, r, frozenset({"n_links",
                                                                              "inputs"}))
                                      + fc.byte_variants(p.read_bytes(), r, 30, text=False)),
    "Trajectory.from_csv": ("traj_csv", "traj.csv", lambda p, r: fc.csv_variants(
        p.read_bytes(), r) + fc.byte_variants(p.read_bytes(), r, 60, text=True)
        + fc.special_variants()),
    "Trajectory.from_json": ("traj_json", "traj.json", lambda p, r: fc.json_variants(
        json.loads(p.read_text()), None, r) + fc.byte_variants(p.read_bytes(), r, 60, text=True)
        + fc.special_variants()),
    "read_rows": ("rows", "rows.jsonl", lambda p, r: fc.jsonl_variants(p.read_bytes(), {
        "format", "version", "robot", "difficulty", "index", "method", "seed", "success",
        "explored_nodes", "planning_time", "online_time", "collision_checks"}, r)
        + fc.byte_variants(p.read_bytes(), r, 60, text=True, empty_ok=True)
        + fc.special_variants(missing_ok=True, empty_ok=True)),
    "read_checkpoint": ("candidates", "candidates.jsonl", lambda p, r: fc.jsonl_variants(
        p.read_bytes(), {"index", "status", "seed", "effort"}, r,
        header_checked={"format", "version", "base_seed"})
        + fc.byte_variants(p.read_bytes(), r, 60, text=True, empty_ok=True)
        + fc.special_variants(missing_ok=True, empty_ok=True)),
    "collect_manifest": ("manifest", "d.npz.shards/manifest.json", lambda p, r: fc.json_variants(
        json.loads(p.read_text()), None, r) + fc.byte_variants(p.read_bytes(), r, 60, text=True)
        + fc.special_variants(missing_ok=True)),
}

MS, MG = fc.MAGICIAN_START, fc.MAGICIAN_GOAL
CLI_BASES = {  # name -> (argv, input files {name: seed}, outputs, exit codes of success)
    "plan": (["plan", "--robot", "magician", "--scene", "{d}/scene.json", "--start", MS,
              "--goal", MG, "--planner", "rrt-line", "--max-nodes", "20", "--seed", "0",
              "--out-dir", "{d}/out"], {"scene.json": "scene"}, ["out"], (0, 1)),
    "plan-problem": (["plan", "--robot", "magician", "--problem", "easy:0", "--planner",
                      "rrt-line", "--max-nodes", "5", "--out-dir", "{d}/out"], {}, ["out"],
                     (0, 1)),
    "plan-scbf": (["plan", "--robot", "magician", "--scene", "{d}/scene.json", "--start", MS,
                   "--goal", MG, "--planner", "scbf-rrt", "--model", "{d}/model.pt",
                   "--max-nodes", "5", "--out-dir", "{d}/out"],
                  {"scene.json": "scene", "model.pt": "checkpoint"}, ["out"], (0, 1)),
    "problems-show": (["problems", "show", "--file", "{d}/problems.npz", "--index", "0",
                       "--scene-out", "{d}/s.json"], {"problems.npz": "problems"}, ["s.json"],
                      (0,)),
    "problems-grade": (["problems", "grade", "--robot", "magician", "--scene", "{d}/scene.json",
                        "--start", MS, "--goal", MG, "--seed", "0"], {"scene.json": "scene"},
                       [], (0, 1)),
    "collect": (["collect", "--robot", "magician", "--out", "{d}/d.npz", "--scenes", "2",
                 "--samples-per-scene", "6", "--rollouts-per-scene", "1", "--rollout-steps",
                 "3", "--fd-step", "0.01", "--action-noise", "0.3", "--seed", "0",
                 "--workers", "1", "--quiet"], {"d.npz.shards/manifest.json": "manifest"},
                ["d.npz", "d.npz.shards"], (0,)),
    "train": (["train", "--robot", "magician", "--data", "{d}/data.npz", "--epochs", "1",
               "--batch-size", "4", "--lr", "0.001", "--seed", "0", "--threads", "1",
               "--quiet", "--out", "{d}/m.pt", "--log-dir", "{d}/logs"],
              {"data.npz": "dataset"}, ["m.pt", "logs"], (0,)),
    "bench-table1": (["bench", "table1", "--report-only", "--out", "{d}/t1"],
                     {"t1/rows.jsonl": "rows"},
                     ["t1/table1.md", "t1/table1.csv", "t1/table1.png"], (0,)),
}

_BIG = "9" * 5000
# (value, must be refused): a value that is a well-formed number may be in or out of range
INT_VALUES = [("", True), (" ", True), ("x", True), ("1.5", True), ("1e3", True),
              ("nan", True), ("٣", True), ("²", True), ("1_0", True), ("0x10", True),
              (" 1", True), ("1\n", True), (_BIG, True), ("-" + _BIG, True), (str(2**64), True),
              (str(2**63), True), ("-1", False), ("0", False), ("+1", False),
              (str(2**31), False), (str(10**18 - 1), False)]
FLOAT_VALUES = [("", True), ("nan", True), ("NaN", True), ("inf", True), ("-inf", True),
                ("Infinity", True), ("1e400", True), ("x", True), ("1,5", True), ("٣", True),
                ("0x1p3", True), (_BIG, True), ("-1", False), ("0", False), ("1e308", False),
                ("-1e308", False), ("5e-324", False), ("1e-400", False)]
Q_VALUES = [("", True), (",", True), ("0,0,0", True), ("0,0,0,0,0", True), ("nan,0,0,0", True),
            ("inf,0,0,0", True), ("1e400,0,0,0", True), ("0,,0,0", True), ("٣,0,0,0", True),
            ("0;0;0;0", True), (_BIG + ",0,0,0", True), (",".join(["0"] * 100000), True),
            ("100,0,0,0", True), ("0x1,0,0,0", True), ("1e-400,0.3,0.2,0", False)]
PROBLEM_VALUES = [(v, True) for v in ("", "easy", "easy:", ":0", "hard:²", "hard:٣",
                                      "hard:" + _BIG, "easy:-1", "easy:1e3", "easy:0 ",
                                      " easy:0", "easy:99999", "medium:0", "easy:0:1", "EASY:0",
                                      "easy:1234567890")]
# a robot or planner name in other letter case may be taken: only a clean outcome is asked
NAME_VALUES = [("", True), ("PANDA", False), ("panda ", False), ("../x", True),
               ("x" * 10000, True), ("ur5", True)]
# special paths laid down in every argument case's folder
SPECIALS = {"fifo": fc.Variant("", b"", special=fc.FIFO),
            "afolder": fc.Variant("", b"", special=fc.FOLDER),
            "null-link": fc.Variant("", b"", special=fc.DEV_NULL),
            "afile": fc.Variant("", b"not a folder")}
PATH_IN_VALUES = [(v, True) for v in ("", " ", "{d}/missing", "{d}/afolder", "{d}/fifo",
                                      "/dev/zero", "{d}/null-link", "{d}/x\x00y")]
PATH_OUT_VALUES = [(v, True) for v in ("", " ", "{d}/fifo", "{d}/null-link", "{d}/afile/sub")]
OPTION_VALUES = {
    **dict.fromkeys(("--max-nodes", "--seed", "--index", "--scenes", "--samples-per-scene",
                     "--rollouts-per-scene", "--rollout-steps", "--workers", "--epochs",
                     "--batch-size", "--threads"), INT_VALUES),
    **dict.fromkeys(("--action-noise", "--fd-step", "--lr"), FLOAT_VALUES),
    **dict.fromkeys(("--start", "--goal"), Q_VALUES), "--problem": PROBLEM_VALUES,
    **dict.fromkeys(("--robot", "--planner"), NAME_VALUES),
    **dict.fromkeys(("--scene", "--model", "--file", "--data"), PATH_IN_VALUES),
    **dict.fromkeys(("--out-dir", "--scene-out", "--log-dir"), PATH_OUT_VALUES),
    # --out names a file for collect/train, a folder for bench: both must refuse these
    "--out": [*PATH_OUT_VALUES, ("{d}/afolder", False)],
}


# ---------------------------------------------------------------------------- the classes added
# (issue 22): the viewer, train-rl, il, bench controller / arena, the policy, actor, demo and
# recording readers, checkpoints whose checksums were recomputed, and library argument types
#: Options a variant never leaves out: without --duration the viewer serves until Ctrl-C.
KEEP = {"--duration"}
_CBF_META = {"format", "version", "kind", "robot", "n_dof", "q_lower", "q_upper"}
_POLICY_META = _CBF_META | {"hidden", "u_max"}
_ACTOR_META = {"format", "version", "robot", "n_dof", "q_lower", "q_upper", "delta_scale"}
NEW_READERS = {  # as READERS
    "DemoDataset.load": ("demos", "demos.npz", lambda p, r: fc.npz_variants(
        p, {"format", "version", "robot", "n_dof", "u_max"}, r,
        required={"q", "q_goal", "obs", "obs_grad", "u", "scene_id", "source"})
        + fc.byte_variants(p.read_bytes(), r, 40, text=False) + fc.special_variants()),
    "load_recording": ("recording", "view.npz", lambda p, r: fc.npz_variants(
        p, {"format", "version", "robot", "title"}, r,
        required={"times", "states", "clearance", "h", "correction", "tree_states",
                  "tree_parent"}, nan_ok=frozenset({"h", "correction"}))
        + fc.byte_variants(p.read_bytes(), r, 40, text=False) + fc.special_variants()),
    "load_checkpoint (resealed)": ("checkpoint", "model.pt", lambda p, r:
                                   fc.resealed_checkpoint_variants(p, r, _CBF_META | {"hidden"})),
    "load_checkpoint (point cloud, resealed)": (
        "cloud_checkpoint", "cloud.pt", lambda p, r: fc.resealed_checkpoint_variants(
            p, r, _CBF_META | {"n_links", "inputs"})),
    "load_policy (resealed)": ("policy", "sil.pt", lambda p, r: fc.resealed_checkpoint_variants(
        p, r, _POLICY_META) + fc.checkpoint_variants(p, r) + fc.special_variants()),
    "load_policy (point cloud, resealed)": (
        "cloud_policy", "oil.pt", lambda p, r: fc.resealed_checkpoint_variants(
            p, r, _POLICY_META | {"n_links", "inputs"})),
    "load_actor (resealed)": ("actor", "srl.pt", lambda p, r: fc.resealed_checkpoint_variants(
        p, r, _ACTOR_META | {"reach", "distance_scale"}) + fc.special_variants()),
    "load_cloud_actor (resealed)": (
        "cloud_actor", "orl.pt", lambda p, r: fc.resealed_checkpoint_variants(
            p, r, _ACTOR_META | {"inputs"})),
}
_VIEW = ["--no-browser", "--duration", "0", "--port", "0"]
NEW_CLI_BASES = {  # as CLI_BASES
    "view-problem": (["view", "--robot", "magician", "--problem", "easy:0", "--planner",
                      "rrt-line", "--seed", "0", "--host", "127.0.0.1", *_VIEW], {}, [], (0,)),
    "view-row": (["view", "--row", "{d}/rows.jsonl:1", *_VIEW], {"rows.jsonl": "rows"}, [],
                 (0,)),
    "il-train": (["il", "train", "--robot", "magician", "--data", "{d}/demos.npz",
                  "--max-epochs", "1", "--patience", "1", "--batch-size", "4", "--lr", "0.001",
                  "--seed", "0", "--threads", "1", "--out", "{d}/il.pt", "--log-dir",
                  "{d}/il", "--quiet"], {"demos.npz": "demos"}, ["il.pt", "il"], (0,)),
    "train-rl": (["train-rl", "--robot", "magician", "--timesteps", "20", "--eval-every", "10",
                  "--eval-episodes", "1", "--max-minutes", "0.2", "--seed", "0", "--out",
                  "{d}/rl.pt", "--log-dir", "{d}/rl", "--quiet"], {}, ["rl.pt", "rl"], (0,)),
    "bench-controller": (["bench", "controller", "--robots", "magician", "--settings",
                          "static", "--methods", "lqr", "--seeds", "0", "--limit", "1",
                          "--horizon", "5", "--goal-tolerance", "0.2", "--margin", "0",
                          "--workers", "1", "--out", "{d}/bc", "--quiet"], {}, ["bc"], (0,)),
    "bench-arena": (["bench", "arena", "--robots", "magician", "--methods", "rrt-line",
                     "--seeds", "0", "--budgets", "0.05", "--limit", "1", "--workers", "1",
                     "--out", "{d}/ar", "--quiet"], {}, ["ar"], (0,)),
}
# work-size options: in-range huge values are legitimate long runs, not hostile input
_WORK_VALUES = [(v, r) for v, r in INT_VALUES if v not in (str(2**31), str(10**18 - 1))]
_SEEDS_VALUES = [(v, True) for v in ("", ",", "٣", "1_0", "-1", "x", "0,٣", _BIG, "0x1",
                                     "1.5", str(2**64))] + [("0,1", False), ("3", False)]
NEW_OPTION_VALUES = {
    **OPTION_VALUES,
    "--port": [*INT_VALUES, ("99999", True), ("65536", True), ("-1", True)],
    "--host": [(v, True) for v in ("", " ", "bogus.invalid", "8.8.8.8", "x" * 300, "a b",
                                   "999.1.1.1")] + [("localhost", False), ("::1", False)],
    "--duration": [(v, r or v == "-1") for v, r in FLOAT_VALUES if v not in ("1e308",)]
    + [("1e308", True), ("-0.5", True)],
    "--row": [(v, True) for v in ("{d}/rows.jsonl:²", "{d}/rows.jsonl:0", "{d}/rows.jsonl",
                                  "{d}/rows.jsonl:" + _BIG, "{d}/rows.jsonl:-1",
                                  "{d}/rows.jsonl:999999", "{d}/fifo:1", "/dev/zero:1",
                                  "{d}/afolder:1", "{d}/null-link:1", ":1", "")],
    **dict.fromkeys(("--timesteps", "--eval-every", "--eval-episodes", "--limit",
                     "--max-epochs", "--patience", "--horizon"), _WORK_VALUES),
    "--seeds": _SEEDS_VALUES,
    **dict.fromkeys(("--max-minutes", "--goal-tolerance", "--margin"), FLOAT_VALUES),
    "--budgets": [(v, True) for v in ("", "nan", "inf", "x", "1e400", "0.05:nan:3",
                                      "0.05:20:" + _BIG)] + [("0.05,0.1", False)],
    **dict.fromkeys(("--robots", "--methods", "--settings"), [
        ("", True), ("ur5", True), ("x" * 10000, True), (",", True), ("magician,magician",
                                                                       False)]),
}

#: Library calls: (call, argument, values, must_refuse(value label)).
_Q_CALLS = ("world.clearance", "world.distance", "world.in_collision")
LIBRARY = [
    *((call, "q", fc.Q_ARGS, lambda label: True) for call in _Q_CALLS),
    ("plan", "start", fc.Q_ARGS, lambda label: True),
    ("plan", "goal", fc.Q_ARGS, lambda label: True),
    ("plan", "seed", fc.SCALAR_ARGS, lambda label: label != "0"),
    ("plan", "max_explored", fc.SCALAR_ARGS,
     lambda label: label not in ("0", "-1", "2**64", "-2**63", "None")),
    ("plan", "time_limit", fc.SCALAR_ARGS,
     lambda label: label not in ("0", "-1", "2**64", "-2**63", "None", "1e-12", "1e-300",
                                 "1.5", "inf")),
    ("plan", "method", [("''", ""), ("'RRT'", "RRT"), ("None", None), ("3", 3),
                        ("a 10000-letter name", "x" * 10000)], lambda label: True),
    ("plan", "validator", [("''", ""), ("None", None), ("3", 3), ("'x'", "x")],
     lambda label: True),
    ("plan", "goal_criterion", [("''", ""), ("None", None), ("3", 3)], lambda label: True),
    ("plan", "robot", [("'ur5'", "ur5"), ("None", None), ("3", 3), ("''", "")],
     lambda label: True),
    ("plan", "scene", [("None", None), ("3", 3), ("'scene.json'", "scene.json"), ("{}", {})],
     lambda label: True),
    ("plan", "artefacts", [("{'x': 1}", {"x": 1}), ("[1]", [1]), ("3", 3), ("'x'", "x")],
     lambda label: True),
    ("plan", "settings", [("3", 3), ("'x'", "x"), ("{}", {})], lambda label: True),
    ("plan", "model_path", [("''", ""), ("a missing file", "{d}/missing.pt"), ("3", 3)],
     lambda label: True),
    ("CollisionWorld", "robot", [("'ur5'", "ur5"), ("'magician'", "magician"), ("None", None),
                                 ("3", 3)], lambda label: True),
    ("CollisionWorld", "scene", [("None", None), ("3", 3), ("'x'", "x"), ("{}", {})],
     lambda label: True),
    ("Trajectory.resample", "dt", fc.SCALAR_ARGS, lambda label: label not in ("1.5", "2**64")),
    ("Trajectory", "times", [("nan", [float("nan"), 1.0]), ("decreasing", [1.0, 0.0]),
                             ("one", [0.0]), ("'x'", "x"), ("None", None),
                             ("inf", [0.0, float("inf")])], lambda label: True),
    ("Trajectory", "states", fc.Q_ARGS, lambda label: True),
    ("Trajectory.to_csv", "path", [(v, v) for v in (
        "/proc/self/status", "/proc/self/new.csv", "", " ", "{d}/fifo", "{d}/null-link",
        "{d}/afolder", "{d}/afile/sub", "{d}/x\x00y", "/dev/zero")], lambda label: True),
]


def library_cases() -> dict[str, list[Case]]:
    """Every hostile value of every library argument, one case each (all run: they are quick)."""
    out: dict[str, list[Case]] = defaultdict(list)
    for call, arg, values, refuse in LIBRARY:
        for label, value in values:
            out[f"library {call}"].append(Case(
                f"library {call}", f"{arg} = {label}", dict(SPECIALS),
                {"kind": "library", "call": call, "args": {arg: value}}, [],
                must_refuse=refuse(label), always=True))
    return dict(out)


def reader_cases(seeds: dict[str, Path], rng: random.Random,
                 readers: dict[str, tuple] | None = None) -> dict[str, list[Case]]:
    """Every variant of every reader's seed file (``readers``, default :data:`READERS`), plus
    a path that is empty or holds NUL."""
    out = {}
    for reader, (seed, name, variants) in (READERS if readers is None else readers).items():
        args = (lambda p: [p, fc.COLLECT]) if reader == "collect_manifest" else (lambda p: [p])
        path = "{d}/d.npz" if reader == "collect_manifest" else "{d}/" + name
        outputs = ["d.npz", "d.npz.shards"] if reader == "collect_manifest" else []
        cases = [Case(reader, v.what, {name: v}, {"kind": "reader", "reader": reader,
                                                  "args": args(path)}, outputs, v.must_refuse,
                      always=v.special is not None)
                 for v in variants(seeds[seed], rng)]
        if reader != "collect_manifest":  # its path is not the manifest's
            cases += [Case(reader, f"path {p!r}", {}, {"kind": "reader", "reader": reader,
                                                       "args": [p]}, [], True, always=True)
                      for p in ("", "bad\x00path")]
        out[reader] = cases
    return out


def cli_cases(seeds: dict[str, Path], files: dict[str, list[Case]], rng: random.Random,
              bases: dict[str, tuple] | None = None, readers: dict[str, tuple] | None = None,
              options: dict[str, list] | None = None) -> dict[str, list[Case]]:
    """For each base command (default :data:`CLI_BASES`): hostile values of each option,
    options dropped, repeated or unknown, and the reader variants (of ``readers``, default
    :data:`READERS`) of its input files; option values from ``options`` (default
    :data:`OPTION_VALUES`)."""
    bases = CLI_BASES if bases is None else bases
    options = OPTION_VALUES if options is None else options
    readers = READERS if readers is None else readers
    seed_reader = {seed: reader for reader, (seed, _, _) in readers.items()}
    out = {}
    for base, (argv, inputs, outputs, ok) in bases.items():
        seed_files = {n: fc.Variant("seed", seeds[s].read_bytes()) for n, s in inputs.items()}
        proto = Case(f"cli {base}", "", {**seed_files, **SPECIALS}, {
            "kind": "cli", "argv": argv, "cwd": "{d}/cwd"}, [*outputs, "cwd/out", "cwd/runs"],
            ok_codes=ok)
        variants = [("the valid command", argv, False, {}, False),
                    ("an unknown option", [*argv, "--bogus"], True, {}, False),
                    ("an option without its value", [*argv, "--seed"], True, {}, False)]
        for i, opt in enumerate(argv):
            if opt.startswith("--") and i + 1 < len(argv) and not argv[i + 1].startswith("--"):
                if opt not in KEEP:  # left out, the viewer would serve until Ctrl-C
                    variants.append((f"{opt} left out", argv[:i] + argv[i + 2:], False, {},
                                     False))
                variants.append((f"{opt} given twice", argv[:i + 2] + argv[i:], False, {}, False))
                variants += [(f"{opt} {value[:40]!r}", [*argv[:i + 1], value, *argv[i + 2:]],
                              refuse, {}, False) for value, refuse in options.get(opt, [])]
        for name, seed in inputs.items():
            reader = seed_reader[seed]
            for c in files[reader]:
                v = c.files.get(readers[reader][1])
                if v is not None:
                    variants.append((f"{name}: {c.what}", argv, c.must_refuse, {name: v},
                                     c.always))
        cases = [dataclasses.replace(proto, what=what, files={**proto.files, **extra},
                                     call={**proto.call, "argv": new_argv}, must_refuse=refuse,
                                     always=always)
                 for what, new_argv, refuse, extra, always in variants]
        rng.shuffle(cases)
        out[base] = cases
    return out


def sample(groups: dict[str, list[Case]], per_group: int, rng: random.Random) -> list[Case]:
    """``per_group`` cases of each group (special paths always among them), in a seeded order."""
    picked = []
    for cases in groups.values():
        first = [c for c in cases if c.always]
        rest = [c for c in cases if not c.always]
        picked += first + rng.sample(rest, max(0, min(len(rest), per_group - len(first))))
    return picked


# ---------------------------------------------------------------------------- the worker
class Worker:
    """tests/fuzz_worker.py in a child process; restarted after a hang or a crash."""

    def __init__(self, log: Path, timeout: float = CASE_TIMEOUT) -> None:
        self.log = log
        self.timeout = timeout
        self.proc: subprocess.Popen | None = None
        self.buf = b""

    def _start(self) -> None:
        env = {**os.environ, "PYTHONPATH": str(fc.REPO / "src"), "MPLBACKEND": "Agg",
               "OMP_NUM_THREADS": "1"}
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen([sys.executable, str(Path(__file__).with_name(
                "fuzz_worker.py"))], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                stderr=log, env=env, cwd=self.log.parent)
        self.buf = b""
        if self._line(WORKER_START_TIMEOUT) is None:
            raise RuntimeError(f"the fuzz worker did not start; see {self.log}")

    def _line(self, timeout: float) -> dict[str, Any] | None:
        end = time.monotonic() + timeout
        fd = self.proc.stdout.fileno()
        while b"\n" not in self.buf:
            left = end - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                return None
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                return None
            self.buf += chunk
        line, _, self.buf = self.buf.partition(b"\n")
        return json.loads(line)

    def run(self, request: dict[str, Any]) -> dict[str, Any]:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        try:
            self.proc.stdin.write((json.dumps(request) + "\n").encode())
            self.proc.stdin.flush()
        except BrokenPipeError:
            pass
        answer = self._line(self.timeout)
        if answer is not None:
            return answer
        try:  # no answer: it died (the pipe closed) or it is still busy
            code = self.proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            self.close()
            return {"status": "hang"}
        return {"status": "crash", "code": code}

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
        if self.proc is not None:
            self.proc.wait()


# ---------------------------------------------------------------------------- one case
def _lay_down(path: Path, v: fc.Variant) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if v.special == fc.MISSING:
        return
    if v.special == fc.FIFO:
        os.mkfifo(path)
    elif v.special == fc.FOLDER:
        path.mkdir()
    elif v.special in (fc.DEV_ZERO, fc.DEV_NULL):
        path.symlink_to(v.special.removeprefix("link:"))
    elif v.special == fc.SPARSE_GIANT:
        with open(path, "wb") as fh:
            fh.truncate(int(v.special.removeprefix("sparse:")))
    else:
        path.write_bytes(v.content.encode() if isinstance(v.content, str) else v.content)


def snapshot(roots: list[Path]) -> dict[str, tuple]:
    """Kind, size, mtime and content hash of every path under ``roots`` (links not followed);
    folders by kind only (adding a file changes a folder's mtime)."""
    out: dict[str, tuple] = {}

    def add(p: Path) -> None:
        st = os.lstat(p)
        if stat.S_ISDIR(st.st_mode):
            out[str(p)] = ("folder",)
        elif stat.S_ISLNK(st.st_mode):
            out[str(p)] = ("symlink", os.readlink(p))
        elif stat.S_ISREG(st.st_mode):
            digest = None
            if st.st_size <= 4 * 2**20:
                digest = hashlib.sha256(p.read_bytes()).hexdigest()
            out[str(p)] = ("file", st.st_size, st.st_mtime_ns, st.st_ino, digest)
        else:
            out[str(p)] = (stat.filemode(st.st_mode)[0], st.st_ino)

    for root in roots:
        if not os.path.lexists(root):
            continue
        add(root)
        for dirpath, dirnames, filenames in os.walk(root):
            for name in dirnames + filenames:
                add(Path(dirpath) / name)
    for dev in ("/dev/null", "/dev/zero"):
        out[dev] = (stat.S_ISCHR(os.stat(dev).st_mode),)
    return out


def changes(before: dict[str, tuple], after: dict[str, tuple], allowed: list[str]) -> list[str]:
    """Paths changed or removed, and new paths outside ``allowed`` (prefixes)."""
    bad = [f"{p} changed or removed" for p, sig in before.items() if after.get(p) != sig]
    bad += [f"{p} appeared" for p in after if p not in before
            and not any(p == a or p.startswith(a + "/") for a in allowed)]
    return bad


def judge(case: Case, res: dict[str, Any]) -> str | None:
    """Why ``res`` is not a clean outcome of ``case`` (None: it is)."""
    status = res["status"]
    if status == "hang":
        return f"hang (no answer in {CASE_TIMEOUT:.0f} s)"
    if status == "crash":
        return f"worker crashed (exit {res['code']})"
    if status == "exception":
        return f"{res['type']}: {res['message']} [{res['where']}]"
    if case.call["kind"] in ("reader", "library"):
        if status == "cbfinc_error":
            msg = res["message"].strip()
            return None if msg and "\n" not in msg else f"{res['type']} message not one line"
        return "accepted silently" if case.must_refuse else None
    code, err = res["code"], res["stderr"].strip().splitlines()
    if code == 2:
        if len(err) == 1 and err[0].startswith("cbfinc: error: "):
            return None
        return f"exit 2 with stderr {err[-3:]!r}"
    if code == 3:
        return err[-1].removesuffix(" (run with --debug for the traceback)") if err else "exit 3"
    if code in case.ok_codes and "Traceback" not in res["stderr"]:
        return f"accepted silently (exit {code})" if case.must_refuse else None
    return f"exit {code} with stderr {err[-3:]!r}"


def _fill(obj: Any, d: Path) -> Any:
    if isinstance(obj, str):
        return obj.replace("{d}", str(d))
    if isinstance(obj, list):
        return [_fill(x, d) for x in obj]
    if isinstance(obj, dict):
        return {k: _fill(v, d) for k, v in obj.items()}
    return obj


def outcome(case: Case, res: dict[str, Any], why: str | None) -> str:
    """The class of a case's outcome, for the campaign's counts."""
    status = res["status"]
    if status in ("hang", "crash"):
        return status
    if status == "exception":
        return "traceback (an exception not cbfinc's)"
    if case.call["kind"] != "cli":
        if status == "cbfinc_error":
            return "clean error" if why is None else "error not on one line"
        return "silent acceptance" if case.must_refuse else "accepted (valid or lenient)"
    code = res["code"]
    if code == 2:
        return "clean error" if why is None else "exit 2 without one cbfinc: line"
    if code == 3:
        return "internal error (exit 3)"
    if code in case.ok_codes and "Traceback" not in res["stderr"]:
        return "silent acceptance" if case.must_refuse else "accepted (valid or lenient)"
    return "traceback or other exit"


def run_all(cases: list[Case], root: Path, tally: Counter | None = None, prefix: str = "case"
            ) -> tuple[list[tuple[Case, str, Path]], float]:
    """Run ``cases``; return the failures (case, why, kept folder) and the wall time.
    ``tally``, if given, counts the outcome classes (:func:`outcome`) and cases that changed
    files they must not."""
    t0 = time.perf_counter()
    worker = Worker(root / "worker.log")
    failures = []
    watched = [*PACKAGE_DIRS, root / "seeds"]
    try:
        for i, case in enumerate(cases):
            d = root / f"{prefix}{i:05d}"
            (d / "cwd").mkdir(parents=True)
            for name, v in case.files.items():
                _lay_down(d / name, v)
            before = snapshot([d, *watched])
            res = worker.run({"id": i, **_fill(case.call, d)})
            why = judge(case, res)
            changed = changes(before, snapshot([d, *watched]),
                              [str(d / o) for o in case.outputs])
            if tally is not None:
                tally[outcome(case, res, why)] += 1
                tally["files changed (data loss or stray files)"] += bool(changed)
            if changed:
                why = (why + "; " if why else "") + "files changed: " + ", ".join(changed[:3])
            if why is None:
                shutil.rmtree(d)
            else:
                failures.append((case, why, d))
    finally:
        worker.close()
    return failures, time.perf_counter() - t0


def report(failures: list[tuple[Case, str, Path]], n: int, seconds: float) -> str:
    """Failures grouped by target and cause, each with one reproduction."""
    groups: dict[tuple[str, str], list[tuple[Case, str, Path]]] = defaultdict(list)
    for case, why, d in failures:
        cause = why.split(":")[0] if not why.startswith("cbfinc: internal") else why[:60]
        groups[(case.target, cause[:80])].append((case, why, d))
    lines = [f"{len(failures)} of {n} fuzz cases failed ({seconds:.0f} s):"]
    for (target, cause), items in sorted(groups.items()):
        case, why, d = items[0]
        call = case.call.get("argv") or case.call.get("args")
        lines.append(f"- {target} / {cause}: {len(items)} case(s); e.g. {case.what!r} -> "
                     f"{why[:200]}; files in {d}; call {json.dumps(call)[:200]}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- the tests
@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> tuple[Path, dict[str, Path]]:
    root = tmp_path_factory.mktemp("fuzz")
    return root, fc.build_seeds(root / "seeds")


def _fuzz(seeds, per_reader: int, per_command: int) -> None:
    root, files = seeds
    rng = random.Random(20240513)
    readers = reader_cases(files, rng)
    cases = sample(readers, per_reader, rng) + sample(cli_cases(files, readers, rng),
                                                      per_command, rng)
    tally: Counter = Counter()
    failures, seconds = run_all(cases, root, tally)
    print(f"{len(cases)} fuzz cases in {seconds:.1f} s: " + json.dumps(dict(tally)))
    assert not failures, report(failures, len(cases), seconds)


def test_fuzz_readers_and_commands(seeds) -> None:
    """A few hundred cases: every reader and command, special paths always included."""
    _fuzz(seeds, per_reader=22, per_command=14)


@pytest.mark.slow
def test_fuzz_readers_and_commands_long(seeds) -> None:
    """Over 2000 cases."""
    _fuzz(seeds, per_reader=170, per_command=70)


def _only_line_1(case: Case) -> Case:
    """``view --row FILE:1`` reads line 1 alone: damage to another line of FILE (which
    ``read_rows`` must refuse) may be accepted."""
    import re

    line = re.search(r"line (\d+):", case.what)
    elsewhere = (line is not None and line.group(1) != "1") or "a line that is" in case.what
    return dataclasses.replace(case, must_refuse=case.must_refuse and not elsewhere)


def _fuzz_new(seeds, per_reader: int, per_command: int) -> None:
    """The classes the first campaign missed; prints the count of each outcome class."""
    root, files = seeds
    rng = random.Random(20261225)
    readers = reader_cases(files, rng, NEW_READERS)
    old_readers = {"read_rows": reader_cases(files, rng)["read_rows"]}  # view --row's input
    commands = cli_cases(files, {**readers, **old_readers}, rng, NEW_CLI_BASES,
                         {**NEW_READERS, "read_rows": READERS["read_rows"]}, NEW_OPTION_VALUES)
    commands["view-row"] = [_only_line_1(c) for c in commands["view-row"]]
    cases = (sample(readers, per_reader, rng) + sample(commands, per_command, rng)
             + [c for group in library_cases().values() for c in group])
    tally: Counter = Counter()
    failures, seconds = run_all(cases, root, tally, prefix="new")
    print(f"{len(cases)} fuzz cases in {seconds:.1f} s: " + json.dumps(dict(tally)))
    assert not failures, report(failures, len(cases), seconds)


def test_fuzz_viewer_training_benches_library_and_resealed_checkpoints(seeds) -> None:
    """The viewer, il, the new readers, resealed checkpoints and every library case; a small
    sample of each (train-rl and the benches take seconds a case: a few of them)."""
    _fuzz_new(seeds, per_reader=12, per_command=5)


@pytest.mark.slow
def test_fuzz_viewer_training_benches_library_and_resealed_checkpoints_long(seeds) -> None:
    """Over 1000 cases of the classes the first campaign missed."""
    _fuzz_new(seeds, per_reader=110, per_command=45)


def test_the_harness_sees_each_kind_of_failure(seeds, tmp_path) -> None:
    """The judge and the snapshot catch what they must: a wrong exception, a silent
    acceptance, a traceback, a destroyed input, a stray file, a hang."""
    base = Case("t", "t", {}, {"kind": "reader"}, must_refuse=True)
    assert judge(base, {"status": "exception", "type": "KeyError", "message": "x",
                        "where": "w"}).startswith("KeyError")
    assert judge(base, {"status": "ok"}) == "accepted silently"
    assert judge(base, {"status": "cbfinc_error", "type": "E", "message": "one\ntwo"})
    assert judge(base, {"status": "cbfinc_error", "type": "E", "message": "one line"}) is None
    cli = Case("t", "t", {}, {"kind": "cli"})
    assert judge(cli, {"status": "exit", "code": 2, "stderr": "usage: x\ncbfinc: error: y"})
    assert judge(cli, {"status": "exit", "code": 3, "stderr": "cbfinc: internal error: E: m"})
    assert judge(cli, {"status": "exit", "code": 0, "stderr": "Traceback (most recent..."})
    assert judge(cli, {"status": "exit", "code": 2, "stderr": "cbfinc: error: y\n"}) is None
    f = tmp_path / "f"
    f.write_text("a")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    before = snapshot([tmp_path])
    f.write_text("b")
    fifo.unlink()
    fifo.write_text("")
    (tmp_path / "new").write_text("")
    bad = changes(before, snapshot([tmp_path]), [])
    assert len(bad) == 3, bad
    worker = Worker(tmp_path / "w.log", timeout=3.0)
    try:
        assert worker.run({"id": 0, "kind": "reader", "reader": "_sleep", "args": [60]}) == {
            "status": "hang"}
        assert worker.run({"id": 1, "kind": "reader", "reader": "_exit", "args": [9]}) == {
            "status": "crash", "code": 9}
        # a fresh worker takes the next case
        assert worker.run({"id": 2, "kind": "reader", "reader": "_sleep", "args": [0]}
                          )["status"] == "ok"
    finally:
        worker.close()
