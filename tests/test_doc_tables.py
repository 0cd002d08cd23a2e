"""The generated tables of the docs equal what their shipped rows give (cbfinc docs tables)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from cbfinc.cli import build_parser, main
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments import doc_tables
from cbfinc.experiments.doc_tables import TABLES, check_docs, marker, rebuild, used_tables

ROOT = Path(__file__).resolve().parents[1]


def test_every_generated_table_equals_its_rows():
    """The check that keeps every figure of a generated table equal to its rows."""
    assert check_docs(ROOT, build_parser()) == []


def test_the_user_guide_fits_its_budget():
    assert (ROOT / "docs" / "guide.md").stat().st_size <= 60_000


def test_every_generator_is_used_and_its_sources_are_shipped():
    assert used_tables(ROOT) == set(TABLES)
    for table in TABLES.values():
        for source in table.sources:
            assert (ROOT / source).exists(), (table.name, source)


def _doc(name: str, body: str) -> str:
    return f"# x\n\ntext\n{marker(name)}\n{body}\n{doc_tables._END}\nmore text\n"


def test_a_changed_figure_is_rebuilt_and_the_text_around_it_kept():
    good = TABLES["control_step"].render(ROOT)
    assert "| **" in good  # the total line, from benchmarks/results/control_step.csv
    wrong = good.replace(good.splitlines()[2].split("|")[2], " 1.0 ", 1)
    assert wrong != good
    assert rebuild(_doc("control_step", wrong), ROOT) == _doc("control_step", good)


def test_bad_markers_are_refused():
    with pytest.raises(InvalidInputError, match="unknown table"):
        rebuild("<!-- table: nope source=x -->\n|a|\n<!-- end table -->", ROOT)
    with pytest.raises(InvalidInputError, match="source must be"):
        rebuild("<!-- table: control_step source=other.csv -->\n|a|\n<!-- end table -->",
                ROOT)
    with pytest.raises(FileFormatError, match="has no"):
        rebuild(f"{marker('control_step')}\n|a|\n", ROOT)
    with pytest.raises(FileFormatError, match="must read"):
        rebuild("<!-- table: control_step -->\n|a|\n<!-- end table -->", ROOT)


def test_the_command_checks_and_rewrites(tmp_path, capsys):
    (tmp_path / "docs").mkdir()
    (tmp_path / "benchmarks/results").mkdir(parents=True)
    shutil.copy(ROOT / "benchmarks/results/control_step.csv", tmp_path / "benchmarks/results")
    doc = tmp_path / "docs/page.md"
    doc.write_text(_doc("control_step", "| stale |"))
    assert main(["docs", "tables", "--check", "--root", str(tmp_path)]) == 1
    assert "docs/page.md" in capsys.readouterr().out
    assert main(["docs", "tables", "--root", str(tmp_path)]) == 0
    assert doc.read_text() == _doc("control_step", TABLES["control_step"].render(ROOT))
    assert main(["docs", "tables", "--check", "--root", str(tmp_path)]) == 0
    assert main(["docs", "tables", "--root", str(tmp_path / "nowhere")]) == 2


def _count(path: Path) -> int:
    """JSON lines of a .jsonl.gz, data lines of a .csv."""
    import gzip

    if path.suffix == ".gz":
        with gzip.open(path, "rt") as f:
            return sum(1 for line in f if line.strip())
    return sum(1 for line in path.read_text().splitlines() if line.strip()) - 1


def test_the_data_manifest_lists_every_file_with_its_row_count():
    import fnmatch
    import re

    data = ROOT / "data"
    entries = {}
    for line in (data / "MANIFEST.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| ") and len(cells) == 4 and cells[0] not in ("file",):
            entries[cells[0].replace("&lt;robot&gt;", "{robot}")] = cells[3]
    on_disk = sorted(str(p.relative_to(data)) for p in data.rglob("*")
                     if p.is_file() and p.name != "MANIFEST.md")
    for name in on_disk:
        assert any(fnmatch.fnmatch(name, e.replace("{robot}", "*")) for e in entries), name
    checked = 0
    for entry, count in entries.items():
        if count == "–":
            continue
        if "{robot}" not in entry:
            assert _count(data / entry) == int(count), entry
            checked += 1
            continue
        per_robot = {r: int(n) for n, r in re.findall(r"(\d+) \((\w+)\)", count)}
        if count.endswith("per robot"):
            per_robot = dict.fromkeys(("panda", "magician"), int(count.split()[0]))
        assert per_robot, entry
        for robot, n in per_robot.items():
            assert _count(data / entry.format(robot=robot)) == n, (entry, robot)
            checked += 1
    assert checked >= 25


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    import re

    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_the_docs_links_resolve():
    """Every relative link of README.md and docs/ names a file that exists and, with a
    ``#anchor``, a heading of that file (the moves of data/ and history/ broke none)."""
    import re

    link = re.compile(r"\]\(([^)\s]+)\)")
    bad = []
    for doc in doc_tables.doc_files(ROOT) + [ROOT / "data" / "MANIFEST.md"]:
        text = re.sub(r"```.*?```", "", doc.read_text(), flags=re.S)
        for target in link.findall(text):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (doc.parent / path).resolve() if path else doc
            if not dest.exists():
                bad.append(f"{doc.relative_to(ROOT)}: {target}")
            elif anchor and dest.suffix == ".md":
                heads = {_slug(h) for h in re.findall(r"^#+ (.*)$", dest.read_text(), re.M)}
                if anchor not in heads:
                    bad.append(f"{doc.relative_to(ROOT)}: {target}")
    assert bad == []


def test_the_readme_figures_equal_the_rows():
    """The README's prose figures, rebuilt from the rows they come from (the arena's
    success-vs-budget rows, the start-up and roll-out-step benchmarks)."""
    import csv

    from cbfinc.experiments.arena_report import summarise
    from cbfinc.experiments.doc_rows import arena_rows

    readme = " ".join((ROOT / "README.md").read_text().split())
    s = summarise(arena_rows(ROOT, "arena_100"))
    n = {(p.robot, p.method, p.budget): p.n_solved for p in s.points}
    b = s.budgets
    ahead = [x for x in b if n[("panda", "scbf-rrt", x)] >= n[("panda", "rrt", x)]]
    last, after = max(ahead), min(x for x in b if x > max(ahead))
    assert all(x <= last for x in ahead)  # ahead at every budget up to `last`, then behind
    assert (f"on the Panda up to {last:.2g} s: {n[('panda', 'scbf-rrt', last)]} vs "
            f"{n[('panda', 'rrt', last)]} problems of 100; at {after:.2g} s RRT is ahead, "
            f"{n[('panda', 'rrt', after)]} vs {n[('panda', 'scbf-rrt', after)]}") in readme
    full = min(x for x in b if n[("panda", "scbf-rrtc", x)] == 100)
    assert f"100 of 100 hard problems by {full:.2g} s" in readme
    with open(ROOT / "benchmarks/results/startup.csv") as f:
        after_row = next(r for r in csv.DictReader(f) if r["variant"] == "after")
    assert f"{float(after_row['answer_median_s']):.2f} s (median of {after_row['runs']})" \
        in readme
    with open(ROOT / "benchmarks/results/rollout_step.csv") as f:
        us = {(r["robot"], r["steer"], r["validator"]): float(r["median_wall_us"])
              for r in csv.DictReader(f) if r["tree"] == "after"}
    ratios = [us[(r, st, "certified")] / us[(r, st, "discrete")]
              for r in ("panda", "magician") for st in ("learned", "lqr")]
    assert f"is {min(ratios):.1f}-{max(ratios):.1f}× faster per control step" in readme
