"""Materials and the mixing rules that turn them into per-pair contact properties.

A :class:`Material` holds what a user measures: density, Young's modulus,
Poisson ratio, restitution and friction coefficients (and, for the linear
model, contact stiffnesses).  :func:`pair_tables` turns one material per
particle type into the per-type-pair tables the kernels read.

Mixing rules (LIGGGHTS 3.8 is the reference; ``src/global_properties.cpp``)
------------------------------------------------------------------------
- Effective Young's modulus (``createYeff``)::

      Y* = 1 / ((1 - nu_i^2) / E_i + (1 - nu_j^2) / E_j)

- Effective shear modulus (``createGeff``)::

      G* = 1 / (2 (2 - nu_i)(1 + nu_i) / E_i + 2 (2 - nu_j)(1 + nu_j) / E_j)

- Damping ratio from restitution (``createBetaEff``, ``createCoeffRestLog``)::

      beta = ln(e) / sqrt(ln(e)^2 + pi^2)          (beta <= 0)

- Restitution ``e`` and friction ``mu`` are per type pair in LIGGGHTS
  (``peratomtypepair``; the user writes the matrix).  grainsim fills that
  matrix with the arithmetic means ``e_ij = (e_i + e_j) / 2`` and
  ``mu_ij = (mu_i + mu_j) / 2``; for one material the matrix is that
  material's ``e`` and ``mu``, exactly what a LIGGGHTS deck with one type
  states.  To reproduce a multi-type LIGGGHTS deck, write these means into
  its ``coefficientRestitution`` / ``coefficientFriction`` matrices.
- Linear model stiffnesses: a material's ``normal_stiffness`` is the contact
  stiffness of two bodies of that material; two materials combine like two
  springs of stiffness ``2 k_i`` and ``2 k_j`` in series (PFC3D's linear
  model puts body stiffnesses in series)::

      k_ij = 2 k_i k_j / (k_i + k_j)            (= k when k_i = k_j)

A plane wall is a body of the wall material with infinite radius and mass: the
same formulas with ``R* = R_i`` and ``m* = m_i`` (``src/fix_wall_gran.cpp``,
``granular_wall.h``: ``sidata.meff = mass``, ``reff = radi``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Material", "PairTables", "pair_tables", "beta_from_restitution", "solid_volume",
           "sphere_mass"]


def _real(name: str, value: object) -> float:
    """``value`` as a float; a boolean or a string (``"2500"``) is not a number here."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {type(value).__name__} "
                         f"{value!r}")
    return float(value)


def _positive_finite(name: str, value: float) -> float:
    value = _real(name, value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return value


@dataclass(frozen=True)
class Material:
    """A particle (or wall) material.

    Parameters
    ----------
    density : float
        Mass density (kg/m^3), > 0.  Sets each sphere's mass
        ``m = 4/3 pi r^3 density`` and moment of inertia ``I = 2/5 m r^2``.
    youngs_modulus : float
        Young's modulus E (Pa), > 0.  Used by the Hertz–Mindlin model.
    poisson_ratio : float
        Poisson ratio nu, in (-1, 0.5).
    restitution : float
        Normal coefficient of restitution e, in (0, 1]; 1 means no damping.
    friction : float
        Coulomb friction coefficient mu, >= 0.
    normal_stiffness, tangential_stiffness : float, optional
        Contact stiffnesses kn, kt (N/m) of the linear model, > 0.  Default:
        ``None``; required when ``model="linear"``.

    Raises
    ------
    ValueError
        Naming the bad value (non-positive density, E or stiffness, nu outside
        (-1, 0.5), e outside (0, 1], mu < 0, or anything not finite).
    """

    density: float
    youngs_modulus: float
    poisson_ratio: float
    restitution: float
    friction: float
    normal_stiffness: float | None = None
    tangential_stiffness: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "density", _positive_finite("density", self.density))
        set_(self, "youngs_modulus", _positive_finite("youngs_modulus", self.youngs_modulus))
        nu = _real("poisson_ratio", self.poisson_ratio)
        if not (-1.0 < nu < 0.5):
            raise ValueError(f"poisson_ratio must lie in (-1, 0.5), got {self.poisson_ratio!r}")
        set_(self, "poisson_ratio", nu)
        e = _real("restitution", self.restitution)
        if not (0.0 < e <= 1.0):
            raise ValueError(f"restitution must lie in (0, 1], got {self.restitution!r}")
        set_(self, "restitution", e)
        mu = _real("friction", self.friction)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise ValueError(f"friction must be finite and >= 0, got {self.friction!r}")
        set_(self, "friction", mu)
        for name in ("normal_stiffness", "tangential_stiffness"):
            value = getattr(self, name)
            if value is not None:
                set_(self, name, _positive_finite(name, value))

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) (Pa)."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


