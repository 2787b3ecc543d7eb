"""Automatic grid choice (``grid="auto"``): a cost model picks the grid and its settings.

Users should not have to know which grid suits their radius distribution.
:class:`AutoGrid` estimates, for every exact grid, the work a search would do
from N, the radius distribution and the density (particles are assumed spread
uniformly through the bounding box of their centres), turns it into an
expected time with per-operation costs measured on this code, and builds the
cheapest grid.

The cost model
--------------
With ``s = 2 r + margin`` the contact size, ``V`` the extent of the centres and
``C(c) = prod_axis (floor(extent / c) + 1)`` the cells a grid of cell ``c`` spans:

``center`` (1-Particle:1-Cell, cell ``c = max s`` or the given size)
    entries ``N``; cells ``C(c)``; pair tests ``13.5 N (N / C)`` (half of the 27
    cells around each particle); ``5 N`` row lookups (binary searches when the
    grid is sparse).  Cost ``N particle_ns + 5 N row_ns + tests candidate_ns +
    C cell_ns`` (or ``N sparse_sort_ns`` instead of the cells when sparse).
    This is :func:`~grainsim.contact.hierarchical_plan.plan_levels` with one level.
``hierarchical``
    the level recipe of :mod:`~grainsim.contact.hierarchical_plan`: entries ``N``;
    own-level tests ``sum_l 13.5 N_l (N_l / C_l)``; cross-level tests
    ``sum_{l<k} (N_k / C_k) sum_{i in l} (1 + (s_i + S_k) / c_k)^3``; row
    lookups and cells likewise; the cost of the best number of levels.
``overlap`` (1-Particle:N-Cells, cell from the model below or the given size)
    :func:`~grainsim.contact.overlap.estimate_overlap_cost` gives entries
    ``E = N mean((2 a / c + 1)^3)`` (``a = r + margin / 2``), cells ``C`` and
    pairs met in shared cells ``E^2 / (2 C)``; cost ``N overlap_particle_ns +
    E entry_ns + encounters encounter_ns + min(C, 4 E) cell_ns``, minimised over
    64 cell sizes like :func:`~grainsim.contact.overlap.default_cell_size`.

The grid with the lowest expected cost is built; the center grid is preferred
to a hierarchical grid that expects to be within :data:`PREFER_SIMPLER` of it
(one level of the hierarchical grid *is* a center grid).  ``stats`` of the
result says what was chosen (``chosen``, ``chosen_settings``) and holds every
estimate (``estimates``: ``entries``, ``cells``, ``candidates``, ``cost_ns``
per grid).

The choice never affects the result: every grid returns exactly the same
pairs, bit for bit.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .center import CenterGrid
from .grid import Grid
from .hierarchical import HierarchicalGrid, box_and_radius_range
from .hierarchical_plan import COST_WEIGHTS, LevelPlan, plan_levels
from .overlap import OverlapGrid, best_cell_size, overlap_model, radius_classes
from .overlap import cost_weights as overlap_cost_weights
from .pairs import Contacts
from .validation import validate_cell_size, validate_margin, validate_particles

#: Extra cost weights (nanoseconds) of the 1-Particle:N-Cells grid, measured on
#: a 2-core x86-64 machine: per particle, per stored entry, per pair met in a
#: shared cell.  Its cells cost ``COST_WEIGHTS["cell_ns"]`` each.
OVERLAP_WEIGHTS = {"overlap_particle_ns": 0.0, "entry_ns": 150.0, "encounter_ns": 3.4}

#: The center grid is chosen over a hierarchical grid expected to be faster by
#: less than this fraction.
PREFER_SIMPLER = 0.05

#: Grids spanning more cells than this are not considered (keys must fit int64).
MAX_BUILDABLE_CELLS = 2.0**61



def _center_estimate(radii: np.ndarray, margin: float, extent: np.ndarray,
                     cell_size: float) -> dict[str, Any]:
    plan = plan_levels(radii, margin, extent, min_cell_size=cell_size, max_levels=1)
    e = plan.estimates
    return {"cell_size": float(cell_size), "entries": e["entries"], "cells": e["cells"],
            "candidates": e["candidates"], "row_lookups": e["row_lookups"],
            "cost_ns": e["cost_ns"]}


def _overlap_estimate(radii: np.ndarray, margin: float, extent: np.ndarray,
                      cell_size: float | None) -> dict[str, Any]:
    half_widths = radii + 0.5 * margin
    box = extent + 2.0 * float(half_widths.max())
    w = dict(COST_WEIGHTS)
    w.update(OVERLAP_WEIGHTS)
    weights = overlap_cost_weights({"particle_ns": w["overlap_particle_ns"],
                                    "entry_ns": w["entry_ns"],
                                    "encounter_ns": w["encounter_ns"], "cell_ns": w["cell_ns"]})
    values, counts = radius_classes(half_widths)
    # The size is the 1-Particle:N-Cells grid's own default, so that choosing
    # "overlap" here means exactly what grid="overlap" builds.
    size = (float(cell_size) if cell_size is not None
            else best_cell_size(values, counts, box, overlap_cost_weights()))
    cost, entries, cells, encounters = overlap_model(values, counts, box, size, weights)
    return {"cell_size": size, "entries": entries, "cells": cells,
            "candidates": encounters, "cost_ns": cost}


def estimate_grid_costs(positions: np.ndarray, radii: np.ndarray, margin: float = 0.0,
                        cell_size: float | None = None) -> tuple[dict[str, dict[str, Any]],
                                                                 LevelPlan]:
    """Expected entries, cells, pair tests and time of every grid (see the module notes).

    Parameters
    ----------
    positions : ndarray, shape (N, 3), N >= 1
        Validated centres (length units).
    radii : ndarray, shape (N,)
        Validated radii (length units).
    margin : float
        Extra contact distance (length units).
    cell_size : float, optional
        A cell size the chosen grid must use (smallest cell for the
        hierarchical grid); grids that cannot use it are left out.

    Returns
    -------
    estimates : dict
        ``{grid: {"cell_size", "entries", "cells", "candidates", "cost_ns", ...}}``.
    plan : LevelPlan
        The hierarchical recipe's levels, reusable by :class:`HierarchicalGrid`.
    """
    box, _, rmax = box_and_radius_range(positions, radii)
    extent = box[1] - box[0]
    largest = 2.0 * float(rmax) + margin
    estimates: dict[str, dict[str, Any]] = {}
    if cell_size is None or cell_size >= largest:
        estimates["center"] = _center_estimate(radii, margin, extent,
                                               largest if cell_size is None else cell_size)
    plan = plan_levels(radii, margin, extent, min_cell_size=cell_size)
    e = plan.estimates
    estimates["hierarchical"] = {"cell_size": e["cell_sizes"][0], "levels": e["levels"],
                                 "level_cell_sizes": list(e["cell_sizes"]),
                                 "level_particles": list(e["particles"]),
                                 "entries": e["entries"], "cells": e["cells"],
                                 "candidates": e["candidates"], "row_lookups": e["row_lookups"],
                                 "cost_ns": e["cost_ns"]}
    estimates["overlap"] = _overlap_estimate(radii, margin, extent, cell_size)
    # A grid whose cells would overflow int64 keys cannot be built (it would
    # raise); the hierarchical recipe never chooses such cells.
    for name in ("center", "overlap"):
        if name in estimates and estimates[name]["cells"] > MAX_BUILDABLE_CELLS:
            if cell_size is None or len(estimates) > 1:
                del estimates[name]
    return estimates, plan


def choose_grid(estimates: dict[str, dict[str, Any]]) -> str:
    """Name of the grid with the lowest expected cost (center preferred on near-ties)."""
    best = min(estimates, key=lambda name: (estimates[name]["cost_ns"], name))
    if (best == "hierarchical" and "center" in estimates
            and estimates["center"]["cost_ns"]
            <= (1.0 + PREFER_SIMPLER) * estimates["hierarchical"]["cost_ns"]):
        return "center"
    return best


class AutoGrid(Grid):
    """The grid a cost model expects to be fastest for these particles.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle centres (length units).
    radii : array_like, shape (N,)
        Particle radii (length units).
    cell_size : float, optional
        Cell size the chosen grid must use; only grids that accept it compete
        (the center grid needs ``cell_size >= 2 max(r) + margin``; for the
        hierarchical grid it is the smallest cell of any level).
    margin : float, optional
        Extra contact distance (Verlet skin).  Default 0.

    Attributes
    ----------
    chosen : str
        Name of the grid built.
    grid : CenterGrid or HierarchicalGrid or OverlapGrid
        The grid itself.
    estimates : dict
        The model's estimates for every grid (see :func:`estimate_grid_costs`).
    """

    name = "auto"

    def __init__(self, positions: Any, radii: Any, cell_size: float | None = None,
                 margin: float = 0.0) -> None:
        positions, radii = validate_particles(positions, radii)
        margin = validate_margin(margin)
        cell_size = validate_cell_size(cell_size)
        t0 = time.perf_counter()
        n = positions.shape[0]
        self.n = n
        self.margin = margin
        if n == 0:
            self.estimates: dict[str, dict[str, Any]] = {}
            self.chosen = "center"
            self.grid: Any = CenterGrid(positions, radii, cell_size, margin)
        else:
            self.estimates, plan = estimate_grid_costs(positions, radii, margin, cell_size)
            self.chosen = choose_grid(self.estimates)
            if self.chosen == "center":
                self.grid = CenterGrid(positions, radii, cell_size, margin)
            elif self.chosen == "hierarchical":
                self.grid = HierarchicalGrid(positions, radii, cell_size, margin, plan=plan)
            else:
                self.grid = OverlapGrid(positions, radii,
                                        self.estimates["overlap"]["cell_size"], margin)
        self.choice_seconds = time.perf_counter() - t0
        self.build_seconds = self.choice_seconds

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the chosen grid."""
        return int(self.grid.memory_bytes)

    @property
    def entries(self) -> int:
        """Particle entries stored by the chosen grid."""
        return int(self.grid.entries)

    def contacts(self) -> Contacts:
        """All pairs closer than ``r_i + r_j + margin``, sorted (see :class:`Contacts`).

        ``stats`` are the chosen grid's, with ``grid = "auto"``, ``chosen`` (its
        name), ``chosen_settings`` (its cell size or levels) and ``estimates``.
        """
        result = self.grid.contacts()
        stats = result.stats
        own = dict(stats)
        stats.clear()
        stats["grid"] = self.name
        stats["chosen"] = self.chosen
        settings: dict[str, Any] = {"cell_size": own.get("cell_size")}
        if self.chosen == "hierarchical":
            settings["levels"] = own.get("levels")
            settings["level_cell_sizes"] = own.get("level_cell_sizes")
        stats["chosen_settings"] = settings
        for key, value in own.items():
            if key not in ("grid", "estimates"):
                stats[key] = value
        stats["build_seconds"] = self.build_seconds
        stats["choice_seconds"] = self.choice_seconds
        stats["estimates"] = self.estimates
        return result
