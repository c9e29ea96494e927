"""Sphinx configuration of the reference site.

Build: ``.venv/bin/python -m sphinx -W --keep-going -b html docs docs/_build/html``
(warnings are errors; ``.ci/run`` builds it). The pages are the Markdown files of this
folder (MyST), which read on GitHub as they are; the API reference is autodoc over the
docstrings, which are written in Sphinx's own roles (``:class:``, ``:mod:``).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import safe_invariance_env  # noqa: E402

project = "safe_invariance_env"
author = "safe_invariance_env developers"
release = safe_invariance_env.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "figures/*.md"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 4

autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": True}
autodoc_typehints = "description"
# A method without a docstring of its own (Gymnasium's step, reset) says nothing here.
autodoc_inherit_docstrings = False
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

html_theme = "furo"
html_title = f"safe_invariance_env {release}"


def _escape_absolute_values(app, what, name, obj, options, lines: list[str]) -> None:
    """The docstrings write |x| for an absolute value and hold no reStructuredText table
    or substitution, so every bar is escaped."""
    lines[:] = [line.replace("|", r"\|") for line in lines]


def setup(app) -> None:
    app.connect("autodoc-process-docstring", _escape_absolute_values)
