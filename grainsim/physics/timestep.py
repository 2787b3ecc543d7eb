"""Automatic time steps: a fraction of the Rayleigh time (Hertz) or of sqrt(m/k) (linear, hooke)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["RAYLEIGH_FRACTION", "CRITICAL_FRACTION", "rayleigh_time", "default_time_step"]

#: Fraction of the smallest Rayleigh time used as the default Hertz step.  LIGGGHTS
#: warns above 20 % of the Rayleigh time; 15 % leaves a margin for fast impacts.
RAYLEIGH_FRACTION = 0.15
#: Fraction of the smallest ``sqrt(m / k)`` used as the default linear step (a
#: head-on pair contact then lasts at least ``pi sqrt(m / 2k) / dt`` ~ 22 steps).
CRITICAL_FRACTION = 0.1


def rayleigh_time(radius, density, shear_modulus, poisson_ratio):
    """Rayleigh time ``pi r sqrt(rho / G) / (0.1631 nu + 0.8766)`` (s).

    The time a Rayleigh surface wave takes to cross a sphere (Li, Xu & Thornton,
    Powder Technol. 2005); the usual bound on a Hertzian DEM step.
    """
    radius = np.asarray(radius, dtype=np.float64)
    return (math.pi * radius * np.sqrt(np.asarray(density) / np.asarray(shear_modulus))
            / (0.1631 * np.asarray(poisson_ratio) + 0.8766))


def default_time_step(model: str, radii: np.ndarray, masses: np.ndarray, types: np.ndarray,
                      materials) -> float:
    """The default step of ``model`` for these particles (see the module constants)."""
    if model == "hertz":
        density = np.array([m.density for m in materials])[types]
        shear = np.array([m.shear_modulus for m in materials])[types]
        nu = np.array([m.poisson_ratio for m in materials])[types]
        return float(RAYLEIGH_FRACTION * np.min(rayleigh_time(radii, density, shear, nu)))
    # Linear and hooke (whose kt defaults to 2/7 kn).
    kn = np.array([m.normal_stiffness for m in materials])[types]
    kt = np.array([m.hooke_tangential_stiffness for m in materials])[types]
    return float(CRITICAL_FRACTION * np.min(np.sqrt(masses / np.maximum(kn, kt))))
