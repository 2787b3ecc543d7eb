"""When two spheres touch: the one definition every finder, kernel and observable uses.

Spheres ``i`` and ``j`` touch, or are within ``margin`` of touching, when

    (dx * dx + dy * dy) + dz * dz < ((r_i + r_j) + margin) ** 2

evaluated in float64 in exactly this order, with ``d = x_i - x_j``.  The grid
kernels, the force kernels (:func:`grainsim.physics.contact_models.pair_contact`),
the CUDA search kernels (:mod:`grainsim.gpu`) and the blocked all-pairs
reference (:class:`grainsim.contact.brute.BruteForce`, which also needs the
distances) write the same expression inline;
:func:`touching` is its NumPy form for everything else, so a pair is
"touching" in one sense everywhere.
"""

from __future__ import annotations

import numpy as np

from .periodic import shifted_positions

__all__ = ["touching"]


def touching(positions: np.ndarray, radii: np.ndarray, first: np.ndarray,
             second: np.ndarray, margin: float = 0.0, shifts: np.ndarray | None = None,
             lengths: np.ndarray | None = None) -> np.ndarray:
    """Which pairs ``(first[k], second[k])`` touch (or lie within ``margin``).

    Parameters
    ----------
    positions : (N, 3) float64
        Centres.
    radii : (N,) float64
        Radii.
    first, second : (M,) int
        Indices into ``positions`` and ``radii`` of each pair.
    margin : float
        Extra gap allowed (0: strict touching).
    shifts : (M, 3) int, optional
        Periodic image shift of each pair: ``second`` is met at
        ``x + shifts * lengths`` (the addition skipped where the shift is 0;
        see :mod:`grainsim.contact.periodic`).
    lengths : (3,) float, optional
        Box lengths along periodic axes (with ``shifts``).

    Returns
    -------
    (M,) bool

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[0.0, 0, 0], [2.0, 0, 0], [1.5, 0, 0]])
    >>> touching(x, np.ones(3), np.array([0, 0]), np.array([1, 2])).tolist()
    [False, True]
    """
    other = positions[second] if shifts is None else \
        shifted_positions(positions[second], shifts, lengths)
    d = positions[first] - other
    squared = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]
    reach = (radii[first] + radii[second]) + margin
    return squared < reach * reach
