"""Warnings grainsim gives when it goes on in a way the user should know about.

A :class:`GrainsimWarning` is raised with :func:`warnings.warn`: in Python it
is an ordinary warning (filter it, or turn it into an error, with the
:mod:`warnings` machinery); under the ``grainsim`` command each one is printed
once on standard error as ``grainsim: warning: MESSAGE``.

Examples
--------
>>> import warnings
>>> from grainsim.base.notices import GrainsimWarning, warn
>>> with warnings.catch_warnings(record=True) as caught:
...     warnings.simplefilter("always")
...     warn("using 2 threads")
>>> caught[0].category is GrainsimWarning, str(caught[0].message)
(True, 'using 2 threads')
"""

from __future__ import annotations

import warnings

__all__ = ["GrainsimWarning", "warn"]


class GrainsimWarning(UserWarning):
    """grainsim went on, but not exactly as asked (a clamped option, a file replaced by a copy)."""


def warn(message: str, stacklevel: int = 3) -> None:
    """Issue a :class:`GrainsimWarning` (``stacklevel`` 3: the caller's caller)."""
    warnings.warn(message, GrainsimWarning, stacklevel=stacklevel)
