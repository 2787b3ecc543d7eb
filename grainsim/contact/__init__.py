"""Contact detection: uniform grids, pair search and a brute-force reference.

This package knows positions and radii and nothing of physics.

- :mod:`~grainsim.contact.grid` — :class:`Grid`, the interface every finder
  implements, and :class:`~grainsim.contact.grid.CellGrid`, the grids that expose cells
- :mod:`~grainsim.contact.center` — 1-Particle:1-Cell grid (``grid="center"``)
- :mod:`~grainsim.contact.overlap` — 1-Particle:N-Cells grid (``grid="overlap"``)
- :mod:`~grainsim.contact.hierarchical` — hierarchical grid (``grid="hierarchical"``):
  the grid and its build
- :mod:`~grainsim.contact.hierarchical_plan` — its level recipe (cost model)
- :mod:`~grainsim.contact.hierarchical_search` — its search kernel
- :mod:`~grainsim.contact.auto` — cost-model grid choice (``grid="auto"``)
- :mod:`~grainsim.contact.brute` — O(N^2) reference (``grid="brute"``)
- :mod:`~grainsim.contact.find` — :func:`find_contacts`, the entry point

Shared pieces:

- :mod:`~grainsim.contact.validation` — input checks shared by every finder
- :mod:`~grainsim.contact.layout` — grid geometry and the one cell-key formula
- :mod:`~grainsim.contact.sorting` — deterministic parallel counting sort
- :mod:`~grainsim.contact.pairs` — :class:`Contacts`; chunked pair buffers to sorted CSR
- :mod:`~grainsim.contact.touch` — the one definition of touching
"""

from .auto import AutoGrid
from .brute import BruteForce
from .center import CenterGrid
from .find import GRIDS, build_grid, find_contacts
from .grid import CellGrid, Grid
from .hierarchical import HierarchicalGrid
from .overlap import OverlapGrid
from .pairs import Contacts

__all__ = ["AutoGrid", "BruteForce", "CellGrid", "CenterGrid", "Contacts", "GRIDS", "Grid",
           "HierarchicalGrid", "OverlapGrid", "build_grid", "find_contacts"]
