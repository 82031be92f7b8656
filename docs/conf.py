"""Sphinx configuration: the user guide (Markdown pages, MyST) and an API
reference generated from the docstrings of the installed package.

Build: ``pip install ".[docs]"`` then ``sphinx-build -W -b html docs /tmp/docs-html``
(CI does this; ``-W`` turns every warning into an error).
"""

from __future__ import annotations

import sparsemocap

project = "sparsemocap"
author = "sparsemocap developers"
copyright = "sparsemocap developers"
release = sparsemocap.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
exclude_patterns = ["_build"]

# API reference: one page per module, found by walking the package
# (autosummary :recursive: in api.rst), so a new module gets its page without
# an edit here. Members are documented on the page of the module that
# defines them: re-exports through __all__ (sparsemocap, evaluation) would
# otherwise appear twice.
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {
    "members": True,
    "show-inheritance": True,
    "ignore-module-all": True,
}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = True

# MyST: ```{directive} fences, $...$ maths and headings as link targets (the
# pages link to each other's sections).
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

# The pages show JSON layouts with "..." placeholders, which the JSON lexer
# rejects; Sphinx then highlights them as plain text, which is what we want.
# The pages are written to read on a repository browser too; a skipped
# heading level there (# then ###) is the author's choice, not an error.
suppress_warnings = ["misc.highlighting_failure", "myst.header"]


def _core_docstrings_verbatim(app, what, name, obj, options, lines):
    """Show the docstrings of the compiled module as written.

    The pybind11 docstrings of ``sparsemocap._core`` are plain text
    (signatures, ``|x|``, ``a*b``), not reStructuredText; as a literal block
    they render as written instead of as markup errors.
    """
    if name.startswith("sparsemocap._core.") and lines:
        lines[:] = ["::", ""] + ["    " + line for line in lines] + [""]


def _readme_links_to_overview(app, docname, source):
    """Point the pages' links to ``../README.md`` at the overview page.

    The pages link to the README as it shows on a repository browser; in the
    built documentation the README is the page ``overview`` (which includes
    it, with the same section anchors).
    """
    source[0] = source[0].replace("](../README.md", "](overview.md")


def setup(app):
    app.connect("autodoc-process-docstring", _core_docstrings_verbatim)
    app.connect("source-read", _readme_links_to_overview)


html_theme = "furo"
html_title = f"sparsemocap {release}"
