"""The machine code a GPU would run: every kernel built as a launch builds it, no GPU.

``tests/test_gpu_ptx.py`` checks the PTX of ``cuda.compile_ptx``, which never
takes the path a launch on a device takes: ``numba.cuda.jit`` then
``CUDACodeLibrary.get_cubin`` (NVVM, then nvJitLink; with link-time
optimisation, NVVM's LTO-IR and nvJitLink's optimiser).  Here each registered
kernel is built by :class:`grainsim.gpu.kernels.Kernel` itself, with a
stand-in for the driver only where the cubin would be loaded
(:func:`grainsim.gpu.offline.offline_device`), for compute capability 9.0
(``sm_90a``, as numba-cuda targets an H100), and its SASS is read with
``cuobjdump -sass``.

* Multiply-adds: the double-precision ``DFMA`` of each kernel must be exactly
  those of ``ptxas --fmad=false`` on the kernel's uncontracted PTX (the
  correctly rounded division and square root are made of ``DFMA``); the guard
  shows numba-cuda's default (LTO) build has more.
* Registers: each kernel's register count must allow its declared
  ``max_threads`` (65,536 registers per block); the guard shows the largest
  kernels cannot launch 1024 threads, which the step used to accept.

Needs ``cuobjdump`` and ``nvdisasm`` (the ``nvidia-cuda-cuobjdump`` and
``nvidia-cuda-nvdisasm`` wheels of the test extras) and ``ptxas``
(``nvidia-cuda-nvcc-cu12``, from ``numba-cuda[cu12]``).
"""

from __future__ import annotations

import os

import pytest

pytest.importorskip("numba_cuda", reason="numba-cuda is not installed (pip install .[test])")

from numba import cuda  # noqa: E402

from grainsim.gpu import kernels, nofma, offline  # noqa: E402

if os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0"):
    pytest.skip("the simulator compiles nothing", allow_module_level=True)
_MISSING = [tool for tool in ("cuobjdump", "nvdisasm", "ptxas")
            if offline.binary_utility(tool) is None]
if _MISSING:
    pytest.skip(f"CUDA binary utilities missing: {', '.join(_MISSING)} (pip install .[test])",
                allow_module_level=True)

CC = (9, 0)
PREFIX = "grainsim.gpu."
#: Kernels whose floating-point work contraction would change (the guard's cases).
GUARDED = ("step_kernels.kick_drift", "search_center.center_search")


@pytest.fixture(scope="module")
def built() -> dict[tuple[str, str], bytes]:
    """The cubin of every registered kernel and signature, as a launch on a GPU builds it."""
    out = {}
    for name, spec in kernels.load_all().items():
        for signature, cubin in offline.device_cubins(spec, CC).items():
            out[name, signature] = cubin
    return out


def _uncontracted(name: str, signature: str) -> dict[str, int]:
    """Opcode counts of ``ptxas --fmad=false`` on the kernel's FMA-free PTX."""
    spec = kernels.REGISTRY[name]
    with kernels.assume_compute_capability(CC), nofma.no_fma():
        ptx, _ = cuda.compile_ptx(spec.py_func, signature, cc=CC)
    assert "fma.rn.f64" not in ptx
    return offline.op_counts(offline.sass(offline.assemble(ptx, "sm_90a", fmad=False)))


def _entry(spec: kernels.KernelSpec, cubin: bytes) -> int:
    """Registers of the kernel's entry in ``cubin`` (helpers such as ``__cuda_sm20_div``
    are separate functions there)."""
    counts = offline.registers(cubin)
    short = spec.py_func.__name__
    found = [count for fn, count in counts.items() if f"{len(short)}{short}B" in fn]
    assert len(found) == 1, counts
    return found[0]


def test_every_kernel_is_built_for_sm_90a(built) -> None:
    assert {name for name, _ in built} == set(kernels.REGISTRY)
    for key, cubin in built.items():
        assert "code for sm_90a" in offline.sass(cubin), key


def test_multiply_adds_are_those_of_the_uncontracted_build(built) -> None:
    got, wanted = {}, {}
    for (name, signature), cubin in built.items():
        got[name] = offline.op_counts(offline.sass(cubin))["DFMA"]
        wanted[name] = _uncontracted(name, signature)["DFMA"]
    assert got == wanted
    # The counts mean something: the kernels with floating-point work have DFMA
    # (division and square root), pairs 181 for compute capability 9.0.
    assert got[PREFIX + "step_kernels.pairs"] > 100


@pytest.mark.parametrize("name", GUARDED)
def test_the_default_build_would_contract(built, name, monkeypatch) -> None:
    """numba-cuda's defaults (LTO, since nvJitLink is installed), as before the fix:
    more DFMA than the uncontracted build, although NVVM was given ``-fma=0``."""
    spec = kernels.REGISTRY[PREFIX + name]
    monkeypatch.setattr(kernels, "jit_options", lambda spec: {})
    monkeypatch.setattr(nofma, "REFUSE_LTO", False)
    (signature, cubin), = offline.device_cubins(spec, CC).items()
    fused = offline.op_counts(offline.sass(cubin))["DFMA"]
    plain = offline.op_counts(offline.sass(built[PREFIX + name, signature]))["DFMA"]
    assert fused > plain == _uncontracted(PREFIX + name, signature)["DFMA"]


def test_no_fma_refuses_link_time_optimisation() -> None:
    spec = kernels.REGISTRY[PREFIX + "check._first_bad"]
    with offline.offline_device(CC), nofma.no_fma(), \
            pytest.raises(ValueError, match="link-time optimisation"):
        cuda.jit(list(spec.signatures), lto=True)(spec.py_func)


def test_registers_allow_each_kernel_its_max_threads(built) -> None:
    limits = {}
    for (name, _), cubin in built.items():
        spec = kernels.REGISTRY[name]
        limits[name] = kernels.max_threads_for_registers(_entry(spec, cubin))
        assert limits[name] >= spec.max_threads, (name, limits[name], spec.max_threads)
    # The guard: 1024 threads, accepted before, cannot launch the largest kernels.
    assert limits[PREFIX + "step_kernels.walls"] < 1024
    assert limits[PREFIX + "step_kernels.pairs"] < 1024


def test_the_driver_limit_is_applied_on_a_device() -> None:
    """A kernel declaring more than its registers allow is held to the driver's limit
    (the stand-in driver's, from the registers of the real build)."""
    spec = kernels.REGISTRY[PREFIX + "step_kernels.walls"]
    loose = kernels.Kernel(kernels.KernelSpec(spec.name, spec.py_func, spec.signatures, 1024))
    with offline.offline_device(CC):
        limit = loose.device_max_threads()
        assert limit < 1024 and limit % 32 == 0
        loose.check_threads(limit)
        with pytest.raises(ValueError, match=rf"step_kernels\.walls accepts: at most {limit}"):
            loose.check_threads(limit + 32)


@pytest.mark.parametrize(("registers", "threads"),
                         [(111, 576), (104, 608), (75, 800), (72, 896), (64, 1024),
                          (40, 1024), (255, 256)])
def test_max_threads_for_registers(registers, threads) -> None:
    """The figures of ``ptxas -v`` and the occupancy calculator for sm_90."""
    assert kernels.max_threads_for_registers(registers) == threads
