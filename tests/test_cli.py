"""The command-line layer: every command answers ``--help``, runs as a script, shares the
options of :mod:`safe_invariance_env.cli.common`, and the console scripts are real."""

from __future__ import annotations

import argparse
import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from safe_invariance_env.cli import common
from safe_invariance_env.errors import ConfigError
from safe_invariance_env.execution import Backend

ROOT = Path(__file__).resolve().parents[1]
#: The folders whose modules may be commands: the library and the repository's agents/.
FOLDERS = ("safe_invariance_env", "agents")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _has_main(tree: ast.Module) -> bool:
    return any(isinstance(node, ast.FunctionDef) and node.name == "main" for node in tree.body)


def _command_files() -> dict[str, Path]:
    """Module name → file, for every module of :data:`FOLDERS` with a top-level ``main``."""
    return {
        _module_name(path): path
        for folder in FOLDERS
        for path in sorted((ROOT / folder).rglob("*.py"))
        if _has_main(_tree(path))
    }


COMMANDS = _command_files()


def _params(modules: list[str]) -> list:
    return list(modules)


def test_the_commands_are_found() -> None:
    expected = {
        "safe_invariance_env.__main__",
        "safe_invariance_env.paper.__main__",
        "safe_invariance_env.bench.__main__",
        "safe_invariance_env.cli.study",
        "safe_invariance_env.cli.census",
        "agents.train",
        "agents.evaluate",
        "agents.sweep.__main__",
    }
    assert expected <= set(COMMANDS)


@pytest.mark.parametrize("module", _params(sorted(COMMANDS)))
def test_every_command_answers_help_with_usage_and_status_0(module, capsys) -> None:
    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("usage: "), captured.out[:200]
    assert captured.err == ""


def _runs_main_as_script(tree: ast.Module) -> bool:
    """Whether the module ends in ``if __name__ == "__main__":`` calling ``main()``."""
    for node in tree.body:
        if (
            isinstance(node, ast.If)
            and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name)
            and node.test.left.id == "__name__"
        ):
            calls = [n for n in ast.walk(node) if isinstance(n, ast.Call)]
            return any(isinstance(c.func, ast.Name) and c.func.id == "main" for c in calls)
    return False


@pytest.mark.parametrize("module", sorted(COMMANDS))
def test_every_command_runs_as_a_script(module) -> None:
    # `python -m <module> --help` must not import the module and print nothing
    assert _runs_main_as_script(_tree(COMMANDS[module])), f"{module}: no __main__ guard"


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_the_repository_root_scripts_answer_help(script) -> None:
    done = subprocess.run(
        [sys.executable, script, "--help"], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith(f"usage: {script} ")


def _pyproject_scripts() -> dict[str, str]:
    tomllib = pytest.importorskip("tomllib")
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def test_console_scripts_are_the_library_commands_under_one_prefix() -> None:
    scripts = _pyproject_scripts()
    assert scripts == common.SCRIPTS  # what `python -m safe_invariance_env` lists
    for name, target in scripts.items():
        assert name == "safe-invariance" or name.startswith("safe-invariance-"), name
        module, _, function = target.partition(":")
        assert module.startswith("safe_invariance_env"), f"{name}: agents/ is not installed"
        assert callable(getattr(importlib.import_module(module), function)), target


def test_a_console_script_shows_its_own_name(monkeypatch, capsys) -> None:
    from safe_invariance_env.cli import study

    monkeypatch.setattr(sys, "argv", [str(Path("venv/bin/safe-invariance-study"))])
    assert common.program(study.MODULE) == "safe-invariance-study"
    with pytest.raises(SystemExit):
        study.main(["--help"])
    assert capsys.readouterr().out.startswith("usage: safe-invariance-study ")
    monkeypatch.setattr(sys, "argv", ["safe-invariance-census"])  # another command's script
    assert common.program(study.MODULE) == "python -m safe_invariance_env.cli.study"
    assert common.program("safe_invariance_env.__main__") == "python -m safe_invariance_env"


def test_the_package_overview_lists_the_console_scripts() -> None:
    from safe_invariance_env.__main__ import overview

    text = overview()
    for name in common.SCRIPTS:
        assert f"  {name} " in text
    assert "  safe-invariance-study   = python -m safe_invariance_env.cli.study" in text


def test_run_turns_a_package_error_into_one_line_and_status_2(capsys) -> None:
    def body(args: argparse.Namespace) -> int:
        raise ConfigError(f"seeds: expected an integer >= 1, got {args.seeds!r}")

    assert common.run("cmd", body, argparse.Namespace(seeds=0)) == 2
    captured = capsys.readouterr()
    assert captured.err == "cmd: error: seeds: expected an integer >= 1, got 0\n"
    assert captured.out == ""
    assert common.run("cmd", lambda args: 1, argparse.Namespace()) == 1  # status passed on


def test_run_lets_other_errors_through() -> None:
    def body(_args: argparse.Namespace) -> int:
        raise ZeroDivisionError("a bug, not an input error")

    with pytest.raises(ZeroDivisionError):
        common.run("cmd", body, argparse.Namespace())


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cmd")
    common.add_overrides(parser, "overrides")
    common.add_json(parser, "report")
    common.add_backend(parser, backend_help="where", workers_help="how many")
    common.add_progress(parser)
    return parser


def test_the_shared_options_and_their_defaults() -> None:
    args = _parser().parse_args([])
    assert (args.set, args.json, args.progress) == ([], None, True)
    assert common.backend_of(args) == Backend("local", 2, None)
    args = _parser().parse_args(
        ["--set", "a=1", "b.c=2", "--set", "d=3", "--json", "out.json", "--quiet"]
    )
    assert args.set == ["a=1", "b.c=2", "d=3"]  # repeated --set options add up
    assert args.json == Path("out.json")
    assert args.progress is False
    assert _parser().parse_args(["--no-progress"]).progress is False
    args = _parser().parse_args(["--backend", "ray", "--address", "auto", "--workers", "3"])
    assert common.backend_of(args) == Backend("ray", 3, "auto")


def test_the_shared_options_refuse_bad_values(capsys) -> None:
    for argv, message in (
        (["--workers", "0"], "argument --workers: expected an integer >= 1, got '0'"),
        (["--backend", "slurm"], "argument --backend: invalid choice: 'slurm'"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            _parser().parse_args(argv)
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err
    args = _parser().parse_args(["--address", "auto"])
    with pytest.raises(ConfigError, match="address: only the 'ray' backend joins a cluster"):
        common.backend_of(args)


def test_write_json_writes_and_says_where(tmp_path, capsys) -> None:
    path = tmp_path / "report.json"
    common.write_json(path, {"a": Path("x")}, default=str)
    assert path.read_text() == '{\n  "a": "x"\n}'
    assert capsys.readouterr().out == f"wrote {path}\n"


def test_the_library_imports_nothing_from_agents() -> None:
    found = []
    for path in sorted((ROOT / "safe_invariance_env").rglob("*.py")):
        for node in ast.walk(_tree(path)):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            found += [
                f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] == "agents"
            ]
    assert not found, "\n".join(found)


def test_the_ppo_options_live_with_the_trainer() -> None:
    from agents import ppo_options, training
    from safe_invariance_env.cli import config

    assert training.check_ppo_options is ppo_options.check_ppo_options
    for name in ppo_options.__all__:
        assert not hasattr(config, name), f"cli.config still has {name}"
