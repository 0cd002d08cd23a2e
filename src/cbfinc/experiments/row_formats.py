"""Every shipped row format's schema in one place, and their field tables for the docs.

The schemas themselves are declared next to their writers (:data:`.table1_rows.ROW_SCHEMA`,
:data:`.arena.ROW_SCHEMA`, :data:`.controller_bench.ROW_SCHEMA`,
:data:`.mbm_bench.ROW_SCHEMA`); this module lists them for
the readers that take a rows file of any format (``cbfinc view --row``, the row regression)
and renders each one's field table for docs/formats.md (``cbfinc docs tables``), so the
documented rules are the checked ones.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cbfinc.infra.row_schema import RowSchema

#: The module that declares each format's schema (``ROW_SCHEMA``), by format kind.
SCHEMA_SOURCES = {
    "table1": "src/cbfinc/experiments/table1_rows.py",
    "arena": "src/cbfinc/experiments/arena.py",
    "controller": "src/cbfinc/experiments/controller_bench.py",
    "mbm": "src/cbfinc/experiments/mbm_bench.py",
}


def row_schemas() -> dict[str, RowSchema]:
    """The schema of every row format, by kind (``"table1"``, ``"arena"``, ``"controller"``).

    Imported when asked: the arena and the controller bench pull in their planners' modules.
    """
    from cbfinc.experiments import arena, controller_bench, mbm_bench, table1_rows

    return {"table1": table1_rows.ROW_SCHEMA, "arena": arena.ROW_SCHEMA,
            "controller": controller_bench.ROW_SCHEMA, "mbm": mbm_bench.ROW_SCHEMA}


def schema_table(kind: str) -> Callable[[Path], str]:
    """The doc-table generator of format ``kind``'s fields (:meth:`RowSchema.field_table`)."""

    def render(root: Path) -> str:
        return row_schemas()[kind].field_table()

    return render
