"""Outlets: regions that take particles out of a simulation.

An :class:`Outlet` is an axis-aligned box; after the drift of every step,
each active particle whose centre lies in it (``lo <= x <= hi``) leaves the
simulation before forces are computed, exactly as a particle crossing an
open face does.  Frozen particles (``Simulation(frozen=...)``) stay put, in an
outlet too: outlets never remove them.  The simulation counts the particles and mass each outlet
has taken (:meth:`grainsim.Simulation.outlet_totals`, the log's
``outlet_<name>_*`` columns) and keeps every removed particle's final state
(:meth:`grainsim.Simulation.removed`).

Examples
--------
>>> import grainsim
>>> hole = grainsim.Outlet(region=((0.0, 0.0, -1.0), (0.01, 0.01, 0.0)), name="hole")
>>> hole
Outlet(name='hole', lo=[0.0, 0.0, -1.0], hi=[0.01, 0.01, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange

from ..base.naming import check_word
from ..base.regions import validate_region
from ..physics.walls import FACES

__all__ = ["Outlet", "Removed", "mark_inside"]


class Outlet:
    """A box that removes every moving particle whose centre enters it.

    Frozen particles are never removed: they stay where they are, as documented
    for ``Simulation(frozen=...)``, even inside an outlet's region.

    Parameters
    ----------
    region : (lo, hi)
        Corners (m), ``lo < hi``; closed (a centre on a face is inside).  It
        may extend beyond the simulation box, e.g. below an open floor.
    name : str, optional
        Used in log columns (``outlet_<name>_mass``, ...) and in
        :meth:`grainsim.Simulation.removed`; default ``"outlet<k>"`` by the
        order outlets are attached.

    Raises
    ------
    ValueError
        When the region is not a pair of finite 3-vectors with ``lo < hi``, or
        the name is not a non-empty word (letters, digits, ``_``, ``-``) or is
        the name of a box face (``"x-"``, ..., ``"z+"``: those name the open
        faces in :meth:`grainsim.Simulation.removed`).
    """

    def __init__(self, region: Any, *, name: str | None = None) -> None:
        bounds = validate_region(region, np.zeros(3), np.ones(3)) if region is not None \
            else None
        if bounds is None:
            raise ValueError("an Outlet needs a region (lo, hi)")
        self.lo = np.ascontiguousarray(bounds[0])
        self.hi = np.ascontiguousarray(bounds[1])
        check_word("outlet", name)
        if name in FACES:  # Removed.where names the open face a particle crossed so
            raise ValueError(f"outlet name {name!r} is the name of a box face, which "
                             f"Simulation.removed().where gives for particles that left "
                             f"through it; choose another")
        self.name = name

    def config(self) -> dict[str, Any]:
        """``{"region": ((lo), (hi)), "name": name}``, the arguments that rebuild it."""
        return {"region": (self.lo.tolist(), self.hi.tolist()), "name": self.name}

    def __repr__(self) -> str:
        return f"Outlet(name={self.name!r}, lo={self.lo.tolist()}, hi={self.hi.tolist()})"


@njit(cache=True, parallel=True)
def mark_inside(positions, active, lo, hi, inside):
    """Flag the active particles whose centre lies in the closed box ``[lo, hi]``.

    Parameters
    ----------
    positions : (N, 3) float64
    active : (N,) bool
    lo, hi : (3,) float64
    inside : (N,) bool, out

    Returns
    -------
    int
        How many are flagged.
    """
    count = 0
    for i in prange(positions.shape[0]):
        hit = active[i]
        for c in range(3):
            hit = hit and lo[c] <= positions[i, c] <= hi[c]
        inside[i] = hit
        if hit:
            count += 1
    return count


@dataclass(frozen=True)
class Removed:
    """Particles that have left a simulation, with their state when they left.

    Attributes
    ----------
    ids : (R,) int64
        Stable ids, ascending.
    step : (R,) int64
        The step after which each was gone; ``time`` (R,) float64 the same in s.
    positions, velocities, angular_velocities : (R, 3) float64
        State at removal (m, m/s, rad/s): for an open face, just past it.
    radii, masses : (R,) float64
        (m, kg).
    where : tuple of str
        Per particle: the open face it crossed (``"z-"``, ...) or the outlet's name.
    """

    ids: np.ndarray
    step: np.ndarray
    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    angular_velocities: np.ndarray
    radii: np.ndarray
    masses: np.ndarray
    where: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.ids.shape[0])
