"""Device arrays and the device-wide primitives the kernels need: stable sort, scan.

grainsim writes no device-wide sort or scan of its own.  On a real GPU with
CuPy installed they are CuPy's (``cupy.argsort``, documented stable, CUB/Thrust
underneath; ``cupy.cumsum``; ``cupy.searchsorted``), run on the device arrays
without copies through ``__cuda_array_interface__``.  Otherwise (numba-cuda's
simulator, or a GPU without CuPy) the same operations run in NumPy on a host
copy: ``np.argsort(kind="stable")``, ``np.cumsum``, ``np.searchsorted``.  Both
are integer results of exactly specified operations (a stable sort, a prefix
sum), so both paths give the same integers and the kernels the same bits.

:func:`backend` says which path is used.
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

from .availability import simulator_enabled

__all__ = ["as_device", "backend", "bounding_box", "empty", "exclusive_scan", "float_sum",
           "is_device_array", "largest", "searchsorted_range", "stable_argsort", "synchronize",
           "to_host"]


def is_device_array(value: Any) -> bool:
    """Whether ``value`` exposes ``__cuda_array_interface__`` (a GPU array)."""
    return hasattr(value, "__cuda_array_interface__")


def backend() -> str:
    """``"cupy"`` when CuPy runs the device-wide primitives, else ``"numpy"``."""
    if simulator_enabled() or importlib.util.find_spec("cupy") is None:
        return "numpy"
    return "cupy"


def as_device(value: Any) -> Any:
    """A numba device array: ``value`` itself (no copy) if on the device, else a copy."""
    from numba import cuda

    if is_device_array(value):
        return cuda.as_cuda_array(value)
    return cuda.to_device(np.ascontiguousarray(value))


def empty(shape: Any, dtype: Any) -> Any:
    """An uninitialised numba device array."""
    from numba import cuda

    return cuda.device_array(shape, dtype=dtype)


def synchronize() -> None:
    """Wait until every kernel and copy queued on the device has finished.

    Launches return before their kernel ends: a clock read after them without
    this measures only the queueing.
    """
    from numba import cuda

    cuda.synchronize()


def to_host(array: Any) -> np.ndarray:
    """Copy of a device array in host memory."""
    return np.asarray(array.copy_to_host())


def _cupy(array: Any) -> Any:
    import cupy

    return cupy.asarray(array)


def stable_argsort(keys: Any) -> Any:
    """Indices sorting ``keys`` (int64 device array, (n,)), ties in index order.

    Returns an int64 device array, shape (n,).
    """
    if backend() == "cupy":
        return as_device(_cupy(keys).argsort().astype("int64", copy=False))
    return as_device(np.argsort(to_host(keys), kind="stable").astype(np.int64, copy=False))


def exclusive_scan(counts: Any) -> tuple[Any, int]:
    """Offsets ``[0, c0, c0 + c1, ...]`` (int64 device array, (n + 1,)) and the total."""
    if backend() == "cupy":
        import cupy

        offsets = cupy.zeros(counts.shape[0] + 1, dtype="int64")
        cupy.cumsum(_cupy(counts), out=offsets[1:])
        return as_device(offsets), int(offsets[-1].get())
    host = to_host(counts)
    offsets = np.zeros(host.shape[0] + 1, dtype=np.int64)
    np.cumsum(host, out=offsets[1:])
    return as_device(offsets), int(offsets[-1])


def float_sum(values: Any) -> float:
    """Sum of an integer device array as a float (cannot overflow)."""
    if backend() == "cupy":
        return float(_cupy(values).sum(dtype="float64").get())
    return float(to_host(values).sum(dtype=np.float64))


def searchsorted_range(sorted_keys: Any, count: int) -> Any:
    """``searchsorted(sorted_keys, arange(count + 1), "left")``: per-cell offsets.

    ``sorted_keys`` is an ascending int64 device array; the result, an int64
    device array of shape (count + 1,), has ``out[k]:out[k + 1]`` the indices of
    key ``k``.
    """
    if backend() == "cupy":
        import cupy

        values = cupy.arange(count + 1, dtype="int64")
        return as_device(cupy.searchsorted(_cupy(sorted_keys), values, side="left")
                         .astype("int64", copy=False))
    values = np.arange(count + 1, dtype=np.int64)
    return as_device(np.searchsorted(to_host(sorted_keys), values, side="left")
                     .astype(np.int64, copy=False))


def bounding_box(positions: Any) -> np.ndarray:
    """Smallest and largest coordinate per axis of (N, 3) device positions, (2, 3) host."""
    if backend() == "cupy":
        p = _cupy(positions)
        return np.stack([p.min(axis=0).get(), p.max(axis=0).get()])
    host = to_host(positions)
    return np.stack([host.min(axis=0), host.max(axis=0)])


def largest(values: Any) -> float:
    """Largest value of a non-empty float64 device array."""
    if backend() == "cupy":
        return float(_cupy(values).max().get())
    return float(to_host(values).max())
