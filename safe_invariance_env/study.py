"""Deprecated alias of :mod:`safe_invariance_env.cli.study` (moved in 0.2.0; see CHANGELOG.md).

``python -m safe_invariance_env.study`` still runs the command, with a deprecation warning.
"""

import sys

from safe_invariance_env._compat import forward_module

__getattr__ = forward_module(__name__, "safe_invariance_env.cli.study")

if __name__ == "__main__":
    sys.exit(__getattr__("main")())
