"""The result of a contact search, and how grids hand their pairs over.

Grid kernels search in parallel over fixed-size chunks of work (particles or
cells).  Each chunk writes the pairs it finds into its own slice of one buffer
(:class:`PairBuffer`); a chunk that finds more pairs than its slice holds keeps
counting, and the search is run once more with slices sized exactly.  Chunks are
fixed in size, never tied to the thread count, so the buffer's content is the
same with any number of threads.  :func:`collect_pairs` then turns the buffer
into the canonical, sorted :class:`Contacts`.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit, prange

from .sorting import scan_histogram, thread_count


@dataclass(frozen=True)
class Contacts:
    """Pairs of particles in contact, sorted, with per-pair distances.

    Attributes
    ----------
    pairs : ndarray of int64, shape (M, 2)
        Index pairs ``(i, j)`` with ``i < j``, unique, rows sorted by ``(i, j)``.
    distances : ndarray of float64, shape (M,)
        Centre distance ``|x_i - x_j|`` of each pair (length units).
    offsets : ndarray of int64, shape (N + 1,)
        CSR offsets by first index: the pairs of particle ``i`` with partners
        ``j > i`` are rows ``offsets[i]:offsets[i + 1]``.
    stats : dict
        What the search did: ``grid``, ``cell_size``, ``cells``,
        ``occupied_cells``, ``entries``, ``candidates``, ``memory_bytes``,
        ``build_seconds``, ``query_seconds`` and grid-specific counters such as
        ``encounters`` for the 1-Particle:N-Cells grid (``ghosts`` with
        periodic axes).
    shifts : ndarray of int64, shape (M, 3)
        Image shift of each pair under periodic boundaries: the separation of
        pair ``(i, j)`` is ``(x_j + shifts * L) - x_i`` per axis (the addition
        skipped where the shift is 0), ``L = hi - lo``; entries are -1, 0 or
        +1, all 0 without periodic axes (see :mod:`grainsim.contact.periodic`).
    """

    pairs: np.ndarray
    distances: np.ndarray
    offsets: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    shifts: np.ndarray = None  # type: ignore[assignment]  # zeros (M, 3) when not given

    def __post_init__(self) -> None:
        if self.shifts is None:
            object.__setattr__(self, "shifts", np.zeros((self.pairs.shape[0], 3), np.int64))

    def __len__(self) -> int:
        return int(self.pairs.shape[0])

    @property
    def n_particles(self) -> int:
        """Number of particles the search was run on."""
        return int(self.offsets.shape[0] - 1)

    def partners(self, i: int) -> np.ndarray:
        """Partners ``j > i`` of particle ``i``, ascending, shape (k,) int64.

        ``i`` follows Python's convention: ``-1`` is the last particle.

        Raises
        ------
        IndexError
            When ``i`` is outside ``[-N, N)``.
        TypeError
            When ``i`` is not an integer.
        """
        n = self.n_particles
        if isinstance(i, (bool, np.bool_)):
            raise TypeError(f"particle index must be an integer, got {i!r}")
        k = operator.index(i)  # TypeError for floats and other non-integers
        if not -n <= k < n:
            raise IndexError(f"particle index {i} is out of range for {n} particles")
        k %= n
        return self.pairs[self.offsets[k]:self.offsets[k + 1], 1]

    def counts(self) -> np.ndarray:
        """Number of contacts of every particle, shape (N,) (both ends counted)."""
        n = self.n_particles
        return (np.bincount(self.pairs[:, 0], minlength=n)
                + np.bincount(self.pairs[:, 1], minlength=n)).astype(np.int64)


def empty_contacts(n: int, stats: dict[str, Any]) -> Contacts:
    """Contacts for ``n`` particles of which no two touch."""
    return Contacts(np.empty((0, 2), dtype=np.int64), np.empty(0, dtype=np.float64),
                    np.zeros(n + 1, dtype=np.int64), stats)


@dataclass
class PairBuffer:
    """Per-chunk slices of one pair buffer.

    Attributes
    ----------
    first, second : int64 arrays, shape (size,)
        Pair ends in input numbering, ``first < second``.
    squared_distance : float64 array, shape (size,)
        Squared centre distance of each pair (the square root is taken once the
        pairs are sorted).
    start, capacity, count : int64 arrays, shape (chunks,)
        Where each chunk's slice begins, how much it holds, and how many pairs
        the chunk found (which may exceed its capacity).
    chunks : int64 array
        The chunks the next search pass must fill, in the order to visit them
        (all chunks on the first pass, the overflowed ones on a retry).
    """

    first: np.ndarray
    second: np.ndarray
    squared_distance: np.ndarray
    start: np.ndarray
    capacity: np.ndarray
    count: np.ndarray
    chunks: np.ndarray

    @classmethod
    def allocate(cls, capacity: np.ndarray, spare: int = 0,
                 chunks: np.ndarray | None = None) -> PairBuffer:
        """Slices of ``capacity`` pairs per chunk, back to back, then ``spare`` free slots."""
        capacity = np.asarray(capacity, dtype=np.int64).copy()
        start = np.zeros(capacity.shape[0], dtype=np.int64)
        np.cumsum(capacity[:-1], out=start[1:])
        total = int(capacity.sum()) + int(spare)
        if chunks is None:
            chunks = np.arange(capacity.shape[0], dtype=np.int64)
        return cls(np.empty(total, np.int64), np.empty(total, np.int64),
                   np.empty(total, np.float64), start, capacity,
                   np.zeros(capacity.shape[0], np.int64), np.asarray(chunks, np.int64))


def search_in_chunks(search: Callable[[PairBuffer], None], capacity: np.ndarray,
                     chunk_order: np.ndarray | None = None) -> PairBuffer:
    """Run ``search`` over a chunked buffer; chunks that overflow are searched again.

    The buffer is allocated with as much free space again behind the slices
    (untouched memory costs nothing until written).  A chunk that finds more
    pairs than its slice holds has counted them all, so only the overflowed
    chunks are searched a second time, into exactly sized slices in the free
    space; if that space is too small, every chunk is searched again with exact
    sizes.  Which slice a chunk's pairs land in never changes the sorted result.

    Parameters
    ----------
    search : callable
        Fills the chunks ``buffer.chunks`` of the :class:`PairBuffer` given to it,
        setting their ``count``.
    capacity : int64 array, shape (chunks,)
        Slice size of each chunk on the first pass (a guess).
    chunk_order : int64 array, shape (chunks,), optional
        Order in which the search visits the chunks (load balancing); default
        ascending.
    """
    capacity = np.maximum(np.asarray(capacity, dtype=np.int64), 16)
    total = int(capacity.sum())
    buffer = PairBuffer.allocate(capacity, spare=total, chunks=chunk_order)
    everything = buffer.chunks
    search(buffer)
    over = buffer.count > buffer.capacity
    if over.any():
        need = buffer.count[over]
        if int(need.sum()) <= buffer.first.shape[0] - total:
            start = np.empty(need.shape[0], dtype=np.int64)
            start[0] = total
            np.cumsum(need[:-1], out=start[1:])
            start[1:] += total
            buffer.start[over] = start
            buffer.capacity[over] = need
            buffer.chunks = everything[over[everything]]
        else:
            buffer = PairBuffer.allocate(buffer.count, chunks=everything)
        search(buffer)
        buffer.chunks = everything
    return buffer


@njit(cache=True, parallel=True)
def _sort_pairs(first, second, squared_distance, start, count, histogram, pairs, out_distance,
                offsets):
    """Counting sort of the chunk slices by first index, then each run by second.

    Chunks are split into ``histogram.shape[0]`` contiguous groups; the result is
    the same for any split because the sort is stable and runs are then sorted.
    """
    groups, n = histogram.shape
    nchunks = start.shape[0]
    for g in prange(groups):
        row = histogram[g]
        row[:] = 0
        for c in range((nchunks * g) // groups, (nchunks * (g + 1)) // groups):
            for k in range(start[c], start[c] + count[c]):
                row[first[k]] += 1
    scan_histogram(histogram, offsets)
    for g in prange(groups):
        row = histogram[g]
        for c in range((nchunks * g) // groups, (nchunks * (g + 1)) // groups):
            for k in range(start[c], start[c] + count[c]):
                i = first[k]
                w = row[i]
                row[i] = w + 1
                pairs[w, 0] = i
                pairs[w, 1] = second[k]
                out_distance[w] = np.sqrt(squared_distance[k])
    for i in prange(n):
        # Insertion sort by partner; runs are a handful of pairs long.
        lo = offsets[i]
        for k in range(lo + 1, offsets[i + 1]):
            j = pairs[k, 1]
            d = out_distance[k]
            m = k
            while m > lo and pairs[m - 1, 1] > j:
                pairs[m, 1] = pairs[m - 1, 1]
                out_distance[m] = out_distance[m - 1]
                m -= 1
            pairs[m, 1] = j
            out_distance[m] = d


def collect_pairs(buffer: PairBuffer, n: int, stats: dict[str, Any]) -> Contacts:
    """Turn a filled :class:`PairBuffer` into sorted :class:`Contacts`."""
    count = np.minimum(buffer.count, buffer.capacity)
    m = int(count.sum())
    if m == 0:
        return empty_contacts(n, stats)
    groups = max(1, min(thread_count(), m // 8192))
    histogram = np.empty((groups, n), dtype=np.int64)
    pairs = np.empty((m, 2), np.int64)
    distances = np.empty(m, np.float64)
    offsets = np.empty(n + 1, np.int64)
    _sort_pairs(buffer.first, buffer.second, buffer.squared_distance, buffer.start, count,
                histogram, pairs, distances, offsets)
    return Contacts(pairs, distances, offsets, stats)
