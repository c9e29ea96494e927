"""The decorator of every compiled kernel, ``@kernel``, and the freshness of its disk cache.

Kernels live beside the numpy code they mirror (a constraint type's compiled rows in its
own module, for instance) and are written in the subset of Python and numpy that numba
compiles. ``@kernel`` compiles a function with numba in nopython mode at its first call
and caches it on disk; without numba it leaves the function as it is, so the modules
import and the package runs on its numpy backend.

**Stale caches.** numba keys a cached kernel on its own source file only, but a kernel
embeds the kernels it calls from other files: after an edit of ``constraints/sphere.py``
the cached ``shield.compiled.registry.block_rows`` would still load and run the old sphere
rows. So each kernel module's cache is stamped with a SHA-256 over every file in
:data:`KERNEL_SOURCES`, and when a module's first kernel is decorated (at its import,
before any of its kernels can run) a cache stamped with other sources is removed.
``tests/test_kernel_cache.py`` checks that every module defining kernels is listed.
"""

from __future__ import annotations

import functools
import hashlib
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])
logger = logging.getLogger(__name__)

_njit: Callable[..., Any] | None
try:
    from numba import njit as _njit
except ImportError:  # the numpy backend needs no numba
    _njit = None

_PACKAGE = Path(__file__).resolve().parent
#: Every file whose functions are compiled into a cached kernel (relative to the package).
KERNEL_SOURCES = (
    "_jit.py",
    "shield/compiled/*.py",
    "constraints/*.py",
    "wrappers/*_kernels.py",
    "wrappers/loop_layout.py",  # constants the kernels freeze at compile time
    "envs/panda_kernels.py",
)
_checked: set[tuple[Path, str]] = set()


@functools.cache
def kernel_sources_digest() -> str:
    """SHA-256 of every file of :data:`KERNEL_SOURCES`, in sorted order."""
    digest = hashlib.sha256()
    for path in kernel_source_files():
        digest.update(path.relative_to(_PACKAGE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def kernel_source_files() -> list[Path]:
    """The files :data:`KERNEL_SOURCES` names."""
    return sorted({path for pattern in KERNEL_SOURCES for path in _PACKAGE.glob(pattern)})


def cache_index(dispatcher: Any) -> Path | None:
    """numba's on-disk index of a cached kernel (it exists once the kernel was compiled),
    or None if numba's cache layout is unknown."""
    try:
        return Path(dispatcher._cache._cache_file._index_path)
    except AttributeError:
        return None


def drop_stale_cache(dispatcher: Any, digest: str | None = None) -> None:
    """Remove the cached kernels of ``dispatcher``'s module if they were built from other
    kernel sources than ``digest`` (default: the installed ones), then stamp the cache."""
    index = cache_index(dispatcher)
    if index is None:
        return
    folder, stem = index.parent, Path(dispatcher.py_func.__code__.co_filename).stem
    digest = digest or kernel_sources_digest()
    stamp = folder / f"{stem}.kernel-sources.sha256"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    stale = [*folder.glob(f"{stem}.*.nbi"), *folder.glob(f"{stem}.*.nbc")]
    try:
        for path in stale:
            path.unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError as error:  # a read-only cache: numba falls back to compiling anyway
        logger.debug("could not refresh the kernel cache in %s: %s", folder, error)
        return
    if stale:
        logger.info("dropped %d cached kernels of %s built from other sources", len(stale), stem)


def kernel(function: F) -> F:
    """``function`` compiled by numba in nopython mode at its first call, cached on disk;
    its module's stale caches dropped first (see the module docstring)."""
    if _njit is None:
        return function
    dispatcher = _njit(cache=True)(function)
    index = cache_index(dispatcher)
    key = (index.parent, Path(function.__code__.co_filename).stem) if index else None
    if key is not None and key not in _checked:
        _checked.add(key)
        drop_stale_cache(dispatcher)
    return dispatcher  # a numba Dispatcher, called like ``function``
