"""The tables of numbers in the docs, rebuilt from the shipped rows: ``cbfinc docs tables``.

Every generated table of a Markdown file under ``docs/`` (or ``README.md``) sits between two
markers that name its generator and the files it is made from::

    <!-- table: table1 source=data/table1_rows.jsonl.gz -->
    | robot | ... |
    <!-- end table -->

:func:`update_docs` rewrites every such block from its rows, with the report functions of the
experiments (:mod:`.table1_report`, :mod:`.arena_report`, :mod:`.controller_report`; the
generators are in :mod:`.doc_rows`, :mod:`.doc_benchmarks` and, for the guide's references to
the code, :mod:`.doc_reference`), so a figure in a table cannot drift from its rows.
:func:`check_docs` reports the blocks that differ (``cbfinc docs tables --check``, run by
tests/test_doc_tables.py). A block's ``source=`` must name exactly the files its generator
reads (:data:`TABLES`), so the reader of a doc sees where each table comes from.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cbfinc import files
from cbfinc.errors import FileFormatError, InvalidInputError
from cbfinc.experiments.doc_benchmarks import (
    cbf_rates,
    control_step,
    family_sets,
    geometry_queries,
    goal_join,
    hcbf_costs,
    observation_stages,
    random_sets,
    rollout_step,
    slice_agreement,
    startup,
    startup_stages,
    viewer_costs,
)
from cbfinc.experiments.doc_reference import api_reference, cli_reference
from cbfinc.experiments.doc_rows import (
    DATA,
    arena_budgets,
    arena_summary,
    controller_cells,
    families,
    families_failures,
    families_ocbf,
    oil_pilot,
    table1_retimed,
    table1_tables,
    table1_targets,
)
from cbfinc.experiments.doc_rows import rows_file as _t1
from cbfinc.experiments.row_formats import SCHEMA_SOURCES, schema_table

_BEGIN = re.compile(r"^<!-- table: (?P<name>[a-z0-9_]+) source=(?P<source>\S+) -->$")
_END = "<!-- end table -->"


@dataclass(frozen=True)
class DocTable:
    """One generated table: its ``name`` (the marker's), the files (or, for the code's own
    references, the source folders) it reads, relative to the repository root, and
    ``render(root) -> Markdown`` (the block's text, without markers)."""

    name: str
    sources: tuple[str, ...]
    render: Callable[..., str]
    #: ``render(root, parser)`` instead: the table documents the ``cbfinc`` parser, which the
    #: caller (the CLI, a level above) hands in, so that nothing here imports the CLI.
    reads_parser: bool = False


# ---------------------------------------------------------------------------------- registry
_LIDAR_SOURCES = (_t1("table1_ocbf"), _t1("table1_oil"), _t1("table1_lidar"))
_LIDAR_METHODS = ("rrt", "ocbf-rrt", "ocbf-rrt-lidar", "oil-rrt", "oil-rrt-lidar", "orl-rrt",
                  "orl-rrt-lidar")
_COMPLETE = (_t1("table1_rl"), _t1("table1"), _t1("table1_sil"), _t1("table1_hcbf"))


def _tables() -> dict[str, DocTable]:
    t = [
        DocTable("table1", (_t1("table1"),), table1_tables((_t1("table1"),))),
        DocTable("table1_targets", (_t1("table1"),), table1_targets),
        DocTable("table1_complete", _COMPLETE,
                 table1_tables(_COMPLETE, limit=400, seeds=(0, 1, 2))),
        DocTable("table1_retimed", (_t1("table1_retimed"),), table1_retimed),
        DocTable("arena_100_budgets", (f"{DATA}/arena/arena_100_rows.jsonl.gz",),
                 arena_budgets("arena_100")),
        DocTable("arena_100_summary", (f"{DATA}/arena/arena_100_rows.jsonl.gz",),
                 arena_summary("arena_100")),
        DocTable("arena_small_summary", (f"{DATA}/arena/arena_small_rows.jsonl.gz",),
                 arena_summary("arena_small")),
        DocTable("families", (_t1("table1_families"),), families),
        DocTable("families_ocbf", (_t1("table1_families"), _t1("table1_families_ocbf")),
                 families_ocbf),
        DocTable("families_failures", (_t1("table1_families"),), families_failures),
        DocTable("controller", (f"{DATA}/controller_rows.jsonl.gz", f"{DATA}/controller.csv"),
                 controller_cells),
        DocTable("table1_ocbf", (_t1("table1_ocbf"),), table1_tables((_t1("table1_ocbf"),))),
        DocTable("table1_hcbf", (_t1("table1_hcbf"),), table1_tables((_t1("table1_hcbf"),))),
        DocTable("table1_sil", (_t1("table1"), _t1("table1_sil")),
                 table1_tables((_t1("table1"), _t1("table1_sil")), methods=("rrt", "sil-rrt"))),
        DocTable("table1_oil", (_t1("table1"), _t1("table1_oil")),
                 table1_tables((_t1("table1"), _t1("table1_oil")), limit=400,
                         methods=("rrt", "oil-rrt"))),
        DocTable("oil_pilot", (_t1("table1"), _t1("table1_sil"), _t1("table1_oil")), oil_pilot),
        DocTable("table1_lidar", _LIDAR_SOURCES,
                 table1_tables(_LIDAR_SOURCES, limit=200, seeds=(0, 1, 2), methods=_LIDAR_METHODS,
                         difficulties=("hard",))),
        DocTable("table1_lidar_vs_ocbf", _LIDAR_SOURCES,
                 table1_tables(_LIDAR_SOURCES, tables=(1,), baseline="ocbf-rrt", limit=200,
                         seeds=(0, 1, 2), methods=_LIDAR_METHODS[1:],
                         difficulties=("hard",))),
        DocTable("scbf_rates", tuple(f"{DATA}/training/{r}/history.csv"
                                     for r in ("panda", "magician")),
                 cbf_rates((("panda", "Panda"), ("magician", "Magician")), epochs=False)),
        DocTable("ocbf_rates", tuple(f"{DATA}/training/{r}/history.csv"
                                     for r in ("panda_ocbf", "magician_ocbf")),
                 cbf_rates((("panda_ocbf", "Panda"),
                             ("magician_ocbf", "Magician (2 cm unsafe band, shipped)")),
                            epochs=True)),
        DocTable("slices", ("docs/figures/slices_panda.json", "docs/figures/slices_magician.json"),
                 slice_agreement),
        DocTable("control_step", ("benchmarks/results/control_step.csv",), control_step),
        DocTable("goal_join", ("benchmarks/results/goal_join.csv",), goal_join),
        DocTable("startup", ("benchmarks/results/startup.csv",), startup),
        DocTable("startup_stages", ("benchmarks/results/startup_stages.csv",), startup_stages),
        DocTable("rollout_step", ("benchmarks/results/rollout_step.csv",), rollout_step),
        DocTable("observation", ("benchmarks/results/observation.csv",), observation_stages),
        DocTable("hcbf", ("benchmarks/results/hcbf.csv",), hcbf_costs),
        DocTable("family_sets", ("src/cbfinc/data/problems",), family_sets),
        DocTable("random_sets", ("src/cbfinc/data/problems",), random_sets),
        DocTable("geometry_panda", ("benchmarks/results/geometry.csv",),
                 geometry_queries("panda")),
        DocTable("geometry_magician", ("benchmarks/results/geometry.csv",),
                 geometry_queries("magician")),
        DocTable("viewer", ("benchmarks/results/viewer.csv",), viewer_costs),
        DocTable("api_reference", ("src/cbfinc",), api_reference),
        DocTable("cli_reference", ("src/cbfinc/cli",), cli_reference, reads_parser=True),
        *(DocTable(f"rows_{kind}", (source,), schema_table(kind))
          for kind, source in SCHEMA_SOURCES.items()),
    ]
    return {x.name: x for x in t}


#: Every generator, by the name its markers use.
TABLES: dict[str, DocTable] = _tables()


# ---------------------------------------------------------------------------------- the docs
def doc_files(root: Path) -> list[Path]:
    """The Markdown files whose tables are checked: README.md and everything under docs/."""
    return [p for p in [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
            if p.is_file()]


def _blocks(text: str, where: str) -> list[tuple[int, int, str, str]]:
    """(first line, end-marker line, name, source) of each generated block of ``text``."""
    lines = text.split("\n")
    out, i = [], 0
    while i < len(lines):
        m = _BEGIN.match(lines[i])
        if lines[i].startswith("<!-- table:") and m is None:
            raise FileFormatError(f"{where}: line {i + 1}: a table marker must read "
                                  "'<!-- table: NAME source=A,B -->'")
        if m:
            try:
                j = lines.index(_END, i + 1)
            except ValueError:
                raise FileFormatError(f"{where}: line {i + 1}: table {m['name']!r} has no "
                                      f"'{_END}'") from None
            out.append((i, j, m["name"], m["source"]))
            i = j
        i += 1
    return out


def rebuild(text: str, root: Path, where: str = "doc",
            cache: dict[str, str] | None = None,
            parser: argparse.ArgumentParser | None = None) -> str:
    """``text`` with every generated block rewritten from its rows.

    Args:
        parser: the ``cbfinc`` parser (:func:`cbfinc.cli.build_parser`), for the CLI
            reference; None refuses a doc that holds that table.

    Raises:
        InvalidInputError: a block naming an unknown generator, or sources other than its
            generator's, or the CLI reference without a parser.
    """
    cache = {} if cache is None else cache
    lines = text.split("\n")
    for first, end, name, source in reversed(_blocks(text, where)):
        table = TABLES.get(name)
        if table is None:
            raise InvalidInputError(f"{where}: line {first + 1}: unknown table {name!r} "
                                    f"(known: {', '.join(TABLES)})")
        if tuple(source.split(",")) != table.sources:
            raise InvalidInputError(f"{where}: line {first + 1}: table {name!r}: source must "
                                    f"be {','.join(table.sources)}, got {source}")
        if name not in cache:
            if table.reads_parser and parser is None:
                raise InvalidInputError(f"{where}: line {first + 1}: table {name!r} needs the "
                                        "cbfinc parser (run `cbfinc docs tables`)")
            cache[name] = (table.render(root, parser) if table.reads_parser
                           else table.render(root))
        lines[first + 1:end] = cache[name].split("\n")
    return "\n".join(lines)


def marker(name: str) -> str:
    """The begin marker of the table ``name`` (what to paste into a doc)."""
    return f"<!-- table: {name} source={','.join(TABLES[name].sources)} -->"


def _stale_docs(root: Path,
                parser: argparse.ArgumentParser | None) -> list[tuple[Path, str]]:
    """(doc, its text with every generated table rebuilt) of each doc that would change."""
    cache: dict[str, str] = {}
    out = []
    for p in doc_files(root):
        text = p.read_text(encoding="utf-8")
        new = rebuild(text, root, str(p.relative_to(root)), cache, parser)
        if new != text:
            out.append((p, new))
    return out


def check_docs(root: str | Path = ".",
               parser: argparse.ArgumentParser | None = None) -> list[str]:
    """The docs whose generated tables differ from their rows: one line per file (none: []).
    ``parser``: the ``cbfinc`` parser, for the CLI reference (see :func:`rebuild`)."""
    root = Path(root)
    return [f"{p.relative_to(root)}: a generated table differs from its rows"
            for p, _ in _stale_docs(root, parser)]


def update_docs(root: str | Path = ".",
                parser: argparse.ArgumentParser | None = None) -> list[Path]:
    """Rewrite the generated tables of every doc in place; returns the files changed.
    ``parser``: the ``cbfinc`` parser, for the CLI reference (see :func:`rebuild`)."""
    changed = []
    for p, new in _stale_docs(Path(root), parser):
        files.write_text(p, new)
        changed.append(p)
    return changed


def used_tables(root: str | Path = ".") -> set[str]:
    """The generator names that some doc uses."""
    root = Path(root)
    return {b[2] for p in doc_files(root)
            for b in _blocks(p.read_text(encoding="utf-8"), str(p))}
