"""The options the commands share, and the one way a command's ``main`` runs.

A shared option means the same in every command that takes it:

- ``--set KEY=VALUE ...`` (:func:`add_overrides`): repeatable, values read as YAML,
  ``a.b=1`` sets one key of a section; checked by the command (``cli.config``);
- ``--json PATH`` (:func:`add_json`, :func:`write_json`): the command's report;
- ``--backend local|ray``, ``--address``, ``--workers`` (:func:`add_backend`,
  :func:`backend_of`): where jobs run (:mod:`~safe_invariance_env.execution`);
- ``--quiet``, alias ``--no-progress`` (:func:`add_progress`): no progress bars.

:func:`run` runs a command's body and turns a :class:`SafeInvarianceError` into one line
``<prog>: error: <message>`` on stderr and exit status 2, the format and status argparse
gives a bad argument. :data:`SCRIPTS` are the library's console scripts; :func:`program`
names a command as the user ran it, for its usage and error lines.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from safe_invariance_env.cli.config import PositiveInt, argument_type
from safe_invariance_env.errors import SafeInvarianceError
from safe_invariance_env.execution import ADDRESS_HELP, BACKENDS, Backend

__all__ = [
    "SCRIPTS",
    "add_backend",
    "add_json",
    "add_overrides",
    "add_progress",
    "backend_of",
    "program",
    "run",
    "stderr_line",
    "write_json",
]

#: The library's console scripts (``[project.scripts]`` of pyproject.toml, tested to be the
#: same): name → ``module:function``. The commands of ``agents/`` are not installed.
SCRIPTS = {
    "safe-invariance": "safe_invariance_env.__main__:main",
    "safe-invariance-paper": "safe_invariance_env.paper.__main__:main",
    "safe-invariance-bench": "safe_invariance_env.bench.__main__:main",
    "safe-invariance-study": "safe_invariance_env.cli.study:main",
    "safe-invariance-census": "safe_invariance_env.cli.census:main",
}


def program(module: str) -> str:
    """The name of ``module``'s command in its usage and error lines: the console script's
    when the process runs as that script (e.g. ``safe-invariance-study``), else
    ``python -m <module>`` (a package for its ``__main__``)."""
    script = Path(sys.argv[0]).stem if sys.argv and sys.argv[0] else ""
    if SCRIPTS.get(script, "").partition(":")[0] == module:
        return script
    return f"python -m {module.removesuffix('.__main__')}"


def add_overrides(parser: argparse.ArgumentParser, help: str) -> None:
    """``--set KEY=VALUE ...`` into ``args.set`` (a list of strings; repeated ``--set``
    options add up), for the command to parse and check."""
    parser.add_argument(
        "--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE", help=help
    )


def add_json(parser: argparse.ArgumentParser, help: str, default: Path | None = None) -> None:
    """``--json PATH`` into ``args.json`` (a :class:`~pathlib.Path`, or ``default``)."""
    parser.add_argument("--json", type=Path, default=default, metavar="PATH", help=help)


def add_backend(
    parser: argparse.ArgumentParser, backend_help: str, workers_help: str, workers: int = 2
) -> None:
    """``--backend local|ray``, ``--address`` (a Ray cluster) and ``--workers N`` (jobs at
    once on this machine, >= 1, refused while parsing); :func:`backend_of` checks them
    together."""
    parser.add_argument("--backend", choices=BACKENDS, default="local", help=backend_help)
    parser.add_argument("--address", help=ADDRESS_HELP)
    parser.add_argument(
        "--workers", type=argument_type(PositiveInt), default=workers, help=workers_help
    )


def backend_of(args: argparse.Namespace) -> Backend:
    """The :class:`Backend` of :func:`add_backend`'s options; :class:`ConfigError` for an
    address without ``--backend ray``."""
    return Backend(args.backend, args.workers, args.address)


def add_progress(parser: argparse.ArgumentParser, help: str = "no progress bar") -> None:
    """``--quiet`` (or ``--no-progress``) sets ``args.progress`` to False."""
    parser.add_argument(
        "--quiet", "--no-progress", dest="progress", action="store_false", help=help
    )


def write_json(path: Path, document: Any, default: Callable[[Any], Any] | None = None) -> None:
    """Write ``document`` as indented JSON to ``path`` (``default`` as in
    :func:`json.dumps`) and print ``wrote <path>``."""
    path.write_text(json.dumps(document, indent=2, default=default))
    print(f"wrote {path}")


def stderr_line(prog: str, text: str) -> None:
    """``<prog>: <text>`` on stderr."""
    print(f"{prog}: {text}", file=sys.stderr)


def run(prog: str, body: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """``body(args)``'s exit status; a :class:`SafeInvarianceError` it raises (bad input,
    a failed check) becomes ``<prog>: error: <message>`` on stderr and status 2."""
    try:
        return body(args)
    except SafeInvarianceError as error:
        stderr_line(prog, f"error: {error}")
        return 2
