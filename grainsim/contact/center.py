"""1-Particle:1-Cell grid (``grid="center"``): each particle in the cell of its centre.

The seed's first representation.  Every particle is stored exactly once, in the
cell that holds its centre, so the structure has exactly N entries.  With cells
at least as large as the largest contact distance ``2 * max(r) + margin``, two
particles in contact are in the same or in adjacent cells, so the 27 cells
around a particle are all that must be searched.

How it is built
---------------
1. Cell key of every particle (parallel).
2. Stable sort of the particles by key: a counting sort with one offset per cell
   when the grid spans few cells per particle (dense), a merge sort of the keys
   otherwise (sparse), so memory follows the particles, not the empty space.
3. Positions and radii are copied in sorted order (``[x, y, z, r]`` rows), so a
   cell's particles, and a row of three cells adjacent in x, are contiguous.

How it is searched (half stencil)
---------------------------------
Particles are visited in sorted order.  Because keys are ordered like
``(iz, iy, ix)``, all partners of particle ``p`` that come after it in sorted
order lie in its own x-row of three cells (after ``p`` itself) or in the four
rows ``(dz, dy) = (0, 1), (1, -1), (1, 0), (1, 1)``; each such row is one
contiguous run of the sorted arrays.  Every pair of particles in neighbouring
cells is therefore tested exactly once (13 cells and half the own cell).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numba import njit, prange

# cell_coordinate and cell_keys live in layout (the one home of the key formula);
# they stay importable from here.
from .grid import CellGrid
from .layout import GridLayout, cell_coordinate, cell_keys, make_layout
from .pairs import Contacts, PairBuffer, collect_pairs, empty_contacts, search_in_chunks
from .sorting import count_runs, sort_by_key, use_dense_cells
from .validation import bounding_box, validate_cell_size, validate_margin, validate_particles

#: Particles per parallel work chunk of the search (fixed, so results do not
#: depend on the thread count).
CHUNK = 2048


@njit(cache=True, parallel=True)
def gather_sorted(positions, radii, keys, order, sorted_xyzr, sorted_keys):
    """Copy centres and radii (structure of arrays, shape (4, N)) and keys in sorted order."""
    for p in prange(order.shape[0]):
        i = order[p]
        sorted_xyzr[0, p] = positions[i, 0]
        sorted_xyzr[1, p] = positions[i, 1]
        sorted_xyzr[2, p] = positions[i, 2]
        sorted_xyzr[3, p] = radii[i]
        sorted_keys[p] = keys[i]


@njit(cache=True, inline="always")
def lower_bound(values, lo, hi, key):
    """First index in ``values[lo:hi]`` (sorted) whose value is not below ``key``."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if values[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, inline="always")
def cell_run(cell_start, cell_offset, sorted_keys, key_lo, key_hi, dense, key_first, key_last):
    """Sorted-index range of the particles with cell keys in ``[key_first, key_last]``.

    Dense grids read it from the per-cell offsets ``cell_start[cell_offset + key]``;
    sparse ones search the sorted keys ``sorted_keys[key_lo:key_hi]``.
    """
    if dense:
        return cell_start[cell_offset + key_first], cell_start[cell_offset + key_last + 1]
    return (lower_bound(sorted_keys, key_lo, key_hi, key_first),
            lower_bound(sorted_keys, key_lo, key_hi, key_last + 1))


@njit(cache=True, inline="always")
def test_run(lo, hi, xp, yp, zp, rp, a, xs, ys, zs, rs, order, margin,
             out_first, out_second, out_d2, write, limit):
    """Test particle ``a`` (at ``xp, yp, zp``, radius ``rp``) against sorted particles ``lo:hi``.

    Contacts are written from ``write`` on, as ``(min, max)`` input indices and
    squared distances, never past ``limit``; hits beyond it are only counted
    (the caller retries with exact sizes).  Returns ``(write, hits)``.
    """
    hits = 0
    if limit - write >= hi - lo:
        # Room for every candidate: write each one and keep it only if it is a
        # contact, without branching on the test.
        for q in range(lo, hi):
            dx = xs[q] - xp
            dy = ys[q] - yp
            dz = zs[q] - zp
            d2 = dx * dx + dy * dy + dz * dz
            # (r_i + r_j) + margin: the same rounding as every other finder.
            cut = (rp + rs[q]) + margin
            b = order[q]
            out_first[write] = min(a, b)
            out_second[write] = max(a, b)
            out_d2[write] = d2
            hit = d2 < cut * cut
            write += hit
            hits += hit
    else:
        for q in range(lo, hi):
            dx = xs[q] - xp
            dy = ys[q] - yp
            dz = zs[q] - zp
            d2 = dx * dx + dy * dy + dz * dz
            cut = (rp + rs[q]) + margin
            if d2 < cut * cut:
                if write < limit:
                    b = order[q]
                    out_first[write] = min(a, b)
                    out_second[write] = max(a, b)
                    out_d2[write] = d2
                    write += 1
                hits += 1
    return write, hits


