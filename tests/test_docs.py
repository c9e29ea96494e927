"""The README and the docs as a user meets them: short, their examples run, their links
resolve, their generated tables are what the committed measurement files say."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest

from safe_invariance_env.cli import results

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: The documents whose every Python block must run as written.
RUNNABLE = (README, ROOT / "docs" / "own_env.md")
_BLOCK = re.compile(r"```python\n(.*?)```", re.DOTALL)
_LINK = re.compile(r"\]\(([^)#\s]+)(#[^)\s]*)?\)")


def test_the_readme_is_read_in_five_minutes() -> None:
    assert len(README.read_text().splitlines()) <= 250


def test_the_quick_start_has_the_two_commands_ci_relies_on() -> None:
    text = README.read_text()
    assert "bash setup.sh && .venv/bin/python train.py" in text
    assert "bash setup.sh && .venv/bin/python -m pytest" in text
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/python -m pytest" in ci


def _blocks() -> list:
    return [
        pytest.param(document.name, k, match.group(1), id=f"{document.name}-{k}")
        for document in RUNNABLE
        for k, match in enumerate(_BLOCK.finditer(document.read_text()))
    ]


@pytest.mark.parametrize(("document", "index", "code"), _blocks())
def test_every_python_example_runs_as_written(document: str, index: int, code: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the RK4 → Euler switch says so
        exec(compile(code, f"{document}[{index}]", "exec"), {"__name__": "__example__"})


def test_every_relative_link_of_the_readme_and_docs_resolves() -> None:
    documents = [README, ROOT / "configs" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for document in documents:
        for target, _ in _LINK.findall(document.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (document.parent / target).exists():
                broken.append(f"{document.relative_to(ROOT)} → {target}")
    assert broken == []


def test_the_readme_tables_are_what_the_results_files_say() -> None:
    text = README.read_text()
    assert "<!-- results:summary -->" in text
    assert results.rewrite(text) == text, (
        "README.md's results table differs from results/: run "
        ".venv/bin/python -m safe_invariance_env.cli.results --write"
    )


def test_the_results_command_names_a_missing_file(tmp_path, capsys) -> None:
    assert results.main(["--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "safety.json: missing" in err


def test_record_pytest_reads_the_summary_line(tmp_path) -> None:
    log = tmp_path / "log"
    log.write_text("....\n== 3 failed, 640 passed, 43 warnings in 1248.10s (0:20:48) ==\n")
    record = results.record_pytest(log, tmp_path / "tests.json")
    assert (record["passed"], record["failed"], record["seconds"]) == (640, 3, 1248.10)
