"""Training sweeps over config keys × seeds (``python -m safe_invariance_env.sweep``).

:func:`load_sweep` reads and checks a sweep file, :func:`run_sweep` trains and evaluates
every trial (Ray Tune on the ``ray`` backend, one after another on ``local``) and
:func:`write_comparison` writes the table (CSV, Markdown) and plot comparing them; the
file format is in :mod:`~safe_invariance_env.sweep.search`.
"""

from safe_invariance_env.sweep.search import (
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
