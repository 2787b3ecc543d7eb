"""Candidate (particle, triangle) contacts found on a uniform grid, and by brute force.

Triangles are stored the way the 1-Particle:N-Cells grid
(:mod:`grainsim.contact.overlap`) stores particles: each triangle in every
cell its bounding box overlaps, counted first, then filled into one CSR array
(:func:`bin_triangles`).  A particle searches the cells its box of half-width
``r + margin`` overlaps (:func:`search_candidates`).  A (particle, triangle)
pair met in several cells is tested in one only: the cell holding the lower
corner of the intersection of the two boxes, which lies in both.  The test
itself is exact: the true distance from the centre to the triangle is below
``r + margin`` (plus the triangle's face-band slack, see
:func:`grainsim.physics.triangles.triangle_geometry`), so the grid finds
exactly the pairs :func:`brute_candidates` finds, whatever the cell size,
triangle size or sphere size.  Each particle's candidates are sorted by
triangle index.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .layout import cell_coordinate, key_of_cell
from .triangle_geometry import true_distance_sq

__all__ = ["TriangleGrid", "bin_triangles", "search_candidates", "brute_candidates"]

#: At most this many cells per triangle-or-particle in the grid (the cell size grows).
MAX_CELLS_PER_ITEM = 8


@njit(cache=True, inline="always")
def _cell(x, origin, h, n):
    return cell_coordinate(x, origin, h, n)


@njit(cache=True, inline="always")
def _box_cells(t, tri_lo, tri_hi, origin, h, nx, ny, nz):
    """Cell ranges ``x0, x1, y0, y1, z0, z1`` (inclusive) of triangle ``t``'s box."""
    return (_cell(tri_lo[t, 0], origin[0], h, nx), _cell(tri_hi[t, 0], origin[0], h, nx),
            _cell(tri_lo[t, 1], origin[1], h, ny), _cell(tri_hi[t, 1], origin[1], h, ny),
            _cell(tri_lo[t, 2], origin[2], h, nz), _cell(tri_hi[t, 2], origin[2], h, nz))


