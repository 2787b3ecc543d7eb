"""``Simulation``: contact detection and DEM physics composed, with timers and callbacks.

Quick start::

    mat = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                            restitution=0.5, friction=0.5)
    sim = grainsim.Simulation.from_arrays(positions, radii, box=(lo, hi), material=mat)
    sim.run(1000)
    sim.positions, sim.velocities, sim.angular_velocities   # (N, 3), input order
    sim.time, sim.step_count, sim.timings

How a step runs (see :mod:`grainsim.physics.integrator`): half kick and drift;
the pair list is rebuilt with a Verlet skin when some particle has moved more
than half the skin since the last build (every step when ``skin == 0``);
particle–wall forces (sparse: only particles touching a wall store anything),
then every candidate pair evaluated once, in parallel, in its canonical
orientation (:func:`grainsim.physics.contact_models.pair_forces`, forces and
torques stored per pair), then one parallel pass per particle that adds its
pairs' stored terms in stable-id order of the partner, the walls and gravity,
and applies the second half kick (:func:`grainsim.physics.integrator.gather_kick`).
Timers: ``integration`` is the first half kick and drift, ``walls`` the wall
pass, ``forces`` the pair pass plus the sum and second kick.  Every few rebuilds
the particles are reordered internally by grid cell for memory locality (the
pair list follows that order); results do not depend on that order, on the
grid, on the skin or on the thread count, bit for bit.

Every step writes into spare buffers (swapped, never copied) and swaps them in
only when the step is sound, so when a step fails (non-finite values, or an overlap beyond
``max_overlap``) the state before that step is what the simulation still holds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numba
import numpy as np
from numba import njit, prange

from .contact import GRIDS, find_contacts
from .physics.contact_models import MODELS, pair_elastic_energy, pair_forces
from .physics.history import PairList, build_pair_list, carry_history
from .physics.integrator import gather_kick, kick_drift
from .physics.materials import Material, pair_tables
from .physics.timestep import default_time_step
from .physics.walls import FACES, Box, wall_elastic_energy, wall_forces_sparse

__all__ = ["Simulation", "SimulationError", "PHASES", "DEFAULT_SKIN_FRACTION",
           "DEFAULT_MAX_OVERLAP", "DEFAULT_REORDER_EVERY"]

#: Timer names, in the order a step runs them.
PHASES = ("integration", "reorder", "grid_build", "pair_search", "history", "forces", "walls",
          "callbacks")
#: Default Verlet skin, as a fraction of the largest radius.
DEFAULT_SKIN_FRACTION = 0.4
#: Default limit on overlap / (smaller) radius; beyond it a step is an error.
DEFAULT_MAX_OVERLAP = 0.25
#: Reorder particles by grid cell every this many pair-list rebuilds (0: never).
DEFAULT_REORDER_EVERY = 20
#: Below this many particles a run uses one thread: waking workers costs more
#: than it saves (and much more on a loaded machine).  Results are identical.
SERIAL_BELOW = 4096
#: Slack on the half-skin test, far above rounding, far below any skin in use.
_SKIN_SLACK = 1.0 - 1e-6


class SimulationError(RuntimeError):
    """A step produced a non-finite state or an overlap beyond ``max_overlap``.

    Attributes
    ----------
    step : int
        The step that failed (``step_count + 1`` at the time); the simulation
        still holds the state before it.
    particle : int
        Stable id (input index) of the first bad particle.
    """

    def __init__(self, message: str, step: int, particle: int) -> None:
        super().__init__(message)
        self.step = step
        self.particle = particle


@dataclass
class _Callback:
    function: Callable[["Simulation"], Any]
    every: int


def _as_vectors(name: str, value: Any, n: int) -> np.ndarray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape ({n}, 3)") from None
    if array.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {array.shape}")
    bad = np.flatnonzero(~np.isfinite(array).all(axis=1))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] is not finite: {array[bad[0]].tolist()}")
    return np.ascontiguousarray(array)


@njit(cache=True, parallel=True)
def _cell_keys(positions, active, origin, cell, nx, ny, nz, keys):
    """Cell key of each centre (z-major), inactive particles last."""
    big = nx * ny * nz
    for i in prange(positions.shape[0]):
        if not active[i]:
            keys[i] = big
            continue
        ix = min(max(int(np.floor((positions[i, 0] - origin[0]) / cell)), 0), nx - 1)
        iy = min(max(int(np.floor((positions[i, 1] - origin[1]) / cell)), 0), ny - 1)
        iz = min(max(int(np.floor((positions[i, 2] - origin[2]) / cell)), 0), nz - 1)
        keys[i] = (iz * ny + iy) * nx + ix


class Simulation:
    """A DEM simulation of spheres in a box.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Sphere centres (m), inside the box (``lo <= x <= hi``).
    radii : array_like, shape (N,)
        Sphere radii (m), positive.
    velocities, angular_velocities : array_like, shape (N, 3), optional
        Initial velocities (m/s) and angular velocities (rad/s).  Default 0.
    box : (lo, hi), optional
        Box corners (m).  Default: the tightest box holding every sphere.
    walls : sequence of str, optional
        Faces that are walls, from ``"x-", "x+", "y-", "y+", "z-", "z+"``;
        the others are open.  Default: all six.
    material : Material or sequence of Material
        One material for every particle, or one per type (with ``types``).
    types : array_like of int, shape (N,), optional
        Index into ``material`` of each particle.  Default: all 0.
    wall_material : Material, optional
        Material of the walls.  Default: each particle meets a wall of its own
        material.
    model : {"hertz", "linear"}
        Hertz–Mindlin with tangential history (LIGGGHTS 3.8), or linear
        spring–dashpot with tangential history (needs the materials'
        ``normal_stiffness`` and ``tangential_stiffness``).
    grid : {"center", "overlap", "hierarchical", "auto", "brute"}
        Contact finder (:func:`grainsim.find_contacts`); results are identical.
    cell_size : float, optional
        Grid cell size (m); default per grid.
    skin : float, optional
        Verlet skin (m), >= 0.  0 rebuilds the pair list every step.  Default:
        :data:`DEFAULT_SKIN_FRACTION` times the largest radius.
    dt : float, optional
        Time step (s).  Default: :func:`grainsim.physics.default_time_step`
        (15 % of the smallest Rayleigh time for Hertz, 10 % of the smallest
        ``sqrt(m / k)`` for linear).
    gravity : (3,) float
        Gravity (m/s^2).  Default ``(0, 0, -9.81)``.
    max_overlap : float, optional
        Largest allowed overlap as a fraction of the (smaller) radius, in (0, 1).
        Initial overlaps beyond it raise ``ValueError``; during a run, a step
        producing one raises :class:`SimulationError`.  Default 0.25.
    reorder_every : int, optional
        Reorder particles by grid cell every this many rebuilds (0: never).
    threads : int, optional
        Threads the kernels use during :meth:`run`.  Default: Numba's current
        setting (``numba.set_num_threads``), or 1 below :data:`SERIAL_BELOW`
        particles.  Results are bit-identical with any thread count.

    Raises
    ------
    ValueError
        On any bad input, naming it, before any work is done.
    """

    def __init__(self, positions: Any, radii: Any, *, velocities: Any = None,
                 angular_velocities: Any = None, box: Any = None,
                 walls: Sequence[str] = FACES, material: Material | Sequence[Material],
                 types: Any = None, wall_material: Material | None = None,
                 model: str = "hertz", grid: str = "center", cell_size: float | None = None,
                 skin: float | None = None, dt: float | None = None,
                 gravity: Sequence[float] = (0.0, 0.0, -9.81),
                 max_overlap: float = DEFAULT_MAX_OVERLAP,
                 reorder_every: int = DEFAULT_REORDER_EVERY, threads: int | None = None
                 ) -> None:
        # ---- validation: everything before any work --------------------------------
        if not isinstance(model, str) or model not in MODELS:
            raise ValueError(f"unknown model {model!r}; choose one of {sorted(MODELS)}")
        if not isinstance(grid, str) or grid not in GRIDS:
            raise ValueError(f"unknown grid {grid!r}; choose one of {sorted(GRIDS)}")
        try:
            x = np.array(positions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("positions must be a numeric array of shape (N, 3)") from None
        if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] == 0:
            raise ValueError(f"positions must have shape (N, 3) with N >= 1, got {x.shape}")
        n = x.shape[0]
        x = _as_vectors("positions", x, n)
        try:
            r = np.array(radii, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"radii must be a numeric array of shape ({n},)") from None
        if r.shape != (n,):
            raise ValueError(f"radii must have shape ({n},) to match positions, got {r.shape}")
        bad = np.flatnonzero(~(np.isfinite(r) & (r > 0)))
        if bad.size:
            raise ValueError(f"radii must be positive and finite; radii[{bad[0]}] = {r[bad[0]]!r}")
        v = np.zeros((n, 3)) if velocities is None else _as_vectors("velocities", velocities, n)
        w = (np.zeros((n, 3)) if angular_velocities is None
             else _as_vectors("angular_velocities", angular_velocities, n))

        materials = self._materials(material)
        if wall_material is not None and not isinstance(wall_material, Material):
            raise ValueError(f"wall_material must be a Material, got {type(wall_material).__name__}")
        if types is None:
            if len(materials) > 1:
                raise ValueError(f"{len(materials)} materials given but no types: pass types=, "
                                 f"the material index of each particle")
            type_of = np.zeros(n, np.int64)
        else:
            type_arr = np.asarray(types)
            if type_arr.shape != (n,):
                raise ValueError(f"types must have shape ({n},), got {type_arr.shape}")
            if type_arr.dtype.kind not in "iub":
                raise ValueError(f"types must be integers, got dtype {type_arr.dtype}")
            type_of = type_arr.astype(np.int64)
            bad = np.flatnonzero((type_of < 0) | (type_of >= len(materials)))
            if bad.size:
                raise ValueError(f"types[{bad[0]}] = {type_of[bad[0]]} is not a material index "
                                 f"in [0, {len(materials)})")
        if model == "linear":
            for k, mat in enumerate(materials + ([wall_material] if wall_material else [])):
                if mat.normal_stiffness is None or mat.tangential_stiffness is None:
                    raise ValueError(f"model='linear' needs normal_stiffness and "
                                     f"tangential_stiffness on every material; material {k} "
                                     f"lacks them")

        if box is None:
            box = ((x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0))
        self.box = Box.make(box, walls)
        outside = np.flatnonzero(((x < self.box.lo) | (x > self.box.hi)).any(axis=1))
        if outside.size:
            k = outside[0]
            raise ValueError(f"particle {k} at {x[k].tolist()} is outside the box "
                             f"lo={self.box.lo.tolist()} hi={self.box.hi.tolist()}")
        g = np.asarray(gravity, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be a finite 3-vector, got {gravity!r}")
        if skin is None:
            skin = DEFAULT_SKIN_FRACTION * float(r.max())
        skin = float(skin)
        if not (math.isfinite(skin) and skin >= 0.0):
            raise ValueError(f"skin must be finite and >= 0, got {skin!r}")
        max_overlap = float(max_overlap)
        if not (0.0 < max_overlap < 1.0):
            raise ValueError(f"max_overlap must lie in (0, 1), got {max_overlap!r}")
        if not (isinstance(reorder_every, (int, np.integer)) and reorder_every >= 0):
            raise ValueError(f"reorder_every must be an integer >= 0, got {reorder_every!r}")
        if threads is not None and not (isinstance(threads, (int, np.integer))
                                        and 1 <= threads <= numba.config.NUMBA_NUM_THREADS):
            raise ValueError(f"threads must be an integer in [1, "
                             f"{numba.config.NUMBA_NUM_THREADS}], got {threads!r}")
        self.threads = None if threads is None else int(threads)
        if cell_size is not None:
            cell_size = float(cell_size)
            if not (math.isfinite(cell_size) and cell_size > 0):
                raise ValueError(f"cell_size must be positive and finite, got {cell_size!r}")

        density = np.array([m.density for m in materials])[type_of]
        mass = 4.0 / 3.0 * math.pi * r ** 3 * density
        if dt is None:
            dt = default_time_step(model, r, mass, type_of, materials)
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")

        self.model = model
        self.grid = grid
        self.cell_size = cell_size
        self.skin = skin
        self.dt = dt
        self.gravity = g
        self.max_overlap = max_overlap
        self.reorder_every = int(reorder_every)
        self.materials = tuple(materials)
        self.wall_material = wall_material
        self.tables = pair_tables(materials, wall_material)
        self._props = self.tables.packed()
        self._model_code = MODELS[model]
        self._wall_axis = self.box.wall_axis
        self._wall_upper = self.box.wall_upper
        self._open = self.box.open_faces

        # ---- state, internal order (starts as input order) --------------------------
        self.n = n
        self._ids = np.arange(n, dtype=np.int64)
        self._radii = r
        self._mass = mass
        self._inv_mass = 1.0 / mass
        self._inv_inertia = 1.0 / (0.4 * mass * r * r)
        self._types = type_of
        nw = len(self.box.walls)
        self._x, self._v, self._w = x, v, w
        self._f = np.zeros((n, 3))
        self._t = np.zeros((n, 3))
        self._active = np.ones(n, np.bool_)
        # Wall springs, sparse per particle: _wall_flag[i] False means all zero
        # (and _wall_buf[i] unused); see grainsim.physics.walls.wall_forces_sparse.
        self._wall_buf = np.zeros((n, nw, 3))
        self._wall_flag = np.zeros(n, np.bool_)
        self._spare = [np.empty((n, 3)) for _ in range(5)] + [np.empty(n, np.bool_),
                                                               np.empty((n, nw, 3)),
                                                               np.empty(n, np.bool_)]
        # Half-step velocities (scratch, never committed): the last two entries of _spare.
        self._spare += [np.empty((n, 3)), np.empty((n, 3))]
        # Walls' total force, torque, overlap per particle (rows valid where flagged).
        self._wall_force = np.empty((n, 3))
        self._wall_torque = np.empty((n, 3))
        self._wall_ratio = np.empty(n)
        self._pairs: PairList | None = None
        self._history_buffers = [np.empty((0, 3)), np.empty((0, 3))]
        self._history_current = 0
        self._callbacks: list[_Callback] = []
        self._ready = False

        self.time = 0.0
        self.step_count = 0
        self.rebuilds = 0
        self.reorders = 0
        self.left = 0
        self.timings: dict[str, float] = {phase: 0.0 for phase in PHASES}
        self._check_initial_overlaps()

    # ---- construction helpers -------------------------------------------------------
    @classmethod
    def from_arrays(cls, positions: Any, radii: Any, velocities: Any = None,
                    angular_velocities: Any = None, **options: Any) -> "Simulation":
        """Build a simulation from arrays (see :class:`Simulation` for every option)."""
        return cls(positions, radii, velocities=velocities,
                   angular_velocities=angular_velocities, **options)

    @staticmethod
    def _materials(material: Any) -> list[Material]:
        if isinstance(material, Material):
            return [material]
        if material is None:
            raise ValueError("material is required: a Material or a sequence of them")
        try:
            materials = list(material)
        except TypeError:
            raise ValueError(f"material must be a Material or a sequence of them, "
                             f"got {type(material).__name__}") from None
        if not materials:
            raise ValueError("material is an empty sequence")
        for k, m in enumerate(materials):
            if not isinstance(m, Material):
                raise ValueError(f"material[{k}] is not a Material: {m!r}")
        return materials

    def _check_initial_overlaps(self) -> None:
        contacts = find_contacts(self._x, self._radii, grid=self.grid,
                                 cell_size=self.cell_size, margin=self.skin)
        pairs = contacts.pairs
        if len(pairs):
            ri = self._radii[pairs[:, 0]]
            rj = self._radii[pairs[:, 1]]
            ratio = ((ri + rj) - contacts.distances) / np.minimum(ri, rj)
            k = int(np.argmax(ratio))
            if ratio[k] > self.max_overlap:
                i, j = pairs[k]
                raise ValueError(f"particles {i} and {j} overlap by {ratio[k]:.3g} of the "
                                 f"smaller radius, beyond max_overlap={self.max_overlap}")
        for w, (axis, upper) in enumerate(zip(self._wall_axis, self._wall_upper)):
            dist = (self.box.hi[axis] - self._x[:, axis]) if upper else \
                (self._x[:, axis] - self.box.lo[axis])
            ratio = (self._radii - dist) / self._radii
            k = int(np.argmax(ratio))
            if ratio[k] > self.max_overlap:
                raise ValueError(f"particle {k} overlaps wall {self.box.walls[w]!r} by "
                                 f"{ratio[k]:.3g} of its radius, beyond "
                                 f"max_overlap={self.max_overlap}")

    # ---- public state (input order) -------------------------------------------------
    def _stable(self, internal: np.ndarray) -> np.ndarray:
        out = np.empty_like(internal)
        out[self._ids] = internal
        return out

    def _internal_index(self) -> np.ndarray:
        """Internal index of every stable id, shape (N,) (the inverse of ``_ids``)."""
        return self._stable(np.arange(self.n, dtype=np.int64))

    @property
    def positions(self) -> np.ndarray:
        """Centres (m), shape (N, 3), input order (a copy)."""
        return self._stable(self._x)

    @property
    def velocities(self) -> np.ndarray:
        """Velocities (m/s), shape (N, 3), input order (a copy)."""
        return self._stable(self._v)

    @property
    def angular_velocities(self) -> np.ndarray:
        """Angular velocities (rad/s), shape (N, 3), input order (a copy)."""
        return self._stable(self._w)

    @property
    def forces(self) -> np.ndarray:
        """Total force on each particle at the current state (N), shape (N, 3)."""
        return self._stable(self._f)

    @property
    def torques(self) -> np.ndarray:
        """Total torque on each particle (N m), shape (N, 3)."""
        return self._stable(self._t)

    @property
    def active(self) -> np.ndarray:
        """Whether each particle is still in the simulation, shape (N,) bool."""
        return self._stable(self._active)

    @property
    def radii(self) -> np.ndarray:
        """Radii (m), shape (N,)."""
        return self._stable(self._radii)

    @property
    def masses(self) -> np.ndarray:
        """Masses (kg), shape (N,)."""
        return self._stable(self._mass)

    @property
    def types(self) -> np.ndarray:
        """Material index of each particle, shape (N,)."""
        return self._stable(self._types)

    @property
    def n_active(self) -> int:
        """Number of particles still in the simulation."""
        return int(np.count_nonzero(self._active))

    @property
    def _wall_history(self) -> np.ndarray:
        """Wall springs as a dense (N, W, 3) array, internal order (a copy)."""
        return np.where(self._wall_flag[:, None, None], self._wall_buf, 0.0)

    @_wall_history.setter
    def _wall_history(self, value: np.ndarray) -> None:
        value = np.array(value, dtype=np.float64)
        self._wall_buf = np.ascontiguousarray(value)
        self._wall_flag = np.ascontiguousarray(value.reshape(self.n, -1).any(axis=1))

    @property
    def wall_history(self) -> np.ndarray:
        """Tangential springs of particle–wall contacts (m), shape (N, W, 3), input order."""
        return self._stable(self._wall_history)

    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Touching particle pairs now, with their tangential springs.

        Returns
        -------
        pairs : (K, 2) int64
            Stable ids ``i < j``, sorted.
        history : (K, 3) float64
            Tangential spring of each pair (m).
        """
        self._setup()
        pl = self._pairs
        order = pl.stable_order(self._ids)
        a, b = pl.first[order], pl.second[order]
        d = self._x[a] - self._x[b]
        rsq = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]
        rs = self._radii[a] + self._radii[b]
        touch = (rsq < rs * rs) & self._active[a] & self._active[b]
        pairs = np.stack([self._ids[a[touch]], pl.key_second[order][touch]], axis=1)
        return pairs, pl.history[order][touch]

    def energy(self) -> dict[str, float]:
        """Energies (J): kinetic, rotational, gravitational potential, elastic, total.

        ``elastic`` is the energy stored in the contact springs, normal and
        tangential, particle–particle and particle–wall (see
        :func:`grainsim.physics.contact_models.spring_energy`); the potential is
        ``-m g . x``.  Sums run over active particles in stable-id order.
        """
        self._setup()
        order = self._internal_index()
        act = self._active[order]
        m = self._mass[order][act]
        v = self._v[order][act]
        w = self._w[order][act]
        x = self._x[order][act]
        inertia = 0.4 * m * self._radii[order][act] ** 2
        kinetic = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v)))
        rotational = 0.5 * float(np.sum(inertia * np.einsum("ij,ij->i", w, w)))
        potential = -float(np.sum(m * (x @ self.gravity)))
        pl = self._pairs
        elastic = pair_elastic_energy(self._model_code, pl.first, pl.second,
                                      pl.stable_order(self._ids),
                                      self._x, self._radii, self._types, self._active,
                                      self._props, pl.history)
        elastic += wall_elastic_energy(self._model_code, order, self._x, self._radii,
                                       self._types, self._active, self.box.lo, self.box.hi,
                                       self._wall_axis, self._wall_upper, self._props,
                                       self._wall_history)
        return {"kinetic": kinetic, "rotational": rotational, "potential": potential,
                "elastic": float(elastic),
                "total": kinetic + rotational + potential + float(elastic)}

    @property
    def stats(self) -> dict[str, Any]:
        """Counters: steps, rebuilds, reorders, particles left, candidate pairs, contacts."""
        return {"steps": self.step_count, "rebuilds": self.rebuilds, "reorders": self.reorders,
                "left": self.left, "active": self.n_active,
                "candidate_pairs": len(self._pairs) if self._pairs is not None else 0,
                "contacts": int(len(self.contacts()[0])), "dt": self.dt, "skin": self.skin}

    # ---- callbacks --------------------------------------------------------------------
    def add_callback(self, function: Callable[["Simulation"], Any], every: int = 1) -> None:
        """Call ``function(sim)`` after every ``every``-th step (by ``step_count``).

        Use it for writers, logs or stopping criteria; the state read inside is
        the state after that step.
        """
        if not callable(function):
            raise ValueError(f"callback must be callable, got {function!r}")
        if not (isinstance(every, (int, np.integer)) and every >= 1):
            raise ValueError(f"every must be an integer >= 1, got {every!r}")
        self._callbacks.append(_Callback(function, int(every)))

    # ---- the loop ---------------------------------------------------------------------
    def run(self, steps: int) -> "Simulation":
        """Advance ``steps`` time steps; returns ``self``.

        Raises
        ------
        SimulationError
            When a step produces a non-finite state or an overlap beyond
            ``max_overlap``; the state before that step is kept.
        """
        if not (isinstance(steps, (int, np.integer)) and steps >= 0):
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        previous = numba.get_num_threads()
        threads = self.threads
        if threads is None:
            threads = 1 if self.n < SERIAL_BELOW else previous
        numba.set_num_threads(threads)
        try:
            self._setup()
            timings = self.timings
            for _ in range(int(steps)):
                self._step()
                if self._callbacks:
                    t0 = time.perf_counter()
                    for cb in self._callbacks:
                        if self.step_count % cb.every == 0:
                            cb.function(self)
                    timings["callbacks"] += time.perf_counter() - t0
        finally:
            numba.set_num_threads(previous)
        return self

    def _build(self, positions: np.ndarray, active: np.ndarray, ids: np.ndarray,
               radii: np.ndarray, old: PairList | None) -> PairList:
        """New pair list over the active particles, history carried from ``old``."""
        timings = self.timings
        t0 = time.perf_counter()
        n_act = int(np.count_nonzero(active))
        if n_act == self.n:
            local = np.arange(self.n, dtype=np.int64)
            sub_x, sub_r = positions, radii
        elif n_act and active[:n_act].all():
            local = np.arange(n_act, dtype=np.int64)
            sub_x, sub_r = positions[:n_act], radii[:n_act]
        else:
            local = np.flatnonzero(active).astype(np.int64)
            sub_x, sub_r = positions[local], radii[local]
        if n_act >= 1:
            found = find_contacts(sub_x, sub_r, grid=self.grid, cell_size=self.cell_size,
                                  margin=self.skin)
            local_pairs = found.pairs
            build = float(found.stats.get("build_seconds", 0.0))
        else:
            local_pairs = np.empty((0, 2), np.int64)
            build = 0.0
        t1 = time.perf_counter()
        timings["grid_build"] += build
        timings["pair_search"] += (t1 - t0) - build
        pl = build_pair_list(local_pairs, local, ids, positions.copy())
        if old is not None and len(pl) and len(old):
            # The old list is in the internal order of before this step (self._ids).
            carry_history(old.start, old.key_second, old.history, self._internal_index(),
                          pl.start, pl.key_second, ids, pl.history)
        timings["history"] += time.perf_counter() - t1
        return pl

    def _history_out(self, m: int) -> np.ndarray:
        """The history buffer not holding the committed history, at least ``m`` rows."""
        spare = 1 - self._history_current
        if self._history_buffers[spare].shape[0] < m:
            self._history_buffers[spare] = np.empty((max(m + m // 4, 64), 3))
        return self._history_buffers[spare][:m]

    def _commit_history(self, pairs: PairList, history_out: np.ndarray) -> None:
        pairs.history = history_out
        self._history_current = 1 - self._history_current

    def _forces(self, positions, velocities, omegas, active, ids, radii, masses, inv_mass,
                inv_inertia, types, pairs: PairList, history_out, wall_flag_in, wall_in,
                wall_flag_out, wall_out, update: bool, forces, torques, kick: bool,
                new_velocities, new_omegas) -> int:
        """Wall forces, pair forces (each pair once), then the per-particle sum and kick.

        Returns the bad particle's stable id, or N.
        """
        timings = self.timings
        t0 = time.perf_counter()
        wall_forces_sparse(self._model_code, positions, velocities, omegas, radii, masses,
                           types, active, self.box.lo, self.box.hi, self._wall_axis,
                           self._wall_upper, self._props, self.dt, update, wall_flag_in,
                           wall_in, wall_flag_out, wall_out, self._wall_force,
                           self._wall_torque, self._wall_ratio)
        t1 = time.perf_counter()
        result, order = pairs.force_scratch(radii)
        pair_forces(self._model_code, order, pairs.first, pairs.second, positions, velocities,
                    omegas, radii, masses, types, active, self._props, self.dt, update,
                    pairs.history, history_out, result)
        bad = gather_kick(pairs.neighbor_start, pairs.neighbor_entry, result, positions,
                          velocities, omegas, masses, inv_mass, inv_inertia, active, ids,
                          wall_flag_out, self._wall_force, self._wall_torque,
                          self._wall_ratio, self.gravity, self.dt, kick, self.max_overlap,
                          forces, torques, new_velocities, new_omegas)
        timings["walls"] += t1 - t0
        timings["forces"] += time.perf_counter() - t1
        return int(bad)

    def _setup(self) -> None:
        """Pair list and forces of the initial state (no history update, no kick)."""
        if self._ready:
            return
        self._pairs = self._build(self._x, self._active, self._ids, self._radii, None)
        self.rebuilds += 1
        wall_out, flag_out = self._spare[6], self._spare[7]
        history_out = self._history_out(len(self._pairs))
        bad = self._forces(self._x, self._v, self._w, self._active, self._ids, self._radii,
                           self._mass, self._inv_mass, self._inv_inertia, self._types,
                           self._pairs, history_out, self._wall_flag, self._wall_buf,
                           flag_out, wall_out, False, self._f, self._t, False, self._v,
                           self._w)
        if bad < self.n:
            self._pairs = None
            raise SimulationError(f"the initial state is not sound at particle {bad}",
                                  0, bad)
        self._commit_history(self._pairs, history_out)
        self._spare[6], self._spare[7] = self._wall_buf, self._wall_flag
        self._wall_buf, self._wall_flag = wall_out, flag_out
        self._ready = True

    def _step(self) -> None:
        timings = self.timings
        t0 = time.perf_counter()
        x2, v2, w2, f2, t2, active2, wall_out, flag_out, vh, wh = self._spare
        moved, left = kick_drift(self._x, self._v, self._w, self._f, self._t, self._inv_mass,
                                 self._inv_inertia, self._active, self.dt, self.box.lo,
                                 self.box.hi, self._open, self._pairs.reference, x2, vh, wh,
                                 active2)
        timings["integration"] += time.perf_counter() - t0

        ids, radii, mass, types = self._ids, self._radii, self._mass, self._types
        inv_mass, inv_inertia = self._inv_mass, self._inv_inertia
        wall_in, flag_in = self._wall_buf, self._wall_flag
        pairs = self._pairs
        reordered = False
        rebuild = self.skin == 0.0 or moved > (0.5 * self.skin) ** 2 * _SKIN_SLACK
        if rebuild:
            if self.reorder_every and (self.rebuilds % self.reorder_every == 0):
                t0 = time.perf_counter()
                perm = self._locality_order(x2, active2)
                ids, radii, mass, types = ids[perm], radii[perm], mass[perm], types[perm]
                x2, vh, wh, active2 = x2[perm], vh[perm], wh[perm], active2[perm]
                inv_mass, inv_inertia = inv_mass[perm], inv_inertia[perm]
                wall_in, flag_in = wall_in[perm], flag_in[perm]
                reordered = True
                timings["reorder"] += time.perf_counter() - t0
            pairs = self._build(x2, active2, ids, radii, self._pairs)

        history_out = self._history_out(len(pairs))
        bad = self._forces(x2, vh, wh, active2, ids, radii, mass, inv_mass, inv_inertia, types,
                           pairs, history_out, flag_in, wall_in, flag_out, wall_out, True,
                           f2, t2, True, v2, w2)
        if bad < self.n:
            raise self._failure(bad, x2, v2, w2, ids, active2)

        # ---- commit ----------------------------------------------------------------
        spare = [self._x, self._v, self._w, self._f, self._t, self._active, self._wall_buf,
                 self._wall_flag, self._spare[8], self._spare[9]]
        self._x, self._v, self._w, self._f, self._t = x2, v2, w2, f2, t2
        self._active, self._wall_buf, self._wall_flag = active2, wall_out, flag_out
        self._spare = spare
        if reordered:
            self._ids, self._radii, self._mass, self._types = ids, radii, mass, types
            self._inv_mass, self._inv_inertia = inv_mass, inv_inertia
            self.reorders += 1
        self._commit_history(pairs, history_out)
        self._pairs = pairs
        if rebuild:
            self.rebuilds += 1
        self.left += int(left)
        self.step_count += 1
        self.time = self.step_count * self.dt

    def _locality_order(self, positions: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Permutation sorting particles by grid cell (inactive ones last)."""
        cell = 2.0 * float(self._radii.max()) + self.skin
        lo = self.box.lo
        shape = np.maximum(np.ceil((self.box.hi - lo) / cell).astype(np.int64), 1)
        keys = np.empty(self.n, np.int64)
        _cell_keys(positions, active, lo, cell, shape[0], shape[1], shape[2], keys)
        return np.argsort(keys, kind="stable")

    def _failure(self, bad: int, x, v, w, ids, active) -> SimulationError:
        k = int(np.flatnonzero(ids == bad)[0])
        step = self.step_count + 1
        if not (np.isfinite(x[k]).all() and np.isfinite(v[k]).all() and np.isfinite(w[k]).all()):
            reason = "a non-finite position or velocity"
        else:
            reason = (f"an overlap beyond max_overlap={self.max_overlap} of its radius "
                      f"(time step dt={self.dt:g} too large?)")
        return SimulationError(f"step {step}: particle {bad} has {reason}; the simulation "
                               f"keeps the state before this step", step, bad)

    def __repr__(self) -> str:
        return (f"Simulation(n={self.n}, model={self.model!r}, grid={self.grid!r}, "
                f"dt={self.dt:g}, skin={self.skin:g}, step_count={self.step_count}, "
                f"time={self.time:g})")
