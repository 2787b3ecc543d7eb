"""Sphinx configuration for the grainsim documentation.

Build (from the repository root)::

    python -m sphinx -W -b html docs docs/_build/html

The build works offline.  There is deliberately no ``sphinx.ext.intersphinx``:
its inventories for NumPy and SciPy are downloaded at build time, and neither
the CI machine nor the device machines can reach the network, so references to
``numpy.ndarray`` and friends render as plain text instead of links.
"""

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Document the checkout this file belongs to, not an installed copy.
sys.path.insert(0, str(ROOT))

import grainsim  # noqa: E402

project = "grainsim"
author = "grainsim developers"
copyright = "grainsim developers"
release = grainsim.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
]

# The gallery executes its examples (a few seconds each); GRAINSIM_DOCS_GALLERY=0
# skips it for a quick build of the reference and guides.
GALLERY = os.environ.get("GRAINSIM_DOCS_GALLERY", "1") != "0"
if GALLERY:
    extensions.append("sphinx_gallery.gen_gallery")
    sphinx_gallery_conf = {
        "examples_dirs": "examples",
        "gallery_dirs": "auto_examples",
        "filename_pattern": r"/plot_",
        "download_all_examples": False,
        "remove_config_comments": True,
        # Same pictures on every build: no timestamps in the generated pages.
        "show_memory": False,
        "matplotlib_animations": False,
    }
    exclude_gallery = []
else:
    exclude_gallery = ["examples", "auto_examples", "gallery.rst"]

templates_path = ["_templates"]
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", *exclude_gallery]

html_theme = "furo"
html_title = f"grainsim {release}"

# autosummary writes one page per public name into api/generated/.
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_typehints = "none"  # numpydoc's Parameters section already gives types

# numpydoc: the members table of a class comes from autosummary, not numpydoc,
# so the two do not emit the same stub twice.
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
# numpydoc validation is the source docstrings' business; the build only needs
# them to render.
numpydoc_validation_checks = set()

nitpicky = False
