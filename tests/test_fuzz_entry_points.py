"""Hostile input to the entry points added after the first two fuzz campaigns, and one campaign
over every entry point (the slow suite).

The new classes: ``cbfinc robot setup`` (its URDF, its ``--srdf``, its options), ``--srdf`` of
the planning commands (the planners' SRDF reader), ``cbfinc problems import mbm`` (the
MotionBenchMaker file), ``cbfinc bench mbm`` (its problem folder, its rows, ``--report-only``),
``cbfinc demo --controller``, the library's :class:`cbfinc.SafetyFilter` (its constructor, its
settings, ``filter(q, u_nominal, observation, t)`` with wrong shapes, dtypes, non-finite values,
another robot's world, a cloud in another frame; checkpoints with recomputed checksums, another
robot's checkpoint), the batch checks (``CollisionWorld.check_states`` and
``min_distance_batch``), scene files v2 with cylinders, spheres and capsules and the primitives'
constructors, and the ``mbm-panda`` robot. The judge, the worker and the snapshot are
tests/test_fuzz.py's: a clean outcome, no hang, nothing outside the named outputs changed.

``test_fuzz_every_entry_point_long`` (``-m slow``) samples every class of the three campaigns
(over 2000 cases) and prints the count of each outcome class.
"""

from __future__ import annotations

import dataclasses
import json
import random
from collections import Counter
from pathlib import Path

import fuzz_cases as fc
import pytest
import test_fuzz as tf
from test_fuzz import Case

#: SafetyFilter's checkpoint: the state barrier's checked meta fields.
_CBF_META = {"format", "version", "kind", "robot", "n_dof", "q_lower", "q_upper", "hidden"}
#: Fields ``bench mbm``'s row reader checks (the first row's and the last's).
_MBM_ROW_CHECKED = {"format", "version", "robot", "problem_id", "family", "index", "method",
                    "seed", "success", "time_limit", "time_to_solution", "wall_time",
                    "path_length", "dense_valid", "postprocess", "explored_nodes",
                    "collision_checks", "stop_reason", "validator"}


def _bytes_of(p: Path) -> bytes:
    return p.read_bytes()


# ---------------------------------------------------------------------------- readers
#: MBM fields the importer does not read: an obstacle's name and its Euler angles (the
#: quaternion is read), a problem's copy of its family's name (the family key is read), the
#: file's robot (the joint names are checked instead).
_MBM_UNREAD = ("['name']", "['orientation_euler_xyz']", "['problem']", "['robot']")


def _unread(variants: list[fc.Variant], fields: tuple[str, ...], *, prefix: bool = False
            ) -> list[fc.Variant]:
    """``variants`` with those of ``fields`` (anywhere; ``prefix``: the mutation's path
    starts with one) not required to be refused, but for the values the strict JSON decoder
    refuses anywhere."""
    def unread(what: str) -> bool:
        return what.startswith(fields) if prefix else any(f in what for f in fields)

    return [dataclasses.replace(v, must_refuse=v.must_refuse and not unread(v.what) or
                                v.what.split(" = ")[-1].startswith(
                                    ("NaN", "Inf", "-Inf", "1e400", "a 5000", "nesting")))
            for v in variants]


def _mbm_read_fields_only(variants: list[fc.Variant]) -> list[fc.Variant]:
    """MBM variants, those of a field the importer does not read not required to be
    refused."""
    return _unread(variants, _MBM_UNREAD)


