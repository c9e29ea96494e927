"""Training sweeps over config keys × seeds (``python -m agents.sweep``).

:func:`load_sweep` reads and checks a sweep file, :func:`run_sweep` trains and evaluates
every trial (Ray Tune on the ``ray`` backend, one after another on ``local``) and
:func:`write_comparison` writes the table (CSV, Markdown) and plot comparing them; the
file format is in :mod:`~agents.sweep.search`.
"""

from agents.sweep.search import (
    RECORD_KEYS,
    Sweep,
    load_sweep,
    run_sweep,
    run_trial,
    trial_name,
    write_comparison,
)

__all__ = [
    "RECORD_KEYS",
    "Sweep",
    "load_sweep",
    "run_sweep",
    "run_trial",
    "trial_name",
    "write_comparison",
]
