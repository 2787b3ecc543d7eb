"""``device="cuda"`` without a usable GPU: a clear error naming what is missing.

Runs in the normal (compiled, no simulator) process.  On a machine with a GPU
the tests that need its absence skip.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import grainsim
from grainsim.gpu import CudaUnavailableError, availability, cuda_status

X = np.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0]])
R = np.ones(2)


def test_missing_numba_cuda_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "numba_cuda" else real(name, *a))
    with pytest.raises(CudaUnavailableError, match="numba-cuda is not installed"):
        grainsim.find_contacts(X, R, device="cuda")


def test_no_gpu_is_named() -> None:
    if availability.simulator_enabled() or cuda_status()[0]:
        pytest.skip("CUDA is usable here")
    usable, reason = cuda_status()
    assert not usable and reason
    with pytest.raises(CudaUnavailableError,
                       match="needs a CUDA GPU, but (numba-cuda|no NVIDIA CUDA driver|"
                             "the CUDA driver)"):
        grainsim.find_contacts(X, R, device="cuda")


@pytest.mark.parametrize("kwargs, error, match", [
    ({"grid": "hierarchical"}, NotImplementedError, "grid='hierarchical' does not run on the GPU"),
    ({"grid": "brute"}, NotImplementedError, "does not run on the GPU"),
    ({"periodic": ("x",), "box": ([0, 0, 0], [10, 10, 10])}, NotImplementedError,
     "periodic axes do not run on the GPU"),
    ({"grid": "nope"}, ValueError, "unknown grid"),
    ({"margin": -1.0}, ValueError, "margin must be >= 0"),
])
def test_unsupported_or_bad_requests_fail_first(kwargs: dict, error: type, match: str) -> None:
    """Checked before the GPU is looked for: the same error with or without one."""
    with pytest.raises(error, match=match):
        grainsim.find_contacts(X, R, device="cuda", **kwargs)


def test_bad_host_input_is_a_value_error_before_the_gpu() -> None:
    with pytest.raises(ValueError, match=r"positions\[1\] is not finite"):
        grainsim.find_contacts([[0, 0, 0], [np.nan, 0, 0]], R, device="cuda")


def test_device_argument() -> None:
    with pytest.raises(ValueError, match="unknown device 'gpu'"):
        grainsim.find_contacts(X, R, device="gpu")
    with pytest.raises(ValueError, match="keep_on_device=True needs device='cuda'"):
        grainsim.find_contacts(X, R, keep_on_device=True)
    assert grainsim.find_contacts(X, R, device="cpu").pairs.tolist() == [[0, 1]]