def entry_reader_cases(seeds: dict[str, Path], rng: random.Random) -> dict[str, list[Case]]:
    """Every variant of the new readers' seed files, plus an empty path and one with a NUL."""
    def group(reader: str, name: str, variants: list[fc.Variant], *, args: list | None = None,
              beside: dict[str, fc.Variant] | None = None) -> list[Case]:
        call = {"kind": "reader", "reader": reader, "args": args or ["{d}/" + name]}
        cases = [Case(reader, v.what, {**(beside or {}), name: v}, call, [], v.must_refuse,
                      always=v.special is not None) for v in variants]
        for p in ("", "bad\x00path"):
            bad_args = [p if a == "{d}/" + name else a for a in call["args"]]
            cases.append(Case(reader, f"path {p!r}", dict(beside or {}),
                              {**call, "args": bad_args}, [], True, always=True))
        return cases

    s = seeds
    scene2 = json.loads(s["scene_v2"].read_text())
    srdf = s["srdf"].read_text()
    links = ("base", "l1", "l2", "l3", "tip")
    urdf_seed = {"arm.urdf": fc.Variant("seed", _bytes_of(s["urdf"]))}
    panda = fc.Variant("the panda's shipped state barrier (another robot)",
                       _bytes_of(s["panda_scbf"]))
    scene_files = {f"mbm_set/scenes/{p.name}": fc.Variant("seed", _bytes_of(p))
                   for p in s["mbm_index"].parent.joinpath("scenes").iterdir()}
    out = {
        "load_scene (v2)": group("load_scene (v2)", "scene2.json", fc.json_variants(
            scene2, None, rng, optional=frozenset({"velocity"}))
            + fc.byte_variants(_bytes_of(s["scene_v2"]), rng, 40, text=True)
            + fc.special_variants()),
        "read_srdf": group("read_srdf", "arm.srdf", fc.xml_variants(
            srdf, rng, links, links_known=False)
                           + fc.byte_variants(srdf.encode(), rng, 30, text=True)
                           + fc.special_variants()),
        "Robot.from_urdf (srdf)": group(
            "Robot.from_urdf (srdf)", "arm.srdf", fc.xml_variants(srdf, rng, links)
            + fc.byte_variants(srdf.encode(), rng, 30, text=True) + fc.special_variants(),
            args=["{d}/arm.urdf", "{d}/arm.srdf"], beside=urdf_seed),
        "Robot.from_urdf": group("Robot.from_urdf", "arm.urdf", fc.urdf_variants(
            s["urdf"].read_text(), rng) + fc.byte_variants(_bytes_of(s["urdf"]), rng, 30,
                                                           text=True) + fc.special_variants()),
        "read_mbm": group("read_mbm", "mbm.json", _mbm_read_fields_only(fc.json_variants(
            json.loads(s["mbm"].read_text()), None, rng))
            + fc.byte_variants(_bytes_of(s["mbm"]), rng, 40, text=True)
            + fc.special_variants()),
        "load_scene_problems": group(
            # its source is the importer's free-form provenance (file, hash, licence)
            "load_scene_problems", "mbm_set/problems.json", _unread(fc.json_variants(
                json.loads(s["mbm_index"].read_text()), None, rng), ("['source'][",),
                prefix=True)
            + fc.byte_variants(_bytes_of(s["mbm_index"]), rng, 30, text=True)
            + fc.special_variants(), beside=scene_files),
        # a resumable log: a piece after the last newline is a write cut short (a crash can
        # leave NUL bytes there), so a lone NUL byte or first byte is an empty log
        "MBM_ROWS.read": group("MBM_ROWS.read", "rows.jsonl", fc.jsonl_variants(
            _bytes_of(s["mbm_rows"]), _MBM_ROW_CHECKED, rng) + [dataclasses.replace(
                v, must_refuse=v.must_refuse and v.what not in (
                    "a NUL byte file", "cut to its first byte")) for v in fc.byte_variants(
                _bytes_of(s["mbm_rows"]), rng, 30, text=True, empty_ok=True)]
            + fc.special_variants(missing_ok=True, empty_ok=True)),
        "SafetyFilter (resealed)": group(
            "SafetyFilter (resealed)", "model.pt", fc.resealed_checkpoint_variants(
                s["checkpoint"], rng, _CBF_META) + fc.special_variants() + [panda]),
    }
    return out


