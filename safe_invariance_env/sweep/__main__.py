"""``python -m safe_invariance_env.sweep SWEEP.yaml``: train and compare a sweep's trials.

    python -m safe_invariance_env.sweep configs/sweep.yaml                  # here, in turn
    python -m safe_invariance_env.sweep configs/sweep.yaml --backend ray    # Ray Tune, local
    python -m safe_invariance_env.sweep configs/sweep.yaml --backend ray --address auto

Prints the comparison table and writes ``runs/<name>/trials.{csv,md,png}`` next to the
trials' run folders. Exit status 1 if a trial failed (the others' table is still written),
2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from safe_invariance_env.config import PositiveInt, argument_type, parse_overrides
from safe_invariance_env.errors import JobsFailedError, SafeInvarianceError
from safe_invariance_env.execution import ADDRESS_HELP, BACKENDS, Backend
from safe_invariance_env.sweep import load_sweep, run_sweep, write_comparison


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m safe_invariance_env.sweep",
        description="Train PPO over a grid or random search of config keys × seeds.",
    )
    parser.add_argument("sweep", type=Path, help="sweep YAML (format: safe_invariance_env.sweep)")
    parser.add_argument(
        "--set",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=VALUE",
        help="override config keys of every trial, e.g. total_timesteps=20000",
    )
    parser.add_argument("--runs-dir", help="where the sweep's folder goes (default: runs_dir)")
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: trials one after another here; ray: Ray Tune (pip install -e '.[ray]')",
    )
    parser.add_argument(
        "--address",
        help=ADDRESS_HELP,
    )
    parser.add_argument(
        "--workers", type=argument_type(PositiveInt), default=2, help="CPUs of a local Ray"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar (local)")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    status = 0
    try:
        backend = Backend(args.backend, args.workers, args.address)
        sweep = load_sweep(args.sweep, parse_overrides(args.set), args.runs_dir)
        try:
            records = run_sweep(sweep, backend, progress=not args.quiet)
        except JobsFailedError as error:
            print(f"sweep: {error}", file=sys.stderr)
            records, status = [r for r in error.results if r is not None], 1
        if records:
            csv_path, markdown_path, plot_path = write_comparison(sweep, records)
            print(markdown_path.read_text(), end="")
            print(f"wrote {csv_path}, {markdown_path} and {plot_path}")
    except SafeInvarianceError as error:
        print(f"sweep: error: {error}", file=sys.stderr)
        return 2
    return status


if __name__ == "__main__":
    sys.exit(main())
