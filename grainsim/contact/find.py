"""``find_contacts``: the one entry point to every contact finder."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .auto import AutoGrid
from .brute import BruteForce
from .center import CenterGrid
from .devices import DEVICES
from .grid import Grid
from .hierarchical import HierarchicalGrid
from .overlap import OverlapGrid
from .pairs import Contacts
from .periodic import PeriodicGrid, validate_periodic

if TYPE_CHECKING:
    from ..gpu.rows import DeviceContacts

#: Grid names accepted by :func:`find_contacts`, with the class that implements each.
#: All are :class:`~grainsim.contact.grid.Grid` subclasses, built the same way.
GRIDS: dict[str, type[Grid]] = {"center": CenterGrid, "overlap": OverlapGrid,
                                "hierarchical": HierarchicalGrid, "auto": AutoGrid,
                                "brute": BruteForce}


def validate_grid(grid: Any) -> str:
    """``grid`` if it names a finder of :data:`GRIDS`; else a ``ValueError`` listing them."""
    if not isinstance(grid, str) or grid not in GRIDS:
        raise ValueError(f"unknown grid {grid!r}; choose one of {sorted(GRIDS)}")
    return grid


def build_grid(positions: Any, radii: Any, *, grid: str = "center",
               cell_size: float | None = None, margin: float = 0.0, box: Any = None,
               periodic: Any = None) -> Grid:
    """Build the named grid over the particles (see :func:`find_contacts`).

    Every grid is built the same way, ``GRIDS[grid](positions, radii,
    cell_size=cell_size, margin=margin)`` (see :class:`~grainsim.contact.grid.Grid`).
    With a periodic axis the grid is built over the spheres and their ghost
    images (:class:`~grainsim.contact.periodic.PeriodicGrid`), except ``brute``,
    which tests every image itself.
    """
    cls = GRIDS[validate_grid(grid)]
    flags = validate_periodic(periodic)
    if flags.any():
        if cls is BruteForce:
            return BruteForce(positions, radii, cell_size=cell_size, margin=margin, box=box,
                              periodic=flags)
        return PeriodicGrid(positions, radii, cell_size=cell_size, margin=margin, inner=cls,
                            box=box, periodic=flags)
    # Every grid checks its own input (positions, radii, cell size, margin) first.
    return cls(positions, radii, cell_size=cell_size, margin=margin)




def find_contacts(positions: Any, radii: Any, *, grid: str = "center",
                  cell_size: float | None = None, margin: float = 0.0, box: Any = None,
                  periodic: Any = None, device: str = "cpu",
                  keep_on_device: bool = False) -> Contacts | DeviceContacts:
    """Find every pair of spheres closer than the sum of their radii plus a margin.

    A pair ``(i, j)`` is in contact when ``|x_i - x_j| < r_i + r_j + margin``
    (strictly), evaluated in float64 as
    ``dx**2 + dy**2 + dz**2 < ((r_i + r_j) + margin)**2``.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres (length units).  float32 and integers are converted.
    radii : array_like, shape (N,)
        Sphere radii (length units), positive and finite.
    grid : {"center", "overlap", "hierarchical", "auto", "brute"}
        ``"center"``: 1-Particle:1-Cell grid (:class:`CenterGrid`), best for
        narrow radius distributions.  ``"overlap"``: 1-Particle:N-Cells grid
        (:class:`OverlapGrid`), any cell size, robust to wide distributions.
        ``"hierarchical"``: one 1-Particle:1-Cell grid per radius class with a
        one-direction cross-level search (:class:`HierarchicalGrid`), levels
        chosen by the Krijgsman-Ogarko-Luding cost model; near-monodisperse
        cost at any polydispersity.  ``"auto"``: the grid and settings a cost model
        expects to be fastest (:class:`AutoGrid`; ``stats["chosen"]`` says
        which).  ``"brute"``: all pairs, O(N^2), the reference.
    cell_size : float, optional
        Cell edge length (length units).  Default: per grid, see its class
        (for ``"hierarchical"`` the smallest cell of any level).
    margin : float, optional
        Extra distance added to every contact distance, e.g. a Verlet skin.
    box : (lo, hi), optional
        Box corners (length units); needed with periodic axes, unused otherwise.
    periodic : (px, py, pz) booleans or axis names, optional
        Periodic axes (``(True, True, False)`` or ``("x", "y")``).  Pairs then
        follow the minimum-image convention: see :mod:`grainsim.contact.periodic`.
        Positions must lie in ``[lo, hi]`` along periodic axes (use
        :func:`~grainsim.contact.periodic.wrap_positions`), and each periodic
        axis must be at least ``2 * (2 * max(radii) + margin)`` long.
    device : {"cpu", "cuda"}
        Where the search runs.  ``"cuda"``: on an NVIDIA GPU
        (:mod:`grainsim.gpu.search`), for ``grid="center"`` and
        ``grid="overlap"`` without periodic axes; the same result, bit for
        bit.  ``positions`` and ``radii`` may then be device arrays
        (``__cuda_array_interface__``, float64, C-contiguous), used without a
        copy.
    keep_on_device : bool
        With ``device="cuda"``, return :class:`~grainsim.gpu.DeviceContacts`
        (arrays left in GPU memory; ``.to_host()`` gives the ``Contacts``).

    Returns
    -------
    Contacts
        ``pairs`` (M, 2) int64 with ``i < j`` sorted by ``(i, j)``, ``distances``
        (M,), CSR ``offsets`` (N + 1,) by first index, ``shifts`` (M, 3) int64
        (the separation of pair ``(i, j)`` is ``(x_j + shifts * L) - x_i``; all
        zero without periodic axes) and ``stats``.

    Raises
    ------
    ValueError
        On bad input (shapes, NaN or infinite values, non-positive radii, bad
        cell size or margin, unknown grid, a periodic axis too short, a
        position outside the periodic box, an unknown device), naming the
        problem and the first offending index, before any work is done.
    NotImplementedError
        With ``device="cuda"``, for another grid or periodic axes.
    grainsim.gpu.CudaUnavailableError
        With ``device="cuda"`` on a machine without numba-cuda, a CUDA driver
        or a GPU (the message names which).

    Examples
    --------
    >>> import numpy as np, grainsim
    >>> c = grainsim.find_contacts([[0, 0, 0], [1.5, 0, 0], [5, 0, 0]], [1.0, 1.0, 1.0])
    >>> c.pairs.tolist(), c.distances.tolist()
    ([[0, 1]], [1.5])

    Through a periodic face (box length 10 along x): the image of sphere 1 at
    ``9.5 - 10 = -0.5`` is 1 away from sphere 0.

    >>> c = grainsim.find_contacts([[0.5, 0, 0], [9.5, 0, 0]], [1.0, 1.0],
    ...                            box=([0, -5, -5], [10, 5, 5]), periodic=("x",))
    >>> c.pairs.tolist(), c.shifts.tolist(), c.distances.tolist()
    ([[0, 1]], [[-1, 0, 0]], [1.0])
    """
    validate_grid(grid)
    if device not in DEVICES:
        raise ValueError(f"unknown device {device!r}; choose one of {list(DEVICES)}")
    if device == "cuda":
        from ..gpu.search import find_contacts_cuda

        return find_contacts_cuda(positions, radii, grid=grid, cell_size=cell_size,
                                  margin=margin, periodic=periodic,
                                  keep_on_device=bool(keep_on_device))
    if keep_on_device:
        raise ValueError("keep_on_device=True needs device='cuda'")
    return build_grid(positions, radii, grid=grid, cell_size=cell_size, margin=margin,
                      box=box, periodic=periodic).contacts()
