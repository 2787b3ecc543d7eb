"""Deterministic parallel building blocks: stable counting sort and prefix sums.

Every grid is built from these: the particles (or cell entries) are grouped by
cell key with a stable counting sort when the keys are dense, or with a stable
comparison sort when they are sparse.  Both give the same order whatever the
number of threads, which is what makes every result thread-count independent.

All large arrays are allocated by the Python callers and passed in, so that
memory is visible to ``tracemalloc`` and sized by a counting pass, as a GPU
version would need.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

#: A grid is stored densely (one offset per cell) when it spans at most this many
#: cells per stored entry (plus a constant); otherwise only occupied cells are
#: kept, found by binary search in the sorted keys.
DENSE_CELLS_PER_ENTRY = 4
DENSE_CELLS_CONSTANT = 1 << 16


def use_dense_cells(cells: int, entries: int) -> bool:
    """Whether a grid spanning ``cells`` cells with ``entries`` entries is kept dense."""
    return cells <= DENSE_CELLS_PER_ENTRY * entries + DENSE_CELLS_CONSTANT


def thread_count() -> int:
    """Number of threads Numba's parallel kernels will use now."""
    return numba.get_num_threads()


@njit(cache=True)
def _chunk_bounds(n, chunks, c):
    """Start and end of chunk ``c`` when ``n`` items are split into ``chunks``."""
    return (n * c) // chunks, (n * (c + 1)) // chunks


@njit(cache=True, parallel=True)
def scan_histogram(histogram, bucket_start):
    """Turn per-chunk bucket counts into per-chunk write positions, in place.

    Items are ordered by bucket first, then by chunk, so a stable scatter of
    chunk ``c``'s items of bucket ``b`` starts at ``histogram[c, b]`` afterwards.

    Parameters
    ----------
    histogram : int64 array, shape (chunks, nbuckets)
        Count of each bucket in each chunk; replaced by write positions.
    bucket_start : int64 array, shape (nbuckets + 1,)
        Output: start of every bucket, and the total count at the end.
    """
    chunks, nbuckets = histogram.shape
    blocks = max(1, min(nbuckets, 4 * chunks))
    block_total = np.zeros(blocks + 1, dtype=np.int64)
    for blk in prange(blocks):
        lo, hi = _chunk_bounds(nbuckets, blocks, blk)
        s = 0
        for b in range(lo, hi):
            for c in range(chunks):
                s += histogram[c, b]
        block_total[blk + 1] = s
    for blk in range(blocks):
        block_total[blk + 1] += block_total[blk]
    for blk in prange(blocks):
        lo, hi = _chunk_bounds(nbuckets, blocks, blk)
        s = block_total[blk]
        for b in range(lo, hi):
            bucket_start[b] = s
            for c in range(chunks):
                count = histogram[c, b]
                histogram[c, b] = s
                s += count
    bucket_start[nbuckets] = block_total[blocks]


@njit(cache=True, parallel=True)
def counting_sort(keys, histogram, order, bucket_start):
    """Stable counting sort of integer ``keys`` in ``[0, nbuckets)``.

    Parameters
    ----------
    keys : int64 array, shape (n,)
        Bucket of each item; every value must be in ``[0, nbuckets)``.
    histogram : int64 array, shape (chunks, nbuckets)
        Scratch space, any content; one row per parallel chunk.
    order : int64 array, shape (n,)
        Output: item indices sorted by key, ties in input order.
    bucket_start : int64 array, shape (nbuckets + 1,)
        Output: ``order[bucket_start[b]:bucket_start[b + 1]]`` are the items of
        bucket ``b``.
    """
    n = keys.shape[0]
    chunks = histogram.shape[0]
    for c in prange(chunks):
        row = histogram[c]
        row[:] = 0
        lo, hi = _chunk_bounds(n, chunks, c)
        for i in range(lo, hi):
            row[keys[i]] += 1
    scan_histogram(histogram, bucket_start)
    for c in prange(chunks):
        row = histogram[c]
        lo, hi = _chunk_bounds(n, chunks, c)
        for i in range(lo, hi):
            k = keys[i]
            order[row[k]] = i
            row[k] += 1


@njit(cache=True)
def count_runs(sorted_values):
    """Number of distinct values in a sorted array (occupied cells of sorted keys)."""
    n = sorted_values.shape[0]
    if n == 0:
        return 0
    runs = 1
    for i in range(1, n):
        runs += sorted_values[i] != sorted_values[i - 1]
    return runs


def sort_by_key(keys: np.ndarray, nbuckets: int,
                dense: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Stable sort of ``keys``; with ``dense`` also the start of every bucket.

    Parameters
    ----------
    keys : int64 array, shape (n,)
        Values in ``[0, nbuckets)``.
    nbuckets : int
        Number of possible key values.
    dense : bool
        Use a counting sort and return ``bucket_start`` of shape (nbuckets + 1,);
        otherwise a stable merge sort and ``None``.

    Returns
    -------
    order : int64 array, shape (n,)
    bucket_start : int64 array, shape (nbuckets + 1,), or None
    """
    n = keys.shape[0]
    if not dense:
        return np.argsort(keys, kind="stable").astype(np.int64, copy=False), None
    chunks = max(1, min(thread_count(), n // 4096))
    histogram = np.empty((chunks, nbuckets), dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    bucket_start = np.empty(nbuckets + 1, dtype=np.int64)
    counting_sort(keys, histogram, order, bucket_start)
    return order, bucket_start
