"""Sphinx configuration of the reference site.

Build: ``.venv/bin/python -m sphinx -W --keep-going -b html docs docs/_build/html``
(warnings are errors; ``.ci/run`` builds it). The pages are the Markdown files of this
folder (MyST), which read on GitHub as they are; the API reference is autodoc over the
docstrings, which are written in Sphinx's own roles (``:class:``, ``:mod:``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from docutils import nodes
from sphinx import addnodes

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
# Array types by their names, not numpy's expansion of them.
autodoc_type_aliases = {
    "ArrayLike": "numpy.typing.ArrayLike",
    "FloatArray": "FloatArray",
    "IntArray": "IntArray",
    "BoolArray": "BoolArray",
}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

html_theme = "furo"
html_title = f"safe_invariance_env {release}"


def _escape_absolute_values(app, what, name, obj, options, lines: list[str]) -> None:
    """The docstrings write |x| for an absolute value and hold no reStructuredText table
    or substitution, so every bar is escaped."""
    lines[:] = [line.replace("|", r"\|") for line in lines]


def _alias_names(app, doctree) -> None:
    """Sphinx 8 prints an alias inside a generic (``tuple[FloatArray, ...]``) as the
    nodes ``TypeAliasForwardRef`` ``(`` ``'FloatArray'`` ``)``; the reader wants the name."""
    for ref in list(doctree.findall(addnodes.pending_xref)):
        parent = ref.parent
        if ref.astext() != "TypeAliasForwardRef" or parent is None:
            continue
        index = parent.index(ref)
        parts = parent.children[index : index + 4]
        if len(parts) < 4 or parts[1].astext() != "(" or parts[3].astext() != ")":
            continue
        name = parts[2].astext().strip("'‘’")
        for part in parts[1:]:
            parent.remove(part)
        parent.replace(ref, nodes.Text(name))


def setup(app) -> None:
    app.connect("autodoc-process-docstring", _escape_absolute_values)
    app.connect("doctree-read", _alias_names)
