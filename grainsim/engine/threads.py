"""``threads(n)``: the one place grainsim sets Numba's thread count.

Every kernel runs on Numba's parallel threads.  Callers that want another
count for a while (a run, a sweep case, a command) use this context manager,
which restores the previous count on exit, so a library call never changes
the caller's setting behind its back.  Results never depend on the count.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numba
import numpy as np

__all__ = ["threads", "max_threads", "validate_threads"]


def max_threads() -> int:
    """The most threads Numba can use in this process (``NUMBA_NUM_THREADS``)."""
    return int(numba.config.NUMBA_NUM_THREADS)


def validate_threads(count, name: str = "threads") -> int | None:
    """``count`` as an int in ``[1, max_threads()]``, or None (keep the current setting).

    Raises
    ------
    ValueError
        When ``count`` is not None and not an integer in that range.
    """
    if count is None:
        return None
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) \
            or not 1 <= count <= max_threads():
        raise ValueError(f"{name} must be an integer in [1, {max_threads()}], got {count!r}")
    return int(count)


@contextmanager
def threads(count: int | None) -> Iterator[int]:
    """Run the body with ``count`` Numba threads, then restore the previous count.

    Parameters
    ----------
    count : int or None
        Threads, in ``[1, max_threads()]``; None keeps the current setting.

    Yields
    ------
    int
        The thread count in effect inside the body.

    Examples
    --------
    >>> import numba
    >>> from grainsim.engine.threads import threads
    >>> before = numba.get_num_threads()
    >>> with threads(1) as n:
    ...     n, numba.get_num_threads()
    (1, 1)
    >>> numba.get_num_threads() == before
    True
    """
    count = validate_threads(count)
    previous = numba.get_num_threads()
    if count is not None:
        numba.set_num_threads(count)
    try:
        yield numba.get_num_threads()
    finally:
        numba.set_num_threads(previous)
