"""CUDA kernels of the 1-Particle:1-Cell grid (``grid="center"``, ``device="cuda"``).

The same grid as :class:`grainsim.contact.CenterGrid`: the same layout
(:func:`~grainsim.contact.center.center_layout`), the same cell-key formula
(:mod:`grainsim.contact.layout`), particles ordered by a stable sort of their
keys and copied in that order.  The search differs in shape only: one thread
per particle visits the full 27-cell stencil (nine contiguous x-rows of three
cells) and keeps the partners with a larger input index, so every pair is
found by exactly one thread and rows come out in CSR order
(:mod:`grainsim.gpu.rows`).
"""

from __future__ import annotations

import math

from numba import cuda

from ..contact.center import cell_run
from ..contact.layout import cell_coordinate, key_of_cell
from .kernels import kernel
from .rows import sort_row

__all__: list[str] = []


@kernel("void(float64[:, ::1], float64, float64, float64, float64, int64, int64, int64, "
        "int64[::1])")
def center_keys(positions, ox, oy, oz, cell_size, nx, ny, nz, keys):
    """Key of the cell holding each centre (as :func:`~grainsim.contact.layout.cell_keys`)."""
    i = cuda.grid(1)
    if i >= keys.shape[0]:
        return
    ix = cell_coordinate(positions[i, 0], ox, cell_size, nx)
    iy = cell_coordinate(positions[i, 1], oy, cell_size, ny)
    iz = cell_coordinate(positions[i, 2], oz, cell_size, nz)
    keys[i] = key_of_cell(ix, iy, iz, nx, ny)


@kernel("void(float64[:, ::1], float64[::1], int64[::1], int64[::1], float64[:, ::1], "
        "int64[::1])")
def center_gather(positions, radii, keys, order, sorted_xyzr, sorted_keys):
    """Centres and radii (4, N) and keys in sorted order."""
    p = cuda.grid(1)
    if p >= order.shape[0]:
        return
    i = order[p]
    sorted_xyzr[0, p] = positions[i, 0]
    sorted_xyzr[1, p] = positions[i, 1]
    sorted_xyzr[2, p] = positions[i, 2]
    sorted_xyzr[3, p] = radii[i]
    sorted_keys[p] = keys[i]


@kernel("void(float64[:, ::1], int64[::1], int64[::1], int64[::1], boolean, float64, "
        "float64, float64, float64, int64, int64, int64, float64, boolean, int64[::1], "
        "int64[::1], int64[:, ::1], float64[::1])")
def center_search(sorted_xyzr, sorted_keys, order, cell_start, dense, ox, oy, oz, cell_size,
                  nx, ny, nz, margin, write, offsets, counts, pairs, distances):
    """Count (``write`` false) or write and sort the row of sorted particle ``p``.

    Counting stores ``counts[order[p]]``; writing fills rows
    ``offsets[a]:offsets[a + 1]`` of ``pairs`` and ``distances``,
    ``a = order[p]``.
    """
    p = cuda.grid(1)
    n = sorted_keys.shape[0]
    if p >= n:
        return
    xs = sorted_xyzr[0]
    ys = sorted_xyzr[1]
    zs = sorted_xyzr[2]
    rs = sorted_xyzr[3]
    a = order[p]
    xp = xs[p]
    yp = ys[p]
    zp = zs[p]
    rp = rs[p]
    ix = cell_coordinate(xp, ox, cell_size, nx)
    iy = cell_coordinate(yp, oy, cell_size, ny)
    iz = cell_coordinate(zp, oz, cell_size, nz)
    x0 = max(ix - 1, 0)
    x1 = min(ix + 1, nx - 1)
    start = offsets[a] if write else 0
    found = 0
    for jz in range(max(iz - 1, 0), min(iz + 1, nz - 1) + 1):
        for jy in range(max(iy - 1, 0), min(iy + 1, ny - 1) + 1):
            base = key_of_cell(0, jy, jz, nx, ny)
            lo, hi = cell_run(cell_start, 0, sorted_keys, 0, n, dense, base + x0, base + x1)
            for q in range(lo, hi):
                b = order[q]
                if b <= a:
                    continue
                dx = xs[q] - xp
                dy = ys[q] - yp
                dz = zs[q] - zp
                d2 = dx * dx + dy * dy + dz * dz
                # (r_i + r_j) + margin: the same rounding as every other finder.
                cut = (rp + rs[q]) + margin
                if d2 < cut * cut:
                    if write:
                        pairs[start + found, 0] = a
                        pairs[start + found, 1] = b
                        distances[start + found] = math.sqrt(d2)
                    found += 1
    if write:
        sort_row(pairs, distances, start, start + found)
    else:
        counts[a] = found
