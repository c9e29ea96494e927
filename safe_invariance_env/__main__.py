"""``python -m safe_invariance_env``: the version, the environments and the commands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import gymnasium

from safe_invariance_env import __version__

#: The commands of the project (run from the repository root), one line each.
COMMANDS = (
    ("python train.py", "train PPO behind the shield (Ctrl-C saves, --resume RUN goes on)"),
    ("python evaluate.py", "policies shielded vs unshielded: a table, plots, a video"),
    ("python -m safe_invariance_env.paper", "the paper's Examples 1-3 (Figs. 3 and 5)"),
    ("python -m safe_invariance_env.bench", "what the shield costs on this machine"),
    ("python -m safe_invariance_env.study", "the long Remark 6 study (--backend ray: a cluster)"),
    ("python -m safe_invariance_env.census", "which rows conflict in infeasible steps"),
    ("python -m safe_invariance_env.sweep", "train over config keys × seeds, compare the trials"),
)


def overview() -> str:
    """The text ``python -m safe_invariance_env`` prints."""
    envs = sorted(name for name in gymnasium.registry if name.startswith("SafeInvariance/"))
    width = max(len(command) for command, _ in COMMANDS)
    lines = [
        f"safe_invariance_env {__version__}: invariance control (Kimmel & Hirche, T-RO 2017)"
        " as a safety shield",
        "",
        "environments (gymnasium.make; importing safe_invariance_env registers them):",
        *(f"  {name}" for name in envs),
        "",
        "commands (each takes --help):",
        *(f"  {command.ljust(width)}  {what}" for command, what in COMMANDS),
        "",
        "docs: README.md in the repository root (quick start, training, evaluation, the paper)",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    argparse.ArgumentParser(
        prog="python -m safe_invariance_env",
        description="Print the version, the registered environments and the commands.",
    ).parse_args(argv)
    print(overview())
    return 0


if __name__ == "__main__":
    sys.exit(main())
