"""Axis-aligned regions (outlets, insertions, stress averages): the one check of ``(lo, hi)``."""

from __future__ import annotations

import numpy as np

__all__ = ["validate_region"]


def validate_region(region, box_lo: np.ndarray, box_hi: np.ndarray) -> np.ndarray:
    """``region`` as a (2, 3) float64 ``(lo, hi)``; None gives the box.

    Raises
    ------
    ValueError
        When it is not a pair of finite 3-vectors with ``lo < hi``.
    """
    if region is None:
        return np.array([box_lo, box_hi], dtype=np.float64)
    try:
        lo, hi = region
        lo, hi = np.asarray(lo), np.asarray(hi)
        if lo.dtype.kind not in "iuf" or hi.dtype.kind not in "iuf":  # no strings, booleans
            raise TypeError
        bounds = np.array([lo.astype(np.float64), hi.astype(np.float64)])
    except (TypeError, ValueError):
        raise ValueError(f"region must be a pair (lo, hi) of 3-vectors, got {region!r}") from None
    if bounds.shape != (2, 3) or not np.all(np.isfinite(bounds)):
        raise ValueError(f"region must be a pair (lo, hi) of finite 3-vectors, got {region!r}")
    if not np.all(bounds[0] < bounds[1]):
        raise ValueError(f"region needs lo < hi on every axis, got lo={bounds[0].tolist()} "
                         f"hi={bounds[1].tolist()}")
    return bounds
