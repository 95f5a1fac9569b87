"""Sphinx configuration of the reverb-twin site.

sphinx-build -W -b html docs docs/_build/html
"""

from pathlib import Path

import reverb_twin

project = "reverb-twin"
author = "The reverb-twin developers"
copyright = "the reverb-twin developers, MIT licence"
release = reverb_twin.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinxarg.ext",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
templates_path = ["_templates"]
# What is not a page: the results folders' data and the specs and scripts that made them, the
# calibration's helper scripts, the build, and sphinx-gallery's own outputs of no page.
exclude_patterns = [
    "_build",
    "**/episodes",
    "**/trajectories",
    "**/points",
    "**/policies",
    "auto_examples/*.ipynb",
    "auto_examples/*.py",
    "auto_examples/*.zip",
    "auto_examples/*.json",
    "auto_examples/*.codeobj.json",
    "sg_execution_times.rst",
]

# MyST: the existing Markdown carries over; headings get anchors so "page.md#section" resolves.
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

# The API reference: one page per public module, every public name with its docstring.
autosummary_generate = True
autosummary_imported_members = False
# A package re-exports names from its modules; each is documented once, where it is defined.
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_typehints = "description"
autodoc_member_order = "bysource"
# The docstrings are reST field lists (``:param x:``), which napoleon passes through.
napoleon_google_docstring = False
napoleon_numpy_docstring = True

# Every script in examples/ is a gallery item, executed at each build; a failing one fails it.
sphinx_gallery_conf = {
    "examples_dirs": str(Path(__file__).parent.parent / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"\.py$",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "image_scrapers": ("matplotlib",),
    "within_subsection_order": "FileNameSortKey",
}

html_theme = "furo"
html_title = f"reverb-twin {release}"
html_static_path = []
