"""The explicit float selects of the shared bodies equal Python's (and Numba's CPU) ``max``/``min``
bit for bit, NaN and signed zeros included; coincident centres fail a step alike everywhere."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from grainsim.physics.integrator import wrap_coordinate
from grainsim.physics.selects import larger, smaller

VALUES = [math.nan, -math.inf, -1.5, -0.0, 0.0, 2.5, math.inf]


def _bits(x: float) -> int:
    return int(np.float64(x).view(np.int64))


@njit
def _numba_max(a, b):
    return max(a, b)


@njit
def _numba_min(a, b):
    return min(a, b)


@pytest.mark.parametrize("a", VALUES)
@pytest.mark.parametrize("b", VALUES)
def test_selects_are_pythons_max_and_min(a: float, b: float) -> None:
    for ours, python, numba in ((larger, max, _numba_max), (smaller, min, _numba_min)):
        want = _bits(python(a, b))
        assert _bits(ours(a, b)) == want == _bits(ours.py_func(a, b))
        assert _bits(numba(a, b)) == want  # what the CPU did before: unchanged bits


def test_wrap_coordinate_keeps_a_nan() -> None:
    """With libdevice ``fmax`` a NaN coordinate became ``lo`` on the GPU only; the step's
    finite check then saw a finite position there (compiled: Python's ``math.floor``
    refuses a NaN)."""
    y, _ = wrap_coordinate(math.nan, 0.0, 1.0, 1.0)
    assert math.isnan(y)
    assert wrap_coordinate(0.25, 0.0, 1.0, 1.0) == (0.25, 0)
    assert wrap_coordinate(1.25, 0.0, 1.0, 1.0) == (0.25, 1)
