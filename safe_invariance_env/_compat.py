"""Deprecated import paths: modules and names that moved in 0.2.0 forward to their new home.

Each old module is a few lines calling :func:`forward_module`; it warns once per import
(``DeprecationWarning``, attributed to the importing code, not to importlib) and then
resolves every attribute from the new module, so ``from old.path import Name`` keeps
working until the alias is removed (see CHANGELOG.md).
"""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Callable
from types import FrameType
from typing import Any


def _caller_stacklevel(old: str) -> int:
    """``stacklevel`` for :func:`warnings.warn` in :func:`warn_moved` that names the code
    importing ``old``: frames of this module, of importlib and of ``old`` itself are skipped."""
    level = 2
    frame: FrameType | None = sys._getframe(2)
    while frame is not None:
        module = frame.f_globals.get("__name__", "")
        if not (
            frame.f_code.co_filename.startswith("<frozen ")
            or module in (__name__, old)
            or module.startswith("importlib")
        ):
            break
        frame, level = frame.f_back, level + 1
    return level


def warn_moved(old: str, new: str) -> None:
    """One DeprecationWarning saying that ``old`` is now ``new``."""
    warnings.warn(
        f"{old} moved to {new} in safe_invariance_env 0.2.0; import it from there "
        "(the old path will be removed)",
        DeprecationWarning,
        stacklevel=_caller_stacklevel(old),
    )


def forward_module(old: str, new: str) -> Callable[[str], Any]:
    """Warn that module ``old`` moved to ``new``; return the ``__getattr__`` for ``old``."""
    warn_moved(old, new)
    target = importlib.import_module(new)

    def __getattr__(name: str) -> Any:
        try:
            return getattr(target, name)
        except AttributeError:
            raise AttributeError(
                f"module {old!r} (now {new!r}) has no attribute {name!r}"
            ) from None

    return __getattr__


def forward_names(old: str, names: dict[str, str]) -> Callable[[str], Any]:
    """The ``__getattr__`` of a package whose names ``names`` (name → new module) moved:
    each access warns and resolves the name from its new module."""

    def __getattr__(name: str) -> Any:
        if name not in names:
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        warn_moved(f"{old}.{name}", f"{names[name]}.{name}")
        return getattr(importlib.import_module(names[name]), name)

    return __getattr__
