"""Cached kernels built from other kernel sources are dropped before their first call."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

from safe_invariance_env.shield.compiled.cache import drop_stale_cache, kernel_sources_digest

MODULE = """
from numba import njit

@njit(cache=True)
def twice(x):
    return 2.0 * x
"""


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def test_a_cache_from_other_sources_is_dropped_and_a_current_one_kept(tmp_path: Path) -> None:
    source = tmp_path / "cached_kernels_under_test.py"
    source.write_text(MODULE)
    module = _load(source)
    assert module.twice(2.0) == 4.0  # compiles and writes the cache
    folder = Path(module.twice._cache._cache_file._index_path).parent
    cached = lambda: sorted(folder.glob("cached_kernels_under_test.*.nb[ic]"))  # noqa: E731
    assert cached()
    stamp = folder / "cached_kernels_under_test.kernel-sources.sha256"
    stamp.write_text(kernel_sources_digest())
    drop_stale_cache(module, "twice")
    assert cached(), "a cache built from the current sources was dropped"
    stamp.write_text("0" * 64)  # as if built before a kernel source changed
    drop_stale_cache(module, "twice")
    assert not cached()
    assert stamp.read_text() == kernel_sources_digest()
