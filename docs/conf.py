"""Sphinx configuration of the pisrl documentation (``nox -s docs`` builds it into ``_build/``).

The pages are Markdown (MyST); the API reference is generated from the docstrings by autodoc.
The figure pages show the committed images of ``paper_figures/`` by relative paths, and the
replication page includes ``paper_figures/REPLICATION.md`` as it is generated.

The site works offline (a file:// URL, no network): the theme ships its own styles and fonts,
and MathJax comes from ``sphinx-mathjax-offline``, which copies MathJax into ``_static/mathjax``.
``docs/check_site.py`` opens the built pages in headless Chromium and checks exactly that.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Document the package of this tree even when another copy is installed.
sys.path.insert(0, str(ROOT))
# The project's own Sphinx extensions (the verdict classes of the replication table).
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

import pisrl  # noqa: E402

project = "pisrl"
author = "The pisrl developers"
copyright = "the pisrl developers (MIT license)"
release = pisrl.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    # MathJax 3.2.2 in the site's _static/ (it sets mathjax_path; `setup` below picks the output)
    "sphinx-mathjax-offline",
    "sphinx.ext.viewcode",
    "verdicts",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# The docstrings use reST with numpy-style sections in places; napoleon reads both.
napoleon_google_docstring = True
napoleon_numpy_docstring = True
autodoc_member_order = "bysource"
autodoc_default_options = {"members": ""}
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
# Cross-references to third-party names (numpy, numba types) are not resolved: no intersphinx
# (the build is offline), and a reference Sphinx cannot find is left as plain text.
nitpicky = False

# MathJax 3 (the bundled copy), SVG output: the glyphs are drawn as paths, so no web font has to
# load from a file:// page. MyST adds the classes that MathJax is to process to this config.
MATHJAX_OUTPUT = "mathjax/tex-svg.js"
mathjax3_config = {"svg": {"fontCache": "global"}}

# sphinx-book-theme (on the PyData theme): the whole table of contents in the left sidebar, a
# wide article, readable tables; its styles, scripts and icon fonts are all in _static/.
html_theme = "sphinx_book_theme"
html_title = f"pisrl {release}"
html_theme_options = {
    "home_page_in_toc": True,
    "show_navbar_depth": 1,
    "show_toc_level": 2,
    "use_download_button": False,
    "use_fullscreen_button": False,
    # The search field is in the sidebar; the page header stays empty.
    "navbar_persistent": [],
    # The verdict table's page needs the width: no page table of contents beside it.
    "secondary_sidebar_items": {"**": ["page-toc"], "replication": []},
}
# The copies of the sources keep Sphinx's ``.md.txt`` (sphinx-book-theme would name them ``.md``),
# so that no copy under _build/ is taken for a page of docs/ (tests/test_docs.py reads those).
html_sourcelink_suffix = ".txt"
html_static_path = ["_static"]
# The verdict colours, the wide verdict table, listings that wrap (see the file's comments).
html_css_files = ["pisrl.css"]

# Gymnasium's own methods (``reset``, ``step``, ``render``) carry Google-style docstrings that
# are not ours; document what the project wrote only.
autodoc_inherit_docstrings = False


# --- Markdown docstrings ---------------------------------------------------------------------
# The environment's class docstring follows Gymnasium's convention for environment pages: it is
# Markdown (``## Description``, pipe tables, a fenced doctest). Autodoc would read it as reST;
# this hook hands such a docstring to MyST instead, its ``##`` headings shown as rubrics.


def _markdown_docstring(app, what, name, obj, options, lines):
    """Wrap a Markdown docstring (its first line a ``## `` heading) in ``md-docstring``."""
    first = next((line for line in lines if line.strip()), "")
    if not first.startswith("## "):
        return
    body = [f"   {line}" if line.strip() else "" for line in lines]
    lines[:] = [".. md-docstring::", "", *body, ""]


def setup(app):
    from docutils import nodes
    from docutils.utils import new_document
    from myst_parser.parsers.sphinx_ import MystParser
    from sphinx.util.docutils import SphinxDirective

    class MarkdownDocstring(SphinxDirective):
        """Parse the directive's content as MyST Markdown; ``## Title`` becomes a rubric."""

        has_content = True

        def run(self) -> list[nodes.Node]:
            text = []
            for line in self.content:
                if line.startswith("## "):
                    text += ["", f"```{{rubric}} {line[3:].strip()}", "```", ""]
                else:  # reST roles written in the docstring, as MyST roles
                    text.append(re.sub(r":(mod|func|class|data|meth|attr):`", r"{py:\1}`", line))
            document = new_document(self.env.docname, self.state.document.settings)
            MystParser().parse("\n".join(text), document)
            return list(document.children)

    # sphinx-mathjax-offline points mathjax_path at its CHTML build when it is set up, which
    # is before this function runs: choose the SVG build of the same bundled copy.
    app.config.mathjax_path = MATHJAX_OUTPUT
    app.add_directive("md-docstring", MarkdownDocstring)
    app.connect("autodoc-process-docstring", _markdown_docstring)
    return {"parallel_read_safe": True}
