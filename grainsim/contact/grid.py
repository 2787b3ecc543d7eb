"""``Grid``: the interface every contact finder implements, ``brute`` included.

:func:`~grainsim.contact.find_contacts` builds the class that
:data:`~grainsim.contact.GRIDS` names with one constructor call,
``cls(positions, radii, cell_size=cell_size, margin=margin)``, and asks it for
``contacts()``; no grid is a special case.  What every grid offers is declared
by :class:`Grid`.  The two single uniform grids, ``center`` and ``overlap``, also
expose their cells, declared by :class:`CellGrid`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

from .layout import GridLayout
from .pairs import Contacts


class Grid(ABC):
    """A contact finder over a fixed set of spheres: build once, then ``contacts()``.

    Every grid is constructed as ``Grid(positions, radii, cell_size=None,
    margin=0.0)``; a grid may add keyword options of its own after these four.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres (length units).  Validated: float32 and integers are
        converted, NaN and infinite values are a ``ValueError``.
    radii : array_like, shape (N,)
        Sphere radii (length units), positive and finite.
    cell_size : float, optional
        Cell edge length (length units).  Its meaning and default are the
        grid's own (see each class); a grid without cells validates it and
        ignores it, so that any grid can be named with the same arguments.
    margin : float, optional
        Extra contact distance (a Verlet skin).  Default 0.

    Attributes
    ----------
    name : str
        The grid's key in :data:`~grainsim.contact.GRIDS` and its
        ``stats["grid"]`` (a class attribute).
    n : int
        Number of spheres.
    margin : float
        The validated margin.
    build_seconds : float
        Wall time of the build (seconds).

    Notes
    -----
    Only :class:`CellGrid` subclasses (:class:`~grainsim.contact.CenterGrid`,
    :class:`~grainsim.contact.OverlapGrid`) offer ``layout``,
    ``cell_particles(cell)`` and ``occupied_cells()``: a cell ``(ix, iy, iz)``
    means something only in a single uniform grid.  The hierarchical grid has
    one grid per level (see its ``layouts``), the auto grid is whichever grid
    it chose (its ``grid`` attribute) and the brute-force finder has no cells.

    Examples
    --------
    >>> import grainsim
    >>> from grainsim.contact import GRIDS, Grid
    >>> all(issubclass(cls, Grid) for cls in GRIDS.values())
    True
    >>> finder = grainsim.build_grid([[0, 0, 0], [1.5, 0, 0]], [1.0, 1.0], grid="brute")
    >>> isinstance(finder, Grid), finder.entries, finder.contacts().pairs.tolist()
    (True, 2, [[0, 1]])
    """

    name: ClassVar[str]
    n: int
    margin: float
    build_seconds: float

    @abstractmethod
    def __init__(self, positions: Any, radii: Any, cell_size: float | None = None,
                 margin: float = 0.0) -> None:
        """Validate the input and build the structure (see the class docstring)."""

    @abstractmethod
    def contacts(self) -> Contacts:
        """All pairs closer than ``r_i + r_j + margin``, sorted (see :class:`Contacts`)."""

    @property
    @abstractmethod
    def memory_bytes(self) -> int:
        """Bytes held by the grid's own structure (not counting the input)."""

    @property
    @abstractmethod
    def entries(self) -> int:
        """Particle entries stored: N for one entry per sphere, more when spheres repeat."""


class CellGrid(Grid):
    """A single uniform grid of cubic cells that exposes its cells.

    Attributes
    ----------
    layout : GridLayout
        Origin, cell size and cells per axis.  Cell ``(ix, iy, iz)`` has the key
        ``layout.key((ix, iy, iz))``.
    """

    layout: GridLayout

    @abstractmethod
    def cell_particles(self, cell: tuple[int, int, int]) -> np.ndarray:
        """Indices of the particles stored in cell ``(ix, iy, iz)``, int64.

        Raises
        ------
        ValueError
            If the cell lies outside the grid.
        """

    @abstractmethod
    def occupied_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """CSR view over the occupied cells: ascending keys (K,) and offsets (K + 1,)."""
