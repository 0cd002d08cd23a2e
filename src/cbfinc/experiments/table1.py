"""Table I of the paper (state-based setting): RRT vs sCBF-INC-RRT on the easy / hard sets.

The public names of the three parts, in one place (what ``cbfinc bench table1`` uses):

* :mod:`.table1_trials`: settings, the trial list, one trial, the resumable run;
* :mod:`.table1_rows`: the row format, its validating reader;
* :mod:`.table1_report`: summaries, paired statistics, Markdown, CSV and the plot.
"""

from cbfinc.experiments.table1_report import (
    PAPER_TABLE1,
    Table1Cell,
    Table1Comparison,
    Table1Summary,
    format_csv,
    format_markdown,
    plot_table1,
    summarise,
    write_report,
)
from cbfinc.experiments.table1_rows import (
    ROW_FORMAT,
    ROW_SCHEMA,
    ROWS_FILE,
    TIMING_FIELDS,
    VALIDATORS,
    Trial,
    read_rows,
    trial_key,
)
from cbfinc.experiments.table1_trials import (
    Table1Run,
    Table1Settings,
    check_models,
    load_table1_problem_set,
    order_trials,
    problem_hash,
    run_table1,
    run_trial,
)
from cbfinc.methods import TABLE1_METHODS

__all__ = [
    "PAPER_TABLE1", "ROWS_FILE", "ROW_FORMAT", "ROW_SCHEMA", "TABLE1_METHODS", "TIMING_FIELDS",
    "VALIDATORS", "Table1Cell", "Table1Comparison", "Table1Run", "Table1Settings", "Table1Summary",
    "Trial", "check_models", "format_csv", "format_markdown", "load_table1_problem_set",
    "order_trials", "plot_table1", "problem_hash", "read_rows", "run_table1", "run_trial",
    "summarise", "trial_key", "write_report",
]
