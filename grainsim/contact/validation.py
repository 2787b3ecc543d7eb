"""Input checks shared by every contact finder.

Numba kernels do not check bounds, so everything that reaches a kernel is
validated here first: shapes, dtypes, finiteness and ranges.  Every error is a
``ValueError`` that names the argument, the rule and the first offending index.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

#: Largest coordinate magnitude, radius, margin or cell size accepted.  Squared
#: distances of values up to this size cannot overflow float64 (1e100 squared
#: times a few is far below 1.8e308), so the contact test ``d^2 < cut^2`` is exact
#: in the sense of never turning into ``inf < inf``.
MAX_MAGNITUDE = 1e100

#: Smallest radius accepted: ``(2 * MIN_RADIUS) ** 2`` must not underflow to zero,
#: otherwise two coincident particles would not be reported as touching.
MIN_RADIUS = 1e-100


def _as_float_array(value: Any, name: str) -> np.ndarray:
    """Convert ``value`` to a float64 array, rejecting non-real dtypes."""
    array = np.asarray(value)
    if array.dtype == object or array.dtype.kind not in "iuf":
        raise ValueError(
            f"{name} must be an array of real numbers (float or integer), "
            f"got dtype {array.dtype}"
        )
    return np.asarray(array, dtype=np.float64, order="C")


def validate_particles(positions: Any, radii: Any) -> tuple[np.ndarray, np.ndarray]:
    """Check and convert particle positions and radii.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle centres.  float32 and integer input is converted to float64.
    radii : array_like, shape (N,)
        Particle radii, positive and finite.

    Returns
    -------
    positions : ndarray of float64, shape (N, 3), C-contiguous
    radii : ndarray of float64, shape (N,)

    Raises
    ------
    ValueError
        On a wrong shape or dtype, a non-finite coordinate, a radius that is not
        positive and finite, or values outside the supported magnitude range.
        The message names the first offending index.
    """
    pos = _as_float_array(positions, "positions")
    rad = _as_float_array(radii, "radii")
    if pos.size == 0 and pos.ndim <= 2:
        pos = pos.reshape(0, 3)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got shape {pos.shape}")
    n = pos.shape[0]
    if rad.ndim != 1:
        raise ValueError(f"radii must have shape (N,) = ({n},), got shape {rad.shape}")
    if rad.shape[0] != n:
        raise ValueError(
            f"radii and positions disagree: {rad.shape[0]} radii for {n} positions"
        )
    if n == 0:
        return pos, rad

    bad = _first_bad_values(pos, rad, MAX_MAGNITUDE, MIN_RADIUS)
    raise_bad_values(bad, n, lambda i: pos[i].tolist(), lambda i: float(rad[i]))
    return pos, rad


#: The rules checked per particle, in the order of :func:`raise_bad_values`'s ``bad``.
PARTICLE_RULES = ("non-finite position", "position too far", "NaN radius",
                  "non-positive radius", "infinite radius", "radius out of range")


def raise_bad_values(bad: Any, n: int, position: Any, radius: Any) -> None:
    """Raise the ``ValueError`` for the first rule of :data:`PARTICLE_RULES` broken.

    Parameters
    ----------
    bad : sequence of int, length 6
        First index breaking each rule, or ``n`` where none does (what
        :func:`_first_bad_values` and the CUDA check of device arrays compute).
    n : int
        Number of particles.
    position, radius : callable
        ``position(i)`` the coordinates of particle ``i`` as a list,
        ``radius(i)`` its radius as a float (read from wherever the arrays live).
    """
    bad = [int(b) for b in bad]
    if bad[0] < n:
        raise ValueError(f"positions[{bad[0]}] is not finite: {position(bad[0])}")
    if bad[1] < n:
        raise ValueError(
            f"positions[{bad[1]}] = {position(bad[1])} is beyond the supported range "
            f"|x| <= {MAX_MAGNITUDE:g}"
        )
    if bad[2] < n:
        raise ValueError(f"radii[{bad[2]}] is NaN")
    if bad[3] < n:
        raise ValueError(f"radii[{bad[3]}] = {radius(bad[3])!r} must be positive")
    if bad[4] < n:
        raise ValueError(f"radii[{bad[4]}] = {radius(bad[4])!r} is not finite")
    if bad[5] < n:
        raise ValueError(
            f"radii[{bad[5]}] = {radius(bad[5])!r} is outside the supported range "
            f"[{MIN_RADIUS:g}, {MAX_MAGNITUDE:g}]"
        )


@njit(cache=True, parallel=True)
def _first_bad_values(positions, radii, max_magnitude, min_radius):
    """First index breaking each rule, or N: [non-finite position, position too
    far, NaN radius, non-positive radius, infinite radius, radius out of range]."""
    n = positions.shape[0]
    chunks = 64
    first = np.full((chunks, 6), n, dtype=np.int64)
    for c in prange(chunks):
        for i in range((n * c) // chunks, (n * (c + 1)) // chunks):
            for axis in range(3):
                x = positions[i, axis]
                if not np.isfinite(x):
                    first[c, 0] = min(first[c, 0], i)
                elif abs(x) > max_magnitude:
                    first[c, 1] = min(first[c, 1], i)
            r = radii[i]
            if np.isnan(r):
                first[c, 2] = min(first[c, 2], i)
            elif not r > 0.0:
                first[c, 3] = min(first[c, 3], i)
            elif not np.isfinite(r):
                first[c, 4] = min(first[c, 4], i)
            elif r < min_radius or r > max_magnitude:
                first[c, 5] = min(first[c, 5], i)
    result = np.empty(6, dtype=np.int64)
    for rule in range(6):
        result[rule] = first[:, rule].min()
    return result


@njit(cache=True, parallel=True)
def bounding_box(positions):
    """Smallest and largest coordinate per axis, shape (2, 3); NaN-free input."""
    n = positions.shape[0]
    chunks = 64
    partial = np.empty((chunks, 2, 3))
    for c in prange(chunks):
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for i in range((n * c) // chunks, (n * (c + 1)) // chunks):
            for axis in range(3):
                x = positions[i, axis]
                lo[axis] = min(lo[axis], x)
                hi[axis] = max(hi[axis], x)
        partial[c, 0] = lo
        partial[c, 1] = hi
    box = np.empty((2, 3))
    for axis in range(3):
        box[0, axis] = partial[:, 0, axis].min()
        box[1, axis] = partial[:, 1, axis].max()
    return box


def _as_real_scalar(value: Any, name: str) -> float:
    # float() would also take "1.0" and True: neither is a number here.
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if np.ndim(value) != 0:
        raise ValueError(f"{name} must be a scalar, got {value!r}")
    return result


def validate_real(value: Any, name: str) -> float:
    """``value`` as a float: a real scalar, not a boolean or a string such as ``"1.0"``."""
    return _as_real_scalar(value, name)


def validate_margin(margin: Any, name: str = "margin") -> float:
    """Return ``margin`` as a float after checking it is finite and >= 0.

    ``name`` is what the message calls it (the engine passes ``"skin"``).
    """
    m = _as_real_scalar(margin, name)
    if not math.isfinite(m):
        raise ValueError(f"{name} must be finite, got {m!r}")
    if m < 0.0:
        raise ValueError(f"{name} must be >= 0, got {m!r}")
    if m > MAX_MAGNITUDE:
        raise ValueError(f"{name} = {m!r} exceeds the supported {MAX_MAGNITUDE:g}")
    return m


def validate_cell_size(cell_size: Any) -> float | None:
    """Return ``cell_size`` as a float (or None) after checking it is finite and > 0."""
    if cell_size is None:
        return None
    c = _as_real_scalar(cell_size, "cell_size")
    if not math.isfinite(c):
        raise ValueError(f"cell_size must be finite, got {c!r}")
    if not c > 0.0:
        raise ValueError(f"cell_size must be positive, got {c!r}")
    if c > MAX_MAGNITUDE:
        raise ValueError(f"cell_size = {c!r} exceeds the supported {MAX_MAGNITUDE:g}")
    return c