# ---------------------------------------------------------------------------- commands
def _q_values(n: int) -> list[tuple[str, bool]]:
    """Hostile joint vectors of an n-joint robot (as tests/test_fuzz.py's Q_VALUES)."""
    z = ["0"] * n

    def with_(first: str) -> str:
        return ",".join([first, *z[1:]])

    return [("", True), (",", True), (",".join(z[:-1]), True), (",".join(z + ["0"]), True),
            (with_("nan"), True), (with_("inf"), True), (with_("1e400"), True),
            (with_("٣"), True), (";".join(z), True), (with_(tf._BIG), True),
            (",".join(["0"] * 100000), True), (with_("100"), True), (with_("0x1"), True),
            (with_(""), True)]


_TIME_VALUES = [(v, r) for v, r in tf.FLOAT_VALUES if v not in ("1e308",)]
_NAMES = [("", True), ("x" * 10000, True), (",", True), ("nosuch", True)]
SRDF_OPTION = [*tf.PATH_IN_VALUES, ("{d}/notes.txt", True)]
ENTRY_OPTION_VALUES = {
    **tf.NEW_OPTION_VALUES,
    "--srdf": SRDF_OPTION,
    "--samples": tf._WORK_VALUES, "--per-family": tf._WORK_VALUES,
    "--tool": [("", True), ("nolink", True), ("x" * 10000, True), ("l2", False)],
    "--mounts": [("", True), (",", True), ("nolink", True), ("l2,nolink", True),
                 ("l2,l2", False), ("base", False)],
    "--problems": tf.PATH_IN_VALUES, "--families": _NAMES, "--methods": _NAMES,
    "--time-limit": _TIME_VALUES,
    "--validator": [("", True), ("x", True), ("CERTIFIED", False), ("certified", False)],
    "--out-dir": [*tf.PATH_OUT_VALUES, ("{d}/afolder", False)],
}
_NO_DRAW = ["--no-figures", "--no-replay"]
# as tests/test_fuzz.py's CLI_BASES; "afolder" (an empty folder) is an output where --out-dir
# may name it
ENTRY_CLI_BASES = {
    "robot-setup": (["robot", "setup", "{d}/arm.urdf", "--srdf", "{d}/arm.srdf", "--out",
                     "{d}/robot", "--samples", "50", "--seed", "0", "--tool", "tip",
                     "--mounts", "l2,l3", "--quiet"],
                    {"arm.urdf": "urdf", "arm.srdf": "srdf"}, ["robot", "cwd/arm"], (0,)),
    "plan-urdf-srdf": (["plan", "--robot", "{d}/arm.urdf", "--srdf", "{d}/arm.srdf", "--scene",
                        "{d}/scene2.json", "--start", fc.ARM_START, "--goal", fc.ARM_GOAL,
                        "--planner", "rrt-line", "--max-nodes", "20", "--seed", "0",
                        *_NO_DRAW, "--out-dir", "{d}/out"],
                       {"arm.urdf": "urdf", "arm.srdf": "srdf", "scene2.json": "scene_v2"},
                       ["out", "afolder"], (0, 1)),
    "plan-mbm-panda": (["plan", "--robot", "mbm-panda", "--scene", "{d}/scene2.json", "--start",
                        fc.MBM_START, "--goal", fc.MBM_GOAL, "--planner", "rrt-line",
                        "--max-nodes", "20", "--seed", "0", *_NO_DRAW, "--out-dir", "{d}/out"],
                       {"scene2.json": "scene_v2"}, ["out", "afolder"], (0, 1)),
    "problems-import-mbm": (["problems", "import", "mbm", "{d}/mbm.json", "--out", "{d}/imp",
                             "--robot", "mbm-panda", "--check"], {"mbm.json": "mbm"}, ["imp"],
                            (0,)),
    "bench-mbm": (["bench", "mbm", "--problems", "{d}/mbm_set", "--methods", "rrtc-line",
                   "--families", "box", "--per-family", "1", "--seeds", "0", "--time-limit",
                   "0.2", "--validator", "discrete", "--no-post", "--workers", "1", "--out",
                   "{d}/mb", "--quiet"], {"mbm_set/problems.json": "mbm_index"}, ["mb"], (0,)),
    "bench-mbm-report": (["bench", "mbm", "--report-only", "--out", "{d}/mb"],
                         {"mb/rows.jsonl": "mbm_rows"}, ["mb/mbm.md", "mb/mbm.csv"], (0,)),
    "demo-controller": (["demo", "--controller", "--robot", "magician", "--out-dir", "{d}/dc"],
                        {}, ["dc", "afolder"], (0,)),
}
#: Readers of each base's input files (seed name -> reader), beyond tests/test_fuzz.py's.
ENTRY_SEED_READERS = {
    "urdf": ("Robot.from_urdf", "arm.urdf"), "srdf": ("read_srdf", "arm.srdf"),
    "scene_v2": ("load_scene (v2)", "scene2.json"), "mbm": ("read_mbm", "mbm.json"),
    "mbm_index": ("load_scene_problems", "mbm_set/problems.json"),
    "mbm_rows": ("MBM_ROWS.read", "rows.jsonl"),
}


