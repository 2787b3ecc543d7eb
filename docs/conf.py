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

# The gallery executes its examples (a few seconds each once the Numba kernels
# are compiled); GRAINSIM_DOCS_GALLERY=0 builds its pages without running them
# (sphinx-gallery's plot_gallery=False: code, no pictures) for a quick build.
extensions.append("sphinx_gallery.gen_gallery")
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "plot_gallery": os.environ.get("GRAINSIM_DOCS_GALLERY", "1") != "0",
    "download_all_examples": False,
    "show_memory": False,
    "matplotlib_animations": False,
    # A failing example fails the build (as -W does for the rest).
    "only_warn_on_example_error": False,
}

templates_path = ["_templates"]
# examples/ holds the gallery sources; auto_examples/ is what Sphinx reads.
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "examples"]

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


# ``.. grainsim-cli-help:: [SUBCOMMAND]`` renders ``grainsim [SUBCOMMAND] --help``
# from grainsim.cli.build_parser() at build time, so the CLI reference cannot
# drift from the parser (sphinx-argparse would do the same with one more
# dependency).
from docutils import nodes  # noqa: E402
from docutils.parsers.rst import Directive  # noqa: E402


class CliHelp(Directive):
    optional_arguments = 1

    def run(self):
        import argparse

        from grainsim.cli import build_parser

        parser = build_parser()
        if self.arguments:
            actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
            parser = actions[0].choices[self.arguments[0]]
        # A fixed width, so the text does not depend on the terminal of the build.
        os.environ["COLUMNS"] = "90"
        text = parser.format_help()
        return [nodes.literal_block(text, text)]


# ``.. grainsim-scene-reference::`` renders every table and key of a scene file from
# grainsim.io.scene_tables.SCHEMA, the declaration the validator checks against, so
# the reference cannot drift from what ``grainsim run`` accepts.
from docutils.statemachine import StringList  # noqa: E402
from sphinx.util.docutils import SphinxDirective  # noqa: E402
from sphinx.util.nodes import nested_parse_with_titles  # noqa: E402


class SceneReference(SphinxDirective):
    def run(self):
        from grainsim.io.scene_tables import reference_rst

        node = nodes.section()
        node.document = self.state.document
        source = "grainsim/io/scene_tables.py (SCHEMA)"
        text = StringList(reference_rst().splitlines(), source=source)
        nested_parse_with_titles(self.state, text, node)
        return node.children


def setup(app):
    app.add_directive("grainsim-cli-help", CliHelp)
    app.add_directive("grainsim-scene-reference", SceneReference)
