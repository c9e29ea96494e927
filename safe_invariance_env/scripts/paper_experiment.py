"""``evaluate.py --preset paper-experiment``: prints the paper experiment's table.

The experiment itself (trials, options, figures) is :mod:`safe_invariance_env.evaluation.paper`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from safe_invariance_env.evaluation import COMPACT_COLUMNS, Column, markdown_table
from safe_invariance_env.evaluation.paper import run_paper_experiment


def run_preset(
    folder: Path,
    workers: int,
    json_path: Path | None,
    columns: Sequence[Column] = COMPACT_COLUMNS,
) -> int:
    """Run both trials, print the table and the Fig. 8–9 numbers, write figures and JSON."""
    rows = run_paper_experiment(folder, workers)
    print(markdown_table(rows, columns))
    for row in rows:
        if "max_phi" in row:
            print(
                f"{row['policy']}: shielded max Φ = {row['max_phi']:+.2e}, "
                f"max deviation after 1 s = {row['max_deviation']:.3f} m"
            )
    print(f"wrote {folder}/paper_no_contact.png and {folder}/paper_pushes.png")
    if json_path:
        json_path.write_text(json.dumps({"preset": "paper-experiment", "results": rows}, indent=2))
        print(f"wrote {json_path}")
    return 0
