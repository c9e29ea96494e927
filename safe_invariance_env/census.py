"""Deprecated alias of :mod:`safe_invariance_env.cli.census` (moved in 0.2.0; see CHANGELOG.md).

``python -m safe_invariance_env.census`` still runs the command, with a deprecation warning.
"""

import sys

from safe_invariance_env._compat import forward_module

__getattr__ = forward_module(__name__, "safe_invariance_env.cli.census")

if __name__ == "__main__":
    sys.exit(__getattr__("main")())
