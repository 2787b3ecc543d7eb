"""Sphere packings for demonstrations, studies, benchmarks and scenes.

- :func:`random_radii`, :func:`random_packing`, :func:`cube_side`: *random*
  placements (spheres may overlap), the standard input for measuring contact
  detection: centres uniform in a cube sized for a given solid fraction, radii
  drawn from a named distribution.
- :func:`dense_packing`: a dense random packing without overlaps of given
  radii in a box (:mod:`grainsim.packing.dense`).
- :func:`poured_packing`: the bed a pour under gravity leaves, every sphere
  resting on its neighbours (:mod:`grainsim.packing.poured`).
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.materials import solid_volume

__all__ = ["DISTRIBUTIONS", "cube_side", "random_packing", "random_radii"]

#: Radius distributions understood by :func:`random_radii`.
DISTRIBUTIONS = ("uniform", "bidisperse", "volume", "lognormal")


def random_radii(n: int, rmin: float, rmax: float, distribution: str = "uniform",
                 large_fraction: float = 0.01, seed: int = 0) -> np.ndarray:
    """Draw ``n`` radii between ``rmin`` and ``rmax``.

    Parameters
    ----------
    n : int
        Number of radii.
    rmin, rmax : float
        Smallest and largest radius (length units), ``0 < rmin <= rmax``.
    distribution : {"uniform", "bidisperse", "volume", "lognormal"}
        ``"uniform"``: uniform in radius by number.  ``"bidisperse"``: a number
        fraction ``large_fraction`` of radius ``rmax``, the rest ``rmin``.
        ``"volume"``: equal solid volume per radius class of equal width, a
        truncated power law with number density proportional to r**-3 over
        [rmin, rmax] (many more small particles).
        ``"lognormal"``: ``ln r`` normal with median ``sqrt(rmin * rmax)`` and
        standard deviation ``ln(rmax / rmin) / 4``, truncated to [rmin, rmax]
        (the limits sit at two standard deviations; draws outside are redrawn).
    large_fraction : float
        Number fraction of large particles for ``"bidisperse"``.
    seed : int
        Seed of the random generator.

    Returns
    -------
    ndarray of float64, shape (n,)
    """
    for name, value in (("rmin", rmin), ("rmax", rmax)):
        if isinstance(value, (bool, str, bytes)) or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not 0 < rmin <= rmax:
        raise ValueError(f"need 0 < rmin <= rmax, got rmin={rmin!r}, rmax={rmax!r}")
    rng = np.random.default_rng(seed)
    if distribution == "uniform":
        return rng.uniform(rmin, rmax, n)
    if distribution == "bidisperse":
        if not 0 <= large_fraction <= 1:
            raise ValueError(f"large_fraction must be in [0, 1], got {large_fraction!r}")
        large = rng.random(n) < large_fraction
        return np.where(large, rmax, rmin).astype(np.float64)
    if distribution == "volume":
        if rmin == rmax:
            return np.full(n, float(rmin))
        # Inverse CDF of p(r) ~ r**-3 on [rmin, rmax].
        u = rng.random(n)
        a, b = rmin ** -2.0, rmax ** -2.0
        return (a - u * (a - b)) ** -0.5
    if distribution == "lognormal":
        if rmin == rmax:
            return np.full(n, float(rmin))
        return _truncated_lognormal(rng, n, rmin, rmax)
    raise ValueError(f"unknown distribution {distribution!r}; choose one of {DISTRIBUTIONS}")


def _truncated_lognormal(rng: np.random.Generator, n: int, rmin: float,
                         rmax: float) -> np.ndarray:
    """Lognormal radii truncated to [rmin, rmax] at two standard deviations of ln r."""
    mu = 0.5 * (np.log(rmin) + np.log(rmax))
    sigma = 0.25 * (np.log(rmax) - np.log(rmin))
    radii = np.empty(n)
    missing = np.arange(n)
    while missing.size:  # 95 % of draws land inside; a few rounds suffice
        draw = np.exp(rng.normal(mu, sigma, missing.size))
        inside = (draw >= rmin) & (draw <= rmax)
        radii[missing[inside]] = draw[inside]
        missing = missing[~inside]
    return radii


def cube_side(radii: np.ndarray, solid_fraction: float) -> float:
    """Side of the cube in which ``radii`` fill ``solid_fraction`` of the volume."""
    if not 0 < solid_fraction:
        raise ValueError(f"solid_fraction must be positive, got {solid_fraction!r}")
    return float((solid_volume(radii) / solid_fraction) ** (1.0 / 3.0))


def random_packing(n: int, rmin: float, rmax: float, solid_fraction: float = 0.5,
                   distribution: str = "uniform", large_fraction: float = 0.01,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random centres in a cube sized for ``solid_fraction``, radii from a distribution.

    Returns
    -------
    positions : ndarray of float64, shape (n, 3)
        Centres uniform in ``[0, L)**3`` (length units).
    radii : ndarray of float64, shape (n,)
    """
    radii = random_radii(n, rmin, rmax, distribution, large_fraction, seed)
    side = cube_side(radii, solid_fraction)
    positions = np.random.default_rng(seed + 1).random((n, 3)) * side
    return positions, radii
