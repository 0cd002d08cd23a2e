"""The row schemas and their one reader (:mod:`cbfinc.infra.row_schema`): every shipped row file
reads with its schema, and the same bad value is refused the same way in every row format and
by every command that reads rows."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from cbfinc import cli
from cbfinc.errors import FileFormatError
from cbfinc.experiments.row_formats import row_schemas
from cbfinc.infra.row_schema import Field, RowSchema, Rule, read_row_at, schema_of

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
#: Every row file a command wrote; data/tuning/ holds the logs of benchmark scripts (one line per
#: tuning plan or per model, docs/models.md), which no command reads back and have no row format.
SHIPPED = sorted(p for p in DATA.rglob("*.jsonl.gz") if "tuning" not in p.relative_to(DATA).parts)
#: A shipped file of each format, its first row the good row the bad ones are made from.
FIRST = {"table1": DATA / "table1_rows.jsonl.gz",
         "arena": DATA / "arena" / "arena_100_rows.jsonl.gz",
         "controller": DATA / "controller_rows.jsonl.gz",
         "mbm": DATA / "mbm" / "mbm_subset_rows.jsonl.gz"}
KINDS = tuple(FIRST)


def _first_row(kind: str) -> dict:
    with gzip.open(FIRST[kind], "rt") as f:
        return json.loads(f.readline())


def _lines(path: Path) -> int:
    with gzip.open(path, "rt") as f:
        return sum(1 for line in f if line.strip())


# ------------------------------------------------------------------------- the shipped files
def test_every_shipped_row_file_has_a_format():
    assert len(SHIPPED) >= 13
    formats = {s.format for s in row_schemas().values()}
    for path in SHIPPED:
        with gzip.open(path, "rt") as f:
            assert json.loads(f.readline())["format"] in formats, path


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(DATA)))
def test_every_shipped_row_file_reads_with_its_schema(path, monkeypatch):
    if path.parent.name == "robots":  # a robot folder's rows: read as `--robot FOLDER` would
        from cbfinc.robots import robot_profile as rp

        monkeypatch.setattr(rp, "_LOADED", {})
        monkeypatch.setenv(rp.FOLDERS_ENV, "")  # not delenv: that undoes nothing where unset
        rp.register_profile(rp.load_profile(ROOT / "examples" / "robots" /
                                            path.name.split("_")[0]))
    with gzip.open(path, "rt") as f:
        first = json.loads(f.readline())
    schema = schema_of(first, str(path), tuple(row_schemas().values()))
    rows = schema.read(path)
    assert len(rows) == _lines(path)  # every line valid, no trial twice
    # the writer and the schema agree: a row holds the schema's fields and no other
    names = {"format", "version"} | {f.name for f in schema.fields}
    must = names - {f.name for f in schema.fields if f.absent_ok}
    assert all(must <= set(r) <= names for r in rows), path


# ------------------------------------------------------------------------- the same bad value
#: (change to the good row, the message after ``line 1: ``); ``{fmt}`` is the row's format.
#: ``None`` as a value deletes the field.
SAME_BAD = {
    "success 'yes'": ({"success": "yes"}, "success: must be true or false, got 'yes'"),
    "success 1": ({"success": 1}, "success: must be true or false, got 1"),
    "version 2": ({"version": 2}, "version: must be the integer 1, got 2"),
    "version true": ({"version": True}, "version: must be the integer 1, got True"),
    "version 1.0": ({"version": 1.0}, "version: must be the integer 1, got 1.0"),
    "another format": ({"format": "x"}, "format: must be '{fmt}', got 'x'"),
    "wall_time -1": ({"wall_time": -1}, "wall_time: must be a finite number >= 0, got -1"),
    "wall_time a string": ({"wall_time": "1"},
                           "wall_time: must be a finite number >= 0, got '1'"),
    "wall_time missing": ({"wall_time": None},
                          "wall_time: missing (must be a finite number >= 0)"),
    "success missing": ({"success": None}, "success: missing (must be true or false)"),
    "robot ur5": ({"robot": "ur5"}, "robot: must be one of magician, mbm-panda, panda, got 'ur5'"),
    "index 1.5": ({"index": 1.5}, "index: must be an integer >= 0, got 1.5"),
    "index true": ({"index": True}, "index: must be an integer >= 0, got True"),
    "seed -1": ({"seed": -1}, "seed: must be an integer >= 0, got -1"),
    "problem_hash empty": ({"problem_hash": ""},
                           "problem_hash: must be a non-empty string, got ''"),
    "git_rev 5": ({"git_rev": 5}, "git_rev: must be a non-empty string or null, got 5"),
    "finished_utc missing": ({"finished_utc": None},
                             "finished_utc: missing (must be a non-empty string)"),
}


def _bad_line(kind: str, change: dict) -> str:
    row = _first_row(kind)
    for k, v in change.items():
        if v is None:
            del row[k]
        else:
            row[k] = v
    return json.dumps(row)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("what", SAME_BAD)
def test_the_same_bad_value_is_refused_the_same_way_in_every_format(kind, what, tmp_path):
    change, msg = SAME_BAD[what]
    schema = row_schemas()[kind]
    path = tmp_path / "rows.jsonl"
    path.write_text(_bad_line(kind, change) + "\n")
    expected = f"rows file {path}: line 1: {msg.format(fmt=schema.format)}"
    with pytest.raises(FileFormatError) as info:
        schema.read(path)
    assert str(info.value) == expected
    with pytest.raises(FileFormatError) as info:
        schema.read_line(path, 1)
    assert str(info.value) == expected


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("text, msg", [
    ("[1,2]", "row: must be a {fmt} JSON object, got 'list'"),
    ("NaN", "not valid JSON (NaN is not allowed)"),
    ("[" * 100000 + "]" * 100000, "JSON nested too deeply"),
])
def test_a_line_that_is_no_row_is_refused_the_same_way(kind, text, msg, tmp_path):
    schema = row_schemas()[kind]
    path = tmp_path / "rows.jsonl"
    path.write_text(text + "\n")
    with pytest.raises(FileFormatError) as info:
        schema.read(path)
    assert str(info.value) == f"rows file {path}: line 1: {msg.format(fmt=schema.format)}"


@pytest.mark.parametrize("kind", KINDS)
def test_a_nan_time_is_refused_by_the_json_reader_in_every_format(kind, tmp_path):
    path = tmp_path / "rows.jsonl"
    path.write_text(_bad_line(kind, {"wall_time": 1.5}).replace('"wall_time": 1.5',
                                                                 '"wall_time": NaN') + "\n")
    with pytest.raises(FileFormatError, match=r"line 1: not valid JSON \(NaN is not allowed\)"):
        row_schemas()[kind].read(path)


@pytest.mark.parametrize("kind", KINDS)
def test_an_unknown_field_is_kept_in_every_format(kind, tmp_path):
    path = tmp_path / "rows.jsonl"
    path.write_text(_bad_line(kind, {"note": "mine"}) + "\n")
    assert row_schemas()[kind].read(path)[0]["note"] == "mine"


# ------------------------------------------------------------------------- every command
#: The commands that read a rows file of each format, ``{f}``: the file, ``{d}``: its folder.
COMMANDS = {
    "table1": [["bench", "table1", "--report-only", "--out", "{d}"],
               ["bench", "combine", "--rows", "{f}", "--out", "{d}/combined"],
               ["view", "--row", "{f}:1", "--no-browser", "--duration", "0"]],
    "arena": [["bench", "arena", "--report-only", "--out", "{d}"]],
    "controller": [["bench", "controller", "--report-only", "--out", "{d}"]],
    "mbm": [["bench", "mbm", "--report-only", "--out", "{d}"]],
}


@pytest.mark.parametrize("kind, argv", [(k, a) for k, argvs in COMMANDS.items() for a in argvs],
                         ids=lambda x: x if isinstance(x, str) else " ".join(x[:2]))
@pytest.mark.parametrize("what", ["success 'yes'", "version 2", "wall_time missing"])
def test_every_command_refuses_a_bad_row_with_the_readers_line(kind, argv, what, tmp_path,
                                                               capsys):
    change, msg = SAME_BAD[what]
    path = tmp_path / "rows.jsonl"
    path.write_text(_bad_line(kind, change) + "\n")
    code = cli.main([a.format(f=path, d=tmp_path) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [f"cbfinc: error: rows file {path}: line 1: {msg}"], err


# ------------------------------------------------------------------------- the schema itself
TOY = RowSchema("toy.row", 3, (
    Field("n", "int", low=1), Field("x", "float", low=0, above=True, nullable=True),
    Field("name", "choice", choices=lambda: ("a", "b")),
    Field("ids", "int_list", low=0), Field("extra", "object", absent_ok=True),
    Field("even", "custom", test=lambda v: v % 2 == 0, must="an even number"),
), key=lambda r: r["n"], order=lambda k: -k,
    rules=(Rule("x", "null exactly when n is 1", lambda r: (r["x"] is None) == (r["n"] == 1)),))


def _toy(**change) -> dict:
    return {"format": "toy.row", "version": 3, "n": 2, "x": 0.5, "name": "a", "ids": [0],
            "even": 4, **change}


@pytest.mark.parametrize("change, msg", [
    ({"n": 0}, "n: must be an integer >= 1, got 0"),
    ({"x": 0}, "x: must be a finite number > 0 or null, got 0"),
    ({"name": "c"}, "name: must be one of a, b, got 'c'"),
    ({"ids": []}, "ids: must be a non-empty list of integers >= 0, got []"),
    ({"ids": [1, False]}, "ids: must be a non-empty list of integers >= 0, got [1, False]"),
    ({"extra": []}, "extra: must be an object, got []"),
    ({"even": 3}, "even: must be an even number, got 3"),
    ({"x": None}, "x: must be null exactly when n is 1, got None"),
])
def test_each_field_kind_and_rule_is_checked(change, msg):
    with pytest.raises(FileFormatError) as info:
        TOY.check(_toy(**change), "here")
    assert str(info.value) == f"here: {msg}"
    assert TOY.check(_toy(), "here") == _toy()  # absent_ok: "extra" may be missing


def test_read_keeps_the_first_row_of_a_trial_sorts_and_ignores_a_torn_line(tmp_path):
    path = tmp_path / "rows.jsonl"
    rows = [_toy(n=2), _toy(n=3), _toy(n=2, x=9.0)]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"format": "toy')
    assert TOY.read(path) == [_toy(n=3), _toy(n=2)]
    assert TOY.read(tmp_path / "none.jsonl") == []  # a run that wrote no row yet
    with pytest.raises(FileFormatError, match="no such file"):
        TOY.read(tmp_path / "none.jsonl.gz")
    with pytest.raises(FileFormatError, match="has 3 complete lines, no line 4"):
        TOY.read_line(path, 4)
    gz = tmp_path / "rows.jsonl.gz"
    gz.write_bytes(gzip.compress(path.read_bytes()))
    assert TOY.read(gz) == TOY.read(path) and TOY.read_line(gz, 3) == _toy(n=2, x=9.0)


def test_a_line_of_several_formats_is_read_with_the_schema_it_names(tmp_path):
    schemas = tuple(row_schemas().values())
    path = tmp_path / "rows.jsonl"
    path.write_text(json.dumps(_first_row("arena")) + "\n" + json.dumps(_toy()) + "\n")
    assert read_row_at(path, 1, schemas) == _first_row("arena")
    with pytest.raises(FileFormatError, match="line 2: format: must be one of cbfinc.table1_row, "
                                              "cbfinc.arena_row, cbfinc.controller_row, "
                                              "cbfinc.mbm_row, got 'toy.row'"):
        read_row_at(path, 2, schemas)


def test_a_schema_is_refused_when_it_is_malformed():
    with pytest.raises(ValueError, match="kind must be one of"):
        Field("a", "number")
    with pytest.raises(ValueError, match="a test goes with kind 'custom' only"):
        Field("a", "int", test=bool)
    with pytest.raises(ValueError, match="unique"):
        RowSchema("t", 1, (Field("a", "int"), Field("a", "str")), key=id, order=id)


# ------------------------------------------------------------------------- CSV rows (fig6)
def _csv_with(column: str, value: str) -> str:
    """data/controller.csv with ``column`` of its first data line set to ``value``."""
    lines = (DATA / "controller.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[1].split(",")
    cells[header.index(column)] = value
    return "\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n"


@pytest.mark.parametrize("column, value, msg", [
    ("goal_rate", "nan", "goal_rate: must be a finite number, got 'nan'"),
    ("goal_rate", "inf", "goal_rate: must be a finite number, got 'inf'"),
    ("goal_rate", "1e400", "goal_rate: must be a finite number, got inf"),
    ("goal_rate", "1_0", "goal_rate: must be a finite number, got '1_0'"),
    ("n_seeds", "٣", "n_seeds: must be an integer >= 0, got '٣'"),
    ("n_success", "1.5", "n_success: must be an integer >= 0, got '1.5'"),
    ("n_problems", "-1", "n_problems: must be an integer >= 0, got -1"),
    ("robot", "", "robot: must be a non-empty string, got None"),
    ("goal_rate_hi", "", "goal_rate_hi: must be a finite number, got None"),
])
def test_bench_fig6_reads_its_csv_through_the_row_checks(column, value, msg, tmp_path,
                                                         capsys):
    bad = tmp_path / "c.csv"
    bad.write_text(_csv_with(column, value))
    png = tmp_path / "f.png"
    assert cli.main(["bench", "fig6", "--csv", str(bad), "--png", str(png)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"cbfinc: error: controller summary {bad}: line 2: {msg}"], err
    assert not png.exists()


def test_a_csv_interval_with_one_end_or_a_short_line_is_refused(tmp_path):
    from cbfinc.experiments.controller_report import read_csv_summary

    bad = tmp_path / "c.csv"
    text = _csv_with("makespan_hi", "")
    bad.write_text(text)
    with pytest.raises(FileFormatError, match="line 2: makespan_hi: must be empty exactly when "
                                              "makespan_lo is, got None"):
        read_csv_summary(bad)
    bad.write_text(text.splitlines()[0] + "\npanda,static\n")
    with pytest.raises(FileFormatError, match="line 2: must have 22 cells"):
        read_csv_summary(bad)
    bad.write_text("robot,setting\npanda,static\n")
    with pytest.raises(FileFormatError, match="line 1: variant: missing column"):
        read_csv_summary(bad)
