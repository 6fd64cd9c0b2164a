"""Sphinx configuration of the slungload_gym documentation (furo theme, MyST markdown, MyST-NB).

Build (strict, as CI does in tests/test_docs.py):
    sphinx-build -W --keep-going -b html docs docs/_build/html
The tutorials (docs/tutorials/*.md, MyST-NB text notebooks) execute during the build; a failing
cell fails it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))
# The notebooks' kernels inherit this: matplotlib's inline backend, so that plt.show() puts the figure
# in the page (MPLBACKEND=Agg, which scripts/test.sh sets for the tests, would drop every figure).
os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame renders off screen

import slungload_gym  # noqa: E402

project = "slungload_gym"
author = "slungload_gym contributors"
copyright = "slungload_gym contributors, MIT licence"
release = version = slungload_gym.__version__

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax served from the site itself (no CDN: the site works offline)
    "slungload_docs",
]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "**/.ipynb_checkpoints", "jupyter_execute"]

# MyST
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# MyST-NB: execute every notebook at every build; a cell that raises fails the build.
nb_execution_mode = "force"
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_execution_timeout = 240
nb_merge_streams = True

# autodoc
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autosummary_generate = False
autodoc_default_options = {"exclude-members": "__weakref__, __init__"}

html_theme = "furo"
html_title = f"slungload_gym {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
