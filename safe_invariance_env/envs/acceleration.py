"""Whether the env's per-physics-step code runs compiled (``envs/kernels.py``) or in numpy.

Compiled when numba works and ``SAFE_INVARIANCE_BACKEND`` is not ``numpy`` (the same switch
as the shield's default backend, so one variable runs everything on the numpy reference).
Both give bitwise the same results.
"""

from __future__ import annotations

import functools
import importlib
import os
from types import ModuleType

from safe_invariance_env.shield.backends import BACKEND_VARIABLE, compiled_unavailable


@functools.cache
def loaded_kernels() -> ModuleType | None:
    """The compiled env kernels module, or None if numba cannot run here."""
    if compiled_unavailable() is not None:
        return None
    try:
        kernels = importlib.import_module("safe_invariance_env.envs.kernels")
    except (ImportError, OSError):
        return None
    from safe_invariance_env.shield.compiled.cache import drop_stale_cache

    drop_stale_cache(kernels, "env_substeps")
    return kernels


def use_env_kernels() -> bool:
    """Whether a new env (or human) runs the compiled kernels (else the numpy code).

    Objects keep the answer, not the module, so that they stay picklable and copyable.
    """
    return os.environ.get(BACKEND_VARIABLE) != "numpy" and loaded_kernels() is not None
