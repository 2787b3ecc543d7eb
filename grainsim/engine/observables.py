"""What a :class:`~grainsim.Simulation` reports about its contacts: result types and stress.

The engine computes these with its own kernels
(:meth:`~grainsim.Simulation.contact_forces`,
:meth:`~grainsim.Simulation.wall_forces`, :meth:`~grainsim.Simulation.stress`);
this module holds the result types and the averaging behind the stress, which
knows forces, branch vectors and masses, never the engine's internals.

Sign convention of the stress: **compression positive**, as in soil
mechanics.  For a contact ``c`` acting on body ``p`` with force ``f_c`` (from
its partner) and branch vector ``l_c`` from the partner's centre (or the wall
contact point) to ``p``'s centre, a compressive contact has ``f_c`` parallel
to ``l_c``, and

    sigma = (1 / V) sum_c w_c f_c (x) l_c + (1 / V) sum_p m_p v'_p (x) v'_p

where ``w_c`` is the fraction of the branch segment inside the averaging
region (1 for the whole box; a region is half-open, ``lo <= x < hi``) and
``v'_p`` a particle's velocity relative to the region's mass-weighted mean
velocity.  Weighting by the segment fraction
is the exact volume average of the contact stress field over a box-shaped
region (a top-hat coarse graining, Goldhirsch 2010, Granular Matter 12:239),
so thin regions, such as a slab at the floor, come out right.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base.regions import validate_region

__all__ = ["ContactForces", "WallForces", "Stress", "segment_fraction_inside",
           "contact_stress", "kinetic_stress", "validate_region"]


@dataclass(frozen=True)
class ContactForces:
    """Touching particle pairs and their forces at one state.

    Pairs are oriented and sorted as :meth:`grainsim.Simulation.contacts`:
    stable ids ``i < j``, rows sorted by ``(i, j)``.

    Attributes
    ----------
    pairs : (K, 2) int64
        Stable ids ``(i, j)``, ``i < j``.
    normal, tangential : (K, 3) float64
        Normal and tangential parts of the force on ``i`` from ``j`` (N).
    overlap : (K,) float64
        ``r_i + r_j - |x_i - x_j|`` (m), > 0.
    point : (K, 3) float64
        Contact point (m): the middle of the overlap, on the line of centres
        at ``r_i - overlap / 2`` from ``x_i``.
    branch : (K, 3) float64
        ``x_i - x_j`` (m): from ``j``'s centre to ``i``'s (to ``j``'s periodic
        image the pair touches through: ``x_i - (x_j + shifts * L)``).
    shifts : (K, 3) int64
        Periodic image shift of ``j`` (zeros without periodic axes).
    """

    pairs: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    overlap: np.ndarray
    point: np.ndarray
    branch: np.ndarray
    shifts: np.ndarray = None  # type: ignore[assignment]  # zeros (K, 3) when not given

    def __post_init__(self) -> None:
        if self.shifts is None:
            object.__setattr__(self, "shifts", np.zeros((self.pairs.shape[0], 3), np.int64))

    @property
    def force(self) -> np.ndarray:
        """Total force on ``i`` from ``j`` (N), shape (K, 3)."""
        return self.normal + self.tangential

    def __len__(self) -> int:
        return int(self.pairs.shape[0])


@dataclass(frozen=True)
class WallForces:
    """What the particles do to each wall face at one state.

    Attributes
    ----------
    walls : tuple of str
        Face names (``"x-"``, ...), in the box's fixed order.
    force : (W, 3) float64
        Force the particles exert on each wall (N): a bed of weight ``W`` at
        rest pushes the floor ``z-`` with ``(0, 0, -W)``.
    torque : (W, 3) float64
        Torque of those forces about :attr:`centre` (N m), each force acting
        at its contact point (the particle centre projected onto the wall).
    centre : (W, 3) float64
        Centre of each face (m), the point torques are taken about.
    contacts : (W,) int64
        Particles touching each wall.
    particle_contacts : (N,) int64
        Number of walls each particle touches, by stable id.
    """

    walls: tuple[str, ...]
    force: np.ndarray
    torque: np.ndarray
    centre: np.ndarray
    contacts: np.ndarray
    particle_contacts: np.ndarray

    def by_wall(self) -> dict[str, np.ndarray]:
        """``{face name: force (3,)}``, the force on each wall."""
        return {name: self.force[k] for k, name in enumerate(self.walls)}


@dataclass(frozen=True)
class Stress:
    """Stress tensors averaged over a region (Pa), compression positive.

    Attributes
    ----------
    contact : (3, 3) float64
        The Love–Weber contact stress ``(1/V) sum_c w_c f_c (x) l_c``; its
        rows are the force components, columns the branch components (it is
        not symmetric while tangential forces or rotation matter).
    kinetic : (3, 3) float64
        ``(1/V) sum_p m_p v'_p (x) v'_p`` over the active particles whose
        centre lies in the region (``lo <= x < hi``), with velocities relative
        to their mass-weighted mean.
    volume : float
        ``V``, the region's volume (m^3).
    region : (2, 3) float64
        ``(lo, hi)`` of the region.
    """

    contact: np.ndarray
    kinetic: np.ndarray
    volume: float
    region: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """``contact + kinetic`` (Pa), shape (3, 3)."""
        return self.contact + self.kinetic

    @property
    def pressure(self) -> float:
        """Mean normal stress ``trace(total) / 3`` (Pa), compression positive."""
        return float(np.trace(self.total)) / 3.0


def segment_fraction_inside(start: np.ndarray, end: np.ndarray, region: np.ndarray,
                            closed_upper: bool = False) -> np.ndarray:
    """Fraction of each segment ``start -> end`` that lies inside an axis-aligned box.

    Parameters
    ----------
    start, end : (K, 3) float64
        Segment end points.
    region : (2, 3) float64
        ``(lo, hi)``, half-open ``lo <= x < hi`` (closed with ``closed_upper``).
        This matters only for a segment lying in a face of the region: it is
        counted in exactly one of two regions that share that face.
    closed_upper : bool
        Count the upper faces as inside (for the whole simulation box).

    Returns
    -------
    (K,) float64 in [0, 1]

    Examples
    --------
    >>> import numpy as np
    >>> box = np.array([[0.0, 0, 0], [1.0, 1, 1]])
    >>> segment_fraction_inside(np.array([[-1.0, 0.5, 0.5], [0.2, 0.2, 0.2]]),
    ...                         np.array([[1.0, 0.5, 0.5], [0.3, 0.3, 0.3]]), box).tolist()
    [0.5, 1.0]
    """
    d = end - start
    t0 = np.zeros(start.shape[0])
    t1 = np.ones(start.shape[0])
    lo, hi = region
    for axis in range(3):
        a, da = start[:, axis], d[:, axis]
        moving = da != 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[axis] - a) / da
            tb = (hi[axis] - a) / da
        # A segment that does not move along this axis is inside for all t or for none.
        within = (a >= lo[axis]) & ((a <= hi[axis]) if closed_upper else (a < hi[axis]))
        enter = np.where(moving, np.minimum(ta, tb), np.where(within, -np.inf, np.inf))
        leave = np.where(moving, np.maximum(ta, tb), np.where(within, np.inf, -np.inf))
        t0 = np.maximum(t0, enter)
        t1 = np.minimum(t1, leave)
    return np.clip(t1 - t0, 0.0, 1.0)


def contact_stress(forces: np.ndarray, branches: np.ndarray, weights: np.ndarray,
                   volume: float) -> np.ndarray:
    """``(1/V) sum_c w_c f_c (x) l_c`` (Pa), shape (3, 3).

    Parameters
    ----------
    forces : (K, 3) float64
        Force on the body of each contact (N).
    branches : (K, 3) float64
        From the partner (or wall contact point) to that body's centre (m).
    weights : (K,) float64
        Share of each contact counted (segment fraction inside the region).
    volume : float
        Averaging volume (m^3).
    """
    return np.einsum("k,ki,kj->ij", weights, forces, branches) / volume


def kinetic_stress(masses: np.ndarray, velocities: np.ndarray, volume: float) -> np.ndarray:
    """``(1/V) sum_p m_p v'_p (x) v'_p`` with ``v'`` relative to the mass-weighted mean (Pa)."""
    if masses.shape[0] == 0:
        return np.zeros((3, 3))
    mean = masses @ velocities / masses.sum()
    fluctuation = velocities - mean
    return np.einsum("p,pi,pj->ij", masses, fluctuation, fluctuation) / volume
