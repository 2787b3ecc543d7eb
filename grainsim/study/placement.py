"""Initial particle states of the study's two scenes.

- :func:`overlapping_packing` — the detection-only scene: centres uniform in a
  cube, spheres free to overlap (the standard input for timing contact search).
- :func:`poured_bed` — the DEM scene's start: the spheres poured into the box
  (:func:`grainsim.packing.poured_packing`), every one resting on its
  neighbours, then listed in cell order.
- :func:`settle_packing` — random placement without overlap (the scene's
  earlier start, a dilute gas): spheres placed at random in the box, the
  smaller sphere of an overlapping pair drawing again until no two overlap by
  more than a small tolerance, then listed in cell order.

Both take the radii already drawn and the box side, so that the sweep decides
what is held constant (see :mod:`grainsim.study.cases`).

Which function makes each scene's start, and the sentence ``report.md`` says
about it, are one :class:`Placement` per scene (:data:`SETTLE_PLACEMENT`,
:data:`DETECT_PLACEMENT`), read through :func:`placement`:
:func:`grainsim.study.measure.initial_state` calls its ``place`` and the
report prints its ``note``.  To start the settle scene from another bed (a
dense packing, say), replace :data:`SETTLE_PLACEMENT` with another
``Placement``; nothing else changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..contact import find_contacts
from ..packing import poured_packing
from .cases import SETTLE_OVERLAP_TOLERANCE

#: Most rounds of random placement before the placement gives up.
MAX_PLACEMENT_ROUNDS = 2000
#: Most candidate centres a pending sphere draws in one round.
MAX_CANDIDATES = 256


def overlapping_packing(radii: np.ndarray, side: float, seed: int) -> np.ndarray:
    """Centres uniform in ``[0, side)**3`` (m); spheres may overlap.

    Parameters
    ----------
    radii : ndarray, shape (N,)
        Radii (m); only their number is used.
    side : float
        Side of the cube (m).
    seed : int
        Seed of the random generator.

    Returns
    -------
    ndarray of float64, shape (N, 3)
    """
    return np.random.default_rng(seed).random((len(radii), 3)) * side


def _clashes(radii: np.ndarray, i: np.ndarray, j: np.ndarray, distances: np.ndarray,
             tolerance: float) -> np.ndarray:
    """Whether pairs (i, j) overlap by more than ``tolerance`` of the smaller radius."""
    depth = radii[i] + radii[j] - distances
    return depth > tolerance * np.minimum(radii[i], radii[j])


def _draw(positions: np.ndarray, radii: np.ndarray, pending: np.ndarray, side: float,
          tolerance: float, rng: np.random.Generator) -> None:
    """New centres for the ``pending`` spheres (indices into ``radii``, sorted largest first).

    While few spheres are pending, each draws up to :data:`MAX_CANDIDATES`
    candidate centres at once (so that the whole set never exceeds ``2 N``
    points) and keeps the first that clashes with no sphere staying put, or
    else the first that clashes with no larger such sphere (it will push the
    smaller ones out), or else the first.
    """
    n, m = len(radii), len(pending)
    k = int(min(MAX_CANDIDATES, max(1, n // max(m, 1))))
    r = radii[pending, None, None]
    candidates = r + rng.random((m, k, 3)) * (side - 2.0 * r)
    if k == 1:
        positions[pending] = candidates[:, 0]
        return
    staying = np.ones(n, dtype=bool)
    staying[pending] = False
    fixed = np.flatnonzero(staying)
    points = np.concatenate([positions[fixed], candidates.reshape(-1, 3)])
    owner = np.concatenate([fixed, np.repeat(pending, k)])
    contacts = find_contacts(points, radii[owner], grid="overlap")
    a, b = contacts.pairs[:, 0], contacts.pairs[:, 1]
    # a < b: a fixed sphere always comes before a candidate; keep fixed-candidate pairs
    keep = (a < len(fixed)) & (b >= len(fixed))
    a, b = a[keep], b[keep]
    clash = _clashes(radii[owner], a, b, contacts.distances[keep], tolerance)
    a, b = a[clash], b[clash] - len(fixed)
    any_clash = np.zeros(m * k, dtype=bool)
    any_clash[b] = True
    larger_clash = np.zeros(m * k, dtype=bool)
    larger_clash[b[fixed[a] < owner[len(fixed) + b]]] = True
    free = ~any_clash.reshape(m, k)
    fair = ~larger_clash.reshape(m, k)
    choice = np.where(free.any(axis=1), free.argmax(axis=1),
                      np.where(fair.any(axis=1), fair.argmax(axis=1), 0))
    positions[pending] = candidates[np.arange(m), choice]


def settle_packing(radii: np.ndarray, side: float, seed: int, overlap_tolerance: float = 0.01,
                   order_cell: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Spheres placed at random in the cube ``[0, side]**3`` with almost no overlap.

    Vectorised random placement with the larger sphere of a pair winning:
    every sphere draws a centre (at least its radius from every face); the
    overlapping pairs are found with the 1-Particle:N-Cells grid (exact); of
    each pair overlapping by more than ``overlap_tolerance`` of the smaller
    radius, the smaller sphere (the later one, ties by index after sorting by
    radius, largest first) draws a new centre.  Rounds repeat until no pair
    overlaps by more than the tolerance.  A sphere only ever moves because of
    a larger one, so the largest settle first and the small ones fill the
    room left (as random sequential addition, largest first, would).  When
    few spheres are left to place, each draws several candidate centres per
    round (see :func:`_draw`).  The result depends only on the radii, the
    side and ``seed``.

    Parameters
    ----------
    radii : ndarray, shape (N,)
        Radii (m).
    side : float
        Side of the cube (m); must exceed every diameter.
    seed : int
        Seed of the random generator.
    overlap_tolerance : float
        Largest overlap depth allowed, as a fraction of the smaller radius of
        the pair (a start with a few light contacts, like a poured bed).
    order_cell : float, optional
        The spheres are returned sorted by the cell of this size (m) holding
        their centre, z slowest, as a settled bed held in memory would be.
        Default: the largest diameter.

    Returns
    -------
    positions : ndarray of float64, shape (N, 3)
        Centres (m).
    radii : ndarray of float64, shape (N,)
        The radii in the same (cell) order.

    Raises
    ------
    ValueError
        If the spheres do not fit: a diameter exceeds the side, or placement
        has not finished after :data:`MAX_PLACEMENT_ROUNDS` rounds (solid
        fraction too high for random placement).
    """
    radii = np.sort(np.asarray(radii, dtype=np.float64))[::-1].copy()
    n = len(radii)
    if 2.0 * radii[0] >= side:
        raise ValueError(f"a sphere of radius {radii[0]:g} m does not fit in a box of side "
                         f"{side:g} m")
    rng = np.random.default_rng(seed)
    positions = np.empty((n, 3))
    pending = np.arange(n)
    for _ in range(MAX_PLACEMENT_ROUNDS):
        _draw(positions, radii, pending, side, overlap_tolerance, rng)
        contacts = find_contacts(positions, radii, grid="overlap")
        i, j = contacts.pairs[:, 0], contacts.pairs[:, 1]
        clash = _clashes(radii, i, j, contacts.distances, overlap_tolerance)
        # pairs have i < j and radii are sorted largest first: j is the smaller one
        pending = np.unique(j[clash])
        if pending.size == 0:
            break
    else:
        raise ValueError(f"random placement of {n} spheres in a box of side {side:g} m did not "
                         f"finish in {MAX_PLACEMENT_ROUNDS} rounds; lower the solid fraction")
    return cell_order(positions, radii, side, order_cell)


