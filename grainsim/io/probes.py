"""Quantities the writers need that :class:`grainsim.Simulation` does not expose (yet).

- :func:`contact_forces`: normal and tangential force of every touching pair;
- :func:`wall_forces_by_wall`: the force the particles exert on each wall;
- :func:`wall_contact_counts`: walls touched by each particle.

Each is evaluated at the current state with the engine's own kernels
(:func:`grainsim.physics.contact_models.pair_forces`,
:func:`grainsim.physics.walls.wall_forces_sparse`) in their setup mode
(``update=False``: the tangential springs are read, never advanced), so the
force law is exactly the engine's.  Velocities are the full-step velocities
held after a step, so damping terms differ from those the step itself used
(half-step velocities) by O(dt).

PRIVATE STATE READ (to be replaced by public ``Simulation`` methods; see the
issue-5 report): ``sim._pairs`` (``first``, ``second``, ``history``), ``sim._x``,
``sim._v``, ``sim._w``, ``sim._radii``, ``sim._mass``, ``sim._types``,
``sim._active``, ``sim._ids``, ``sim._props``, ``sim._model_code``,
``sim._wall_axis``, ``sim._wall_upper``, ``sim._wall_history``.  Nothing is written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.contact_models import PAIR_FORCE, PAIR_RATIO, empty_pair_result, pair_forces
from ..physics.walls import wall_forces_sparse
from ..simulation import Simulation

__all__ = ["ContactForces", "WallProbe", "contact_forces", "wall_probe", "wall_forces_by_wall",
           "wall_contact_counts", "coordination_number"]


@dataclass
class ContactForces:
    """Touching pairs and their forces.

    Attributes
    ----------
    pairs : (K, 2) int64
        Stable ids ``i < j``, sorted (as :meth:`Simulation.contacts`).
    normal, tangential : (K, 3) float64
        Normal and tangential parts of the force on ``i`` from ``j`` (N).
    """

    pairs: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray


def contact_forces(sim: Simulation) -> ContactForces:
    """Normal and tangential force of every touching particle pair at the current state."""
    sim.contacts()  # public call that makes sure the pair list exists
    pl = sim._pairs  # PRIVATE: the pair list (internal order) and its tangential springs
    m = len(pl)
    result = empty_pair_result(m)
    history_scratch = np.empty((m, 3))
    # Visited in stable-id order (any order gives the same rows), read in it too.
    order = pl.stable_order(sim._ids)
    pair_forces(sim._model_code, order, pl.first, pl.second, sim._x, sim._v, sim._w,
                sim._radii, sim._mass, sim._types, sim._active, sim._props, sim.dt, False,
                pl.history, history_scratch, result)
    touching = order[result[order, PAIR_RATIO] >= 0.0]
    first, second = pl.first[touching], pl.second[touching]
    f = result[touching, PAIR_FORCE:PAIR_FORCE + 3]
    d = sim._x[first] - sim._x[second]
    normal_dir = d / np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
    normal = np.einsum("ij,ij->i", f, normal_dir)[:, None] * normal_dir
    pairs = np.stack([sim._ids[first], pl.key_second[touching]], axis=1).astype(np.int64)
    return ContactForces(pairs, normal, f - normal)


def _per_wall(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """Force of each wall on each particle (W, N, 3) and touching flags (W, N), internal order."""
    sim.contacts()
    n, walls = sim.n, len(sim.box.walls)
    forces = np.zeros((walls, n, 3))
    touching = np.zeros((walls, n), np.bool_)
    torque = np.empty((n, 3))
    scratch = np.empty((n, 1, 3))
    touched = np.empty(n, np.bool_)
    for w in range(walls):
        history = np.ascontiguousarray(sim._wall_history[:, w:w + 1, :])  # PRIVATE
        # Only particles touching the wall are written by the kernel.
        force = np.zeros((n, 3))
        ratio = np.full(n, -1.0)
        wall_forces_sparse(sim._model_code, sim._x, sim._v, sim._w, sim._radii, sim._mass,
                           sim._types, sim._active, sim.box.lo, sim.box.hi,
                           np.ascontiguousarray(sim._wall_axis[w:w + 1]),
                           np.ascontiguousarray(sim._wall_upper[w:w + 1]), sim._props, sim.dt,
                           False, np.any(history != 0.0, axis=(1, 2)), history, touched,
                           scratch, force, torque, ratio)
        forces[w] = force
        touching[w] = ratio >= 0.0
    return forces, touching


@dataclass
class WallProbe:
    """Wall quantities at one state.

    Attributes
    ----------
    forces : dict of str -> (3,) float64
        Force (N) the particles exert on each wall, by face name.
    contact_counts : (N,) int64
        Number of walls each particle touches, input order.
    """

    forces: dict[str, np.ndarray]
    contact_counts: np.ndarray


def wall_probe(sim: Simulation) -> WallProbe:
    """Per-wall forces and per-particle wall contact counts at the current state.

    A wall's force is the negated sum, over active particles in stable-id
    order, of that wall's force on them (gravity excluded: a resting bed of
    weight ``W`` pushes the floor ``z-`` with ``(0, 0, -W)``).
    """
    forces, touching = _per_wall(sim)
    order = sim._internal_index()  # PRIVATE
    by_wall = {name: -forces[w][order].sum(axis=0) for w, name in enumerate(sim.box.walls)}
    counts = np.empty(sim.n, np.int64)
    counts[sim._ids] = touching.sum(axis=0)
    return WallProbe(by_wall, counts)


def wall_forces_by_wall(sim: Simulation) -> dict[str, np.ndarray]:
    """Force (N) the particles exert on each wall, by face name (see :func:`wall_probe`)."""
    return wall_probe(sim).forces


def wall_contact_counts(sim: Simulation) -> np.ndarray:
    """Number of walls each particle touches, shape (N,), input order."""
    return wall_probe(sim).contact_counts


def coordination_number(pairs: np.ndarray, n_active: int) -> float:
    """Mean particle–particle contacts per active particle, ``2 K / N_active``."""
    return 2.0 * len(pairs) / n_active if n_active else 0.0
