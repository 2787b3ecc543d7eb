"""Fused multiply-add off for grainsim's kernels: the one home of this workaround.

Why
---
A GPU result equals the CPU result bit for bit only if both round every
operation the same way.  NVVM contracts ``a * b + c`` into ``fma.rn.f64`` by
default (one rounding instead of two), and numba-cuda has no public switch to
stop it (NVIDIA/numba-cuda#118, PR #839).  NVVM itself accepts ``-fma=0``.
It has effect only when NVVM emits PTX: with link-time optimisation (which
numba-cuda turns on whenever nvJitLink is installed) NVVM emits LTO-IR and
nvJitLink contracts at link time, whatever NVVM was told.  So the registered
kernels are compiled with ``lto=False`` (:func:`grainsim.gpu.kernels.jit_options`),
and :func:`no_fma` refuses LTO-IR outright.

How
---
numba-cuda passes its NVVM options to
``numba.cuda.cudadrv.nvvm.compile_ir(llvmir, **options)``.  :func:`install`
wraps that function once; the wrapper adds ``fma=False`` only while the calling
thread is inside :func:`no_fma`.  Every launch and PTX compilation of a
registered kernel (:mod:`grainsim.gpu.kernels`) runs inside :func:`no_fma`, so
kernels are compiled (lazily, on first launch) without contraction, and code of
other packages compiled outside that block is untouched.  ``fastmath`` must stay
off for our kernels (it turns ``fma`` back on and flushes denormals).

``tests/test_gpu_ptx.py`` compiles every registered kernel to PTX and fails if
``fma.rn.f64`` appears; ``tests/test_gpu_sass.py`` builds each as a launch on a
GPU builds it (compile and link, :mod:`grainsim.gpu.offline`) and compares the
multiply-adds of its machine code with an assembly that contracts nothing, so
a numba-cuda change that breaks this is caught.
When numba-cuda grows a public option, replace this module by it.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from .availability import simulator_enabled

__all__ = ["install", "no_fma"]

#: Whether :func:`no_fma` refuses LTO-IR (the tests switch it off to show why).
REFUSE_LTO = True

_state = threading.local()
_installed = False
_lock = threading.Lock()


def _active() -> bool:
    return getattr(_state, "depth", 0) > 0


def install() -> None:
    """Wrap numba-cuda's ``nvvm.compile_ir`` once (idempotent)."""
    global _installed
    with _lock:
        if _installed or simulator_enabled():
            return  # the simulator compiles nothing
        from numba.cuda.cudadrv import nvvm

        original = nvvm.compile_ir

        def compile_ir(llvmir: Any, **options: Any) -> Any:
            if _active():
                if options.get("fastmath"):
                    raise ValueError("grainsim kernels must not be compiled with fastmath")
                if "gen-lto" in options and REFUSE_LTO:
                    raise ValueError(
                        "grainsim kernels must not be compiled with link-time optimisation "
                        "(lto=False): nvJitLink would contract multiply-adds")
                options["fma"] = False
            return original(llvmir, **options)

        compile_ir.__wrapped__ = original  # type: ignore[attr-defined]
        nvvm.compile_ir = compile_ir
        _installed = True


@contextmanager
def no_fma() -> Iterator[None]:
    """Within this block, kernels compiled by this thread get NVVM's ``-fma=0``.

    Raises
    ------
    ValueError
        When a kernel is compiled inside with ``fastmath`` or to LTO-IR.
    """
    install()
    _state.depth = getattr(_state, "depth", 0) + 1
    try:
        yield
    finally:
        _state.depth -= 1
