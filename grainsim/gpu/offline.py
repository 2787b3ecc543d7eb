"""Build the kernels exactly as numba-cuda builds them for a GPU, without a GPU.

Launching a registered kernel on a device (:class:`grainsim.gpu.kernels.Kernel`)
compiles it with ``numba.cuda.jit`` and *links* it (``CUDACodeLibrary.get_cubin``:
NVVM, then nvJitLink, or NVVM's LTO-IR then nvJitLink's link-time
optimisation) before the driver loads the cubin.  Only the last step needs a
driver.  :func:`offline_device` stands in for the driver at exactly that step:
numba-cuda asks it for the device's compute capability and hands it the linked
cubin to load, which it keeps.  Everything before (the signatures, the
options, the LTO decision, NVVM, nvJitLink) is numba-cuda's own code, so
:func:`device_cubins` returns the machine code a real GPU would run.

:func:`sass` and :func:`registers` read that machine code with the CUDA
binary utilities (``cuobjdump`` and the ``nvdisasm`` it runs, from the
``nvidia-cuda-cuobjdump`` and ``nvidia-cuda-nvdisasm`` wheels of the test
extras): ``tests/test_gpu_sass.py`` counts the double-precision multiply-adds
(``DFMA``) in it and checks each kernel's register use against its
threads-per-block limit.  Nothing here is used when stepping.
"""

from __future__ import annotations

import re
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any
from unittest import mock

from .kernels import Kernel, KernelSpec

__all__ = ["binary_utility", "device_cubins", "offline_device", "op_counts", "registers", "sass"]


class _Module:
    """What the stand-in driver returns for a loaded cubin."""

    initialized = True

    def __init__(self, cubin: bytes, images: dict[str, bytes]) -> None:
        self._cubin = cubin
        self._images = images

    def get_function(self, name: str) -> Any:
        self._images[name] = self._cubin
        return _Function(self, name)


class _Function:
    """A loaded kernel; its ``attrs.maxthreads`` is the driver's limit, from its registers."""

    def __init__(self, module: _Module, name: str) -> None:
        self.module = module
        self._name = name

    @property
    def attrs(self) -> Any:
        from types import SimpleNamespace

        from .kernels import max_threads_for_registers

        count = registers(self.module._cubin)[self._name]
        return SimpleNamespace(regs=count, maxthreads=max_threads_for_registers(count))


@contextmanager
def offline_device(cc: tuple[int, int] = (9, 0)) -> Iterator[dict[str, bytes]]:
    """A stand-in for a driver and a device of compute capability ``cc``.

    Inside the block, numba-cuda compiles and links kernels as for that device
    (it derives the target, ``sm_90a`` for 9.0, as it does on a GPU); the
    cubin it would load is recorded, by kernel entry name, in the yielded
    dictionary.  A loaded kernel's ``max_threads_per_block`` is what the driver
    would give, from the registers of its cubin
    (:func:`~grainsim.gpu.kernels.max_threads_for_registers`).  Nothing can be
    launched.

    Parameters
    ----------
    cc : tuple of int
        Compute capability of the device to build for.

    Yields
    ------
    dict of str to bytes
        Filled with the linked cubins, by entry name.
    """
    import numba.cuda.dispatcher as dispatcher
    from numba.cuda.cudadrv import devices

    images: dict[str, bytes] = {}

    class _Device:
        compute_capability = tuple(cc)
        id = -1  # a cache key of numba-cuda's, never a real device's

    class _Context:
        device = _Device()

        def create_module_image(self, cubin: Any, setup: Any, teardown: Any) -> _Module:
            return _Module(bytes(getattr(cubin, "code", cubin)), images)

    with mock.patch.object(dispatcher, "get_current_device", lambda: _Device()), \
            mock.patch.object(devices, "get_context", lambda devnum=None: _Context()):
        yield images


def device_cubins(spec: KernelSpec, cc: tuple[int, int] = (9, 0)) -> dict[str, bytes]:
    """The linked cubin of each signature of ``spec``, built as a launch builds it.

    Parameters
    ----------
    spec : KernelSpec
        A registered kernel (:data:`grainsim.gpu.kernels.REGISTRY`).
    cc : tuple of int
        Compute capability of the device to build for.

    Returns
    -------
    dict of str to bytes
        Cubin by signature (as the registry spells it).
    """
    with offline_device(cc) as images:
        dispatcher = Kernel(spec).dispatcher  # what the first launch creates
    out = {}
    for signature, (_, overload) in zip(spec.signatures, dispatcher.overloads.items(),
                                        strict=True):
        out[signature] = images[overload.entry_name]
    return out


def binary_utility(name: str) -> str | None:
    """The path of a CUDA binary utility (``cuobjdump``, ``ptxas``), or None."""
    from cuda import pathfinder

    return pathfinder.find_nvidia_binary_utility(name)


def _cuobjdump(cubin: bytes, *flags: str) -> str:
    tool = binary_utility("cuobjdump")
    if tool is None:
        raise RuntimeError("cuobjdump was not found: pip install nvidia-cuda-cuobjdump "
                           "nvidia-cuda-nvdisasm (in the test extras)")
    with tempfile.NamedTemporaryFile(suffix=".cubin") as file:
        file.write(cubin)
        file.flush()
        done = subprocess.run([tool, *flags, file.name], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"cuobjdump {' '.join(flags)} failed: {done.stderr.strip()}")
    return done.stdout


def sass(cubin: bytes) -> str:
    """The SASS (machine code) of ``cubin``, from ``cuobjdump -sass``."""
    return _cuobjdump(cubin, "-sass")


def registers(cubin: bytes) -> dict[str, int]:
    """Registers per thread of each function of ``cubin`` (``cuobjdump -res-usage``)."""
    text = _cuobjdump(cubin, "-res-usage")
    names = re.findall(r"Function (\S+?):?\s*$", text, flags=re.M)
    counts = [int(r) for r in re.findall(r"\bREG:(\d+)", text)]
    if len(names) != len(counts):
        raise RuntimeError(f"could not read cuobjdump -res-usage:\n{text}")
    return dict(zip(names, counts, strict=True))


def op_counts(code: str, ops: tuple[str, ...] = ("DFMA", "DMUL", "DADD")) -> dict[str, int]:
    """How many instructions of each opcode in ``ops`` (with any modifiers) ``code`` has."""
    return {op: len(re.findall(rf"\b{op}(?:\.[A-Z0-9_]+)*\s", code)) for op in ops}


def assemble(ptx: str, arch: str = "sm_90a", fmad: bool = False) -> bytes:
    """``ptxas`` of ``ptx`` for ``arch``: with ``fmad=False`` nothing is contracted."""
    tool = binary_utility("ptxas")
    if tool is None:
        raise RuntimeError("ptxas was not found (the nvidia-cuda-nvcc-cu12 wheel)")
    with tempfile.TemporaryDirectory() as folder:
        source, target = f"{folder}/kernel.ptx", f"{folder}/kernel.cubin"
        with open(source, "w") as file:
            file.write(ptx)
        done = subprocess.run([tool, f"-arch={arch}", f"--fmad={str(fmad).lower()}", source,
                               "-o", target], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"ptxas failed: {done.stderr.strip()}")
        with open(target, "rb") as file:
            return file.read()
