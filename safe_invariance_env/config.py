"""Deprecated alias of :mod:`safe_invariance_env.cli.config`.

Moved in 0.2.0 (CHANGELOG.md); importing this module warns once.
"""

from safe_invariance_env._compat import forward_module

__getattr__ = forward_module(__name__, "safe_invariance_env.cli.config")