def entry_cli_cases(seeds: dict[str, Path], files: dict[str, list[Case]], rng: random.Random
                    ) -> dict[str, list[Case]]:
    """tests/test_fuzz.py's command variants of :data:`ENTRY_CLI_BASES` (options hostile, left
    out, repeated; the input files' reader variants), and for each base the cases this module
    adds: the positional file hostile, options that the command must not ignore."""
    readers = {reader: (seed, name, None) for seed, (reader, name) in ENTRY_SEED_READERS.items()}
    dofs = {"plan-urdf-srdf": 3, "plan-mbm-panda": 7}  # the others' joint vectors: magician's
    out = {}
    for base, spec in ENTRY_CLI_BASES.items():
        options = ENTRY_OPTION_VALUES
        if base in dofs:
            options = {**options, **dict.fromkeys(("--start", "--goal"), _q_values(dofs[base]))}
        out.update(tf.cli_cases(seeds, files, rng, {base: spec}, readers, options))
    # the scene files the imported folder's index names lie beside it in every bench-mbm case
    scenes = {f"mbm_set/scenes/{p.name}": fc.Variant("seed", p.read_bytes())
              for p in seeds["mbm_index"].parent.joinpath("scenes").iterdir()}
    out["bench-mbm"] = [dataclasses.replace(c, files={**scenes, **c.files})
                        for c in out["bench-mbm"]]
    notes = fc.Variant("", b"not an SRDF")
    for base, cases in out.items():
        for c in cases:
            c.files.setdefault("notes.txt", notes)
        argv = ENTRY_CLI_BASES[base][0]
        proto = next(c for c in cases if c.what == "the valid command")
        extra: list[tuple[str, list[str], bool]] = []
        for i, a in enumerate(argv):
            if a.startswith("{d}/") and not argv[i - 1].startswith("--"):  # a positional
                extra += [(f"positional {a} -> {v!r}", [*argv[:i], v, *argv[i + 1:]], True)
                          for v, _ in tf.PATH_IN_VALUES]
        if base == "demo-controller":  # options a --controller run must not ignore
            extra += [("--srdf with the built-in robot", [*argv, "--srdf", "{d}/notes.txt"],
                       True), ("--problem 'bogus' with --controller",
                               [*argv, "--problem", "bogus"], True),
                      ("--robot a URDF (no shipped barrier)",
                       [*argv[:3], "{d}/arm.urdf", *argv[4:]], True),
                      ("--robot mbm-panda (no shipped barrier)",
                       [*argv[:3], "mbm-panda", *argv[4:]], True)]
            proto = dataclasses.replace(proto, files={**proto.files, "arm.urdf": fc.Variant(
                "seed", seeds["urdf"].read_bytes())})
        if base == "robot-setup":
            extra.append(("--srdf and --no-srdf", [*argv, "--no-srdf"], True))
        cases += [dataclasses.replace(proto, what=what, call={**proto.call, "argv": new},
                                      must_refuse=refuse, always=True)
                  for what, new, refuse in extra]
    return out


