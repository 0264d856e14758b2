"""Sphinx configuration of the API reference (built offline, warnings as errors).

    python -m sphinx -W -b html docs/api docs/api/_build

The reference is generated from the docstrings (numpydoc form) of the four
packages; nothing is fetched at build time (no intersphinx).
"""

import os
import sys

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))

project = "interreality"
author = "the interreality authors"
copyright = "the interreality authors, MIT licence"
extensions = ["sphinx.ext.autodoc", "numpydoc"]
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_validation_checks = set()
numpydoc_xref_param_type = False
suppress_warnings = ["autodoc.import_object"]
html_theme = "alabaster"
html_static_path = []
templates_path = []
exclude_patterns = ["_build"]


def _plain_bars(app, what, name, obj, options, lines):
    """|x| in the docstrings is an absolute value, not a reST substitution."""
    for i, line in enumerate(lines):
        lines[i] = line.replace("|", "\\|")


def setup(app):
    app.connect("autodoc-process-docstring", _plain_bars, priority=400)
