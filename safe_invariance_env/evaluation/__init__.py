"""Evaluation as a library: episodes of policies shielded vs unshielded, rows, table, figures.

:func:`evaluate` runs policies × settings on paired seeds and returns result rows
(:data:`RESULT_KEYS`) and the episodes; :func:`markdown_table` formats the rows
(every column, :data:`COLUMNS`, or the default few, :data:`COMPACT_COLUMNS`);
:mod:`~safe_invariance_env.evaluation.plots` and :mod:`~safe_invariance_env.evaluation.video`
draw them; :mod:`~safe_invariance_env.evaluation.separation` reads the runs in ISO/TS
15066's terms (:func:`separation_table`); :func:`shield_latency` reads the shield's time
per physics step of a run (p50 / p99 / max); :mod:`~safe_invariance_env.paper.experiment` is
the paper's experiment (Sec. V).
``evaluate.py`` is the command line over this.
"""

from safe_invariance_env.evaluation.episodes import (
    COLUMNS,
    COMPACT_COLUMNS,
    RESULT_KEYS,
    Column,
    Episode,
    Job,
    column_help,
    env_options_for,
    evaluate,
    markdown_table,
    run_job,
    shield_latency,
    summarize,
)
from safe_invariance_env.evaluation.separation import separation_table

__all__ = [
    "COLUMNS",
    "COMPACT_COLUMNS",
    "RESULT_KEYS",
    "Column",
    "Episode",
    "Job",
    "column_help",
    "env_options_for",
    "evaluate",
    "markdown_table",
    "run_job",
    "separation_table",
    "shield_latency",
    "summarize",
]
