"""Where contact detection runs: the devices and the grids each supports.

Kept apart from the finders and from the GPU code (importing it needs no
numba-cuda), so the entry point, the GPU search, the engine and the study
check requests against one list, with one message.
"""

from __future__ import annotations

__all__ = ["CUDA_GRIDS", "DEVICES", "cuda_grid_refusal"]

#: Devices :func:`grainsim.find_contacts` runs on.
DEVICES = ("cpu", "cuda")
#: Grids whose search runs on the GPU (``device="cuda"``).
CUDA_GRIDS = ("center", "overlap")


def cuda_grid_refusal(grid: str) -> str:
    """Why ``grid`` does not run on the GPU ("" when it does)."""
    if grid in CUDA_GRIDS:
        return ""
    return (f'grid={grid!r} does not run on the GPU yet: device="cuda" supports '
            f'grid={" or ".join(repr(g) for g in CUDA_GRIDS)}')
