"""Brute-force reference: every pair tested, O(N^2), written with NumPy only.

It shares no code with the grid kernels, so that the property tests compare two
independent implementations of the same definition: a pair ``(i, j)`` is in
contact when ``dx**2 + dy**2 + dz**2 < ((r_i + r_j) + margin)**2`` evaluated in
float64 with ``dx = x_j - x_i``.

With periodic axes it tests every image of ``j`` itself, ``dx = (x_j + s L) - x_i``
for ``s`` in {-1, 0, 1} per periodic axis, and keeps the nearest (ties: the
first shift in lexicographic order), without ghosts: an independent reference
for :class:`~grainsim.contact.periodic.PeriodicGrid`.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np

from .grid import Grid
from .pairs import Contacts, empty_contacts
from .periodic import (
    box_lengths,
    canonical_pairs,
    check_inside,
    periodic_reach_check,
    validate_periodic,
    validate_periodic_box,
)
from .validation import validate_cell_size, validate_margin, validate_particles

#: Rows of the distance matrix computed at once (bounds temporary memory).
_BLOCK = 512


class BruteForce(Grid):
    """All-pairs contact search for tests and small N.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres (length units).
    radii : array_like, shape (N,)
        Sphere radii (length units).
    cell_size : float, optional
        Ignored: there are no cells.  It is still validated (positive and
        finite, or None) like every grid's, so that the same arguments work
        with every grid name, e.g. ``Simulation(grid="brute", cell_size=...)``,
        and a bad value is an error whichever grid is named.
    margin : float, optional
        Extra contact distance.  Default 0.
    box : (lo, hi), optional
        Box corners, needed with periodic axes.
    periodic : three booleans or axis names, optional
        Periodic axes (see :func:`~grainsim.contact.find_contacts`).

    Notes
    -----
    Before the grids shared one constructor the third positional argument was
    ``margin``; pass ``margin`` by keyword.
    """

    name = "brute"

    def __init__(self, positions: Any, radii: Any, cell_size: float | None = None,
                 margin: float = 0.0, box: Any = None, periodic: Any = None) -> None:
        self.positions, self.radii = validate_particles(positions, radii)
        self.margin = validate_margin(margin)
        validate_cell_size(cell_size)
        self.n = int(self.positions.shape[0])
        self.periodic = validate_periodic(periodic)
        self.length = np.zeros(3)
        if self.periodic.any():
            lo, hi = validate_periodic_box(box, self.periodic)
            reach = 2.0 * float(self.radii.max()) + self.margin if self.n else self.margin
            periodic_reach_check(lo, hi, self.periodic, reach)
            check_inside(self.positions, lo, hi, self.periodic)
            self.length = box_lengths(lo, hi, self.periodic)
        self.build_seconds = 0.0  # nothing is built

    @property
    def memory_bytes(self) -> int:
        """0: no structure beyond the validated input."""
        return 0

    @property
    def entries(self) -> int:
        """N: every sphere once."""
        return self.n

    def contacts(self) -> Contacts:
        """All pairs closer than ``r_i + r_j + margin``, sorted (see :class:`Contacts`)."""
        pos, rad, margin = self.positions, self.radii, self.margin
        n = pos.shape[0]
        stats: dict[str, Any] = {"grid": self.name, "cell_size": None, "cells": 1,
                                 "occupied_cells": min(n, 1), "entries": n,
                                 "candidates": n * (n - 1) // 2, "memory_bytes": 0,
                                 "build_seconds": 0.0, "query_seconds": 0.0}
        t0 = time.perf_counter()
        if self.periodic.any():
            result = self._periodic_contacts(stats)
            stats["query_seconds"] = time.perf_counter() - t0
            return result
        firsts, seconds, dists = [], [], []
        for start in range(0, n, _BLOCK):
            stop = min(n, start + _BLOCK)
            rows = np.arange(start, stop)
            d = pos[None, :, :] - pos[rows, None, :]
            d2 = (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2]
            cut = (rad[rows, None] + rad[None, :]) + margin
            hit = (d2 < cut * cut) & (np.arange(n)[None, :] > rows[:, None])
            r, c = np.nonzero(hit)
            firsts.append(rows[r])
            seconds.append(c)
            dists.append(np.sqrt(d2[r, c]))
        stats["query_seconds"] = time.perf_counter() - t0
        if n < 2 or sum(len(f) for f in firsts) == 0:
            return empty_contacts(n, stats)
        first = np.concatenate(firsts).astype(np.int64)
        second = np.concatenate(seconds).astype(np.int64)
        # np.nonzero is row-major, so rows come out sorted by (i, j) already.
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(first, minlength=n), out=offsets[1:])
        return Contacts(np.stack([first, second], axis=1), np.concatenate(dists),
                        offsets, stats)

    def _periodic_contacts(self, stats: dict[str, Any]) -> Contacts:
        """Every pair at its nearest image (see the module notes)."""
        pos, rad, margin, length = self.positions, self.radii, self.margin, self.length
        n = pos.shape[0]
        choices = [(-1, 0, 1) if self.periodic[a] else (0,) for a in range(3)]
        shifts = np.array(list(itertools.product(*choices)), np.int64)
        firsts, seconds, dists, images = [], [], [], []
        block = max(1, _BLOCK // len(shifts))
        for start in range(0, n, block):
            stop = min(n, start + block)
            rows = np.arange(start, stop)
            best = np.full((stop - start, n), np.inf)
            which = np.zeros((stop - start, n), np.int64)
            for k, s in enumerate(shifts):
                d2 = None
                for a in range(3):
                    xj = pos[None, :, a] + s[a] * length[a] if s[a] else pos[None, :, a]
                    d = xj - pos[rows, None, a]
                    d2 = d * d if d2 is None else d2 + d * d
                nearer = d2 < best
                best = np.where(nearer, d2, best)
                which = np.where(nearer, k, which)
            cut = (rad[rows, None] + rad[None, :]) + margin
            hit = (best < cut * cut) & (np.arange(n)[None, :] > rows[:, None])
            r, c = np.nonzero(hit)
            firsts.append(rows[r])
            seconds.append(c)
            dists.append(np.sqrt(best[r, c]))
            images.append(shifts[which[r, c]])
        if n < 2:
            return empty_contacts(n, stats)
        return canonical_pairs(np.concatenate(firsts).astype(np.int64),
                               np.concatenate(seconds).astype(np.int64),
                               np.concatenate(images), np.concatenate(dists), n, stats)
