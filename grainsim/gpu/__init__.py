"""GPU backend (CUDA through numba-cuda)."""