@njit(cache=True)
def bin_triangles(tri_lo, tri_hi, origin, h, nx, ny, nz):
    """CSR of triangles per cell: every cell each triangle's box overlaps (count, then fill).

    Returns
    -------
    cell_start : (nx * ny * nz + 1,) int64
    cell_tri : (S,) int64
        Triangle indices, increasing within each cell.
    """
    ncell = nx * ny * nz
    count = np.zeros(ncell + 1, np.int64)
    t_count = tri_lo.shape[0]
    for t in range(t_count):
        x0, x1, y0, y1, z0, z1 = _box_cells(t, tri_lo, tri_hi, origin, h, nx, ny, nz)
        for z in range(z0, z1 + 1):
            for y in range(y0, y1 + 1):
                for x in range(x0, x1 + 1):
                    count[key_of_cell(x, y, z, nx, ny) + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    fill = count[:-1].copy()
    cell_tri = np.empty(count[ncell], np.int64)
    for t in range(t_count):
        x0, x1, y0, y1, z0, z1 = _box_cells(t, tri_lo, tri_hi, origin, h, nx, ny, nz)
        for z in range(z0, z1 + 1):
            for y in range(y0, y1 + 1):
                for x in range(x0, x1 + 1):
                    k = key_of_cell(x, y, z, nx, ny)
                    cell_tri[fill[k]] = t
                    fill[k] += 1
    return count, cell_tri


@njit(cache=True, inline="always")
def _visit(i, positions, radii, margin, max_slack, tri_x, tri_n, tri_bary, tri_lo, tri_hi,
           tri_slack, origin, h, nx, ny, nz, cell_start, cell_tri, out, base):
    """Count (``base < 0``) or write from ``out[base]`` the candidates of particle ``i``."""
    reach = radii[i] + margin + max_slack
    px = positions[i, 0]
    py = positions[i, 1]
    pz = positions[i, 2]
    plo0 = px - reach
    plo1 = py - reach
    plo2 = pz - reach
    x0 = _cell(plo0, origin[0], h, nx)
    x1 = _cell(px + reach, origin[0], h, nx)
    y0 = _cell(plo1, origin[1], h, ny)
    y1 = _cell(py + reach, origin[1], h, ny)
    z0 = _cell(plo2, origin[2], h, nz)
    z1 = _cell(pz + reach, origin[2], h, nz)
    k = 0
    for z in range(z0, z1 + 1):
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                cell = key_of_cell(x, y, z, nx, ny)
                for s in range(cell_start[cell], cell_start[cell + 1]):
                    t = cell_tri[s]
                    # Boxes disjoint: no contact possible.
                    if tri_lo[t, 0] > px + reach or tri_hi[t, 0] < plo0 or \
                            tri_lo[t, 1] > py + reach or tri_hi[t, 1] < plo1 or \
                            tri_lo[t, 2] > pz + reach or tri_hi[t, 2] < plo2:
                        continue
                    # Only in the cell of the intersection's lower corner (in both boxes).
                    if _cell(max(plo0, tri_lo[t, 0]), origin[0], h, nx) != x or \
                            _cell(max(plo1, tri_lo[t, 1]), origin[1], h, ny) != y or \
                            _cell(max(plo2, tri_lo[t, 2]), origin[2], h, nz) != z:
                        continue
                    cut = radii[i] + margin + tri_slack[t]
                    if true_distance_sq(t, px, py, pz, tri_x, tri_n, tri_bary) < cut * cut:
                        if base >= 0:
                            out[base + k] = t
                        k += 1
    return k


@njit(cache=True, parallel=True)
def search_candidates(positions, radii, active, margin, tri_x, tri_n, tri_bary, tri_lo, tri_hi,
                      tri_slack, origin, h, nx, ny, nz, cell_start, cell_tri):
    """Candidate triangles of every active particle on the grid of :func:`bin_triangles`.

    Returns
    -------
    cand_start : (N + 1,) int64
    cand_tri : (C,) int64
        Sorted by triangle index within each particle.
    """
    n = positions.shape[0]
    max_slack = 0.0
    for t in range(tri_slack.shape[0]):
        max_slack = max(max_slack, tri_slack[t])
    counts = np.zeros(n + 1, np.int64)
    dummy = np.empty(0, np.int64)
    for i in prange(n):
        if active[i]:
            counts[i + 1] = _visit(i, positions, radii, margin, max_slack, tri_x, tri_n,
                                   tri_bary, tri_lo, tri_hi, tri_slack, origin, h, nx, ny, nz,
                                   cell_start, cell_tri, dummy, -1)
    for i in range(n):
        counts[i + 1] += counts[i]
    cand = np.empty(counts[n], np.int64)
    for i in prange(n):
        if counts[i + 1] > counts[i]:
            _visit(i, positions, radii, margin, max_slack, tri_x, tri_n, tri_bary, tri_lo,
                   tri_hi, tri_slack, origin, h, nx, ny, nz, cell_start, cell_tri, cand,
                   counts[i])
            np_sort_segment(cand, counts[i], counts[i + 1])
    return counts, cand


@njit(cache=True, inline="always")
def np_sort_segment(a, lo, hi):
    """Insertion sort of ``a[lo:hi]`` (short segments)."""
    for k in range(lo + 1, hi):
        v = a[k]
        m = k
        while m > lo and a[m - 1] > v:
            a[m] = a[m - 1]
            m -= 1
        a[m] = v


@njit(cache=True, parallel=True)
def brute_candidates(positions, radii, active, margin, tri_x, tri_n, tri_bary, tri_slack):
    """Every (particle, triangle) pair tested: the reference the grid must equal."""
    n = positions.shape[0]
    nt = tri_x.shape[0]
    counts = np.zeros(n + 1, np.int64)
    for i in prange(n):
        if not active[i]:
            continue
        k = 0
        for t in range(nt):
            cut = radii[i] + margin + tri_slack[t]
            if true_distance_sq(t, positions[i, 0], positions[i, 1], positions[i, 2], tri_x,
                                tri_n, tri_bary) < cut * cut:
                k += 1
        counts[i + 1] = k
    for i in range(n):
        counts[i + 1] += counts[i]
    cand = np.empty(counts[n], np.int64)
    for i in prange(n):
        if not active[i]:
            continue
        k = counts[i]
        for t in range(nt):
            cut = radii[i] + margin + tri_slack[t]
            if true_distance_sq(t, positions[i, 0], positions[i, 1], positions[i, 2], tri_x,
                                tri_n, tri_bary) < cut * cut:
                cand[k] = t
                k += 1
    return counts, cand


class TriangleGrid:
    """Triangles binned on a uniform grid over their bounding box; rebinned on demand.

    Parameters
    ----------
    cell_size : float
        Requested cell edge (m); grown when the grid would exceed
        :data:`MAX_CELLS_PER_ITEM` cells per triangle (and at least 4096 cells).
    """

    def __init__(self, cell_size: float) -> None:
        self.requested = float(cell_size)
        self.builds = 0

    def bin(self, tri_lo: np.ndarray, tri_hi: np.ndarray) -> None:
        """Store every triangle in the cells its box ``[tri_lo, tri_hi]`` overlaps."""
        lo = tri_lo.min(axis=0)
        hi = tri_hi.max(axis=0)
        span = np.maximum(hi - lo, 1e-300)
        h = self.requested
        limit = max(MAX_CELLS_PER_ITEM * tri_lo.shape[0], 4096)
        while np.prod(np.ceil(span / h) + 1.0) > limit:
            h *= 1.26
        shape = np.maximum(np.ceil(span / h).astype(np.int64), 1)
        self.origin = lo.astype(np.float64)
        self.cell_size = float(h)
        self.shape = (int(shape[0]), int(shape[1]), int(shape[2]))
        self.cell_start, self.cell_tri = bin_triangles(tri_lo, tri_hi, self.origin, h,
                                                       *self.shape)
        self.builds += 1

    def search(self, positions, radii, active, margin, tri_x, tri_n, tri_bary, tri_lo, tri_hi,
               tri_slack) -> tuple[np.ndarray, np.ndarray]:
        """Candidates ``(cand_start, cand_tri)`` per particle (:func:`search_candidates`)."""
        return search_candidates(positions, radii, active, float(margin), tri_x, tri_n,
                                 tri_bary, tri_lo, tri_hi, tri_slack, self.origin,
                                 self.cell_size, *self.shape, self.cell_start, self.cell_tri)
