"""Is a CUDA device usable here?  And if not, what exactly is missing.

``device="cuda"`` needs three things: the ``numba-cuda`` package, an NVIDIA
driver (``libcuda``) and at least one GPU.  :func:`cuda_status` checks them in
that order without raising; :func:`require_cuda` raises
:class:`CudaUnavailableError` naming the first one missing, before any work is
done.  numba-cuda's simulator (``NUMBA_ENABLE_CUDASIM=1``) counts as a device:
it is how the kernels are tested on machines without a GPU.
"""

from __future__ import annotations

import importlib.util
import os

__all__ = ["CudaUnavailableError", "cuda_status", "require_cuda", "simulator_enabled"]

#: How to get the optional GPU dependencies.
INSTALL_HINT = 'pip install "grainsim[gpu]" (numba-cuda[cu12] and cupy-cuda12x)'


class CudaUnavailableError(RuntimeError):
    """``device="cuda"`` was asked for on a machine that cannot run CUDA kernels."""


def simulator_enabled() -> bool:
    """Whether numba-cuda's simulator is switched on (``NUMBA_ENABLE_CUDASIM=1``)."""
    return os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0")


def numba_cuda_installed() -> bool:
    """Whether the ``numba-cuda`` package (not numba's deprecated built-in) is importable."""
    return importlib.util.find_spec("numba_cuda") is not None


def cuda_status() -> tuple[bool, str]:
    """``(usable, reason)``: whether CUDA kernels can run, and a sentence saying why not.

    The reason is empty when usable; otherwise it names what is missing:
    numba-cuda not installed, no driver, or no GPU.
    """
    if not numba_cuda_installed():
        return False, f"numba-cuda is not installed ({INSTALL_HINT})"
    if simulator_enabled():
        return True, ""
    from numba import cuda
    from numba.cuda.cudadrv.error import CudaSupportError

    try:
        count = len(cuda.gpus)
    except CudaSupportError as error:
        text = " ".join(str(error).split())
        if "driver library cannot be found" in text:
            return False, ("no NVIDIA CUDA driver was found (libcuda is missing): this "
                           "machine cannot run CUDA kernels")
        return False, f"the CUDA driver could not be initialised: {text}"
    if count == 0:
        return False, "the CUDA driver found no GPU on this machine"
    return True, ""


def require_cuda(feature: str = 'device="cuda"') -> None:
    """Raise :class:`CudaUnavailableError` unless CUDA kernels can run.

    Parameters
    ----------
    feature : str
        What asked for the GPU, for the message.

    Raises
    ------
    CudaUnavailableError
        Naming what is missing (numba-cuda, the driver or a GPU).
    """
    usable, reason = cuda_status()
    if not usable:
        raise CudaUnavailableError(f"{feature} needs a CUDA GPU, but {reason}")