# ---------------------------------------------------------------------------- library calls
def _q_args(n: int) -> list[tuple[str, object]]:
    """tests/fuzz_cases.py's Q_ARGS for an n-joint robot."""
    z = [0.0] * n
    return [("nan", [float("nan")] * n), ("inf", [float("inf"), *z[1:]]),
            ("1e308", [1e308, *z[1:]]),
            (f"{n - 1} joints", z[:-1]), (f"{n + 1} joints", [*z, 0.0]), ("empty", []),
            ("a string", ",".join(["0"] * n)), ("None", None), ("nested", [z]),
            ("complex", {"$complex": [z, [1.0, *z[1:]]]}),
            ("text array", {"$array": ["0"] * n, "dtype": "U"}),
            ("bool array", {"$array": [True] * n, "dtype": "bool"}),
            ("object array", {"$object": [{}, *z[1:]]})]


_BATCH_ARGS = [*fc.Q_ARGS, ("a row of nan", [[0.0, 0.3, 0.2, 0.0], [float("nan")] * 4]),
               ("(2, 5)", [[0.0] * 5] * 2), ("3-D", [[[0.0] * 4]]),
               ("an int array", {"$array": [[0, 0, 0, 0]], "dtype": "int64"}),
               ("a row of inf", [[float("inf"), 0.0, 0.0, 0.0]])]
#: Batches that are a valid (N, 4) array or may be taken as one (an empty list: no states).
_VALID_BATCH = {"empty", "nested", "an int array"}
#: Scalars a margin [m] may not be: every non-real, non-finite value; a time [s] may also be
#: None (the current time).
_BAD_MARGIN = {"nan", "inf", "None", '"1"', "[]", "[-1]", "{}", "complex", "true"}
_BAD_TIME = _BAD_MARGIN - {"None"}
_POSITIVE_OK = {"1e-12", "1e-300", "1.5", "2**64"}
_VECTOR3 = [("nan", [float("nan"), 0.0, 0.0]), ("inf", [0.0, float("inf"), 0.0]),
            ("2 entries", [0.0, 0.0]), ("a string", "0,0,0"), ("None", None),
            ("complex", {"$complex": [[0, 0, 0], [1, 0, 0]]}), ("1e308", [1e308, 0.0, 0.0])]
_PANDA_CKPT = str(fc.REPO / "src" / "cbfinc" / "models" / "panda_scbf.pt")
_OBS_BAD = [("None", None), ("3", 3), ("'x'", "x"), ("{}", {}),
            ("another robot's world", "$panda_world"), ("the mbm-panda's world", "$mbm_world")]
