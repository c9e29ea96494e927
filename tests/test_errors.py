"""One exception base: every error the package raises is a SafeInvarianceError.

The source walk keeps the rule true: a ``raise ValueError(...)`` (or any other builtin
exception) anywhere in the package fails here. Representative errors from each layer are
both SafeInvarianceError and the builtin type callers catch today.
"""

from __future__ import annotations

import ast
import builtins
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest

import safe_invariance_env
from safe_invariance_env import errors
from safe_invariance_env.cli.config import merge, parse_overrides
from safe_invariance_env.core import get_solver
from safe_invariance_env.errors import SafeInvarianceError
from safe_invariance_env.robots import PANDA_HOME, PANDA_XML, MujocoRobotModel

PACKAGE = Path(safe_invariance_env.__file__).parent

#: Builtin exceptions the package may still raise, as (file under the package, class name).
#: NotImplementedError marks an abstract method, a programming error rather than a
#: condition a caller handles; the stale-entry check below asks for an entry to go once
#: its raise is gone.
ALLOWED_BUILTIN_RAISES = {
    ("controllers/nominal.py", "NotImplementedError"),
    ("constraints/base.py", "NotImplementedError"),
    # a module's __getattr__ must raise AttributeError (hasattr, import machinery)
    ("_compat.py", "AttributeError"),
}


def _raised_name(node: ast.Raise) -> str | None:
    """Name of the class in ``raise Name(...)``, ``raise Name`` or ``raise mod.Name(...)``."""
    exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
    if isinstance(exc, ast.Name):
        return exc.id
    if isinstance(exc, ast.Attribute):
        return exc.attr
    return None


def _builtin_raises() -> set[tuple[str, str, int]]:
    """(file, builtin exception class, line) of every builtin exception raised in the package."""
    found = set()
    for file in sorted(PACKAGE.rglob("*.py")):
        relative = file.relative_to(PACKAGE).as_posix()
        for node in ast.walk(ast.parse(file.read_text(encoding="utf-8"), filename=str(file))):
            if not isinstance(node, ast.Raise) or node.exc is None:
                continue
            name = _raised_name(node)
            candidate = getattr(builtins, name, None) if name else None
            if isinstance(candidate, type) and issubclass(candidate, BaseException):
                found.add((relative, name, node.lineno))
    return found


def test_the_package_raises_no_builtin_exception() -> None:
    found = _builtin_raises()
    offending = sorted(hit for hit in found if hit[:2] not in ALLOWED_BUILTIN_RAISES)
    assert not offending, (
        "raise a class from safe_invariance_env.errors instead of the builtin "
        f"(file, class, line): {offending}"
    )
    stale = sorted(ALLOWED_BUILTIN_RAISES - {hit[:2] for hit in found})
    assert not stale, f"no longer raised, remove from ALLOWED_BUILTIN_RAISES: {stale}"


def test_the_walk_sees_a_builtin_raise(tmp_path, monkeypatch) -> None:
    """The checker itself: a planted ``raise ValueError`` is reported."""
    (tmp_path / "bad.py").write_text("def f():\n    raise ValueError('x')\n", encoding="utf-8")
    (tmp_path / "good.py").write_text(
        "def f():\n    raise InvalidInputError('x')\n", encoding="utf-8"
    )
    monkeypatch.setattr(f"{__name__}.PACKAGE", tmp_path)
    assert _builtin_raises() == {("bad.py", "ValueError", 2)}


@pytest.mark.parametrize("name", errors.__all__)
def test_every_package_error_is_exported_under_the_base(name: str) -> None:
    cls = getattr(errors, name)
    assert issubclass(cls, SafeInvarianceError)
    assert getattr(safe_invariance_env, name) is cls


def test_the_old_import_paths_give_the_same_classes() -> None:
    from safe_invariance_env.cli import config
    from safe_invariance_env.core import solvers, validation
    from safe_invariance_env.robots import model

    assert validation.InvalidInputError is errors.InvalidInputError
    assert solvers.SolverNotFoundError is errors.SolverNotFoundError
    assert solvers.InfeasibleProblemError is errors.InfeasibleProblemError
    assert model.UnknownNameError is errors.UnknownNameError
    assert config.ConfigError is errors.ConfigError


def test_a_bad_solver_name_is_a_package_error_and_a_key_error() -> None:
    with pytest.raises(SafeInvarianceError) as caught:
        get_solver("gurobi")
    assert isinstance(caught.value, KeyError)
    assert isinstance(caught.value, errors.SolverNotFoundError)
    assert str(caught.value).startswith("unknown solver 'gurobi'; available: ")  # not quoted


def test_an_unknown_robot_point_is_a_package_error_and_a_key_error() -> None:
    model = MujocoRobotModel(mujoco.MjModel.from_xml_path(str(PANDA_XML)))
    with pytest.raises(SafeInvarianceError) as caught:
        model.evaluate(PANDA_HOME, np.zeros(7), ["gripper"])
    assert isinstance(caught.value, KeyError)
    assert str(caught.value).startswith("unknown point 'gripper'; valid points: ee, ")


def test_a_bad_config_is_a_package_error_and_a_value_error() -> None:
    with pytest.raises(SafeInvarianceError) as caught:
        merge({"ppo": {}, "seed": 0}, parse_overrides(["sede=1"]))
    assert isinstance(caught.value, ValueError)
    assert str(caught.value) == "unknown config key 'sede'; valid keys here: ['ppo', 'seed']"
    with pytest.raises(SafeInvarianceError) as caught:
        parse_overrides(["seed"])
    assert isinstance(caught.value, ValueError)


def test_a_bad_action_is_a_package_error_and_a_value_error() -> None:
    env = gymnasium.make("SafeInvariance/PandaHuman-v0").unwrapped
    env.reset(seed=0)
    try:
        with pytest.raises(
            SafeInvarianceError, match=r"action: expected 7 finite numbers"
        ) as caught:
            env.step(np.zeros(3))
        assert isinstance(caught.value, ValueError)
    finally:
        env.close()


def test_a_missing_file_is_a_package_error_and_a_file_not_found_error(tmp_path) -> None:
    from safe_invariance_env.envs.human import ReplayHuman

    with pytest.raises(SafeInvarianceError, match="human trajectory CSV not found") as caught:
        ReplayHuman(tmp_path / "missing.csv", radii=[0.1])
    assert isinstance(caught.value, FileNotFoundError)


def test_the_base_prints_the_plain_message() -> None:
    assert str(errors.UnknownNameError("it's\nhere")) == "it's\nhere"
    assert str(KeyError("it's")) == '"it\'s"'  # what a plain KeyError would print
    assert str(errors.InvalidInputError("a", 1)) == "('a', 1)"
    assert str(errors.SafeInvarianceError()) == ""
