"""Geometry of a uniform grid: origin, cell size, cells per axis, cell keys.

A cell ``(ix, iy, iz)`` has the integer key ``(iz * ny + iy) * nx + ix``
(:func:`key_of_cell`), and a point lies in the cell whose index along each axis
is ``floor((x - origin) / cell_size)`` clamped to the grid
(:func:`cell_coordinate`).  This module is the one home of both formulas:
every grid, and the simulation's particle reordering, computes keys with
:func:`cell_key`, :func:`cell_keys` or :func:`cell_keys_active`, so a particle is
always found again in the cell it was sorted into.  The search kernels walk
x-rows of cells as contiguous key ranges, which relies on this ordering; they
write a row's first key inline (``jz * nx * ny + jy * nx``, the same formula with
``ix = 0``) and the 1-Particle:N-Cells search decodes keys inline, in their
innermost loops.  Keys
are int64 and must never overflow, so the number of cells a grid spans is capped
at :data:`MAX_CELLS` (2**62): a cell size so small that the grid would exceed it
is a ``ValueError``.  Only the cells that hold particles are ever stored (see
:mod:`grainsim.contact.sorting`), so a huge mostly-empty grid costs nothing.

Robustness against rounding
---------------------------
Cell coordinates are computed as ``floor((x - origin) / cell_size)``.  Both the
subtraction and the division are correctly rounded, so the computed value of
``(x - origin) / cell_size`` is within a relative ``2**-52`` of the exact one.
For a grid ``U`` cells wide that is an absolute error of at most ``U * 2**-52``
cells.  :func:`make_layout` therefore returns, besides the requested cell size,
a *slack* in cell units, ``16 * (U + 1) * 2**-52``, that grids use to stay exact:
the 1-Particle:1-Cell grid enlarges its cells by that relative amount so that
two particles closer than the cell size can never land two cells apart, and the
1-Particle:N-Cells grid widens each bounding box by it so that two overlapping
boxes can never get disjoint cell ranges.  Both only add candidate tests; no
pair is ever decided by the grid alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

#: Cap on the number of cells a grid may span, so that int64 keys never overflow.
MAX_CELLS = 2**62

_EPS = 2.0**-52


@dataclass(frozen=True)
class GridLayout:
    """Where a uniform grid lies and how it is cut into cells.

    Attributes
    ----------
    origin : ndarray, shape (3,)
        Lower corner of the grid (length units).
    cell_size : float
        Edge length of a cubic cell used by the kernels (length units).  It may
        exceed the requested size by a relative ``~1e-15 * cells per axis`` (see
        the module notes); ``requested_cell_size`` is what was asked for.
    requested_cell_size : float
        The cell size asked for by the caller or chosen by default.
    shape : tuple of int
        Cells per axis ``(nx, ny, nz)``.
    slack : float
        Rounding allowance in cell units (see module notes).
    """

    origin: np.ndarray
    cell_size: float
    requested_cell_size: float
    shape: tuple[int, int, int]
    slack: float

    @property
    def cells(self) -> int:
        """Number of cells spanned by the grid's bounding box (a Python int)."""
        nx, ny, nz = self.shape
        return nx * ny * nz

    def key(self, cell: tuple[int, int, int]) -> int:
        """Key of cell ``(ix, iy, iz)`` (a Python int).

        Raises
        ------
        ValueError
            If the cell lies outside the grid.

        Examples
        --------
        >>> layout = make_layout(np.zeros(3), np.array([3.0, 1.0, 1.0]), 1.0, inflate=False)
        >>> layout.shape, layout.key((1, 0, 1)), layout.key((3, 0, 0))
        ((4, 2, 2), 9, 3)
        """
        nx, ny, nz = self.shape
        ix, iy, iz = (int(v) for v in cell)
        if not (0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz):
            raise ValueError(f"cell {cell} is outside the grid of shape {self.shape}")
        # The jitted formula run as plain Python: exact on Python ints.
        return key_of_cell.py_func(ix, iy, iz, nx, ny)