@njit(cache=True, inline="always")
def search_half_stencil(p, ix, iy, iz, nx, ny, nz, xs, ys, zs, rs, order, cell_start,
                        cell_offset, sorted_keys, key_lo, key_hi, dense, margin,
                        out_first, out_second, out_d2, write, limit):
    """Test sorted particle ``p``, in cell ``(ix, iy, iz)``, against its half stencil.

    Because keys are ordered like ``(iz, iy, ix)``, the partners of ``p`` after
    it in sorted order lie in its own x-row of three cells (after ``p``) or in
    the rows ``(dz, dy) = (0, 1), (1, -1), (1, 0), (1, 1)``, each one
    contiguous run.  Shared by the center grid and every level of the
    hierarchical grid.  Returns ``(write, hits, candidates)``.
    """
    x0 = max(ix - 1, 0)
    x1 = min(ix + 1, nx - 1)
    xp = xs[p]
    yp = ys[p]
    zp = zs[p]
    rp = rs[p]
    a = order[p]
    nxy = nx * ny
    found = 0
    tested = 0
    for row in range(5):
        jy = iy + (1 if row == 1 else (row - 3 if row > 1 else 0))
        jz = iz + (1 if row > 1 else 0)
        if jy < 0 or jy >= ny or jz >= nz:
            continue
        base = jz * nxy + jy * nx
        lo, hi = cell_run(cell_start, cell_offset, sorted_keys, key_lo, key_hi, dense,
                          base + x0, base + x1)
        if row == 0:
            lo = p + 1
        tested += hi - lo
        write, hits = test_run(lo, hi, xp, yp, zp, rp, a, xs, ys, zs, rs, order, margin,
                               out_first, out_second, out_d2, write, limit)
        found += hits
    return write, found, tested


@njit(cache=True, parallel=True)
def _search(sorted_xyzr, sorted_keys, order, cell_start, dense, origin, cell_size, nx, ny, nz,
            margin, chunk, chunk_ids, out_first, out_second, out_d2, out_start, out_capacity,
            out_count, candidates):
    n = sorted_keys.shape[0]
    ox = origin[0]
    oy = origin[1]
    oz = origin[2]
    xs = sorted_xyzr[0]
    ys = sorted_xyzr[1]
    zs = sorted_xyzr[2]
    rs = sorted_xyzr[3]
    for t in prange(chunk_ids.shape[0]):
        c = chunk_ids[t]
        write = out_start[c]
        limit = write + out_capacity[c]
        found = 0
        tested = 0
        for p in range(c * chunk, min((c + 1) * chunk, n)):
            # Recomputed from the position rather than decoded from the key:
            # two 64-bit divisions cost more than the whole formula.
            ix = cell_coordinate(xs[p], ox, cell_size, nx)
            iy = cell_coordinate(ys[p], oy, cell_size, ny)
            iz = cell_coordinate(zs[p], oz, cell_size, nz)
            write, hits, tests = search_half_stencil(
                p, ix, iy, iz, nx, ny, nz, xs, ys, zs, rs, order, cell_start, 0,
                sorted_keys, 0, n, dense, margin, out_first, out_second, out_d2, write, limit)
            found += hits
            tested += tests
        out_count[c] = found
        candidates[c] = tested


def center_layout(box: np.ndarray, largest_radius: float, margin: float,
                  cell_size: float | None, n: int) -> GridLayout:
    """The 1-Particle:1-Cell grid's layout over the centres' bounding box.

    Shared by :class:`CenterGrid` and the CUDA search (:mod:`grainsim.gpu`), so
    both cut space identically.

    Parameters
    ----------
    box : ndarray, shape (2, 3)
        Smallest and largest centre coordinate per axis (length units).
    largest_radius : float
        ``max(radii)`` (length units); unused when ``n == 0``.
    margin : float
        Validated margin.
    cell_size : float or None
        Validated cell size; default ``2 * max(radii) + margin``.
    n : int
        Number of particles.

    Raises
    ------
    ValueError
        If ``cell_size`` is below the largest contact distance.
    """
    minimum = 2.0 * largest_radius + margin if n else 1.0
    if cell_size is None:
        cell_size = minimum
    elif cell_size < minimum:
        raise ValueError(
            f"cell_size={cell_size!r} is smaller than the largest contact distance "
            f"2 * max(radii) + margin = {minimum!r}: the 1-Particle:1-Cell grid only "
            f"searches the 27 cells around a particle, which finds every contact only "
            f"when cells are at least that large (use grid='overlap' for smaller cells)"
        )
    return make_layout(box[0], box[1], cell_size, inflate=True)