_ALWAYS = lambda label: True  # noqa: E731
ENTRY_LIBRARY = [
    ("SafetyFilter.filter", "q", fc.Q_ARGS, _ALWAYS),
    ("SafetyFilter.filter", "u_nominal", fc.Q_ARGS, lambda label: label not in ("1e308", "1e200")),
    ("SafetyFilter.filter", "observation", [*_OBS_BAD, ("a point cloud", "$cloud")], _ALWAYS),
    ("SafetyFilter.filter", "t", fc.SCALAR_ARGS, lambda label: label in _BAD_TIME),
    ("SafetyFilter.filter (pointcloud)", "q", fc.Q_ARGS, _ALWAYS),
    ("SafetyFilter.filter (pointcloud)", "observation",
     [*_OBS_BAD, ("the scene", "$scene"), ("a cloud in the lidar frame",
                                           "$cloud_in_lidar_frame")], _ALWAYS),
    ("SafetyFilter.filter (pointcloud)", "t", fc.SCALAR_ARGS, lambda label: label in _BAD_TIME),
    ("SafetyFilter", "robot", [("'ur5'", "ur5"), ("None", None), ("3", 3), ("''", ""),
                               ("'mbm-panda' (no shipped barrier)", "mbm-panda")], _ALWAYS),
    ("SafetyFilter", "barrier", [("''", ""), ("'x'", "x"), ("a missing .pt", "{d}/missing.pt"),
                                 ("the panda's checkpoint", _PANDA_CKPT), ("None", None),
                                 ("3", 3), ("a folder named .pt", "{d}/afolder"),
                                 ("'STATE'", "STATE")], _ALWAYS),
    ("SafetyFilter", "settings", [("3", 3), ("'x'", "x"), ("{}", {})], _ALWAYS),
    *(("SafetyFilterSettings", f, fc.SCALAR_ARGS,
       lambda label: label not in _POSITIVE_OK) for f in ("alpha", "slack_weight",
                                                          "control_dt")),
    ("SafetyFilterSettings", "distance_margin", fc.SCALAR_ARGS,
     lambda label: label not in (_POSITIVE_OK | {"0", "None"})),
    ("SafetyFilterSettings", "sim_substeps", fc.SCALAR_ARGS,
     lambda label: label not in ("2**64", "0", "-1")),
    ("SafetyFilterSettings", "u_max", fc.Q_ARGS,  # None: the robot's own bounds
     lambda label: label not in ("1e308", "1e200", "None")),
    ("SafetyFilterSettings", "velocity_term", [("'yes'", "yes"), ("1", 1), ("None", None)],
     _ALWAYS),
    ("SafetyFilter.sensor", "scene_or_world", [("None", None), ("'x'", "x"),
                                               ("another robot's world", "$panda_world")],
     _ALWAYS),
    ("SafetyFilter.sensor", "observation", [("''", ""), ("'x'", "x"), ("None", None)], _ALWAYS),
    ("CloudObservation", "points", [("nan", [[float("nan"), 0.0, 0.0]]), ("(1, 2)", [[0.0, 0.0]]),
                                    ("empty", []), ("ints", {"$array": [[0, 0, 0]],
                                                             "dtype": "int64"}),
                                    ("None", None), ("'x'", "x")], _ALWAYS),
    ("CloudObservation", "normals", [("inf", [[float("inf"), 0.0, 0.0]]), ("None", None)],
     _ALWAYS),
    ("CloudObservation", "valid", [("ints", [1, 0]), ("'x'", "x")], _ALWAYS),
    ("CloudObservation", "frame", [("''", ""), ("3", 3)], _ALWAYS),
    ("CloudObservation", "floor", [("'yes'", "yes"), ("1", 1), ("None", None)], _ALWAYS),
    ("world.check_states", "Q", _BATCH_ARGS, lambda label: label not in _VALID_BATCH),
    ("world.check_states", "t", fc.SCALAR_ARGS, lambda label: label in _BAD_TIME),
    ("world.check_states", "margin", fc.SCALAR_ARGS,
     lambda label: label in _BAD_MARGIN),
    ("world.check_states", "self_collision", [("'no'", "no"), ("None", None), ("2", 2)],
     _ALWAYS),
    ("world.check_states", "scene", [("'no'", "no"), ("[]", [])], _ALWAYS),
    ("world.min_distance_batch", "Q", _BATCH_ARGS, lambda label: label not in _VALID_BATCH),
    ("world.min_distance_batch", "t", fc.SCALAR_ARGS, lambda label: label in _BAD_TIME),
    ("world.distance (t)", "t", fc.SCALAR_ARGS, lambda label: label in _BAD_TIME),
    ("world.clearance (t)", "t", fc.SCALAR_ARGS, lambda label: label in _BAD_TIME),
    ("mbm world.distance", "q", _q_args(7), _ALWAYS),
    ("mbm world.in_collision", "q", _q_args(7), _ALWAYS),
    ("mbm world.check_states", "q", _q_args(7), lambda label: label not in ("nested",)),
    *((kind, dim, fc.SCALAR_ARGS, lambda label: label not in _POSITIVE_OK - {"2**64"})
      for kind, dim in (("Cylinder", "radius"), ("Cylinder", "length"), ("Sphere", "radius"),
                        ("Capsule", "radius"), ("Capsule", "length"))),
    *((kind, v, _VECTOR3, _ALWAYS) for kind in ("Cylinder", "Sphere", "Capsule")
      for v in ("center", "velocity")),
    ("Scene (shapes)", "shapes", [("[1]", [1]), ("'x'", "x"), ("None", None),
                                  ("a box among the shapes", "$box_list")], _ALWAYS),
]


