"""Table I rows (``cbfinc.table1_row`` v1): the trial key and the row schema.

One row per finished trial, one JSON object per line (see docs/formats.md, whose field table
is generated from :data:`ROW_SCHEMA`). :func:`read_rows` is the schema's reader
(:mod:`cbfinc.infra.row_schema`): every field checked, a bad complete line refused with
``<file>: line N: <field>: must be …, got …``, a torn last line (a write cut short) ignored,
rows returned sorted by trial key (:func:`row_order`), so what a run leaves never depends on
the order its trials finished in.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from cbfinc.infra.row_keys import row_key
from cbfinc.infra.row_schema import PROVENANCE_FIELDS, Field, RowSchema, exactly_when
from cbfinc.methods import TABLE1_METHODS
from cbfinc.planning.extensions import END_CAUSES
from cbfinc.planning.problem import SET_NAMES
from cbfinc.planning.result import STOP_REASONS
from cbfinc.robots import robot_names

VALIDATORS = ("discrete", "certified")
ROWS_FILE = "rows.jsonl"
ROW_FORMAT = "cbfinc.table1_row"
ROW_VERSION = 1
#: Row fields measured on the clock: they differ between two runs of the same trial, so they are
#: left out whenever rows of two runs are compared.
TIMING_FIELDS = ("planning_time", "online_time", "wall_time", "finished_utc")


class Trial(NamedTuple):
    """One planning query of the table; also the key of its row."""

    robot: str
    difficulty: str
    index: int  # type: ignore[assignment]  # shadows tuple.index: the rows' own name
    method: str
    seed: int


#: The :class:`Trial` a (validated) row belongs to.
trial_key = row_key(Trial)


def row_order(trial: Trial) -> tuple:
    """Sort key of a trial: problem index, seed, robot, difficulty, method (the order in which
    :func:`~cbfinc.experiments.table1_trials.order_trials` runs them)."""
    return (trial.index, trial.seed, trial.robot, trial.difficulty, trial.method)


# ------------------------------------------------------------------------------ the schema
def _extension_counts(ext: Any) -> bool:
    """``extensions``: ``{counts: {cause: n}, steps: {cause: n}, from_root: n}``."""

    def counts(v: Any) -> bool:
        return (isinstance(v, dict) and set(v) == set(END_CAUSES)
                and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0
                        for x in v.values()))

    fr = ext.get("from_root") if isinstance(ext, dict) else None
    return (isinstance(ext, dict) and counts(ext.get("counts")) and counts(ext.get("steps"))
            and not isinstance(fr, bool) and isinstance(fr, int) and fr >= 0)


#: The ``cbfinc.table1_row`` v1 schema (docs/formats.md, "Table I rows"): every field a report,
#: a resume or the viewer reads, and the rest of what a trial records, so that no damaged row
#: passes unnoticed.
ROW_SCHEMA: RowSchema[Trial] = RowSchema(
    ROW_FORMAT, ROW_VERSION, (
        Field("robot", "choice", "the robot", choices=robot_names),
        Field("difficulty", "choice", "the problem set (easy, hard, a family, FAMILY-tune)",
              choices=SET_NAMES),
        Field("index", "int", "problem index in the set", low=0),
        Field("method", "choice", "the Table I method", choices=TABLE1_METHODS),
        Field("seed", "int", "trial seed", low=0),
        Field("success", "bool", "the paper's criterion: a node within 0.2 rad of the "
              "goal, safe at 2 cm"),
        Field("explored_nodes", "int", "extension attempts, successful or not", low=0),
        Field("planning_time", "float", "wall_time - online_time of the query [s]", low=0),
        Field("online_time", "float", "time in observation and controller calls [s]", low=0),
        Field("wall_time", "float", "wall-clock time of the query [s]", low=0),
        Field("path_duration", "float", "duration of the path, ending at that node [s]", low=0,
              nullable=True),
        Field("max_explored", "int", "the robot's exploration limit", low=1),
        Field("validator", "choice", "the edge validator (`--validator`)", choices=VALIDATORS),
        Field("problem_id", "str", "the problem's id"),
        Field("stop_reason", "choice", "why the planner stopped", choices=STOP_REASONS),
        Field("tree_size", "int", "nodes in the tree at the end, root included", low=1),
        Field("collision_checks", "int", "state checks made", low=0),
        Field("goal_distance", "float", "the final goal error (up to 0.2 on success) [rad]",
              low=0),
        Field("rng_seed", "int_list", "the planner's seed stream ([seed, index])", low=0),
        Field("extensions", "custom", "how the extension attempts ended, per cause (absent in "
              "rows written before it existed)", nullable=True, absent_ok=True,
              test=_extension_counts, must="{counts: {cause: n}, steps: {cause: n}, "
              "from_root: n} over the causes " + ", ".join(END_CAUSES)),
        *PROVENANCE_FIELDS,
    ), trial_key, row_order, rules=(exactly_when("path_duration"),))

#: The validated rows of a ``rows.jsonl`` (or ``.jsonl.gz``), sorted by trial
#: (:meth:`~cbfinc.infra.row_schema.RowSchema.read`).
read_rows = ROW_SCHEMA.read
