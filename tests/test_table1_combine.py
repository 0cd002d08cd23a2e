"""The combined Table I report from several runs' rows files."""

from __future__ import annotations

from pathlib import Path

from cbfinc.cli import main
from cbfinc.experiments.table1_combine import combine_rows
from cbfinc.experiments.table1_rows import read_rows

DATA = Path(__file__).resolve().parents[1] / "data"
HCBF, SIL = DATA / "table1_hcbf_rows.jsonl.gz", DATA / "table1_sil_rows.jsonl.gz"


def test_combine_keeps_the_first_row_of_a_trial_and_filters():
    rows = combine_rows([HCBF, SIL], limit=3, seeds=[0, 1])
    keys = [(r["robot"], r["difficulty"], r["index"], r["method"], r["seed"]) for r in rows]
    assert len(keys) == len(set(keys))
    assert {r["index"] for r in rows} == {0, 1, 2} and {r["seed"] for r in rows} == {0, 1}
    # Panda: rrt, scbf-rrt and hcbf-rrt from the first file, sil-rrt from the second;
    # the Magician has only sIL rows in these two files
    panda = {(r["method"]) for r in rows if r["robot"] == "panda"}
    assert panda == {"rrt", "scbf-rrt", "hcbf-rrt", "sil-rrt"}
    assert len(rows) == 2 * 3 * 2 * 4 + 2 * 3 * 2  # Panda 4 methods, Magician sIL
    # a trial present in both orders keeps the first file's row
    first = {(r["difficulty"], r["index"], r["seed"]): r for r in read_rows(HCBF)
             if r["method"] == "rrt" and r["index"] < 3 and r["seed"] < 2}
    for r in combine_rows([HCBF, HCBF], limit=3, seeds=[0, 1], methods=["rrt"]):
        assert r == first[(r["difficulty"], r["index"], r["seed"])]


def test_cli_writes_the_report_and_refuses_a_missing_file(tmp_path, capsys):
    assert main(["bench", "combine", "--rows", f"{HCBF},{SIL}", "--limit", "2", "--seeds", "0",
                 "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "table1.md").read_text()
    assert "hcbf-rrt vs rrt" in md and "sil-rrt vs rrt" in md
    assert main(["bench", "combine", "--rows", f"{HCBF}", "--limit", "2", "--baseline",
                 "scbf-rrt",
                 "--out", str(tmp_path / "rep2")]) == 0
    md = (tmp_path / "rep2" / "table1.md").read_text()
    assert "hcbf-rrt vs scbf-rrt" in md and "rrt vs scbf-rrt" in md
    assert main(["bench", "combine", "--rows", str(tmp_path / "nope.jsonl"),
                 "--out", str(tmp_path / "x")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["bench", "combine", "--rows", f"{HCBF}", "--baseline", "oil-rrt",
                 "--out", str(tmp_path / "y")]) == 2
    assert "no rows of method 'oil-rrt'" in capsys.readouterr().err
