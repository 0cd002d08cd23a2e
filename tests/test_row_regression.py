"""The row regression check (cbfinc.experiments.row_regression): shipped rows re-run on today's
code keep their outcome fields, and a doctored row is reported.

The quick tests re-run a few rows of each kind of file (Table I, the families, the arena, the
controller-only rows); the slow one (``pytest -m slow``) the full sample of >= 100 rows of every
shipped file that is not superseded.
"""

from __future__ import annotations

import copy
import gzip
import json

import pytest

from cbfinc.experiments import row_regression as rr

DOCS = rr.REPO_ROOT / "data"  # the shipped row files
RETIMED = DOCS / "table1_retimed_rows.jsonl.gz"


@pytest.fixture(scope="module")
def retimed():
    kind, rows = rr.read_shipped(RETIMED)
    assert kind == "table1"
    return rows


def _quick_row(rows, method: str):
    """The first solved Magician row of ``method`` with few explored nodes (a fast re-run)."""
    return next(r for r in rows if r.row["method"] == method and r.row["robot"] == "magician"
                and r.row["success"] and r.row["explored_nodes"] <= 10)


def _write(path, rows) -> str:
    with gzip.open(path, "wt", encoding="utf-8") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    return str(path)


# ------------------------------------------------------------------------- comparing
def test_compare_reports_each_doctored_outcome_field(retimed):
    shipped = _quick_row(retimed, "scbf-rrt").row
    assert rr.compare("table1", shipped, shipped) == ([], [])
    new = copy.deepcopy(shipped)
    new["explored_nodes"] += 1
    new["success"] = 1  # an int, not a bool: not the same outcome field
    new["goal_distance"] = shipped["goal_distance"] + 1e-12  # a newer row: bit-identity
    new["extensions"]["counts"]["horizon"] += 1
    new["planning_time"] = 99.0  # a clock reading: never compared
    diffs, close = rr.compare("table1", shipped, new)
    assert {d[0] for d in diffs} == {"explored_nodes", "success", "goal_distance", "extensions"}
    assert close == []


def test_old_rows_floats_may_be_close_but_not_their_counts(retimed):
    old = copy.deepcopy(_quick_row(retimed, "scbf-rrt").row)
    old["git_rev"] = "2cb56812e717"  # the full Table I's revision, before df528f1
    assert rr.older_than_boundary(old)
    assert not rr.older_than_boundary(_quick_row(retimed, "scbf-rrt").row)
    new = copy.deepcopy(old)
    new["goal_distance"] += 1e-9
    assert rr.compare("table1", old, new) == ([], [("goal_distance", old["goal_distance"],
                                                    new["goal_distance"])])
    new["goal_distance"] += 1e-5  # beyond the tolerance
    new["tree_size"] += 1  # a count is never close
    assert [d[0] for d in rr.compare("table1", old, new)[0]] == ["tree_size", "goal_distance"]


def test_nan_equals_nan_and_bools_only_bools():
    assert rr._same(float("nan"), float("nan"))
    assert not rr._same(True, 1) and not rr._same(0, False) and rr._same(False, False)
    assert rr._same(5, 5.0) and not rr._same(None, 0)


# ------------------------------------------------------------------------- re-running
def test_a_shipped_row_reproduces_and_a_doctored_one_is_reported(retimed):
    item = _quick_row(retimed, "rrt")
    assert rr.rerun_row("table1", item).exact
    doctored = copy.deepcopy(item.row)
    doctored["collision_checks"] += 1
    doctored["stop_reason"] = "max_explored"
    res = rr.rerun_row("table1", rr.ShippedRow(item.path, item.line, doctored))
    assert not res.equal and not res.inputs
    assert {d[0] for d in res.diffs} == {"collision_checks", "stop_reason"}


@pytest.mark.parametrize(("name", "field"), [("arena/arena_100_rows.jsonl.gz", "collision_checks"),
                                           ("controller_rows.jsonl.gz", "n_unsafe")])
def test_a_doctored_arena_or_controller_row_is_reported(name, field):
    kind, rows = rr.read_shipped(DOCS / name)
    item = rr.sample_rows(kind, rows, 1, cover=False)[0]
    doctored = dict(item.row, **{field: item.row[field] + 1})
    res = rr.rerun_row(kind, rr.ShippedRow(item.path, item.line, doctored))
    assert not res.equal and [d[0] for d in res.diffs] == [field]


def test_changed_inputs_are_reported_not_skipped(retimed):
    item = _quick_row(retimed, "scbf-rrt")
    for name, value in (("problem_hash", "0123456789abcdef"), ("model_hash", "c2e477cf0a338a81")):
        row = dict(item.row, **{name: value})
        res = rr.rerun_row("table1", rr.ShippedRow(item.path, item.line, row))
        assert not res.equal and res.inputs and name.split("_")[0] in res.inputs[0]
    row = dict(item.row, index=10**6)  # no such problem today
    res = rr.rerun_row("table1", rr.ShippedRow(item.path, item.line, row))
    assert not res.equal and "beyond today's set" in res.inputs[0]


