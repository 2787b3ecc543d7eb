"""The CUDA backend: grainsim's kernels on an NVIDIA GPU, bit-identical to the CPU.

Importing this package needs neither numba-cuda nor a GPU; the kernel modules
import ``numba.cuda`` and are loaded only once :func:`require_cuda` has passed.

- :mod:`~grainsim.gpu.availability` — is CUDA usable here, and if not, what is
  missing (:func:`cuda_status`, :func:`require_cuda`, :class:`CudaUnavailableError`)
- :mod:`~grainsim.gpu.nofma` — fused multiply-add off for our kernels (the one
  home of that workaround)
- :mod:`~grainsim.gpu.kernels` — the registry of every kernel (:func:`kernel`),
  their launch and their PTX compilation (:func:`compile_all_ptx`)
- :mod:`~grainsim.gpu.arrays` — device arrays, and the device-wide stable sort
  and scan (CuPy on a GPU, NumPy otherwise: the same integers)
- :mod:`~grainsim.gpu.check` — input checks of arrays already on the device
- :mod:`~grainsim.gpu.rows` — pairs written as CSR rows in canonical order;
  :class:`~grainsim.gpu.rows.DeviceContacts`
- :mod:`~grainsim.gpu.search_center`, :mod:`~grainsim.gpu.search_overlap` — the
  kernels of the seed's two grids
- :mod:`~grainsim.gpu.search` — ``find_contacts(..., device="cuda")``
"""

from .availability import CudaUnavailableError, cuda_status, require_cuda
from .kernels import REGISTRY, compile_all_ptx, kernel
from .rows import DeviceContacts

__all__ = ["REGISTRY", "CudaUnavailableError", "DeviceContacts", "compile_all_ptx",
           "cuda_status", "kernel", "require_cuda"]
