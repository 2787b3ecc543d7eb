"""The study's one point of contact with the DEM engine (:mod:`grainsim.simulation`).

Everything the comparison needs from a simulation goes through
:func:`run_settle`, so a change in the engine's API is a change here only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..scenes import SETTLE_MATERIAL, SETTLE_WALLS
from ..simulation import PHASES, Simulation
from .results import COLUMNS

#: The engine's timers (:data:`grainsim.simulation.PHASES`) that the study reports, in
#: the order of their ``<phase>_s`` columns of ``results.csv``: every timer with a
#: column.  The settle scene has no writers and no insertion, so those timers have none.
ENGINE_PHASES: tuple[str, ...] = tuple(column[:-2] for column in COLUMNS
                                       if column.endswith("_s") and column[:-2] in PHASES)


@dataclass
class EngineRun:
    """What one DEM run reports.

    Attributes
    ----------
    seconds : float
        Wall time of the stepping (s).
    phases : dict of str to float
        Seconds per phase, keyed by the names of :data:`ENGINE_PHASES`.
    rebuilds : int
        Pair-list rebuilds during the stepping (the initial build excluded).
    pairs : ndarray, shape (K, 2)
        Touching pairs at the end, ``i < j``, sorted (input order ids).
    positions : ndarray, shape (N, 3)
        Final centres (m), input order.
    """

    seconds: float
    phases: dict[str, float]
    rebuilds: int
    pairs: np.ndarray
    positions: np.ndarray


def settle_simulation(positions: np.ndarray, radii: np.ndarray, box_side: float, grid: str,
                      cell_size: float | None, skin: float,
                      device: str = "cpu") -> Simulation:
    """The settle scene's box, walls (open top), material and gravity around these spheres.

    ``device="cuda"``: the steps run on the GPU (the same bits).
    """
    box = (np.zeros(3), np.full(3, float(box_side)))
    return Simulation.from_arrays(positions, radii, box=box, walls=SETTLE_WALLS,
                                  material=SETTLE_MATERIAL, model="hertz", grid=grid,
                                  cell_size=cell_size, skin=skin, device=device)


def run_settle(positions: np.ndarray, radii: np.ndarray, box_side: float, grid: str,
               cell_size: float | None, skin: float, steps: int,
               device: str = "cpu") -> EngineRun:
    """Build a settle simulation, take its first pair list, then time ``steps`` steps.

    On the GPU the clock stops once the steps' kernels are done: the final
    state is read (downloaded) after it.
    """
    sim = settle_simulation(positions, radii, box_side, grid, cell_size, skin, device)
    sim.run(0)  # initial pair list and forces, outside the timed steps
    before = dict(sim.timings)
    rebuilds_before = sim.rebuilds
    t0 = time.perf_counter()
    sim.run(steps)
    if device == "cuda":
        from numba import cuda

        cuda.synchronize()
    seconds = time.perf_counter() - t0
    phases = {name: sim.timings.get(name, 0.0) - before.get(name, 0.0)
              for name in ENGINE_PHASES}
    pairs, _ = sim.contacts()
    return EngineRun(seconds, phases, sim.rebuilds - rebuilds_before, pairs, sim.positions)

