"""Pairs as rows: how every CUDA search kernel writes its contacts in canonical order.

The CPU finders collect pairs in chunks and sort them by ``(i, j)``
(:func:`grainsim.contact.pairs.collect_pairs`).  On the GPU the canonical order
is built without any device-wide pair sort and without atomics:

1. **Count.**  One thread per particle ``i`` finds the partners ``j > i`` it
   touches and stores how many, ``counts[i]``.  Each pair is found only by the
   thread of its smaller index.
2. **Scan.**  An exclusive prefix sum of the counts gives ``offsets``, the CSR
   offsets by first index of :class:`~grainsim.contact.Contacts`.
3. **Write.**  The same thread repeats the same search and writes its pairs to
   rows ``offsets[i]:offsets[i + 1]``, then orders that row by partner with
   :func:`sort_row` (rows are a handful of pairs long; the CPU finishes its
   pair sort with the same insertion sort).

Every row is the work of one thread, so nothing depends on block scheduling,
and the result is the CPU's, pair for pair.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from numba import njit

from ..contact.pairs import Contacts
from .arrays import to_host

__all__ = ["DeviceContacts", "sort_row"]


@njit(inline="always")
def sort_row(pairs, distances, lo, hi):
    """Insertion sort of rows ``lo:hi`` of ``pairs`` (M, 2) by ``pairs[:, 1]``, in place.

    ``distances`` (M,) moves with its pair.  Partners are distinct, so the
    order is unique.
    """
    for k in range(lo + 1, hi):
        j = pairs[k, 1]
        d = distances[k]
        m = k
        while m > lo and pairs[m - 1, 1] > j:
            pairs[m, 1] = pairs[m - 1, 1]
            distances[m] = distances[m - 1]
            m -= 1
        pairs[m, 1] = j
        distances[m] = d


@dataclass(frozen=True)
class DeviceContacts:
    """:class:`~grainsim.contact.Contacts` whose arrays stay in GPU memory.

    What ``find_contacts(..., device="cuda", keep_on_device=True)`` returns.
    The arrays are numba device arrays (they expose
    ``__cuda_array_interface__``, so CuPy and others read them without a copy).

    Attributes
    ----------
    pairs : device array of int64, shape (M, 2)
        ``(i, j)`` with ``i < j``, rows sorted by ``(i, j)``.
    distances : device array of float64, shape (M,)
        Centre distances (length units).
    offsets : device array of int64, shape (N + 1,)
        CSR offsets by first index.
    stats : dict
        What the search did (see :func:`grainsim.find_contacts`).
    """

    pairs: Any
    distances: Any
    offsets: Any
    stats: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.pairs.shape[0])

    def to_host(self) -> Contacts:
        """The same contacts as a host :class:`~grainsim.contact.Contacts`."""
        return Contacts(to_host(self.pairs), to_host(self.distances), to_host(self.offsets),
                        dict(self.stats))
