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

__all__ = ["threads", "max_threads", "resolve_threads", "validate_threads"]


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


def resolve_threads(count, name: str = "threads") -> int | None:
    """A thread count as commands and scenes give it: 0 is all, more than all is all.

    The one rule of ``grainsim run``, ``detect`` and ``compare --threads`` and
    of a scene's ``run.threads``: an integer >= 0, 0 meaning every thread
    Numba can use (:func:`max_threads`).  More than that is not an error (a
    scene or sweep written on a larger machine still runs, and results do
    not depend on the count): it is reduced to :func:`max_threads` with a
    :class:`~grainsim.base.notices.GrainsimWarning` saying so.

    Parameters
    ----------
    count : int or None
        None keeps the current setting (returned as None).
    name : str
        The option's name, for the error message.

    Returns
    -------
    int or None
        In ``[1, max_threads()]``, or None.

    Raises
    ------
    ValueError
        When ``count`` is not None and not an integer >= 0.
    """
    if count is None:
        return None
    top = max_threads()
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"{name} must be an integer >= 0 (0: all {top} threads), "
                         f"got {count!r}")
    if count == 0:
        return top
    if count > top:
        from .notices import warn

        warn(f"{int(count)} threads asked for, more than the {top} Numba can use here "
             f"(NUMBA_NUM_THREADS); using {top}")
        return top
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
    >>> from grainsim.base.threads import threads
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
