"""Sphinx configuration of the pvtol_design documentation.

Build (from the repository root, after ``pip install '.[docs]'``)::

    python -m sphinx -W --keep-going -n -b html docs docs/_build/html

Warnings are errors (``-W``), cross-references are nitpicky (``-n``). The notebooks in
``notebooks/`` (stored without outputs) are executed by myst-nb and cached in
``docs/_build/.jupyter_cache``: a rebuild re-executes only the notebooks that changed. They run
in the notebooks' fast mode (``PVTOL_FAST=1``: shorter runs, coarser grids, each notebook says
what it shortens) unless ``PVTOL_DOCS_FULL_NOTEBOOKS=1`` is set.
"""

from __future__ import annotations

import logging
import os
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))  # the checkout's package, whether or not it is installed

from docutils.nodes import SkipNode as _SkipNode

import pvtol_design

project = "pvtol_design"
author = "the pvtol_design authors"
copyright = "2026, the pvtol_design authors"
version = release = pvtol_design.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "numpydoc",
    "myst_nb",
    "sphinxarg.ext",
]

exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints", "notebooks/__pycache__"]
templates_path = ["_templates"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
nitpicky = True
smartquotes = False  # option names such as --allow-unstable keep their two hyphens

# --------------------------------------------------------------------------- API reference
autosummary_generate = True
autosummary_imported_members = True
autodoc_typehints = "none"  # the numpydoc Parameters section carries the types
autodoc_default_options = {"members": False}
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
numpydoc_use_plots = False
intersphinx_mapping = {}  # offline builds: no inventories are fetched

# --------------------------------------------------------------------------- MyST and notebooks
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = os.environ.get("PVTOL_DOCS_NB_EXECUTION", "cache")
nb_execution_cache_path = str(HERE / "_build" / ".jupyter_cache")
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True
if os.environ.get("PVTOL_DOCS_FULL_NOTEBOOKS") != "1":
    os.environ["PVTOL_FAST"] = "1"  # inherited by the notebook kernels
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("PVTOL_DESIGN_BACKGROUND_COMPILE", "0")  # no compile left running after the build
_pythonpath = os.environ.get("PYTHONPATH", "")
if str(ROOT) not in _pythonpath.split(os.pathsep):  # the kernels import this checkout too
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), _pythonpath) if p)

# --------------------------------------------------------------------------- HTML
html_theme = "pydata_sphinx_theme"
html_title = f"pvtol_design {release}"
html_static_path: list[str] = []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_last_updated_fmt = None
html_context = {"default_mode": "light"}  # else the theme logs "invalid theme mode" as a console error
html_math_renderer = "mathml"  # rendered at build time (below): no MathJax script from a CDN, works offline

# --------------------------------------------------------------------------- pending fixes
#: TEMPORARY (issue 21): modules other engineers are editing while the site is built; their
#: docstrings' numpydoc and cross-reference warnings are dropped until their docstring fixes
#: are merged (the docs-site branch's report lists them). EMPTY THIS LIST after the merge.
PENDING_DOCSTRING_FIXES: tuple[str, ...] = (
    "pvtol_design/analysis/compare.py",
    "pvtol_design/analysis/sweeps.py",
    "pvtol_design/analysis/limits_study.py",
    "pvtol_design/analysis/margins.py",
    "pvtol_design/simulation/open_air.py",
    "pvtol_design/outputs/report.py",
)


class _PendingDocstringFilter(logging.Filter):
    """Drops a warning located in a docstring of a module in `PENDING_DOCSTRING_FIXES`."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING:
            return True
        where = str(getattr(record, "location", "") or "")
        node_source = getattr(getattr(record, "location", None), "source", None)
        text = " ".join(str(part) for part in (where, node_source, record.getMessage()))
        return not any(module in text for module in PENDING_DOCSTRING_FIXES)


def _constant_doc(app, what, name, obj, options, lines) -> None:
    """A constant exported by `pvtol_design` gets the ``#:`` comment of its defining module."""
    from sphinx.pycode import ModuleAnalyzer

    short = name.rpartition(".")[2]
    defined = {n: m for names in pvtol_design.STAGES.values() for n, m in names.items()}
    if what != "data" or name != f"pvtol_design.{short}" or short not in defined:
        return
    module = f"pvtol_design.{defined[short]}"
    docs = ModuleAnalyzer.for_module(module).find_attr_docs()
    lines[:] = list(docs.get(("", short), [])) + ["", f"Defined in ``{module}``.", ""]


#: ``|x|`` in a docstring is an absolute value, not a reStructuredText substitution.
_ABSOLUTE = re.compile(r"(?<![\\|\w])\|(?=\S)([^|`]*?\S)\|(?![\w|])")
_LITERAL = re.compile(r"(``.*?``|`[^`]*`)")


def _escape_absolute_values(app, what, name, obj, options, lines) -> None:
    """Escape the ``|x|`` of absolute values, outside literals, doctests and tables."""
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        if stripped.startswith((">>>", "...", "+-", "+=")) or stripped.startswith("| "):
            continue
        parts = _LITERAL.split(line)
        parts[::2] = [_ABSOLUTE.sub(r"\\|\1\\|", part) for part in parts[::2]]
        lines[i] = "".join(parts)


def _mathml(tex: str, block: bool) -> str:
    from docutils.utils.math import MathError, latex2mathml

    tex = tex.replace("\u00b0", "^{\\circ}")  # a degree sign typed in a notebook's formula
    try:
        mathml = latex2mathml.tex2mathml(tex, as_block=block)
    except (MathError, SyntaxError) as exc:  # unsupported LaTeX: fail the build, naming it
        raise ValueError(f"cannot render this LaTeX as MathML: {tex!r} ({exc})") from None
    # Chromium draws an accent="true" dot into its base glyph (theta-double-dot looks like
    # theta); as a plain over-script the dots of x', x'' sit visibly above
    return mathml.replace('<mover accent="true">', "<mover>")


def _visit_math(self, node) -> None:
    self.body.append(_mathml(node.astext(), block=False))
    raise _SkipNode


def _visit_math_block(self, node) -> None:
    self.body.append(f'<div class="math notranslate nohighlight">{_mathml(node.astext(), block=True)}</div>')
    raise _SkipNode


def setup(app):
    app.add_html_math_renderer("mathml", (_visit_math, None), (_visit_math_block, None))
    if os.environ.get("PVTOL_DOCS_SHOW_PENDING") != "1":  # =1: list what the filter drops
        for handler in logging.getLogger("sphinx").handlers:
            handler.filters.insert(0, _PendingDocstringFilter())
    app.connect("autodoc-process-docstring", _constant_doc, priority=400)
    app.connect("autodoc-process-docstring", _escape_absolute_values, priority=600)
