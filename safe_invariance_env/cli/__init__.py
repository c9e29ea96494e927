"""The library's command lines and the layer they share.

:mod:`~safe_invariance_env.cli.common` holds the options every command takes the same way
(``--set``, ``--json``, ``--backend``/``--address``/``--workers``, ``--quiet``) and
:func:`~safe_invariance_env.cli.common.run`, which turns a package error into one line
on stderr and exit status 2; :mod:`~safe_invariance_env.cli.config` reads YAML configs
with checked ``--set`` overrides. Each command module has a ``main(argv)``. The commands
of what learns (``train.py``, ``evaluate.py``, ``python -m agents.sweep``) live in the
repository's ``agents/`` folder.
"""
