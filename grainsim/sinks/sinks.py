"""Where particles leave: the open faces of the box and the outlets, with their records.

:class:`Sinks` owns the removal records (``removed_step``, ``removed_by``: per
particle, in the engine's registry) and the totals per outlet.  A particle
that crosses an open face is removed by the drift (code ``-2``); one whose
centre enters an outlet's region after the drift is removed by that outlet
(code ``k``).  Removed particles stay in the arrays, inactive: their final
state is :meth:`Sinks.removed`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..base.naming import unique_name
from .outlets import Outlet, Removed, mark_inside

__all__ = ["Sinks", "OPEN_FACE"]

#: ``removed_by`` of a particle that left through an open face (-1: present).
OPEN_FACE = -2


class Sinks:
    """The outlets and open faces of one simulation.

    Parameters
    ----------
    particles : Particles
        Where ``removed_step`` and ``removed_by`` are registered (records, -1
        while present).
    """

    state_keys = {"outlet_counts": ("i", ("K",)), "outlet_masses": ("f", ("K",))}

    def __init__(self, particles: Any) -> None:
        particles.register("removed_step", (), np.int64, fill=-1, role="record")
        particles.register("removed_by", (), np.int64, fill=-1, role="record")
        self.outlets: list[Outlet] = []
        self.names: list[str] = []
        self.counts = np.zeros(0, np.int64)
        self.masses = np.zeros(0, np.float64)

    def add(self, outlet: Outlet) -> Outlet:
        """Attach an outlet (named ``outlet<k>`` when it has none)."""
        if not isinstance(outlet, Outlet):
            raise ValueError(f"not a grainsim.Outlet: {outlet!r}")
        name = unique_name("outlet", outlet.name, self.names)
        self.outlets.append(outlet)
        self.names.append(name)
        self.counts = np.append(self.counts, 0).astype(np.int64)
        self.masses = np.append(self.masses, 0.0)
        return outlet

    def removals(self, before: np.ndarray, positions: np.ndarray, active: np.ndarray,
                 left: int, frozen: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray] | None:
        """Rows removed by this step's drift (open faces) and outlets (deactivated here).

        ``before`` is the activity before the step, ``active`` after the drift
        (outlets clear it).  Frozen particles (``frozen``) stay put, in an
        outlet too: outlets take moving particles only.  Returns ``(rows,
        codes)`` in this step's internal order before any reorder, or None when
        nobody left.
        """
        rows, codes = [], []
        if left:
            gone = np.flatnonzero(before & ~active)
            rows.append(gone)
            codes.append(np.full(len(gone), OPEN_FACE, np.int64))
        if self.outlets:
            inside = np.empty(positions.shape[0], np.bool_)
            movable = active & ~frozen if frozen is not None else active
            for k, outlet in enumerate(self.outlets):
                if mark_inside(positions, movable, outlet.lo, outlet.hi, inside):
                    hit = np.flatnonzero(inside)
                    active[hit] = False
                    movable[hit] = False
                    rows.append(hit)
                    codes.append(np.full(len(hit), k, np.int64))
        if not rows:
            return None
        return np.concatenate(rows), np.concatenate(codes)

    def recorded(self, particles: Any, rows: np.ndarray, codes: np.ndarray, step: int
                 ) -> tuple[dict[str, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """New records and outlet totals after removing ``rows`` (``codes``) at ``step``.

        Nothing is changed: returns ``({"removed_step": ..., "removed_by": ...},
        (counts, masses))`` for the step's commit.  Masses are summed in
        stable-id order (independent of the layout).
        """
        removed_step = particles["removed_step"].copy()
        removed_by = particles["removed_by"].copy()
        removed_step[rows] = step
        removed_by[rows] = codes
        counts, masses = self.counts.copy(), self.masses.copy()
        ids, mass = particles["ids"], particles["mass"]
        for k in range(len(self.outlets)):
            taken = rows[codes == k]
            if taken.size:
                counts[k] += taken.size
                masses[k] += float(np.sum(mass[taken[np.argsort(ids[taken])]]))
        return {"removed_step": removed_step, "removed_by": removed_by}, (counts, masses)

    def totals(self) -> dict[str, dict[str, float]]:
        """``{name: {"count": int, "mass": float (kg)}}``, in the order attached."""
        return {name: {"count": int(self.counts[k]), "mass": float(self.masses[k])}
                for k, name in enumerate(self.names)}

    def removed(self, particles: Any, box: Any, dt: float) -> Removed:
        """Every particle that has left, with its final state (sorted by stable id)."""
        p = particles
        order = p.internal_index()
        by = p["removed_by"][order]
        ids = np.flatnonzero(by != -1)
        rows = order[ids]
        steps = p["removed_step"][rows]
        x = p["x"]
        where = []
        for k, xi in zip(by[ids], x[rows]):
            if k >= 0:
                where.append(self.names[k])
            else:  # the open face it crossed
                below, above = xi < box.lo, xi > box.hi
                axis = int(np.flatnonzero(below | above)[0])
                where.append("xyz"[axis] + ("-" if below[axis] else "+"))
        return Removed(ids.astype(np.int64), steps, steps * dt, x[rows].copy(),
                       p["v"][rows].copy(), p["w"][rows].copy(), p["radii"][rows].copy(),
                       p["mass"][rows].copy(), tuple(where))

    # ---- state ----------------------------------------------------------------------
    def state_arrays(self, particles: Any) -> dict[str, np.ndarray]:
        return {"removed_step": particles.stable("removed_step"),
                "removed_by": particles.stable("removed_by"),
                "outlet_counts": self.counts.copy(), "outlet_masses": self.masses.copy()}

    def validate_state(self, arrays: dict[str, np.ndarray], step_count: int) -> None:
        """Records consistent with each other, the outlets and ``active`` (ValueError)."""
        removed_by, removed_step = arrays["removed_by"], arrays["removed_step"]
        k = len(self.outlets)
        if np.any((removed_by < -2) | (removed_by >= k)):
            raise ValueError(f"state['removed_by'] must hold -1 (present), -2 (an open face) "
                             f"or an outlet index < {k}")
        if np.any((removed_by == -1) != (removed_step == -1)) or \
                np.any(removed_step > step_count) or np.any(removed_step < -1):
            raise ValueError("state['removed_step'] must be -1 exactly where removed_by is -1, "
                             "else a step <= step_count")
        if np.any(arrays["active"] != (removed_by == -1)):
            raise ValueError("state['active'] disagrees with state['removed_by'] (a particle "
                             "is present exactly when it was not removed)")

    def load_state(self, arrays: dict[str, np.ndarray], particles: Any) -> None:
        order = particles["ids"]
        particles.load({"removed_step": arrays["removed_step"][order],
                        "removed_by": arrays["removed_by"][order]})
        self.counts = arrays["outlet_counts"].copy()
        self.masses = arrays["outlet_masses"].copy()