@dataclass(frozen=True)
class Placement:
    """How a scene's start is made, and what the report says about it.

    Attributes
    ----------
    name : str
        Short name.
    place : callable
        ``place(radii, side, seed) -> (positions (N, 3), radii (N,))``: the
        start of a case from its radii (m, as drawn), the side of its cubic box
        (m) and a seed; the radii come back in the order of the positions.
    note : str
        How the bed was made, one or two sentences for ``report.md``.
    """

    name: str
    place: Callable[[np.ndarray, float, int], tuple[np.ndarray, np.ndarray]]
    note: str


def cell_order(positions: np.ndarray, radii: np.ndarray, side: float,
               cell: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The spheres sorted by the cell of size ``cell`` (m) holding their centre, z slowest.

    As a settled bed held in memory would be; default cell: the largest diameter.
    """
    cell = 2.0 * float(radii.max()) if cell is None else float(cell)
    index = np.minimum((positions / cell).astype(np.int64), int(side / cell))
    order = np.lexsort((index[:, 0], index[:, 1], index[:, 2]))
    return positions[order], radii[order]


def poured_bed(radii: np.ndarray, side: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The settle scene's bed: the radii poured into the cube of side ``side`` (m).

    :func:`grainsim.packing.poured_packing`: every sphere rests on its
    supports (three spheres or walls, two at a circle's lowest point, or the
    floor), touching them by half of
    :data:`~grainsim.study.cases.SETTLE_OVERLAP_TOLERANCE` of the smaller
    radius; the bed fills the lower part of the cube.  Listed in cell order
    (:func:`cell_order`).

    Raises
    ------
    ValueError
        If the bed would rise above the cube (its solid fraction too high).
    """
    radii = np.asarray(radii, dtype=np.float64)
    positions = poured_packing(radii, ((0.0, 0.0, 0.0), (side, side, side)), seed=seed,
                               max_overlap=SETTLE_OVERLAP_TOLERANCE)
    return cell_order(positions, radii, side)


def _overlapping_start(radii: np.ndarray, side: float,
                       seed: int) -> tuple[np.ndarray, np.ndarray]:
    return overlapping_packing(radii, side, seed), radii


#: The settle scene's bed: the radii poured into the box (:func:`poured_bed`).
SETTLE_PLACEMENT = Placement(
    "poured", poured_bed,
    f"spheres of the chosen distribution poured into the box one at a time, each "
    f"dropped at a random place and rolled to rest on three others or the walls (or on "
    f"the floor), as a bed poured under gravity settles (sequential deposition, "
    f"`grainsim.packing.poured_packing`; contacts at an overlap of "
    f"{SETTLE_OVERLAP_TOLERANCE / 2:.1%} of the smaller radius), then listed in cell order. "
    f"The bed fills the lower part of the box, and every sphere touches its neighbours "
    f"whatever the size distribution, as in a granular bed. (The earlier start, random "
    f"placement without overlap at the box's solid fraction, `settle_packing`, was a "
    f"dilute gas with almost no contacts.)")
#: The detection scene's start: centres uniform in the cube (:func:`overlapping_packing`).
DETECT_PLACEMENT = Placement(
    "overlapping", _overlapping_start,
    "centres uniform in the cube, spheres free to overlap "
    "(`grainsim.study.placement.overlapping_packing`).")


def placement(scene: str) -> Placement:
    """The :class:`Placement` that makes the start of ``scene`` (``"settle"`` or ``"detect"``).

    Examples
    --------
    >>> placement("settle").name
    'poured'
    """
    return {"settle": SETTLE_PLACEMENT, "detect": DETECT_PLACEMENT}[scene]