def test_main_exits_1_on_a_doctored_file_and_0_on_the_shipped_rows(retimed, tmp_path, capsys):
    rows = [_quick_row(retimed, "rrt").row, _quick_row(retimed, "scbf-rrt").row]
    good = _write(tmp_path / "good.jsonl.gz", rows)
    assert rr.main(["--files", good, "--sample", "2", "--workers", "1", "--no-progress"]) == 0
    assert "2 sampled: 2 equal (2 bit-identical, 0 close), 0 differing" in capsys.readouterr().out
    bad_rows = copy.deepcopy(rows)
    bad_rows[1]["tree_size"] += 3
    bad = _write(tmp_path / "bad.jsonl.gz", bad_rows)
    assert rr.main(["--files", bad, "--sample", "2", "--workers", "1", "--no-progress"]) == 1
    out = capsys.readouterr().out
    n = rows[1]["tree_size"]
    assert "1 differing" in out and f"tree_size: {n + 3} -> {n}" in out


def test_only_the_ledgers_rows_may_differ():
    def result(line, diffs=(), inputs=()):
        return rr.RowResult(f"f:{line}", line, "t", inputs=inputs, diffs=diffs)

    diff = (("tree_size", 1, 2),)
    rep = rr.FileReport("f", "table1", 3, 3, [result(1), result(2, diff)], known=frozenset({2}),
                        known_why="a documented change")
    assert rep.ok and rep.known_differing == [rep.results[1]] and rep.differing == []
    assert "1 known to differ" in rep.text()
    rep.results.append(result(3, diff))  # a difference the ledger does not list
    assert not rep.ok and rep.differing == [rep.results[2]]
    rep.results[2] = result(3, inputs=("model_hash: changed",))  # changed inputs always fail
    assert not rep.ok
    rep = rr.FileReport("f", "table1", 3, 3, [result(1), result(2)], known=frozenset({2}))
    assert rep.ok and "known to differ but equal now: lines 2" in rep.text()


# ------------------------------------------------------------------------- sampling
def _check_sample(f: rr.ShippedFile) -> None:
    """The sample of a shipped file is fixed, has >= 100 distinct rows, covers every stratum
    and, where the file has several seeds, several seeds."""
    kind, rows = rr.read_shipped(rr.REPO_ROOT / f.path)
    assert kind == f.kind, f.path
    a = rr.sample_rows(kind, rows, rr.DEFAULT_SAMPLE)
    assert [r.line for r in a] == [r.line for r in rr.sample_rows(kind, rows, 100)]
    few = rr.sample_rows(kind, rows, 3, cover=False)
    assert len(few) == min(3, len(rows)), f.path
    assert len(a) >= rr.DEFAULT_SAMPLE, f.path  # every shipped file has enough
    assert len({r.line for r in a}) == len(a)
    k = rr.KINDS[kind]
    eligible = [r for r in rows if k.eligible(r.row)]
    strata = {(*k.stratum(r.row), str(r.row.get("git_rev"))) for r in eligible}
    assert {(*k.stratum(r.row), str(r.row.get("git_rev"))) for r in a} == strata, f.path
    if len({r.row["seed"] for r in eligible}) > 1:  # several seeds, not only the first
        assert len({r.row["seed"] for r in a}) > 1, f.path
    # the ledger of known differences names rows of the sample (else it is stale)
    assert set(f.known) <= {r.line for r in a}, f.path
    assert bool(f.known) == bool(f.known_why), f.path


# the three smallest files here; every file in the slow test (reading them all takes ~10 s)
@pytest.mark.parametrize("path", ["data/table1_robust_rows.jsonl.gz",
                                  "data/arena/arena_small_rows.jsonl.gz",
                                  "data/table1_families_ocbf_rows.jsonl.gz"])
def test_the_sample_is_fixed_spread_and_large_enough(path):
    _check_sample(next(f for f in rr.SHIPPED_FILES if f.path == path))


def test_arena_rows_the_clock_decided_are_not_eligible():
    _, rows = rr.read_shipped(DOCS / "arena" / "arena_100_rows.jsonl.gz")
    stopped = [r.row for r in rows if r.row["stop_reason"] == "time_limit"]
    slow = [r.row for r in rows if r.row["stop_reason"] == "solved"
            and r.row["wall_time"] > 0.1 * r.row["time_limit"]]
    assert stopped and slow
    assert not any(rr.KINDS["arena"].eligible(r) for r in stopped + slow)


def test_a_file_of_another_format_is_refused(tmp_path):
    from cbfinc.errors import FileFormatError

    path = _write(tmp_path / "x.jsonl.gz", [{"format": "something.else", "version": 1}])
    with pytest.raises(FileFormatError, match="format: must be one of"):
        rr.read_shipped(path)


# ------------------------------------------------------------------------- the shipped files
@pytest.mark.parametrize(("name", "n"), [
    ("table1_retimed_rows.jsonl.gz", 3), ("table1_families_rows.jsonl.gz", 2),
    ("arena/arena_100_rows.jsonl.gz", 3), ("controller_rows.jsonl.gz", 3)])
def test_a_few_shipped_rows_of_each_kind_reproduce(name, n):
    rep = rr.check_file(DOCS / name, n, workers=1, cover=False)
    assert len(rep.results) == n
    assert rep.ok, rep.text()


@pytest.mark.slow
@pytest.mark.parametrize("shipped", [f for f in rr.SHIPPED_FILES if not f.superseded],
                         ids=lambda f: f.path)
def test_the_fixed_sample_of_every_shipped_file_reproduces(shipped):
    _check_sample(shipped)
    rep = rr.check_file(rr.REPO_ROOT / shipped.path, rr.DEFAULT_SAMPLE, workers=2)
    assert len(rep.results) >= rr.DEFAULT_SAMPLE
    assert rep.ok, rep.text(show=20)
