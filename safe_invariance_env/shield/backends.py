"""Which implementation runs the shield's per-step math: ``"compiled"`` or ``"numpy"``.

``"compiled"`` (the default) runs the step as numba kernels (``shield/compiled/``), compiled
once per machine into numba's cache; ``"numpy"`` is the readable reference
(``torque_shield.py``, ``constraints/``, ``core/``). Both give the same answers to
round-off. The default can be set for a whole process with the environment variable
``SAFE_INVARIANCE_BACKEND=numpy`` (e.g. to run the test suite on the reference). Without
numba the package runs on ``"numpy"`` and says so once.
"""

from __future__ import annotations

import functools
import importlib
import os
import warnings
from types import ModuleType

from safe_invariance_env.core.validation import InvalidInputError

BACKENDS = ("compiled", "numpy")
DEFAULT_BACKEND = "compiled"
#: Environment variable that sets the default backend of every shield in the process.
BACKEND_VARIABLE = "SAFE_INVARIANCE_BACKEND"
_warned = False


@functools.cache
def compiled_unavailable() -> str | None:
    """Why the compiled backend cannot run here (numba or MuJoCo's library missing), or None."""
    try:
        importlib.import_module("safe_invariance_env.shield.compiled.compiled_shield")
    except (ImportError, OSError) as error:
        return f"{type(error).__name__}: {error}"
    return None


def requested_backend(backend: str | None) -> str:
    """The backend asked for: ``backend``, or the process default when None (whether or
    not it can run here)."""
    return os.environ.get(BACKEND_VARIABLE, DEFAULT_BACKEND) if backend is None else backend


def resolve_backend(backend: str | None) -> str:
    """The backend a shield runs: ``backend``, or the process default when None.

    Raises InvalidInputError for a name not in :data:`BACKENDS`. ``"compiled"`` without a
    working numba falls back to ``"numpy"`` with one warning per process naming the reason.
    """
    source = f"{BACKEND_VARIABLE}={os.environ.get(BACKEND_VARIABLE)!r}"
    name = os.environ.get(BACKEND_VARIABLE, DEFAULT_BACKEND) if backend is None else backend
    if name not in BACKENDS:
        where = f" (from {source})" if backend is None else ""
        raise InvalidInputError(
            f"backend: expected one of {', '.join(map(repr, BACKENDS))}, got {name!r}{where}"
        )
    if name == "compiled":
        reason = compiled_unavailable()
        if reason is not None:
            global _warned
            if not _warned:
                warnings.warn(
                    f"safe_invariance_env: the compiled shield backend is unavailable "
                    f"({reason}); running the numpy backend (pip install numba>=0.68 for speed)",
                    RuntimeWarning,
                    stacklevel=3,
                )
                _warned = True
            return "numpy"
    return name


@functools.cache
def compiled_module(name: str, first_kernel: str) -> ModuleType | None:
    """The numba kernel module ``name`` (its stale caches dropped, keyed on
    ``first_kernel``), or None if numba cannot run here. Modules of every layer load their
    kernels through this one switch (``shield.compiled``, ``wrappers.shield_loop_kernels``,
    ``envs.panda_kernels``)."""
    if compiled_unavailable() is not None:
        return None
    try:
        return importlib.import_module(name)
    except (ImportError, OSError):
        return None


def kernels_of(name: str, first_kernel: str) -> ModuleType:
    """:func:`compiled_module` for code that runs only where the compiled kernels can run
    (its object was built with :func:`use_compiled` true)."""
    module = compiled_module(name, first_kernel)
    assert module is not None, f"{name}: the compiled kernels are unavailable here"
    return module


def use_compiled() -> bool:
    """Whether new envs, humans and premise monitors run compiled kernels (else numpy):
    numba works here and ``SAFE_INVARIANCE_BACKEND`` is not ``numpy`` (the same switch as the
    shields' default backend, so one variable runs everything on the numpy reference; both
    give bitwise the same results). Objects keep the answer, not the module, so that they
    stay picklable and copyable."""
    return os.environ.get(BACKEND_VARIABLE) != "numpy" and compiled_unavailable() is None
