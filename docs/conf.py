"""Sphinx configuration of the torchdrcpi docs site.

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``.

The tutorials (``notebooks/*.ipynb``, linked into ``docs/tutorials/``) are committed with
their outputs and rendered as they are (``nb_execution_mode = "off"``). Set
``TORCHDRCPI_DOCS_EXECUTE=1`` to re-execute them during the build instead (myst-nb
``force`` mode). ``tests/docs/test_notebooks.py`` executes them, with shortened fits, in
the slow test suite; ``jupyter nbconvert --to notebook --execute --inplace
notebooks/*.ipynb`` re-runs them whole and refreshes the committed outputs.
No extension reaches the network: intersphinx is not loaded.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")

import torchdrcpi  # noqa: E402

project = "torchdrcpi"
author = "the torchdrcpi developers"
copyright = "2026, the torchdrcpi developers"
release = version = torchdrcpi.__version__

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_copybutton",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = [
    "_build",
    "results/*.md",
    "results/**/*.md",
    "**.ipynb_checkpoints",
    "Thumbs.db",
    ".DS_Store",
]
root_doc = "index"

# --- MyST / myst-nb ----------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "force" if os.environ.get("TORCHDRCPI_DOCS_EXECUTE") == "1" else "off"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
# Stream outputs merged, but in the order they were written: myst-nb's own merge puts all
# of stdout before all of stderr, which shows fit's summary (stdout) above its progress
# lines (stderr). Only consecutive outputs of the same stream are joined here.
nb_merge_streams = True


def _merge_consecutive_streams(outputs):
    merged = []
    for output in outputs:
        last = merged[-1] if merged else None
        if (
            output.get("output_type") == "stream"
            and last is not None
            and last.get("output_type") == "stream"
            and last.get("name") == output.get("name")
        ):
            last["text"] = last["text"] + output["text"]
        else:
            merged.append(output)
    for output in merged:  # no empty lines left by print()'s separate newline writes
        if output.get("output_type") == "stream":
            output["text"] = "\n".join(x for x in output["text"].split("\n") if x.strip()) + "\n"
    return merged


try:
    import myst_nb.core.render as _nb_render

    if hasattr(_nb_render, "coalesce_streams"):
        _nb_render.coalesce_streams = _merge_consecutive_streams
except ImportError:  # building without myst-nb fails elsewhere, with its own message
    pass

# --- autodoc / napoleon (numpy-style docstrings) ------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": True}
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented_params"
autodoc_class_signature = "separated"
autosummary_generate = False
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = True
napoleon_use_rtype = False
napoleon_preprocess_types = False
add_module_names = False
python_display_short_literal_types = True

# --- HTML ------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"torchdrcpi {release}"
html_static_path = ["_static"]
html_css_files = ["custom.css"]  # full-width content; tables and code scroll, never cut
templates_path = ["_templates"]
html_favicon = "_static/favicon.png"
html_context = {"default_mode": "light"}
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "navbar_align": "left",
    # the navbar as a user goes: getting started, tutorials, user guide, gymnasium, API,
    # results; the changelog and citing under "More"
    "header_links_before_dropdown": 6,
    # the page's own contents go in the left sidebar, under the site's: the article
    # takes the rest of the width (wide tables, install lines)
    "secondary_sidebar_items": [],
    # no external icons, fonts or analytics: the site works offline
}
# The whole site's navigation on every page (docs/_templates/sidebar-site-nav.html): the
# theme's section navigation is empty on top-level pages without sub-pages.
html_sidebars = {"**": ["sidebar-site-nav", "page-toc"]}
html_show_sourcelink = False
suppress_warnings = ["mystnb.unknown_mime_type"]
