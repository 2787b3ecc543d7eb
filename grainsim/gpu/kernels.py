"""The registry of grainsim's CUDA kernels, and how they are launched and compiled.

Every kernel of the package is declared with :func:`kernel`, giving the
signatures it is launched with::

    @kernel("void(float64[:, ::1], int64[::1])")
    def my_kernel(positions, keys):
        ...

    my_kernel[blocks, threads](positions, keys)

The decorator records ``(name, python function, signatures)`` in
:data:`REGISTRY` and returns a :class:`Kernel`, a lazily compiled
``numba.cuda.jit`` dispatcher whose launches (and so its compilation) run
inside :func:`grainsim.gpu.nofma.no_fma`.  :func:`compile_all_ptx` compiles
every registered kernel to PTX for a given compute capability without a GPU;
the PTX test uses it, so a kernel added in any module of ``grainsim.gpu`` is
covered as soon as it is declared (:func:`load_all` imports them all).

Signatures must be given explicitly: they are what the PTX test compiles, and
launching with other types would compile a variant the test never saw.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any
from unittest import mock

from .nofma import no_fma

__all__ = ["REGISTRY", "Kernel", "KernelSpec", "assume_compute_capability",
           "compile_all_ptx", "kernel", "load_all", "launch_config"]

#: Threads per block of every launch (a multiple of the warp size).
THREADS = 128


@dataclass(frozen=True)
class KernelSpec:
    """One registered kernel: its qualified name, Python function and signatures."""

    name: str
    py_func: Callable[..., None]
    signatures: tuple[str, ...]


#: Every kernel declared with :func:`kernel`, by qualified name.
REGISTRY: dict[str, KernelSpec] = {}


def launch_config(n: int, threads: int = THREADS) -> tuple[int, int]:
    """``(blocks, threads)`` covering ``n`` threads (at least one block)."""
    return max(1, -(-int(n) // threads)), threads


class Kernel:
    """A registered CUDA kernel: ``k[blocks, threads](*args)`` launches it without FMA.

    The ``numba.cuda.jit`` dispatcher is created (and compiled for the
    registered signatures) on first use, so importing a kernel module needs
    neither a driver nor a GPU.
    """

    def __init__(self, spec: KernelSpec) -> None:
        self.spec = spec
        self.py_func = spec.py_func
        self._dispatcher: Any = None

    @property
    def dispatcher(self) -> Any:
        """The ``numba.cuda.jit`` dispatcher (created on first access)."""
        if self._dispatcher is None:
            from numba import cuda

            # Compiled eagerly for exactly the registered signatures (what the
            # PTX test checks); other argument types are then an error.
            with no_fma():
                self._dispatcher = cuda.jit(list(self.spec.signatures))(self.py_func)
        return self._dispatcher

    def __getitem__(self, config: tuple[int, int]) -> Callable[..., None]:
        configured = self.dispatcher[config]

        def launch(*args: Any) -> None:
            with no_fma():
                configured(*args)

        return launch

    def __repr__(self) -> str:
        return f"Kernel({self.spec.name!r})"


def kernel(*signatures: str) -> Callable[[Callable[..., None]], Kernel]:
    """Declare a CUDA kernel of the package and register it (see the module notes)."""
    if not signatures:
        raise ValueError("a kernel needs at least one signature, for the PTX test")

    def register(py_func: Callable[..., None]) -> Kernel:
        name = f"{py_func.__module__}.{py_func.__qualname__}"
        spec = KernelSpec(name, py_func, tuple(signatures))
        REGISTRY[name] = spec
        return Kernel(spec)

    return register


def load_all() -> dict[str, KernelSpec]:
    """Import every module of :mod:`grainsim.gpu`, so that all kernels are registered."""
    import grainsim.gpu as package

    for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        importlib.import_module(info.name)
    return REGISTRY


@contextmanager
def assume_compute_capability(cc: tuple[int, int]) -> Iterator[None]:
    """Make numba-cuda believe the current device has compute capability ``cc``.

    A workaround for compiling PTX without a driver, for the PTX test only:
    ``numba.cuda.dispatcher`` asks ``get_current_device().compute_capability``
    when a kernel calls a device function (an ``@njit`` helper), which fails
    without a driver even though ``compile_ptx`` was given ``cc``.  Nothing is
    launched inside this block.
    """
    import numba.cuda.dispatcher as dispatcher

    class _Device:
        compute_capability = tuple(cc)

    with mock.patch.object(dispatcher, "get_current_device", lambda: _Device()):
        yield


def compile_all_ptx(cc: tuple[int, int] = (9, 0)) -> Iterator[tuple[str, str, str]]:
    """PTX of every registered kernel for every signature, FMA off.

    Yields
    ------
    name, signature, ptx : str
    """
    from numba import cuda

    load_all()
    with assume_compute_capability(cc), no_fma():
        for spec in list(REGISTRY.values()):
            for signature in spec.signatures:
                ptx, _ = cuda.compile_ptx(spec.py_func, signature, cc=cc)
                yield spec.name, signature, ptx