def entry_library_cases() -> dict[str, list[Case]]:
    """Every hostile value of every new library argument, one case each."""
    out: dict[str, list[Case]] = {}
    for call, arg, values, refuse in ENTRY_LIBRARY:
        for label, value in values:
            out.setdefault(f"library {call}", []).append(Case(
                f"library {call}", f"{arg} = {label}", dict(tf.SPECIALS),
                {"kind": "library", "call": call, "args": {arg: value}}, [],
                must_refuse=refuse(label), always=True))
    return out


# ---------------------------------------------------------------------------- the tests
@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> tuple[Path, dict[str, Path]]:
    root = tmp_path_factory.mktemp("fuzz_entry")
    s = fc.build_seeds(root / "seeds")
    fc.build_entry_seeds(root / "seeds", s)
    return root, s


def _campaign(seeds, *, per_reader: int, per_command: int, old: tuple[int, int, int, int]
              ) -> None:
    """The new entry points' cases (``per_reader``, ``per_command`` of each group, every
    library case), and ``old`` = (per reader, per command) of tests/test_fuzz.py's first
    campaign and of its second; prints the count of each outcome class and of each target."""
    root, files = seeds
    rng = random.Random(20261226)
    readers = entry_reader_cases(files, rng)
    commands = entry_cli_cases(files, readers, rng)
    cases = (tf.sample(readers, per_reader, rng) + tf.sample(commands, per_command, rng)
             + [c for group in entry_library_cases().values() for c in group])
    if any(old):
        first = tf.reader_cases(files, rng)
        cases += tf.sample(first, old[0], rng) + tf.sample(
            tf.cli_cases(files, first, rng), old[1], rng)
        second = tf.reader_cases(files, rng, tf.NEW_READERS)
        commands2 = tf.cli_cases(files, {**second, "read_rows": first["read_rows"]}, rng,
                                 tf.NEW_CLI_BASES, {**tf.NEW_READERS,
                                                    "read_rows": tf.READERS["read_rows"]},
                                 tf.NEW_OPTION_VALUES)
        commands2["view-row"] = [tf._only_line_1(c) for c in commands2["view-row"]]
        cases += (tf.sample(second, old[2], rng) + tf.sample(commands2, old[3], rng)
                  + [c for group in tf.library_cases().values() for c in group])
    tally: Counter = Counter()
    failures, seconds = tf.run_all(cases, root, tally, prefix="entry")
    per_target = Counter(c.target for c in cases)
    print(f"{len(cases)} fuzz cases ({len(per_target)} targets) in {seconds:.1f} s: "
          + json.dumps(dict(tally)))
    print("cases per target: " + json.dumps(dict(sorted(per_target.items()))))
    assert not failures, tf.report(failures, len(cases), seconds)


def test_fuzz_new_entry_points(seeds) -> None:
    """A small sample of every new class (every library case)."""
    _campaign(seeds, per_reader=10, per_command=4, old=(0, 0, 0, 0))


@pytest.mark.slow
def test_fuzz_every_entry_point_long(seeds) -> None:
    """Over 2000 cases over every entry point of the three campaigns."""
    _campaign(seeds, per_reader=110, per_command=8, old=(45, 4, 30, 2))
