"""The package's layers: every import points down the layer order, no module imports in a
cycle, and every module imports on its own in a fresh interpreter."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "safe_invariance_env"

#: Sub-package or module → layer; an import may only reach the same or a lower layer.
LAYERS = {
    "errors": 0,
    "type_aliases": 0,
    "_compat": 0,
    "_jit": 0,
    "core": 1,
    "robots": 2,
    "constraints": 3,
    "shield": 4,
    "wrappers": 5,
    "envs": 6,
    "controllers": 7,
    "evaluation": 8,
    "execution": 8,
    "cli": 9,
    "paper": 10,
    "bench": 10,
    "__main__": 11,
}

#: Deprecated aliases of moved modules (``_compat.forward_module``): they forward to the new
#: module wherever it now lives, so they have no layer of their own.
DEPRECATED_ALIASES = {
    "safe_invariance_env.agents",
    "safe_invariance_env.agents.controllers",
    "safe_invariance_env.agents.policies",
    "safe_invariance_env.census",
    "safe_invariance_env.config",
    "safe_invariance_env.envs.invariance_shield",
    "safe_invariance_env.envs.premises",
    "safe_invariance_env.envs.safety_monitor",
    "safe_invariance_env.envs.stepping",
    "safe_invariance_env.evaluation.paper",
    "safe_invariance_env.study",
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def _type_only(tree: ast.Module) -> set[int]:
    """ids of the import nodes inside ``if TYPE_CHECKING:`` blocks (annotations only)."""
    hidden: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            hidden |= {id(inner) for inner in ast.walk(node)}
    return hidden


def _imports(path: Path, module: str, runtime_only: bool = False) -> set[str]:
    """Package modules that ``path`` imports, at module level or inside functions (with
    ``runtime_only``, not those under ``if TYPE_CHECKING:``, which never run)."""
    found = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    tree = ast.parse(path.read_text())
    hidden = _type_only(tree) if runtime_only else set()
    for node in ast.walk(tree):
        if id(node) in hidden:
            continue
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                base = f"{base}.{node.module}" if node.module else base
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    modules = _modules()
    return {name for name in found if name in modules and name != module}


def _layer(module: str) -> int | None:
    if module in DEPRECATED_ALIASES:
        return None
    parts = module.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def test_every_module_has_a_layer() -> None:
    missing = sorted(
        m
        for m in _modules()
        if m != "safe_invariance_env" and m not in DEPRECATED_ALIASES and _layer(m) is None
    )
    assert not missing, f"add these to LAYERS: {missing}"


def test_imports_point_down_the_layers() -> None:
    upward = []
    for module, path in _modules().items():
        own = _layer(module)
        for target in _imports(path, module):
            theirs = _layer(target)
            if own is not None and theirs is not None and theirs > own:
                upward.append(f"{module} (layer {own}) imports {target} (layer {theirs})")
            # the root imports envs; only `python -m safe_invariance_env`, above all, may use it
            if own is not None and own < LAYERS["__main__"] and target == "safe_invariance_env":
                upward.append(f"{module} imports the package root")
    assert not upward, "\n".join(upward)


def test_the_library_imports_nothing_from_agents() -> None:
    """``agents/`` (what learns; not installed) sits above the library: no module of the
    package may import it, even lazily inside a function."""
    found = []
    for module, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            found += [f"{module}: {name}" for name in names if name.split(".")[0] == "agents"]
    assert not found, "\n".join(found)


def test_no_import_cycles() -> None:
    modules = _modules()
    graph = {module: _imports(path, module, runtime_only=True) for module, path in modules.items()}
    # A package's __init__ is imported before its submodules: that edge is not a cycle.
    for module in graph:
        graph[module] = {t for t in graph[module] if not module.startswith(f"{t}.")}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                cycles.append(" → ".join([*stack[stack.index(target) :], target]))
            elif target not in state:
                visit(target)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)
    assert not cycles, "\n".join(cycles)


_ALONE = """
import importlib, sys
failed = []
for module in sys.argv[1:]:
    for name in [n for n in sys.modules if n.split(".")[0] == "safe_invariance_env"]:
        del sys.modules[name]
    try:
        importlib.import_module(module)
    except Exception as error:
        failed.append(f"{module}: {type(error).__name__}: {error}")
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


def test_each_module_imports_alone() -> None:
    """Each module first in a process with none of the package loaded (third-party
    modules stay loaded between them: only the package's own import order is tested)."""
    done = subprocess.run(
        [sys.executable, "-c", _ALONE, *_modules()], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout + done.stderr[-2000:]
