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

How a kernel is compiled for a GPU (:func:`jit_options`):

* ``lto=False``.  numba-cuda turns link-time optimisation on whenever nvJitLink
  is installed (``numba-cuda[cu12]`` installs it); NVVM then emits LTO-IR, on
  which its ``-fma=0`` (:mod:`grainsim.gpu.nofma`) has no effect, and nvJitLink,
  to which numba-cuda passes no FMA option, contracts multiply-adds: the
  results would differ from the CPU's.  Without LTO NVVM emits PTX whose
  multiplies and adds carry ``.rn`` (which ``ptxas`` may not contract), and
  nvJitLink only assembles and links it.  Our kernels call no external code, so
  LTO has nothing to optimise across anyway.
* No launch bound or register cap: given one, nvJitLink's assembler uses the
  registers it allows (``gather`` 86 instead of 40 under a bound of 512), which
  costs occupancy.

How many threads per block a kernel accepts: a block has 65,536 registers, so
a kernel using ``r`` registers per thread launches at most
:func:`max_threads_for_registers` ``(r)`` threads (``walls``, 114 registers for
compute capability 9.0: 544); a launch with more fails with
``CUDA_ERROR_LAUNCH_OUT_OF_RESOURCES``.  Each kernel declares ``max_threads``
(:data:`MAX_THREADS` unless it needs fewer registers), and a launch above it is
refused with a :class:`ValueError` naming the kernel, on the device and under
the simulator alike; on a device the driver's own limit for the compiled
kernel is applied too.  ``tests/test_gpu_sass.py`` builds every kernel as a
launch does (:mod:`grainsim.gpu.offline`) and checks both its multiply-adds
and that its registers allow its ``max_threads``.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any
from unittest import mock

from .availability import simulator_enabled
from .nofma import no_fma

__all__ = ["MAX_THREADS", "REGISTRY", "THREADS", "Kernel", "KernelSpec",
           "assume_compute_capability", "compile_all_ptx", "jit_options", "kernel", "load_all",
           "launch_config", "max_threads_for_registers"]

#: Threads per block of a launch unless its caller asks for others (a multiple of
#: the warp size).
THREADS = 128
#: The most threads per block a kernel accepts unless it declares otherwise.  At
#: 512 threads a kernel may use up to 128 registers per thread; the largest of
#: ours, ``walls``, uses 114 for compute capability 9.0 (544 threads at most).
MAX_THREADS = 512


@dataclass(frozen=True)
class KernelSpec:
    """One registered kernel: its qualified name, Python function, signatures and
    the most threads per block it accepts."""

    name: str
    py_func: Callable[..., None]
    signatures: tuple[str, ...]
    max_threads: int = MAX_THREADS


#: Every kernel declared with :func:`kernel`, by qualified name.
REGISTRY: dict[str, KernelSpec] = {}


def launch_config(n: int, threads: int = THREADS) -> tuple[int, int]:
    """``(blocks, threads)`` covering ``n`` threads (at least one block)."""
    return max(1, -(-int(n) // threads)), threads


def jit_options(spec: KernelSpec) -> dict[str, Any]:
    """The ``numba.cuda.jit`` options every registered kernel is compiled with.

    ``lto=False`` keeps multiply-adds uncontracted (see the module notes); the
    simulator compiles nothing and takes no such option.
    """
    return {} if simulator_enabled() else {"lto": False}


def max_threads_for_registers(registers: int, registers_per_block: int = 65536,
                              granularity: int = 256, warp: int = 32,
                              limit: int = 1024) -> int:
    """The most threads per block a kernel using ``registers`` per thread can launch.

    Registers are allocated per warp, in units of ``granularity``; a block may
    use at most ``registers_per_block`` (the values of compute capabilities 5.0
    to 9.0), and has at most ``limit`` threads.

    Parameters
    ----------
    registers : int
        Registers per thread (``ptxas -v``, ``cuobjdump -res-usage``).
    registers_per_block, granularity, warp, limit : int
        The device's figures.

    Returns
    -------
    int
        A multiple of ``warp``.

    Examples
    --------
    >>> max_threads_for_registers(111), max_threads_for_registers(64)
    (576, 1024)
    """
    per_warp = -(-int(registers) * warp // granularity) * granularity
    return min(limit, registers_per_block // per_warp * warp)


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
        self._limit: int | None = None

    @property
    def dispatcher(self) -> Any:
        """The ``numba.cuda.jit`` dispatcher (created on first access)."""
        if self._dispatcher is None:
            from numba import cuda

            # Compiled eagerly for exactly the registered signatures (what the
            # PTX test checks); other argument types are then an error.
            with no_fma():
                self._dispatcher = cuda.jit(list(self.spec.signatures), **jit_options(self.spec))(
                    self.py_func)
        return self._dispatcher

    @property
    def max_threads(self) -> int:
        """The most threads per block this kernel accepts, as declared (no driver needed)."""
        return self.spec.max_threads

    def device_max_threads(self) -> int:
        """The most threads per block on the current device: :attr:`max_threads`, or
        the driver's limit for the compiled kernel if lower (the simulator has none).

        Compiles the kernel on first use.
        """
        if self._limit is None:
            limit = self.spec.max_threads
            if not simulator_enabled():
                found = self.dispatcher.get_max_threads_per_block()
                found = found.values() if isinstance(found, dict) else [found]
                limit = min(limit, *(int(value) for value in found))
            self._limit = limit
        return self._limit

    def check_threads(self, threads: int, device: bool = True) -> None:
        """Raise :class:`ValueError` unless blocks of ``threads`` can launch this kernel.

        Parameters
        ----------
        threads : int
            Threads per block.
        device : bool
            Whether to apply the current device's limit too
            (:meth:`device_max_threads`), or only the declared one.

        Raises
        ------
        ValueError
            Naming the kernel and its limit, if ``threads`` exceeds it.
        """
        limit = self.device_max_threads() if device else self.max_threads
        if threads > limit:
            raise ValueError(
                f"{threads} threads per block is more than kernel {self.spec.name} accepts: "
                f"at most {limit} (its registers per thread times the threads of a block "
                f"must fit the block's registers)")

    def __getitem__(self, config: tuple[int, int]) -> Callable[..., None]:
        self.check_threads(int(config[1]))
        configured = self.dispatcher[config]

        def launch(*args: Any) -> None:
            with no_fma():
                configured(*args)

        return launch

    def __repr__(self) -> str:
        return f"Kernel({self.spec.name!r})"


def kernel(*signatures: str, max_threads: int = MAX_THREADS
           ) -> Callable[[Callable[..., None]], Kernel]:
    """Declare a CUDA kernel of the package and register it (see the module notes).

    Parameters
    ----------
    *signatures : str
        The numba signatures it is compiled and launched with.
    max_threads : int
        The most threads per block it accepts, a multiple of 32 in [32, 1024];
        its registers must allow it (``tests/test_gpu_sass.py`` checks).
    """
    if not signatures:
        raise ValueError("a kernel needs at least one signature, for the PTX test")
    if not (isinstance(max_threads, int) and 32 <= max_threads <= 1024
            and max_threads % 32 == 0):
        raise ValueError(f"max_threads must be a multiple of 32 in [32, 1024], got "
                         f"{max_threads!r}")

    def register(py_func: Callable[..., None]) -> Kernel:
        name = f"{py_func.__module__}.{py_func.__qualname__}"
        spec = KernelSpec(name, py_func, tuple(signatures), max_threads)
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