def make_layout(lower: np.ndarray, upper: np.ndarray, cell_size: float,
                inflate: bool) -> GridLayout:
    """Lay a grid of cubic cells over the box ``[lower, upper]``.

    Parameters
    ----------
    lower, upper : ndarray, shape (3,)
        Corners of the region that must be covered (length units).
    cell_size : float
        Requested cell edge length (length units), positive and finite.
    inflate : bool
        Enlarge the cell by the rounding slack (1-Particle:1-Cell) instead of
        leaving it as requested (1-Particle:N-Cells widens boxes instead).

    Raises
    ------
    ValueError
        If the grid would span more than :data:`MAX_CELLS` cells.
    """
    lower = np.asarray(lower, dtype=np.float64)
    extent = np.asarray(upper, dtype=np.float64) - lower
    if not np.isfinite(extent).all():
        raise ValueError(f"the particles' bounding box {extent.tolist()} overflows float64")
    # Cells per axis in floating point first: an integer cast of a huge value
    # would overflow silently.
    per_axis = np.floor(extent / cell_size) + 1.0
    total = float(np.prod(per_axis))
    if total > MAX_CELLS:
        raise ValueError(
            f"cell_size={cell_size!r} is too small for this domain: the grid would span "
            f"{total:.3g} cells ({' x '.join(f'{a:.3g}' for a in per_axis)}), more than the "
            f"2**62 that int64 cell keys allow; use a larger cell_size"
        )
    widest = float(per_axis.max())
    slack = 16.0 * (widest + 1.0) * _EPS
    used = cell_size * (1.0 + slack) if inflate else cell_size
    # Recompute with the same formula the kernels use, so that the last
    # particle's cell index is at most shape - 1.
    shape = tuple(int(np.floor(e / used)) + 1 for e in extent)
    return GridLayout(origin=lower.copy(), cell_size=float(used),
                      requested_cell_size=float(cell_size), shape=shape, slack=slack)


@njit(cache=True, inline="always")
def cell_coordinate(x, origin, cell_size, cells):
    """Cell index of coordinate ``x`` along one axis, clipped to ``[0, cells)``.

    The one formula used both to sort particles into cells and to find their
    cell again during the search, so both always agree to the bit, on the CPU
    and in the CUDA kernels (``math.floor``: NumPy ufuncs do not compile for
    CUDA, where ``math.floor`` returns a float, hence the ``int``; for these
    finite, bounded values it is the same integer).
    """
    return min(max(int(math.floor((x - origin) / cell_size)), 0), cells - 1)


@njit(cache=True, inline="always")
def key_of_cell(ix, iy, iz, nx, ny):
    """Key ``(iz * ny + iy) * nx + ix`` of cell ``(ix, iy, iz)``: z-major, x fastest."""
    return (iz * ny + iy) * nx + ix


@njit(cache=True, inline="always")
def cell_key(x, y, z, origin, cell_size, nx, ny, nz):
    """Key of the cell holding the point ``(x, y, z)`` (clamped to the grid).

    ``origin`` is the grid's lower corner, shape (3,); ``cell_size`` its cell
    edge; ``nx, ny, nz`` its cells per axis.
    """
    ix = cell_coordinate(x, origin[0], cell_size, nx)
    iy = cell_coordinate(y, origin[1], cell_size, ny)
    iz = cell_coordinate(z, origin[2], cell_size, nz)
    return key_of_cell(ix, iy, iz, nx, ny)


@njit(cache=True, parallel=True)
def cell_keys(positions, origin, cell_size, nx, ny, nz, keys):
    """Key of the cell holding each centre, written to ``keys`` (int64, shape (N,)).

    Parameters
    ----------
    positions : float64 array, shape (N, 3)
        Centres (length units).
    origin : float64 array, shape (3,)
        Lower corner of the grid (length units).
    cell_size : float
        Cell edge (length units).
    nx, ny, nz : int
        Cells per axis.
    keys : int64 array, shape (N,)
        Output.
    """
    for i in prange(positions.shape[0]):
        keys[i] = cell_key(positions[i, 0], positions[i, 1], positions[i, 2], origin,
                           cell_size, nx, ny, nz)


@njit(cache=True, parallel=True)
def cell_keys_active(positions, active, origin, cell_size, nx, ny, nz, keys):
    """Like :func:`cell_keys`, but inactive particles get the key ``nx * ny * nz``.

    That key is past every cell's, so a sort by key puts inactive particles
    last.  ``active`` is a boolean array of shape (N,).
    """
    beyond = nx * ny * nz
    for i in prange(positions.shape[0]):
        if not active[i]:
            keys[i] = beyond
            continue
        keys[i] = cell_key(positions[i, 0], positions[i, 1], positions[i, 2], origin,
                           cell_size, nx, ny, nz)
