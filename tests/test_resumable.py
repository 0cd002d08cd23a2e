"""The resumable run shared by the benchmarks (:mod:`cbfinc.infra.resumable`), the row
schema reader (:mod:`cbfinc.infra.row_schema`) and the shared ``bench`` command flow, on a toy
job (in-process: no worker start-up)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import pytest

from cbfinc import cli
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.infra.executor import ExecutorSettings, Job
from cbfinc.infra.resumable import ResumableRun, RowsFile, rows_text, run_resumable
from cbfinc.infra.row_schema import Field, RowSchema

FMT = "test.row"


class ToyTrial(NamedTuple):
    index: int
    seed: int


def toy_key(row: dict[str, Any]) -> ToyTrial:
    return ToyTrial(row["index"], row["seed"])


def toy_order(trial: ToyTrial) -> tuple:
    return (trial.index, trial.seed)


TOY_SCHEMA = RowSchema(FMT, 1, (Field("index", "int", low=0), Field("seed", "int", low=0)),
                       toy_key, toy_order)
toy_read = TOY_SCHEMA.read
TOY_ROWS = RowsFile("rows.jsonl", toy_read, toy_key, toy_order)
CALLS: list[ToyTrial] = []


def toy_row(trial: ToyTrial) -> dict[str, Any]:
    if trial.index == 99:
        raise InvalidInputError("index: must not be 99, got 99")
    CALLS.append(trial)
    return {"format": FMT, "version": 1, "index": trial.index, "seed": trial.seed,
            "value": 10 * trial.index + trial.seed}


JOB = Job(toy_row, desc="toy")
IN_PROCESS = ExecutorSettings(workers=1)
TRIALS = [ToyTrial(i, s) for i in range(3) for s in (0, 1)]


def run(out: Path, trials=TRIALS, **kw) -> ResumableRun:
    CALLS.clear()
    return run_resumable(JOB, trials, out, TOY_ROWS, executor=IN_PROCESS, progress=False, **kw)


def lines(path: Path) -> list[tuple[int, int]]:
    return [(json.loads(x)["index"], json.loads(x)["seed"])
            for x in path.read_text().splitlines()]


def test_fresh_run_writes_every_row_sorted(tmp_path):
    r = run(tmp_path / "out", set_sizes={"toy": 3})
    assert (r.n_trials, r.n_skipped, r.n_new) == (6, 0, 6)
    assert r.path == tmp_path / "out" / "rows.jsonl" and r.set_sizes == {"toy": 3}
    assert [toy_key(x) for x in r.rows] == sorted(TRIALS, key=toy_order)
    assert lines(r.path) == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]
    assert not (tmp_path / "out" / "cbfinc.lock").exists()  # released


def test_resume_skips_done_trials_cuts_a_torn_line_and_sorts(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    done = [toy_row(ToyTrial(2, 1)), toy_row(ToyTrial(0, 0))]  # completion order, unsorted
    (out / "rows.jsonl").write_text(rows_text(done) + '{"format": "test.row", "ind')
    r = run(out)
    assert (r.n_trials, r.n_skipped, r.n_new) == (6, 2, 4)
    assert sorted(CALLS) == [(0, 1), (1, 0), (1, 1), (2, 0)]  # only the missing trials ran
    assert lines(r.path) == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]
    assert r.rows[0] == done[1] and r.rows[-1] == done[0]  # the old rows are kept as they were
    again = run(out)
    assert (again.n_skipped, again.n_new, CALLS) == (6, 0, [])


def test_nothing_new_leaves_the_file_as_it_is(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    text = rows_text([toy_row(ToyTrial(1, 0)), toy_row(ToyTrial(0, 0))])
    (out / "rows.jsonl").write_text(text)
    r = run(out, trials=[ToyTrial(0, 0), ToyTrial(1, 0)])
    assert r.n_new == 0 and [toy_key(x) for x in r.rows] == [(0, 0), (1, 0)]
    assert (out / "rows.jsonl").read_text() == text  # not rewritten


def test_a_failed_trial_keeps_the_rows_done_before(tmp_path):
    out = tmp_path / "out"
    trials = [ToyTrial(0, 0), ToyTrial(1, 0), ToyTrial(99, 0), ToyTrial(2, 0)]
    with pytest.raises(InvalidInputError, match="must not be 99"):
        run(out, trials=trials)
    assert lines(out / "rows.jsonl") == [(0, 0), (1, 0)]
    assert not (out / "cbfinc.lock").exists()
    r = run(out, trials=[t for t in trials if t.index != 99])
    assert (r.n_skipped, r.n_new, CALLS) == (2, 1, [(2, 0)])


def test_check_resume_refuses_before_anything_runs(tmp_path):
    out = tmp_path / "out"
    run(out, trials=TRIALS[:2])
    before = (out / "rows.jsonl").read_bytes()
    seen = []

    def refuse(path: Path, rows: list[dict[str, Any]]) -> None:
        seen.append((path, len(rows)))
        raise FileFormatError(f"{path}: another model; use another --out folder")

    with pytest.raises(FileFormatError, match="another model"):
        run(out, check_resume=refuse)
    assert seen == [(out / "rows.jsonl", 2)] and CALLS == []
    assert (out / "rows.jsonl").read_bytes() == before


def test_rows_reader_checks_header_and_keeps_the_first_row_of_a_trial(tmp_path):
    path = tmp_path / "rows.jsonl"
    first, second = toy_row(ToyTrial(0, 0)), dict(toy_row(ToyTrial(0, 0)), value=-1)
    path.write_text(rows_text([toy_row(ToyTrial(1, 0)), first, second]))
    assert toy_read(path) == [first, toy_row(ToyTrial(1, 0))]
    for bad, msg in (([1], "row: must be a test.row JSON object, got 'list'"),
                     ({"format": "x", "version": 1}, "format: must be 'test.row', got 'x'"),
                     ({"format": FMT, "version": True},
                      "version: must be the integer 1, got True")):
        path.write_text(json.dumps(bad) + "\n")
        with pytest.raises(FileFormatError) as exc:
            toy_read(path)
        assert str(exc.value) == f"rows file {path}: line 1: {msg}"


@pytest.mark.parametrize("command, message", [
    ("table1", "--report-only: no rows in "),
    ("controller", "--report-only: must find rows in "),
])
def test_bench_report_only_without_rows(command, message, tmp_path, capsys):
    out = tmp_path / "none"
    assert cli.main(["bench", command, "--report-only", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{message}{out / 'rows.jsonl'}" in err, err
    assert not out.exists()


@pytest.mark.parametrize("command", ["table1", "controller"])
def test_bench_seeds_must_be_integers(command, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["bench", command, "--seeds", "0,a", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--seeds: must be integers separated by commas" in err, err
    assert "got 'a'" in err, err  # the value at fault
    assert not out.exists()
