"""``cbfinc bench mbm``: its rows (valid, resumable), the report with VAMP's figures beside."""

from __future__ import annotations

import json

import pytest

from cbfinc.cli import main
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments import mbm_report
from cbfinc.experiments.mbm import VAMP_REFERENCE
from cbfinc.experiments.mbm_bench import MBM_ROWS, MbmSettings, read_rows, run_mbm
from cbfinc.infra.executor import ExecutorSettings

ONE = ExecutorSettings(workers=1)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """One box and one table_pick problem with the straight-line RRT-Connect, 5 s each."""
    out = tmp_path_factory.mktemp("mbm")
    settings = MbmSettings(methods=("rrtc-line",), time_limit=5.0, per_family=1,
                           families=("box", "table_pick"))
    return out, settings, run_mbm(settings, out, progress=False, executor=ONE)


def test_rows_are_valid_and_solved_paths_pass_the_dense_recheck(bench) -> None:
    out, _, run = bench
    rows = read_rows(out / "rows.jsonl")
    assert [r["problem_id"] for r in rows] == ["box-1", "table_pick-1"]
    for r in rows:
        assert r["robot"] == "mbm-panda" and r["method"] == "rrtc-line"
        assert r["success"] and r["dense_valid"] is True
        assert 0 < r["time_to_solution"] <= r["time_limit"]
        assert r["post_length"] <= r["path_length"] + 1e-9 and r["post_duration"] > 0
    assert run.n_new == 2


def test_a_rerun_resumes_and_another_protocol_is_refused(bench) -> None:
    out, settings, _ = bench
    again = run_mbm(settings, out, progress=False, executor=ONE)
    assert (again.n_new, again.n_skipped) == (0, 2)
    other = MbmSettings(methods=("rrtc-line",), time_limit=2.0, per_family=1,
                        families=("box", "table_pick"))
    with pytest.raises(FileFormatError, match="time limit 5.0 s"):
        run_mbm(other, out, progress=False, executor=ONE)


def test_report_puts_vamp_beside_each_family(bench, capsys) -> None:
    out, _, run = bench
    lines = mbm_report.summarise(run.rows)
    assert [(x.family, x.solved, x.trials) for x in lines] == [
        ("box", 1, 1), ("table_pick", 1, 1), ("all", 2, 2)]
    text = mbm_report.format_markdown(lines, run.rows)
    assert "| rrtc-line | box | 1/1 |" in text and "| 100/100 | 142 µs | 330 µs |" in text
    assert VAMP_REFERENCE["all"][:2] == (699, 699)
    assert main(["bench", "mbm", "--out", str(out), "--report-only"]) == 0
    printed = capsys.readouterr().out
    assert "| rrtc-line | **all** | 2/2 |" in printed
    assert (out / "mbm.md").is_file() and (out / "mbm.csv").is_file()


def test_a_bad_row_is_one_line(tmp_path, bench) -> None:
    out, _, _ = bench
    row = json.loads((out / "rows.jsonl").read_text().splitlines()[0])
    row["dense_valid"] = False
    (tmp_path / "rows.jsonl").write_text(json.dumps(row) + "\n" + json.dumps(row) + "\n")
    with pytest.raises(FileFormatError, match="line 1: success: .*dense_valid"):
        MBM_ROWS.read(tmp_path / "rows.jsonl")


def test_methods_and_families_are_checked_before_anything_runs(tmp_path, capsys) -> None:
    with pytest.raises(InvalidInputError, match="methods: unknown value 'scbf-rrtc'"):
        MbmSettings(methods=("scbf-rrtc",))
    assert main(["bench", "mbm", "--families", "shelf", "--out", str(tmp_path / "o")]) == 2
    assert "families: must be some of" in capsys.readouterr().err
    assert not (tmp_path / "o" / "rows.jsonl").exists()



def test_bench_runs_an_imported_folder(tmp_path, capsys) -> None:
    """`problems import` then `bench mbm --problems DIR`: the same problems as the shipped set."""
    from cbfinc.experiments.mbm import read_mbm, shipped_mbm_path

    folder = tmp_path / "imported"
    assert main(["problems", "import", "mbm", str(shipped_mbm_path()), "--out", str(folder)]) == 0
    out = tmp_path / "run"
    assert main(["bench", "mbm", "--problems", str(folder), "--families", "table_under_pick",
                 "--per-family", "1", "--methods", "rrtc-line", "--time-limit", "5",
                 "--no-post", "--quiet", "--out", str(out)]) == 0
    (row,) = read_rows(out / "rows.jsonl")
    assert row["problem_id"] == "table_under_pick-1" and row["success"]
    assert row["postprocess"] is False and row["post_length"] is None
    from cbfinc.experiments.mbm_bench import problem_digest

    shipped = next(p for p in read_mbm() if p.problem_id == "table_under_pick-1")
    assert row["problem_hash"] == problem_digest(shipped)
    assert "| rrtc-line | table_under_pick | 1/1 |" in capsys.readouterr().out
