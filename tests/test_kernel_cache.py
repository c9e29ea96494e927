"""Cached kernels built from other kernel sources are dropped before their first call."""

from __future__ import annotations

import ast
import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

from safe_invariance_env._jit import (
    drop_stale_cache,
    kernel_source_files,
    kernel_sources_digest,
)

PACKAGE = Path(__file__).resolve().parents[1] / "safe_invariance_env"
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
    drop_stale_cache(module.twice)
    assert cached(), "a cache built from the current sources was dropped"
    stamp.write_text("0" * 64)  # as if built before a kernel source changed
    drop_stale_cache(module.twice)
    assert not cached()
    assert stamp.read_text() == kernel_sources_digest()


def _defines_kernels(path: Path) -> bool:
    """Whether a module decorates functions with ``@kernel`` or numba's ``njit``."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef):
            for decorator in node.decorator_list:
                target = decorator.func if isinstance(decorator, ast.Call) else decorator
                if isinstance(target, ast.Name) and target.id in ("kernel", "njit"):
                    return True
    return False


def test_every_module_that_defines_kernels_is_a_kernel_source() -> None:
    """A kernel module outside ``_jit.KERNEL_SOURCES`` would keep stale caches of the kernels
    it calls in other files."""
    defining = {path for path in PACKAGE.rglob("*.py") if _defines_kernels(path)}
    assert defining, "no kernel modules found"
    missing = sorted(str(p.relative_to(PACKAGE)) for p in defining - set(kernel_source_files()))
    assert not missing, f"add these to _jit.KERNEL_SOURCES: {missing}"
