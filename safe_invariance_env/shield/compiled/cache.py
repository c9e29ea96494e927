"""Stale numba caches of kernels that call kernels in another file, dropped before use.

numba keys each cached kernel on its own source file only: when ``shield/compiled/
kernels.py`` changes, the cached ``envs/kernels.py::env_substeps`` that inlines it would
still load, and run the old shield. Before a kernel module's first call, its cache folder's
files for that module are removed if they were written from other kernel sources than
the installed ones (a SHA-256 over every file in :data:`KERNEL_SOURCES`, kept beside them).
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from types import ModuleType

logger = logging.getLogger(__name__)

_PACKAGE = Path(__file__).resolve().parents[2]
#: Every file whose numba functions are compiled into a cached kernel.
KERNEL_SOURCES = (
    _PACKAGE / "shield" / "compiled" / "kernels.py",
    _PACKAGE / "shield" / "compiled" / "mujoco_api.py",
    _PACKAGE / "envs" / "kernels.py",
)


def kernel_sources_digest() -> str:
    """SHA-256 of every file in :data:`KERNEL_SOURCES`, in order."""
    digest = hashlib.sha256()
    for path in KERNEL_SOURCES:
        digest.update(path.read_bytes())
    return digest.hexdigest()


def drop_stale_cache(module: ModuleType, kernel_name: str) -> None:
    """Remove ``module``'s cached kernels if they were built from other kernel sources.

    ``kernel_name`` names one cached kernel of the module, whose cache location (numba's
    ``__pycache__``, ``$NUMBA_CACHE_DIR`` or the user's cache folder) is the module's.
    """
    try:
        index = Path(getattr(module, kernel_name)._cache._cache_file._index_path)
    except AttributeError:  # numba's cache layout changed: nothing known to drop
        return
    folder, stem = index.parent, Path(module.__file__).stem
    stamp = folder / f"{stem}.kernel-sources.sha256"
    digest = kernel_sources_digest()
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
