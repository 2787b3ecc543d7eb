"""The ``>>>`` examples in grainsim's docstrings run and pass (every module of the package)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import grainsim

MODULES = sorted(info.name for info in pkgutil.walk_packages(grainsim.__path__, "grainsim."))


def test_the_package_has_examples():
    examples = sum(len(t.examples) for name in MODULES
                   for t in doctest.DocTestFinder().find(importlib.import_module(name)))
    assert examples >= 30, examples


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             verbose=False, report=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples fail in {name}"
