"""1-Particle:N-Cells grid (``grid="overlap"``): each particle in every cell it overlaps.

The seed's second representation.  A particle is stored in every cell that its
axis-aligned bounding box, the cube of half-width ``r + margin / 2``, overlaps,
so any positive cell size is exact: two particles can only touch if their boxes
overlap, and then they share at least one cell.  Only particles that share a cell
are tested.

How it is built (two passes, as the seed says)
----------------------------------------------
1. **Count.**  For every particle, the integer cell range of its box on each
   axis, and the number of cells it overlaps (their product).  A prefix sum of
   those counts gives every particle's offset and the total number of entries,
   which is checked against :data:`MAX_ENTRIES` before anything is allocated.
2. **Fill.**  Every particle writes the keys of its cells at its offset.  The
   entries are then grouped by cell with a stable sort (a counting sort when the
   grid spans few cells per entry, a merge sort of the keys otherwise, so memory
   follows the particles, not the empty space).

Each pair reported once, without a hash set
-------------------------------------------
Two particles whose boxes overlap share a block of cells; its lowest corner is
``max(lo_i, lo_j)`` per axis, where ``lo`` is the lower end of the integer cell
range computed in the counting pass.  A pair met in a cell is tested only if the
cell is that corner.  The decision uses only the stored integers, never a
recomputed floating-point value, so no pair can be duplicated or dropped.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numba import njit, prange

from .grid import CellGrid
from .layout import GridLayout, key_of_cell, make_layout
from .pairs import Contacts, PairBuffer, collect_pairs, empty_contacts, search_in_chunks
from .sorting import count_runs, sort_by_key, use_dense_cells
from .validation import bounding_box, validate_cell_size, validate_margin, validate_particles

#: Cap on the number of stored entries (cell, particle).  Each entry costs about
#: 40 bytes while the grid is built, so the cap keeps a build under ~10 GiB; a
#: cell size that would need more is a ``ValueError`` raised by the counting
#: pass, before any entry is allocated.
MAX_ENTRIES = 2**28

#: Occupied cells per parallel work chunk of the search.
CHUNK = 1024

#: Cost-model weights for the default cell size, in nanoseconds, measured on a
#: 2-core x86-64 machine: a fixed cost per particle, building one entry (count,
#: fill, sort), testing one encounter in a shared cell, and touching one cell of
#: a dense grid.
COST_WEIGHTS = {"particle_ns": 0.0, "entry_ns": 25.0, "encounter_ns": 3.4, "cell_ns": 1.0}

#: Log-spaced radius classes the cost model sums over (a histogram of the half
#: widths: cheap for millions of particles, exact enough for a model).
_CLASSES = 128


@njit(cache=True)
def _class_histogram(half_widths, stride, smallest, scale, counts, sums):
    """Counts and sums of every ``stride``-th half width per log class."""
    top = counts.shape[0] - 1
    for i in range(0, half_widths.shape[0], stride):
        a = half_widths[i]
        k = min(int(math.log(a / smallest) * scale), top)
        counts[k] += 1.0
        sums[k] += a


def radius_classes(half_widths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Histogram of half widths in log-spaced classes.

    Returns
    -------
    values : ndarray, shape (K,)
        Mean half width of every non-empty class (length units).
    counts : ndarray, shape (K,)
        Number of particles in each class.
    """
    n = half_widths.shape[0]
    smallest, largest = float(half_widths.min()), float(half_widths.max())
    if largest <= smallest * (1.0 + 1e-12):
        return np.array([largest]), np.array([float(n)])
    # A deterministic strided sample of at most ~65,000 stands for the rest; the
    # extremes are always kept.
    stride = max(1, n // 65536)
    scale = _CLASSES / math.log(largest / smallest)
    counts = np.zeros(_CLASSES)
    sums = np.zeros(_CLASSES)
    _class_histogram(half_widths, stride, smallest, scale, counts, sums)
    _class_histogram(np.array([smallest, largest]), 1, smallest, scale, counts, sums)
    sampled = float(counts.sum())
    counts *= n / sampled
    keep = counts > 0
    sums[keep] *= n / sampled
    return sums[keep] / counts[keep], counts[keep]


@njit(cache=True)
def overlap_model(values, counts, extent, size, weights):
    """Cost model of a 1-Particle:N-Cells grid for one cell size.

    Parameters
    ----------
    values, counts : float64 arrays, shape (K,)
        Radius classes of the half widths (see :func:`radius_classes`).
    extent : float64 array, shape (3,)
        Size of the region the boxes occupy (length units).
    size : float
        Cell size (length units).
    weights : float64 array, shape (4,)
        ns per particle, per entry, per encounter and per touched cell.

    Returns
    -------
    cost_ns, entries, cells, encounters : float
    """
    cells = 1.0
    per_axis = np.empty(3)
    for a in range(3):
        per_axis[a] = max(math.ceil(extent[a] / size), 1.0)
        cells *= per_axis[a]
    n = 0.0
    entries = 0.0
    for k in range(values.shape[0]):
        span = 1.0
        for a in range(3):
            span *= min(2.0 * values[k] / size + 1.0, per_axis[a])
        entries += counts[k] * span
        n += counts[k]
    encounters = entries * entries / (2.0 * cells)
    touched = min(cells, 4.0 * entries + 65536.0)
    cost = weights[0] * n + weights[1] * entries + weights[2] * encounters + weights[3] * touched
    return cost, entries, cells, encounters


def cost_weights(weights: dict[str, float] | None = None) -> np.ndarray:
    """(4,) array of :data:`COST_WEIGHTS` with ``weights`` overriding, for :func:`overlap_model`."""
    w = dict(COST_WEIGHTS)
    w.update(weights or {})
    return np.array([w["particle_ns"], w["entry_ns"], w["encounter_ns"], w["cell_ns"]])


def estimate_overlap_cost(half_widths: np.ndarray, extent: np.ndarray, cell_size: float,
                          weights: dict[str, float] | None = None) -> dict[str, float]:
    """Expected entries, cells, encounters and cost of a 1-Particle:N-Cells grid.

    The model assumes particles spread uniformly through the bounding box.  A box
    of side ``2a`` placed at random overlaps on average ``(2a / c + 1)`` cells per
    axis, so a particle has ``e = mean((2a / c + 1)**3)`` entries; with ``E = N e``
    entries over ``C`` cells, the expected number of pairs met in shared cells is
    ``E**2 / (2 C)``.

    Parameters
    ----------
    half_widths : ndarray, shape (N,)
        Bounding-box half widths ``r + margin / 2`` (length units).
    extent : ndarray, shape (3,)
        Size of the bounding box of all boxes (length units).
    cell_size : float
        Candidate cell size (length units).
    weights : dict, optional
        Overrides of :data:`COST_WEIGHTS`.

    Returns
    -------
    dict
        ``entries``, ``cells``, ``encounters`` and ``cost_ns`` (model time).
    """
    values, counts = radius_classes(half_widths)
    cost, entries, cells, encounters = overlap_model(
        values, counts, np.asarray(extent, np.float64), float(cell_size), cost_weights(weights))
    return {"entries": entries, "cells": cells, "encounters": encounters, "cost_ns": cost}


def default_cell_size(half_widths: np.ndarray, extent: np.ndarray,
                      weights: dict[str, float] | None = None) -> float:
    """Cell size that minimises :func:`estimate_overlap_cost`.

    Too small a cell multiplies the entries of every particle; too large a cell
    puts many small particles in one cell (the weakness of 1-Particle:1-Cell).
    The model balances the two over 64 log-spaced sizes from the smallest box
    width to four times the largest one.

    Parameters
    ----------
    half_widths : ndarray, shape (N,)
        Bounding-box half widths ``r + margin / 2`` (length units).
    extent : ndarray, shape (3,)
        Size of the region the boxes occupy (length units).
    weights : dict, optional
        Overrides of :data:`COST_WEIGHTS`.
    """
    values, counts = radius_classes(half_widths)
    return best_cell_size(values, counts, np.asarray(extent, np.float64), cost_weights(weights))


def best_cell_size(values: np.ndarray, counts: np.ndarray, extent: np.ndarray,
                   weights: np.ndarray) -> float:
    """The minimiser behind :func:`default_cell_size`, given the radius classes.

    ``weights`` is the (4,) array of :func:`overlap_model`.
    """
    smallest, largest = float(values[0]), float(values[-1])
    best_size, best_cost = 2.0 * largest, math.inf
    for size in np.geomspace(2.0 * smallest, 8.0 * largest, 64):
        cost, entries, _, _ = overlap_model(values, counts, extent, float(size), weights)
        if entries <= MAX_ENTRIES / 4 and cost < best_cost:
            best_size, best_cost = float(size), cost
    return best_size


@njit(cache=True, inline="always")
def box_cells(x, a, cell_size, slack, upper):
    """Cell range ``(lo, hi)`` along one axis of a box of half width ``a`` at ``x``.

    ``x`` is measured from the grid's origin; the range is widened by ``slack``
    cells (see :mod:`~grainsim.contact.layout`) and clamped to ``[0, upper]``.
    The one formula of the CPU grid and the CUDA one (``math``, not NumPy, so
    it compiles for both).
    """
    lo = int(math.floor((x - a) / cell_size - slack))
    hi = int(math.floor((x + a) / cell_size + slack))
    lo = min(max(lo, 0), upper)
    hi = min(max(hi, lo), upper)
    return lo, hi


@njit(cache=True, parallel=True)
def _count(positions, half_widths, origin, cell_size, slack, nx, ny, nz, ranges, counts):
    """Counting pass: cell range of every box and the number of cells it overlaps."""
    upper = (nx - 1, ny - 1, nz - 1)
    for i in prange(positions.shape[0]):
        a = half_widths[i]
        total = 1
        for axis in range(3):
            lo, hi = box_cells(positions[i, axis] - origin[axis], a, cell_size, slack,
                               upper[axis])
            ranges[i, axis] = lo
            ranges[i, 3 + axis] = hi
            total *= hi - lo + 1
        counts[i] = total


@njit(cache=True, inline="always")
def fill_particle(i, ranges, offsets, nx, ny, keys, particle):
    """Fill pass of particle ``i``: the key of every cell it overlaps, from its offset.

    The body of :func:`_fill`, shared with the GPU kernel (one source).
    """
    e = offsets[i]
    for iz in range(ranges[i, 2], ranges[i, 5] + 1):
        for iy in range(ranges[i, 1], ranges[i, 4] + 1):
            base = key_of_cell(0, iy, iz, nx, ny)  # key of the row's first cell
            for ix in range(ranges[i, 0], ranges[i, 3] + 1):
                keys[e] = base + ix
                particle[e] = i
                e += 1


@njit(cache=True, parallel=True)
def _fill(ranges, offsets, nx, ny, keys, particle):
    """Fill pass: the key of every cell each particle overlaps, at its offset."""
    for i in prange(ranges.shape[0]):
        fill_particle(i, ranges, offsets, nx, ny, keys, particle)


@njit(cache=True, parallel=True)
def _gather_entries(order, keys, particle, positions, radii, ranges, entry_keys, entry_particle,
                    entry_xyzr, entry_lower):
    """Entries in cell order, each with a copy of its particle's data.

    The copies make the search read contiguous memory instead of jumping to
    particle data in input order.
    """
    for e in prange(order.shape[0]):
        gather_entry(e, order, keys, particle, positions, radii, ranges, entry_keys,
                     entry_particle, entry_xyzr, entry_lower)


@njit(cache=True, inline="always")
def gather_entry(e, order, keys, particle, positions, radii, ranges, entry_keys,
                 entry_particle, entry_xyzr, entry_lower):
    """Entry ``e`` in cell order with a copy of its particle's data (body of
    :func:`_gather_entries`, shared with the GPU kernel)."""
    src = order[e]
    i = particle[src]
    entry_keys[e] = keys[src]
    entry_particle[e] = i
    entry_xyzr[0, e] = positions[i, 0]
    entry_xyzr[1, e] = positions[i, 1]
    entry_xyzr[2, e] = positions[i, 2]
    entry_xyzr[3, e] = radii[i]
    entry_lower[0, e] = ranges[i, 0]
    entry_lower[1, e] = ranges[i, 1]
    entry_lower[2, e] = ranges[i, 2]


@njit(cache=True)
def _run_starts(sorted_keys, starts):
    """Start of every run of equal keys, plus the end; ``starts`` sized by count_runs + 1."""
    k = 0
    for e in range(sorted_keys.shape[0]):
        if e == 0 or sorted_keys[e] != sorted_keys[e - 1]:
            starts[k] = e
            k += 1
    starts[k] = sorted_keys.shape[0]


@njit(cache=True, parallel=True)
def _search(entry_xyzr, entry_lower, entry_particle, cell_keys, cell_offsets, nx, ny, margin,
            chunk, chunk_ids, out_first, out_second, out_d2, out_start, out_capacity,
            out_count, candidates, encounters):
    ncells = cell_keys.shape[0]
    nxy = nx * ny
    xs = entry_xyzr[0]
    ys = entry_xyzr[1]
    zs = entry_xyzr[2]
    rs = entry_xyzr[3]
    lx = entry_lower[0]
    ly = entry_lower[1]
    lz = entry_lower[2]
    for t in prange(chunk_ids.shape[0]):
        c = chunk_ids[t]
        write = out_start[c]
        limit = write + out_capacity[c]
        found = 0
        tested = 0
        met = 0
        for cell in range(c * chunk, min((c + 1) * chunk, ncells)):
            key = cell_keys[cell]
            cz = key // nxy
            cy = (key - cz * nxy) // nx
            cx = key - cz * nxy - cy * nx
            lo = cell_offsets[cell]
            hi = cell_offsets[cell + 1]
            k = hi - lo
            met += k * (k - 1) // 2
            for u in range(lo, hi):
                i = entry_particle[u]
                ix0 = lx[u]
                iy0 = ly[u]
                iz0 = lz[u]
                xi = xs[u]
                yi = ys[u]
                zi = zs[u]
                ri = rs[u]
                roomy = limit - write >= hi - u
                for v in range(u + 1, hi):
                    # Test the pair only in the lowest cell both boxes overlap.
                    first_cell = ((max(ix0, lx[v]) == cx) & (max(iy0, ly[v]) == cy)
                                  & (max(iz0, lz[v]) == cz))
                    dx = xs[v] - xi
                    dy = ys[v] - yi
                    dz = zs[v] - zi
                    d2 = dx * dx + dy * dy + dz * dz
                    # (r_i + r_j) + margin: the same rounding as every other finder.
                    cut = (ri + rs[v]) + margin
                    hit = first_cell & (d2 < cut * cut)
                    tested += first_cell
                    if roomy:
                        # Write every pair, keep it only if it is a contact: no
                        # branch on the test result.
                        j = entry_particle[v]
                        out_first[write] = min(i, j)
                        out_second[write] = max(i, j)
                        out_d2[write] = d2
                        write += hit
                    elif hit and write < limit:
                        j = entry_particle[v]
                        out_first[write] = min(i, j)
                        out_second[write] = max(i, j)
                        out_d2[write] = d2
                        write += 1
                    found += hit
        out_count[c] = found
        candidates[c] = tested
        encounters[c] = met


def overlap_layout(box: np.ndarray, half_widths: np.ndarray,
                   cell_size: float | None) -> tuple[GridLayout, str]:
    """The 1-Particle:N-Cells grid's layout, and where its cell size came from.

    Shared by :class:`OverlapGrid` and the CUDA search (:mod:`grainsim.gpu`).

    Parameters
    ----------
    box : ndarray, shape (2, 3)
        Smallest and largest centre coordinate per axis (length units).
    half_widths : ndarray, shape (N,)
        Box half widths ``r + margin / 2`` (length units).
    cell_size : float or None
        Validated cell size; default from the cost model
        (:func:`default_cell_size`).

    Returns
    -------
    layout : GridLayout
    source : {"given", "cost model"}
    """
    n = half_widths.shape[0]
    # Boxes of the widest half width around the centres' bounding box cover
    # every box.
    widest = float(half_widths.max()) if n else 0.0
    lower, upper = box[0] - widest, box[1] + widest
    source = "given"
    if cell_size is None:
        cell_size = default_cell_size(half_widths, upper - lower) if n else 1.0
        source = "cost model"
    return make_layout(lower, upper, cell_size, inflate=False), source


class OverlapGrid(CellGrid):
    """1-Particle:N-Cells uniform grid: each particle stored in every cell it overlaps.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle centres (length units).
    radii : array_like, shape (N,)
        Particle radii (length units).
    cell_size : float, optional
        Cell edge length, any positive value.  Default: the size that minimises
        the cost model of :func:`estimate_overlap_cost` for these radii and this
        density (see :func:`default_cell_size`); for equal spheres it is about
        three diameters.
    margin : float, optional
        Extra contact distance (Verlet skin); boxes have half width
        ``r + margin / 2``.  Default 0.
    max_entries : int, optional
        Cap on stored entries, default :data:`MAX_ENTRIES`.

    Raises
    ------
    ValueError
        On bad input, or if the grid would need more than ``max_entries``
        entries or more than 2**62 cells (the message says how many).
    """

    name = "overlap"

    def __init__(self, positions: Any, radii: Any, cell_size: float | None = None,
                 margin: float = 0.0, max_entries: int = MAX_ENTRIES) -> None:
        positions, radii = validate_particles(positions, radii)
        margin = validate_margin(margin)
        cell_size = validate_cell_size(cell_size)
        t0 = time.perf_counter()
        n = positions.shape[0]
        self.n = n
        self.margin = margin
        half_widths = radii + 0.5 * margin
        box = bounding_box(positions) if n else np.zeros((2, 3))
        self.layout, self.cell_size_source = overlap_layout(box, half_widths, cell_size)
        nx, ny, nz = self.layout.shape
        self.ranges = np.empty((n, 6), dtype=np.int64)
        counts = np.empty(n, dtype=np.int64)
        _count(positions, half_widths, self.layout.origin, self.layout.cell_size,
               self.layout.slack, nx, ny, nz, self.ranges, counts)
        # Float sum first: the int64 sum itself could overflow for absurd sizes.
        needed = float(counts.sum(dtype=np.float64))
        if needed > max_entries:
            raise ValueError(
                f"cell_size={cell_size!r} is too small: the 1-Particle:N-Cells grid would "
                f"store {needed:.4g} entries ({needed / max(n, 1):.4g} cells per particle), "
                f"more than the cap of {max_entries} entries; use a larger cell_size"
            )
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        entries = int(offsets[-1])
        keys = np.empty(entries, dtype=np.int64)
        particle = np.empty(entries, dtype=np.int64)
        _fill(self.ranges, offsets, nx, ny, keys, particle)
        del counts, offsets
        self.dense = use_dense_cells(self.layout.cells, entries)
        order, _ = sort_by_key(keys, self.layout.cells if self.dense else 0, self.dense)
        sorted_keys = np.empty(entries, dtype=np.int64)
        self.entry_particle = np.empty(entries, dtype=np.int64)
        self.entry_xyzr = np.empty((4, entries), dtype=np.float64)
        self.entry_lower = np.empty((3, entries), dtype=np.int64)
        _gather_entries(order, keys, particle, positions, radii, self.ranges, sorted_keys,
                        self.entry_particle, self.entry_xyzr, self.entry_lower)
        del order, keys, particle
        self.cell_offsets = np.empty(count_runs(sorted_keys) + 1, dtype=np.int64)
        _run_starts(sorted_keys, self.cell_offsets)
        self.cell_keys = sorted_keys[self.cell_offsets[:-1]]
        del sorted_keys
        self.build_seconds = time.perf_counter() - t0

    @property
    def entries(self) -> int:
        """Particle entries stored (at least N)."""
        return int(self.entry_particle.shape[0])

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the grid structure."""
        return int(self.ranges.nbytes + self.entry_particle.nbytes + self.entry_xyzr.nbytes
                   + self.entry_lower.nbytes + self.cell_offsets.nbytes + self.cell_keys.nbytes)

    def occupied_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR view over the occupied cells.

        Returns
        -------
        keys : int64 array, shape (K,)
            Keys of the occupied cells, ascending.
        offsets : int64 array, shape (K + 1,)
            ``entry_particle[offsets[k]:offsets[k + 1]]`` are the particles
            overlapping cell ``keys[k]``.
        """
        return self.cell_keys, self.cell_offsets

    def cell_particles(self, cell: tuple[int, int, int]) -> np.ndarray:
        """Indices of the particles whose box overlaps cell ``(ix, iy, iz)``."""
        key = self.layout.key(cell)
        k = int(np.searchsorted(self.cell_keys, key))
        if k == self.cell_keys.shape[0] or self.cell_keys[k] != key:
            return np.empty(0, dtype=np.int64)
        return self.entry_particle[self.cell_offsets[k]:self.cell_offsets[k + 1]].copy()

    def contacts(self) -> Contacts:
        """All pairs closer than ``r_i + r_j + margin``, sorted (see :class:`Contacts`)."""
        nx, ny, _ = self.layout.shape
        ncells = int(self.cell_keys.shape[0])
        stats: dict[str, Any] = {
            "grid": self.name,
            "cell_size": self.layout.requested_cell_size,
            "cell_size_source": self.cell_size_source,
            "cells": self.layout.cells,
            "occupied_cells": ncells,
            "entries": self.entries,
            "candidates": 0,
            "encounters": 0,
            "memory_bytes": self.memory_bytes,
            "build_seconds": self.build_seconds,
            "query_seconds": 0.0,
            "dense_cells": self.dense,
        }
        if self.n < 2:
            return empty_contacts(self.n, stats)
        t0 = time.perf_counter()
        chunks = max(1, -(-ncells // CHUNK))
        candidates = np.zeros(chunks, dtype=np.int64)
        encounters = np.zeros(chunks, dtype=np.int64)
        per_chunk = 4 * max(1, self.n // chunks) + 64

        def search(buffer: PairBuffer) -> None:
            _search(self.entry_xyzr, self.entry_lower, self.entry_particle, self.cell_keys,
                    self.cell_offsets, nx, ny, self.margin, CHUNK, buffer.chunks,
                    buffer.first, buffer.second, buffer.squared_distance, buffer.start,
                    buffer.capacity, buffer.count, candidates, encounters)

        buffer = search_in_chunks(search, np.full(chunks, per_chunk, dtype=np.int64))
        stats["candidates"] = int(candidates.sum())
        stats["encounters"] = int(encounters.sum())
        result = collect_pairs(buffer, self.n, stats)
        stats["query_seconds"] = time.perf_counter() - t0
        return result
