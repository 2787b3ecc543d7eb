"""Where particles come from during a run: the insertions, with their counters.

:class:`Sources` owns the attached :class:`~grainsim.sources.insertion.Insertion`
objects (each keeps its own counters: inserted, mass, missed, batches) and
their part of the state dict.  The engine runs the batches due after each
step (:meth:`grainsim.engine.engine.Engine.run_sources`).
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from ..base.naming import unique_name
from .insertion import Insertion

__all__ = ["Sources"]


class Sources:
    """The insertions of one simulation."""

    state_keys = {"insertion_inserted": ("i", ("J",)), "insertion_masses": ("f", ("J",)),
                  "insertion_missed": ("i", ("J",)), "insertion_batches": ("i", ("J",))}

    def __init__(self) -> None:
        self.insertions: list[Insertion] = []
        self.names: list[str] = []

    def attach(self, insertion: Insertion, owner: Any, densities: np.ndarray,
               box: Any) -> Insertion:
        """Attach ``insertion`` to ``owner`` (one simulation per insertion) in ``box``.

        Raises
        ------
        ValueError
            When it is not an Insertion, its type is not a material index, its
            name is taken, its region lies outside the box, or it is attached
            to another simulation.
        """
        if not isinstance(insertion, Insertion):
            raise ValueError(f"not a grainsim.Insertion: {insertion!r}")
        if insertion.type >= len(densities):
            raise ValueError(f"insertion type {insertion.type} is not a material index in "
                             f"[0, {len(densities)})")
        previous = getattr(insertion, "_owner", None)
        if previous is not None and previous() is not None and previous() is not owner:
            raise ValueError(f"{insertion!r} is attached to another simulation; make one "
                             f"Insertion per simulation")
        name = unique_name("insertion", insertion.name, self.names)
        # Batches place centres in the region clipped to the box: none outside it.
        if np.any(np.minimum(insertion.hi, box.hi) <= np.maximum(insertion.lo, box.lo)):
            raise ValueError(f"insertion {name!r}: its region lo={insertion.lo.tolist()} "
                             f"hi={insertion.hi.tolist()} lies outside the box "
                             f"lo={box.lo.tolist()} hi={box.hi.tolist()}")
        insertion._owner = weakref.ref(owner)
        insertion.density = float(densities[insertion.type])
        self.insertions.append(insertion)
        self.names.append(name)
        return insertion

    def totals(self) -> dict[str, dict[str, float]]:
        """``{name: {"count": int, "mass": float (kg), "missed": int}}``."""
        return {name: {"count": i.inserted, "mass": i.inserted_mass, "missed": i.missed}
                for name, i in zip(self.names, self.insertions)}

    # ---- state ----------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        ins = self.insertions
        return {"insertion_inserted": np.array([i.inserted for i in ins], np.int64),
                "insertion_masses": np.array([i.inserted_mass for i in ins], np.float64),
                "insertion_missed": np.array([i.missed for i in ins], np.int64),
                "insertion_batches": np.array([i.batches for i in ins], np.int64)}

    def validate_state(self, arrays: dict[str, np.ndarray]) -> None:
        for key in ("insertion_inserted", "insertion_missed", "insertion_batches"):
            if np.any(arrays[key] < 0):
                raise ValueError(f"state[{key!r}] must hold counts >= 0")
        if np.any(arrays["insertion_masses"] < 0):
            raise ValueError("state['insertion_masses'] must hold masses >= 0")

    def load_state(self, arrays: dict[str, np.ndarray]) -> None:
        for k, insertion in enumerate(self.insertions):
            insertion.inserted = int(arrays["insertion_inserted"][k])
            insertion.inserted_mass = float(arrays["insertion_masses"][k])
            insertion.missed = int(arrays["insertion_missed"][k])
            insertion.batches = int(arrays["insertion_batches"][k])