class CenterGrid(CellGrid):
    """1-Particle:1-Cell uniform grid: each particle stored in its centre's cell.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle centres (length units).
    radii : array_like, shape (N,)
        Particle radii (length units).
    cell_size : float, optional
        Cell edge length.  Default and minimum: ``2 * max(radii) + margin``, the
        largest contact distance, which is what makes the 27-cell search exact.
    margin : float, optional
        Extra distance: pairs with ``|x_i - x_j| < r_i + r_j + margin`` are
        reported (a Verlet skin).  Default 0.

    Attributes
    ----------
    layout : GridLayout
        Origin, cell size and cells per axis.
    order : ndarray of int64, shape (N,)
        Particle indices sorted by cell: the flat CSR array of the grid.
    memory_bytes : int
        Bytes held by the grid's arrays.

    Notes
    -----
    Cells are kept densely (an offset for every cell of the bounding box) when
    the box spans at most about 4 cells per particle, otherwise only the sorted
    keys are kept and cells are found by binary search, so 1,000 particles
    scattered through a huge box cost a few kB, not the box's volume.
    """

    name = "center"

    def __init__(self, positions: Any, radii: Any, cell_size: float | None = None,
                 margin: float = 0.0) -> None:
        positions, radii = validate_particles(positions, radii)
        margin = validate_margin(margin)
        cell_size = validate_cell_size(cell_size)
        t0 = time.perf_counter()
        n = positions.shape[0]
        self.n = n
        self.margin = margin
        box = bounding_box(positions) if n else np.zeros((2, 3))
        largest = float(radii.max()) if n else 0.0
        self.layout: GridLayout = center_layout(box, largest, margin, cell_size, n)
        nx, ny, nz = self.layout.shape
        self.dense = use_dense_cells(self.layout.cells, n)
        keys = np.empty(n, dtype=np.int64)
        cell_keys(positions, self.layout.origin, self.layout.cell_size, nx, ny, nz, keys)
        self.order, self.cell_start = sort_by_key(keys, self.layout.cells if self.dense else 0,
                                                  self.dense)
        if self.cell_start is None:
            self.cell_start = np.zeros(1, dtype=np.int64)  # unused placeholder
        self.sorted_xyzr = np.empty((4, n), dtype=np.float64)
        self.sorted_keys = np.empty(n, dtype=np.int64)
        gather_sorted(positions, radii, keys, self.order, self.sorted_xyzr, self.sorted_keys)
        self.occupied = count_runs(self.sorted_keys)
        self.build_seconds = time.perf_counter() - t0

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the grid structure."""
        return int(self.order.nbytes + self.cell_start.nbytes + self.sorted_xyzr.nbytes
                   + self.sorted_keys.nbytes)

    @property
    def entries(self) -> int:
        """Particle entries stored: exactly N."""
        return self.n

    def occupied_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR view over the occupied cells.

        Returns
        -------
        keys : int64 array, shape (K,)
            Keys of the occupied cells, ascending.
        offsets : int64 array, shape (K + 1,)
            ``order[offsets[k]:offsets[k + 1]]`` are the particles of cell ``keys[k]``.
        """
        if self.n == 0:
            return np.empty(0, np.int64), np.zeros(1, np.int64)
        change = np.flatnonzero(np.diff(self.sorted_keys)) + 1
        offsets = np.concatenate(([0], change, [self.n])).astype(np.int64)
        return self.sorted_keys[offsets[:-1]].copy(), offsets

    def cell_particles(self, cell: tuple[int, int, int]) -> np.ndarray:
        """Indices of the particles whose centre lies in cell ``(ix, iy, iz)``."""
        key = self.layout.key(cell)
        lo = int(np.searchsorted(self.sorted_keys, key, side="left"))
        hi = int(np.searchsorted(self.sorted_keys, key, side="right"))
        return self.order[lo:hi].copy()

    def contacts(self) -> Contacts:
        """All pairs closer than ``r_i + r_j + margin``, sorted (see :class:`Contacts`)."""
        nx, ny, nz = self.layout.shape
        stats: dict[str, Any] = {
            "grid": self.name,
            "cell_size": self.layout.requested_cell_size,
            "cells": self.layout.cells,
            "occupied_cells": 0,
            "entries": self.n,
            "candidates": 0,
            "memory_bytes": self.memory_bytes,
            "build_seconds": self.build_seconds,
            "query_seconds": 0.0,
            "dense_cells": self.dense,
        }
        if self.n < 2:
            stats["occupied_cells"] = self.n
            return empty_contacts(self.n, stats)
        t0 = time.perf_counter()
        chunks = -(-self.n // CHUNK)
        candidates = np.zeros(chunks, dtype=np.int64)

        def search(buffer: PairBuffer) -> None:
            _search(self.sorted_xyzr, self.sorted_keys, self.order, self.cell_start,
                    self.dense, self.layout.origin, self.layout.cell_size, nx, ny, nz,
                    self.margin, CHUNK, buffer.chunks,
                    buffer.first, buffer.second, buffer.squared_distance, buffer.start,
                    buffer.capacity, buffer.count, candidates)

        buffer = search_in_chunks(search, np.full(chunks, 4 * CHUNK, dtype=np.int64))
        stats["candidates"] = int(candidates.sum())
        stats["occupied_cells"] = self.occupied
        result = collect_pairs(buffer, self.n, stats)
        stats["query_seconds"] = time.perf_counter() - t0
        return result