def beta_from_restitution(e: np.ndarray | float) -> np.ndarray:
    """``ln(e) / sqrt(ln(e)^2 + pi^2)``: LIGGGHTS' ``betaeff`` (0 for e = 1)."""
    log_e = np.log(np.asarray(e, dtype=np.float64))
    return log_e / np.sqrt(log_e * log_e + math.pi ** 2)


@dataclass(frozen=True)
class PairTables:
    """Contact properties per type pair (particle–particle) and per type (wall).

    All arrays are float64; ``T`` is the number of particle types.

    Attributes
    ----------
    youngs_eff, shear_eff, beta, friction, kn, kt : (T + 1, T) arrays
        Rows ``0..T-1``: type pairs; row ``T``: the wall against each type.
        ``youngs_eff`` Y* (Pa), ``shear_eff`` G* (Pa), ``beta`` (<= 0),
        ``friction`` mu, ``kn``/``kt`` linear stiffnesses (N/m; 0 when unset).
    """

    youngs_eff: np.ndarray
    shear_eff: np.ndarray
    beta: np.ndarray
    friction: np.ndarray
    kn: np.ndarray
    kt: np.ndarray

    def packed(self) -> np.ndarray:
        """All tables stacked, shape (6, T + 1, T), in the order the kernels read."""
        return np.ascontiguousarray(np.stack([self.youngs_eff, self.shear_eff, self.beta,
                                              self.friction, self.kn, self.kt]))


def _mix(a: Material, b: Material) -> tuple[float, float, float, float, float, float]:
    ya = (1.0 - a.poisson_ratio ** 2) / a.youngs_modulus
    yb = (1.0 - b.poisson_ratio ** 2) / b.youngs_modulus
    ga = 2.0 * (2.0 - a.poisson_ratio) * (1.0 + a.poisson_ratio) / a.youngs_modulus
    gb = 2.0 * (2.0 - b.poisson_ratio) * (1.0 + b.poisson_ratio) / b.youngs_modulus
    e = 0.5 * (a.restitution + b.restitution) if a is not b else a.restitution
    mu = 0.5 * (a.friction + b.friction) if a is not b else a.friction

    def series(ka: float | None, kb: float | None) -> float:
        if ka is None or kb is None:
            return 0.0
        return 2.0 * ka * kb / (ka + kb) if ka != kb else ka

    return (1.0 / (ya + yb), 1.0 / (ga + gb), float(beta_from_restitution(e)), mu,
            series(a.normal_stiffness, b.normal_stiffness),
            series(a.tangential_stiffness, b.tangential_stiffness))


def pair_tables(materials: Sequence[Material], wall_material: Material | None) -> PairTables:
    """Per-type-pair contact properties by the module's mixing rules.

    Parameters
    ----------
    materials : sequence of Material, length T
        Material of each particle type.
    wall_material : Material or None
        Material of every wall; ``None``: each particle meets a wall of its
        own material.
    """
    t = len(materials)
    out = np.zeros((6, t + 1, t), dtype=np.float64)
    for i, a in enumerate(materials):
        for j, b in enumerate(materials):
            out[:, i, j] = _mix(a, b)
        out[:, t, i] = _mix(a, a if wall_material is None else wall_material)
    return PairTables(*(out[k].copy() for k in range(6)))


def solid_volume(radii) -> float:
    """Total volume of spheres (m^3): ``(4/3) pi sum r^3``, the one formula for it.

    Parameters
    ----------
    radii : ndarray
        Radii (m).
    """
    return float((4.0 / 3.0) * np.pi * np.sum(radii ** 3))


def sphere_mass(radii, density):
    """Mass of spheres (kg): ``4/3 pi r^3 rho``, the one formula the engine uses.

    Parameters
    ----------
    radii : float or ndarray
        Radii (m).
    density : float or ndarray
        Densities (kg/m^3), broadcast against ``radii``.
    """
    return 4.0 / 3.0 * math.pi * radii ** 3 * density
