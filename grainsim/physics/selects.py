"""``max`` and ``min`` of two floats as explicit selects, the same on the CPU and a GPU.

Numba compiles Python's ``max(a, b)`` for floats to a compare and select on the
CPU (``b if b > a else a``, Python's own rule), but numba-cuda lowers it to
libdevice ``fmax`` (PTX ``max.f64``), which ignores a NaN argument and may
order -0.0 and +0.0 differently: ``max(nan, 1.0)`` is NaN on the CPU and 1.0 on
the GPU.  The shared per-item bodies of the physics (run by the CPU loops and
the CUDA kernels alike) use these two functions instead, which spell out the
CPU's select, so both targets give the CPU's bits.  ``tests/test_gpu_ptx.py``
fails if ``max.f64`` or ``min.f64`` appears in a kernel.
"""

from __future__ import annotations

from numba import njit

__all__ = ["larger", "smaller"]


@njit(cache=True, inline="always")
def larger(a, b):
    """``max(a, b)`` by Python's rule: ``b`` if ``b > a``, else ``a`` (a NaN ``a`` stays)."""
    return b if b > a else a


@njit(cache=True, inline="always")
def smaller(a, b):
    """``min(a, b)`` by Python's rule: ``b`` if ``b < a``, else ``a`` (a NaN ``a`` stays)."""
    return b if b < a else a
