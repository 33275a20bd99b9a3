"""Sphinx configuration of the sot2-drake site: ``python -m sphinx -W -b html docs out/docs``."""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parent))  # the package from the source tree, installed or not

project = "sot2-drake"
author = "sot2-drake contributors"
copyright = "sot2-drake contributors, BSD-3-Clause"
release = version = "0.1.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_parser",
    "sot2_docs",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
exclude_patterns = ["_build"]

autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True, "show-inheritance": False}
# Drake's and NumPy's types in the signatures are not on this site.
nitpicky = False

html_theme = "alabaster"
html_static_path = ["_static"]
html_css_files = ["sot2.css"]
html_theme_options = {"description": "SOT2-FNNEC on Drake", "page_width": "1200px"}
