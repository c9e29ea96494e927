"""``python -m agents.sweep SWEEP.yaml``: train and compare a sweep's trials.

    python -m agents.sweep configs/sweep.yaml                  # here, in turn
    python -m agents.sweep configs/sweep.yaml --backend ray    # Ray Tune, local
    python -m agents.sweep configs/sweep.yaml --backend ray --address auto

Prints the comparison table and writes ``runs/<name>/trials.{csv,md,png}`` next to the
trials' run folders. Exit status 1 if a trial failed (the others' table is still written),
2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.sweep import load_sweep, run_sweep, write_comparison
from safe_invariance_env.cli.common import (
    add_backend,
    add_overrides,
    add_progress,
    backend_of,
    program,
    run,
    stderr_line,
)
from safe_invariance_env.cli.config import parse_overrides
from safe_invariance_env.errors import JobsFailedError

#: The module ``python -m`` runs (``__name__`` is ``"__main__"`` then).
MODULE = "agents.sweep.__main__"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=program(MODULE),
        description="Train PPO over a grid or random search of config keys × seeds.",
    )
    parser.add_argument("sweep", type=Path, help="sweep YAML (format: agents.sweep)")
    add_overrides(parser, "override config keys of every trial, e.g. total_timesteps=20000")
    parser.add_argument("--runs-dir", help="where the sweep's folder goes (default: runs_dir)")
    add_backend(
        parser,
        backend_help="local: trials one after another here; ray: Ray Tune "
        "(pip install -e '.[ray]')",
        workers_help="CPUs of a local Ray",
    )
    add_progress(parser, "no progress bar (local)")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the sweep and print its table; exit status 0, 1 if a trial failed, 2 on bad
    input."""
    return run(program(MODULE), _sweep, parse_args(argv))


def _sweep(args: argparse.Namespace) -> int:
    """Train every trial, then print and write the comparison of those that finished."""
    backend = backend_of(args)
    sweep = load_sweep(args.sweep, parse_overrides(args.set), args.runs_dir)
    status = 0
    try:
        records = run_sweep(sweep, backend, progress=args.progress)
    except JobsFailedError as error:
        stderr_line(program(MODULE), str(error))
        records, status = [r for r in error.results if r is not None], 1
    if records:
        csv_path, markdown_path, plot_path = write_comparison(sweep, records)
        print(markdown_path.read_text(), end="")
        print(f"wrote {csv_path}, {markdown_path} and {plot_path}")
    return status


if __name__ == "__main__":
    sys.exit(main())
