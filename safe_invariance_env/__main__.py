"""``python -m safe_invariance_env``: the version, the environments and the commands.

Installed as ``safe-invariance``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import gymnasium

from safe_invariance_env import __version__
from safe_invariance_env.cli.common import SCRIPTS, program

#: The commands of the project as they are run (from the repository root), one line each.
COMMANDS = (
    ("python train.py", "train PPO behind the shield (Ctrl-C saves, --resume RUN goes on)"),
    ("python evaluate.py", "policies shielded vs unshielded: a table, plots, a video"),
    ("python -m agents.sweep", "train over config keys × seeds, compare the trials"),
    ("python -m safe_invariance_env.paper", "the paper's Examples 1-3 (Figs. 3 and 5)"),
    ("python -m safe_invariance_env.bench", "what the shield costs on this machine"),
    (
        "python -m safe_invariance_env.cli.study",
        "the long Remark 6 study (--backend ray: a cluster)",
    ),
    ("python -m safe_invariance_env.cli.census", "which rows conflict in infeasible steps"),
)


def _python_m(entry_point: str) -> str:
    """``module:function`` → the ``python -m`` command that runs the same ``main``."""
    module = entry_point.partition(":")[0]
    return f"python -m {module.removesuffix('.__main__')}"


def overview() -> str:
    """The text ``python -m safe_invariance_env`` prints."""
    envs = sorted(name for name in gymnasium.registry if name.startswith("SafeInvariance/"))
    width = max(len(command) for command, _ in COMMANDS)
    script_width = max(len(script) for script in SCRIPTS)
    lines = [
        f"safe_invariance_env {__version__}: invariance control (Kimmel & Hirche, T-RO 2017)"
        " as a safety shield",
        "",
        "environments (gymnasium.make; importing safe_invariance_env registers them):",
        *(f"  {name}" for name in envs),
        "",
        "commands (run from the repository root; each takes --help):",
        *(f"  {command.ljust(width)}  {what}" for command, what in COMMANDS),
        "",
        "the library's commands as console scripts (pip install -e . installs them):",
        *(
            f"  {script.ljust(script_width)}  = {_python_m(target)}"
            for script, target in SCRIPTS.items()
        ),
        "",
        "docs: README.md in the repository root (quick start, examples, results), and docs/ "
        "(the guarantee, the shield, your own env, training, benchmarks)",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print :func:`overview`; exit status 0."""
    argparse.ArgumentParser(
        prog=program("safe_invariance_env.__main__"),
        description="Print the version, the registered environments and the commands.",
    ).parse_args(argv)
    print(overview())
    return 0


if __name__ == "__main__":
    sys.exit(main())
