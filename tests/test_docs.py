"""The README and the docs as a user meets them: short, their examples run, their links
resolve, their generated tables are what the committed measurement files say."""

from __future__ import annotations

import re
import runpy
import warnings
from pathlib import Path

import pytest

from safe_invariance_env.cli import results

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").rglob("*.md"))
#: The documents whose every Python block must run as written.
RUNNABLE = (README, *DOCS)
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
        pytest.param(
            str(document.relative_to(ROOT)),
            k,
            match.group(1),
            id=f"{document.relative_to(ROOT)}-{k}",
        )
        for document in RUNNABLE
        for k, match in enumerate(_BLOCK.finditer(document.read_text()))
    ]


@pytest.mark.parametrize(("document", "index", "code"), _blocks())
def test_every_python_example_runs_as_written(
    document: str, index: int, code: str, tmp_path: Path
) -> None:
    # From a file of its own, as a user's script would run: numba caches a kernel the
    # example defines next to its file.
    script = tmp_path / f"example_{index}.py"
    script.write_text(code)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the RK4 → Euler switch says so
        runpy.run_path(str(script), run_name="__example__")


def test_every_relative_link_of_the_readme_and_docs_resolves() -> None:
    documents = [README, ROOT / "configs" / "README.md", ROOT / "results" / "README.md", *DOCS]
    broken = []
    for document in documents:
        for target, _ in _LINK.findall(document.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (document.parent / target).exists():
                broken.append(f"{document.relative_to(ROOT)} → {target}")
    assert broken == []


def test_the_readme_has_the_results_table() -> None:
    assert "<!-- results:summary -->" in README.read_text()


@pytest.mark.parametrize("document", results.DOCUMENTS, ids=lambda p: p.name)
def test_every_generated_table_is_what_the_results_files_say(document: Path) -> None:
    text = document.read_text()
    assert results.rewrite(text) == text, (
        f"{document.relative_to(ROOT)}: a table differs from results/: run "
        ".venv/bin/python -m safe_invariance_env.cli.results --write"
    )


def test_every_results_table_is_cited_somewhere() -> None:
    text = "".join(document.read_text() for document in results.DOCUMENTS)
    assert [name for name in results.TABLES if f"<!-- results:{name} -->" not in text] == []


def test_an_edited_number_in_a_table_is_caught() -> None:
    text = README.read_text()
    digit = re.compile(r"\d").search(text, text.index("<!-- results:summary -->"))
    assert digit is not None
    edited = f"{text[: digit.start()]}{(int(digit.group()) + 1) % 10}{text[digit.end() :]}"
    assert results.rewrite(edited) != edited


def test_the_results_command_names_a_missing_file(tmp_path, capsys) -> None:
    assert results.main(["--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "safety.json: missing" in err


def test_the_results_command_names_a_missing_key(tmp_path, capsys) -> None:
    for path in (ROOT / "results").glob("*.json"):
        (tmp_path / path.name).write_text(path.read_text())
    (tmp_path / "study.json").write_text('{"sampled": {"mode": "sampled"}}')
    assert results.main(["--results", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "table 'study'" in err and "lacks the key" in err


def test_record_pytest_reads_the_summary_line(tmp_path) -> None:
    log = tmp_path / "log"
    log.write_text("....\n== 3 failed, 640 passed, 43 warnings in 1248.10s (0:20:48) ==\n")
    record = results.record_pytest(log, tmp_path / "tests.json")
    assert (record["passed"], record["failed"], record["seconds"]) == (640, 3, 1248.10)
