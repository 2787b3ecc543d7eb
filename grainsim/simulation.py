"""``Simulation``: contact detection and DEM physics composed, with timers and writers.

Quick start::

    mat = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                            restitution=0.5, friction=0.5)
    sim = grainsim.Simulation.from_arrays(positions, radii, box=(lo, hi), material=mat)
    sim.add_writer(lambda s: print(s.step_count, s.energy()["kinetic"]),
                   grainsim.Periodic(1000))
    sim.run(10_000)
    sim.positions, sim.velocities, sim.angular_velocities   # (N, 3), input order
    state = sim.state_dict()                                # everything to continue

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
pass, ``forces`` the pair pass plus the sum and second kick, ``writers`` the
writers attached with :meth:`Simulation.add_writer`.  Every few rebuilds the
particles are reordered internally by grid cell for memory locality (the pair
list follows that order); results do not depend on that order, on the grid,
on the skin or on the thread count, bit for bit.

Every step writes into spare buffers (swapped, never copied) and swaps them in
only when the step is sound, so when a step fails (non-finite values, or an overlap beyond
``max_overlap``) the state before that step is what the simulation still holds.
"""

from __future__ import annotations

import functools
import inspect
import math
import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .contact import find_contacts
from .contact.find import CUDA_GRIDS, DEVICES, validate_grid
from .contact.layout import cell_keys_active
from .contact.periodic import periodic_reach_check, validate_periodic, wrap_positions
from .contact.touch import touching
from .contact.validation import (
    validate_cell_size,
    validate_margin,
    validate_particles,
    validate_real,
)
from .insertion import Insertion
from .mesh import Mesh
from .mesh_walls import MESH_STATE_ARRAYS, MeshWalls
from .observables import (
    ContactForces,
    Stress,
    WallForces,
    contact_stress,
    kinetic_stress,
    segment_fraction_inside,
    validate_region,
)
from .outlets import Outlet, Removed, mark_inside
from .physics.contact_models import (
    MODELS,
    PAIR_FORCE,
    PAIR_RATIO,
    empty_pair_result,
    pair_elastic_energy,
    pair_forces,
)
from .physics.history import PairList, apply_wraps, build_pair_list, carry_history
from .physics.integrator import gather_kick, kick_drift
from .physics.materials import Material, pair_tables, sphere_mass
from .physics.rolling import ROLLING_HISTORY, rolling_code
from .physics.timestep import default_time_step
from .physics.walls import Box, wall_elastic_energy, wall_forces_sparse
from .threads import threads as thread_count
from .threads import validate_threads
from .triggers import Periodic, Trigger

__all__ = ["Simulation", "SimulationError", "WriterError", "PHASES", "STATE_FORMAT",
           "DEFAULT_SKIN_FRACTION", "DEFAULT_MAX_OVERLAP", "DEFAULT_REORDER_EVERY"]

#: Timer names, in the order a step runs them (``writers``: after the step).
PHASES = ("integration", "reorder", "grid_build", "pair_search", "history", "forces", "walls",
          "meshes", "insertion", "writers")
#: Version of :meth:`Simulation.state_dict`'s layout (2: periodic image counters and
#: pair shifts; format 1 states, which lack them, are still read).
STATE_FORMAT = 2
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
    """A step failed: a non-finite state, an overlap beyond ``max_overlap``, a mesh crossed.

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


class WriterError(RuntimeError):
    """A writer raised; the run stopped after the last completed step.

    The writer's own exception is chained (``__cause__``).

    Attributes
    ----------
    step : int
        Step count at which the writer ran (that step is complete and kept).
    writer : object
        The writer that raised.
    """

    def __init__(self, message: str, step: int, writer: Any) -> None:
        super().__init__(message)
        self.step = step
        self.writer = writer


@dataclass
class WriterEntry:
    """A writer attached to a simulation, with its trigger.

    Attributes
    ----------
    writer : callable
        Called as ``writer(sim)``.
    trigger : Trigger
    last_step : int or None
        Step count at which it last ran in this process.
    """

    writer: Callable[[Simulation], Any]
    trigger: Trigger
    last_step: int | None = None


@dataclass
class _StepBuffers:
    """Where a step writes its result before it is committed (swapped, never copied)."""

    positions: np.ndarray
    velocities: np.ndarray
    omegas: np.ndarray
    forces: np.ndarray
    torques: np.ndarray
    active: np.ndarray
    wall_springs: np.ndarray
    wall_flag: np.ndarray
    #: Half-step velocities: scratch of one step, never committed.
    half_velocities: np.ndarray
    half_omegas: np.ndarray
    #: Periodic image counters.
    images: np.ndarray

    @classmethod
    def empty(cls, n: int, walls: int, width: int = 3) -> _StepBuffers:
        vectors = [np.empty((n, 3)) for _ in range(5)]
        return cls(*vectors, np.empty(n, np.bool_), np.empty((n, walls, width)),
                   np.empty(n, np.bool_), np.empty((n, 3)), np.empty((n, 3)),
                   np.zeros((n, 3), np.int64))


def _trigger_active(entry: WriterEntry, step: int) -> bool:
    """``entry.trigger.active(step)``, which must be a bool (or 0 or 1)."""
    value = entry.trigger.active(step)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)) and value in (0, 1):
        return bool(value)
    raise TypeError(f"trigger {entry.trigger!r} of writer {entry.writer!r}: active({step}) "
                    f"returned {type(value).__name__} {value!r}, not a bool")


def _check_pair_list(pairs: PairList, n: int) -> None:
    """The pair list's per-particle arrays cover ``n`` particles (the kernels do not check
    bounds: a list left short by a change of N would be read past its end)."""
    if pairs.neighbor_start.shape[0] != n + 1 or pairs.reference.shape[0] != n or \
            pairs.history.shape[0] != len(pairs):
        raise RuntimeError(f"pair list out of step with the particles: "
                           f"{pairs.neighbor_start.shape[0] - 1} particle rows and "
                           f"{pairs.history.shape[0]} springs for {n} particles and "
                           f"{len(pairs)} pairs")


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


def _state_integer(state: Mapping[str, Any], key: str) -> int:
    """``state[key]`` as an int >= 0 (a Python or NumPy integer, or a 0-d integer array)."""
    value = state[key]
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 0:
        raise ValueError(f"state[{key!r}] must be an integer >= 0, got {value!r}")
    return int(value)


def _state_float(state: Mapping[str, Any], key: str) -> float:
    """``state[key]`` as a finite float (a real number or a 0-d real array, not a bool)."""
    value = state[key]
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer,
                                                                     np.floating)):
        raise ValueError(f"state[{key!r}] must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"state[{key!r}] is not finite: {value!r}")
    return value


#: Per-particle arrays of a Simulation in internal order (first axis N); the step
#: buffers (:class:`_StepBuffers`) are the others.
_PARTICLE_ARRAYS = ("_ids", "_radii", "_mass", "_inv_mass", "_inv_inertia", "_types",
                    "_frozen", "_x",
                    "_v", "_w", "_f", "_t", "_active", "_wall_buf", "_wall_flag",
                    "_wall_force", "_wall_torque", "_wall_ratio", "_removed_step",
                    "_removed_by", "_images")


def _without_frozen_pairs(pairs: np.ndarray, frozen: np.ndarray,
                          *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """``arrays`` (rows matching ``pairs``, (M, 2) indices into ``frozen``) without the
    rows of pairs of two frozen particles; the same arrays where there are none."""
    if not len(pairs):
        return arrays
    both = frozen[pairs[:, 0]] & frozen[pairs[:, 1]]
    if not both.any():
        return arrays
    return tuple(a[~both] for a in arrays)


_CUDA_GRIDS = CUDA_GRIDS  # grids whose pair search runs on the GPU


def _cuda_refusal(grid: str, outlets: Sequence[Any], insertions: Sequence[Any],
                  meshes: Sequence[Any]) -> str:
    """Why ``device="cuda"`` cannot run this configuration ("" when it can)."""
    for feature, present in (("meshes", bool(meshes)), ("insertions", bool(insertions)),
                             ("outlets", bool(outlets))):
        if present:
            return (f'{feature} do not run on the GPU yet (device="cuda"); use '
                    f'device="cpu"')
    if grid not in _CUDA_GRIDS:
        return (f'grid={grid!r} does not run on the GPU yet: device="cuda" supports '
                f'grid={" or ".join(repr(g) for g in _CUDA_GRIDS)}')
    return ""


def _on_host(method: Callable[..., Any]) -> Callable[..., Any]:
    """A reader of the state: with ``device="cuda"`` the device's state comes to the host
    first (once per state; nothing crosses while the host copy is current)."""
    @functools.wraps(method)
    def reader(self: Simulation, *args: Any, **kwargs: Any) -> Any:
        if self._host_stale:
            self._sync_host()
        return method(self, *args, **kwargs)

    return reader


def _grown(array: np.ndarray, rows: int) -> np.ndarray:
    """``array`` extended to ``rows`` rows (new rows uninitialised), sharing its buffer.

    When ``array`` is the first rows of a larger buffer (made here before), the
    result is a longer view of it: nothing is copied.  Otherwise a buffer half
    as large again as the old one (or ``rows``, if more) is made and ``array``
    copied in once.
    """
    base = array.base
    prefix = isinstance(base, np.ndarray) and base.dtype == array.dtype and \
        base.shape[1:] == array.shape[1:] and base.ctypes.data == array.ctypes.data and \
        base.flags.c_contiguous
    capacity = base.shape[0] if prefix else array.shape[0]
    if prefix and capacity >= rows:
        return base[:rows]
    buffer = np.empty((max(rows, capacity + capacity // 2 + 16),) + array.shape[1:],
                      array.dtype)
    buffer[:array.shape[0]] = array
    return buffer[:rows]


#: Array keys of a state dict: name -> (dtype kind, shape with N, M, W, K, J, H for
#: particles, pairs, walls, outlets, insertions and rolling-history components).
_STATE_ARRAYS = {
    "ids": ("i", ("N",)), "radii": ("f", ("N",)), "types": ("i", ("N",)),
    "active": ("b", ("N",)), "positions": ("f", ("N", 3)), "velocities": ("f", ("N", 3)),
    "angular_velocities": ("f", ("N", 3)), "forces": ("f", ("N", 3)),
    "torques": ("f", ("N", 3)), "wall_springs": ("f", ("N", "W", 3)),
    "pairs": ("i", ("M", 2)), "pair_springs": ("f", ("M", 3)),
    "verlet_reference": ("f", ("N", 3)), "internal_order": ("i", ("N",)),
    "removed_step": ("i", ("N",)), "removed_by": ("i", ("N",)), "frozen": ("b", ("N",)),
    "wall_rolling": ("f", ("N", "W", "H")), "pair_rolling": ("f", ("M", "H")),
    "outlet_counts": ("i", ("K",)), "outlet_masses": ("f", ("K",)),
    "insertion_inserted": ("i", ("J",)), "insertion_masses": ("f", ("J",)),
    "insertion_missed": ("i", ("J",)), "insertion_batches": ("i", ("J",)),
    "images": ("i", ("N", 3)), "verlet_reference_images": ("i", ("N", 3)),
    "pair_shifts": ("i", ("M", 3)),
    **MESH_STATE_ARRAYS,  # ---- meshes (grainsim.mesh_walls)
}
#: Keys new in state format 2 (zeros when a format 1 state is read).
_STATE_FORMAT_2 = ("images", "verlet_reference_images", "pair_shifts")
_STATE_INTEGERS = ("format", "step_count", "rebuilds", "reorders", "left")
_STATE_FLOATS = ("time", "dt", "skin") + tuple(f"seconds_{phase}" for phase in PHASES)
#: Every key of :meth:`Simulation.state_dict`.
STATE_KEYS = tuple(_STATE_ARRAYS) + _STATE_INTEGERS + _STATE_FLOATS
#: Keys a state may lack when it has no rolling history (H = 0): states written
#: before rolling resistance existed still load.
_ROLLING_KEYS = ("wall_rolling", "pair_rolling")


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
        the others are open.  Default: all six, less those of periodic axes.
    periodic : sequence of str, optional
        Periodic axes, e.g. ``("x", "y")`` (or three booleans).  They have no
        walls (naming one is an error) and no open faces: a centre leaving
        ``[lo, hi)`` comes back through the opposite face, every step, and
        its image counter (:attr:`images`, LAMMPS' image flags) records it;
        :attr:`unwrapped_positions` is the continuous trajectory.  Pairs
        touch through the faces (minimum image, see
        :mod:`grainsim.contact.periodic`).  Initial positions outside the box
        along a periodic axis are wrapped in.  Each periodic axis must be at
        least ``2 * (2 * max(radii) + skin)`` long.  Default: none.
    material : Material or sequence of Material
        One material for every particle, or one per type (with ``types``).
    types : array_like of int, shape (N,), optional
        Index into ``material`` of each particle.  Default: all 0.
    frozen : array_like of bool, shape (N,), optional
        Particles that never move but take part in contacts (as LAMMPS' ``fix
        freeze``; the rough base of a chute).  They must start at rest; their
        forces are still computed (:meth:`frozen_force`).  Outlets never
        remove them.  Default: none.
    wall_material : Material, optional
        Material of the walls.  Default: each particle meets a wall of its own
        material.
    model : {"hertz", "linear", "hooke"}
        Hertz–Mindlin with tangential history (LIGGGHTS 3.8), linear
        spring–dashpot with tangential history (needs the materials'
        ``normal_stiffness`` and ``tangential_stiffness``), or LAMMPS'
        ``gran/hooke/history`` (needs ``normal_stiffness`` and
        ``normal_damping``; see :mod:`grainsim.physics.contact_models`).
    rolling_model : {"epsd2", "cdt", "none"}
        Rolling resistance as LIGGGHTS 3.8's ``rolling_friction epsd2`` (an
        elastic–plastic rolling spring, 3 more history components per
        contact) or ``cdt`` (constant torque), with the materials'
        ``rolling_friction``; see :mod:`grainsim.physics.rolling`.  It acts
        only where ``rolling_friction > 0``: with every ``rolling_friction``
        0 (the default) the simulation is bit for bit the one without it.
        Default ``"epsd2"``.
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
        producing one raises :class:`SimulationError`, and so does a step in
        which a sphere's centre passes through a mesh triangle (a sphere
        moving more than ``2 (1 - max_overlap) r`` per step can, with no
        overlap to show).  Default 0.25.
    reorder_every : int, optional
        Reorder particles by grid cell every this many rebuilds (0: never).
    outlets : sequence of Outlet, optional
        Regions that remove the particles entering them (:class:`grainsim.Outlet`).
    insertions : sequence of Insertion, optional
        Particles added over time (:class:`grainsim.Insertion`).  With them the
        simulation may start with no particles (``positions`` of shape (0, 3));
        the default ``dt`` and ``skin`` then come from their radii.
    meshes : sequence of Mesh, optional
        Triangle-mesh walls (:class:`grainsim.Mesh`), fixed or moving, inside
        the box at ``t = 0``; the box faces stay as given by ``walls``.
    threads : int, optional
        Threads the kernels use during :meth:`run`.  Default: Numba's current
        setting (``numba.set_num_threads``), or 1 below :data:`SERIAL_BELOW`
        particles.  Results are bit-identical with any thread count.
    device : {"cpu", "cuda"}
        Where the steps run.  ``"cuda"``: on an NVIDIA GPU
        (:class:`grainsim.gpu.step.DeviceStep`), bit for bit the CPU's
        results; the state stays in GPU memory across steps and
        :meth:`run` calls, and comes to the host only when read (the
        properties, :meth:`state_dict`, observables, writers, checkpoints).
        The initial forces (before the first step) are computed on the CPU.
        Not with meshes, insertions, outlets or grids other than ``"center"``
        and ``"overlap"`` (``NotImplementedError``).  Default ``"cpu"``.

    Notes
    -----
    State as a value: :meth:`state_dict` gives everything needed to continue
    exactly, :meth:`from_state_dict` (or :meth:`load_state_dict` on a
    simulation with the same particles) continues from it, bit for bit.
    Outputs during a run: :meth:`add_writer` with a trigger.

    Raises
    ------
    ValueError
        On any bad input, naming it, before any work is done.
    NotImplementedError
        With ``device="cuda"``, naming a feature that does not run on the GPU.
    grainsim.gpu.CudaUnavailableError
        With ``device="cuda"`` on a machine without numba-cuda, a CUDA driver or
        a GPU (naming which), before any work is done.
    """

    def __init__(self, positions: Any, radii: Any, *, velocities: Any = None,
                 angular_velocities: Any = None, box: Any = None,
                 walls: Sequence[str] | None = None, periodic: Sequence[str] = (),
                 material: Material | Sequence[Material],
                 types: Any = None, frozen: Any = None, wall_material: Material | None = None,
                 model: str = "hertz", rolling_model: str = "epsd2", grid: str = "center",
                 cell_size: float | None = None,
                 skin: float | None = None, dt: float | None = None,
                 gravity: Sequence[float] = (0.0, 0.0, -9.81),
                 max_overlap: float = DEFAULT_MAX_OVERLAP,
                 reorder_every: int = DEFAULT_REORDER_EVERY, threads: int | None = None,
                 outlets: Sequence[Outlet] = (), insertions: Sequence[Insertion] = (),
                 meshes: Sequence[Mesh] = (), device: str = "cpu") -> None:
        self._construct(positions, radii, velocities=velocities,
                        angular_velocities=angular_velocities, box=box, walls=walls,
                        periodic=periodic, material=material, types=types, frozen=frozen,
                        wall_material=wall_material, model=model,
                        rolling_model=rolling_model, grid=grid,
                        cell_size=cell_size, skin=skin, dt=dt, gravity=gravity,
                        max_overlap=max_overlap, reorder_every=reorder_every, threads=threads,
                        outlets=outlets, insertions=insertions, meshes=meshes,
                        device=device)
        self._check_placement()
        for insertion in self._insertions:  # batches due at the start (start=0)
            self._run_insertion(insertion)

    def _construct(self, positions, radii, *, velocities, angular_velocities, box, walls,
                   periodic, material, types, frozen, wall_material, model, rolling_model,
                   grid, cell_size, skin, dt, gravity, max_overlap, reorder_every, threads,
                   outlets, insertions, meshes=(), device="cpu") -> None:
        """Validate everything, then set up the state at step 0 (no placement checks)."""
        # ---- validation: everything before any work --------------------------------
        if not isinstance(device, str) or device not in DEVICES:
            raise ValueError(f"unknown device {device!r}; choose one of {list(DEVICES)}")
        if not isinstance(model, str) or model not in MODELS:
            raise ValueError(f"unknown model {model!r}; choose one of {sorted(MODELS)}")
        validate_grid(grid)
        # The contact finders' own checks: shapes, finiteness, supported magnitudes.
        x, r = validate_particles(positions, radii)
        n = x.shape[0]
        x, r = x.copy(), r.copy()
        v = np.zeros((n, 3)) if velocities is None else _as_vectors("velocities", velocities, n)
        w = (np.zeros((n, 3)) if angular_velocities is None
             else _as_vectors("angular_velocities", angular_velocities, n))

        materials = self._materials(material)
        if wall_material is not None and not isinstance(wall_material, Material):
            raise ValueError(f"wall_material must be a Material, got "
                             f"{type(wall_material).__name__}")
        type_of = self._types_of(types, n, len(materials))
        frozen_of = self._frozen_of(frozen, n, v, w)
        needed = {"linear": ("normal_stiffness", "tangential_stiffness"),
                  "hooke": ("normal_stiffness", "normal_damping")}.get(model, ())
        for k, mat in enumerate(materials + ([wall_material] if wall_material else [])):
            lacking = [name for name in needed if getattr(mat, name) is None]
            if lacking:
                which = f"material {k}" if k < len(materials) else "wall_material"
                raise ValueError(f"model={model!r} needs {' and '.join(needed)} on every "
                                 f"material; {which} lacks {' and '.join(lacking)}")
        tables = pair_tables(materials, wall_material)
        roll_code = rolling_code(rolling_model, tables.rolling_friction)

        flags = validate_periodic(periodic)
        if box is None:
            if flags.any():
                raise ValueError("periodic axes need box=(lo, hi): the box the particles "
                                 "repeat in")
            if n == 0:
                raise ValueError("a simulation with no particles needs a box (lo, hi)")
            box = ((x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0))
        self.box = Box.make(box, walls, flags)
        # Positions come in anywhere along periodic axes; the state holds them wrapped.
        x, images = wrap_positions(x, (self.box.lo, self.box.hi), flags)
        if np.asarray(gravity).dtype.kind not in "iuf":  # not strings or booleans
            raise ValueError(f"gravity must be a finite 3-vector of numbers, got {gravity!r}")
        g = np.asarray(gravity, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be a finite 3-vector, got {gravity!r}")
        insertions = self._as_list(insertions, Insertion, "insertions")
        for k, insertion in enumerate(insertions):
            if insertion.type >= len(materials):
                raise ValueError(f"insertions[{k}].type = {insertion.type} is not a material "
                                 f"index in [0, {len(materials)})")
        # Defaults cover the particles to come as well as those present.
        expected_r = np.concatenate([r] + [np.array(i.radius_range) for i in insertions])
        expected_types = np.concatenate([type_of] + [np.full(2, i.type, np.int64)
                                                     for i in insertions])
        if expected_r.size == 0 and (skin is None or dt is None):
            raise ValueError("a simulation with no particles and no insertions needs dt and "
                             "skin given")
        skin = validate_margin(DEFAULT_SKIN_FRACTION * float(expected_r.max()) if skin is None
                               else skin, "skin")
        if expected_r.size:
            periodic_reach_check(self.box.lo, self.box.hi, flags,
                                 2.0 * float(expected_r.max()) + skin,
                                 "2 * max(radii) + skin")
        max_overlap = validate_real(max_overlap, "max_overlap")
        if not (0.0 < max_overlap < 1.0):
            raise ValueError(f"max_overlap must lie in (0, 1), got {max_overlap!r}")
        if isinstance(reorder_every, bool) or not (isinstance(reorder_every, (int, np.integer))
                                                   and reorder_every >= 0):
            raise ValueError(f"reorder_every must be an integer >= 0, got {reorder_every!r}")
        self.threads = validate_threads(threads)
        cell_size = validate_cell_size(cell_size)
        outlets = self._as_list(outlets, Outlet, "outlets")

        self._densities = np.array([m.density for m in materials])
        mass = sphere_mass(r, self._densities[type_of])
        if dt is None:
            dt = default_time_step(model, expected_r,
                                   sphere_mass(expected_r, self._densities[expected_types]),
                                   expected_types, materials)
        dt = validate_real(dt, "dt")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        if device == "cuda":  # last: every ValueError comes first, with or without a GPU
            refused = _cuda_refusal(grid, outlets, insertions, meshes)
            if refused:
                raise NotImplementedError(refused)
            from .gpu.availability import require_cuda

            require_cuda('Simulation(device="cuda")')

        self.device = device
        # device="cuda": the DeviceStep holding the state, and whether the host's
        # copy is behind it (the readers decorated @_on_host download it first).
        self._device: Any = None
        self._host_stale = False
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
        self.tables = tables
        self._props = self.tables.packed()
        self._model_code = MODELS[model]
        self.rolling_model = rolling_model
        self._rolling_code = roll_code
        # History per contact: tangential spring, then the rolling model's components.
        self._width = 3 + ROLLING_HISTORY[roll_code]
        self._wall_axis = self.box.wall_axis
        self._wall_upper = self.box.wall_upper
        self._open = self.box.open_faces
        self._periodic = self.box.periodic_flags
        self._lengths = self.box.lengths
        # ---- meshes: all their state and logic live in grainsim.mesh_walls ----
        self._meshes = MeshWalls(meshes, materials, wall_material, model, skin, self.box)
        if self._meshes.meshes and flags.any():
            # Mesh contacts are searched without periodic images: refuse, not miss them.
            raise ValueError("meshes in a box with periodic axes are not supported: a "
                             "particle near a periodic face would not meet the mesh through it")
        if self._meshes.meshes and roll_code:
            raise ValueError("rolling resistance is not applied to mesh contacts: use "
                             "rolling_friction = 0 (or rolling_model='none') with meshes")

        # ---- state, internal order (starts as input order) --------------------------
        self.n = n
        self._ids = np.arange(n, dtype=np.int64)
        self._radii = r
        self._mass = mass
        # Frozen particles take part in contacts but never move: no kick reaches them.
        self._frozen = frozen_of
        self._any_frozen = bool(frozen_of.any())
        self._inv_mass = np.where(frozen_of, 0.0, 1.0 / mass)
        self._inv_inertia = np.where(frozen_of, 0.0, 1.0 / (0.4 * mass * r * r))
        self._types = type_of
        nw = len(self.box.walls)
        self._x, self._v, self._w = x, v, w
        self._images = images
        self._f = np.zeros((n, 3))
        self._t = np.zeros((n, 3))
        self._active = np.ones(n, np.bool_)
        # Wall springs, sparse per particle: _wall_flag[i] False means all zero
        # (and _wall_buf[i] unused); see grainsim.physics.walls.wall_forces_sparse.
        self._wall_buf = np.zeros((n, nw, self._width))
        self._wall_flag = np.zeros(n, np.bool_)
        self._spare = _StepBuffers.empty(n, nw, self._width)
        # Walls' total force, torque, overlap per particle (rows valid where flagged).
        self._wall_force = np.empty((n, 3))
        self._wall_torque = np.empty((n, 3))
        self._wall_ratio = np.empty(n)
        self._pairs: PairList | None = None
        self._history_buffers = [np.empty((0, self._width)), np.empty((0, self._width))]
        self._history_current = 0
        self._writers: list[WriterEntry] = []
        self._ready = False
        # Kernel passes the observables share at one state (see _state_changed).
        self._observed: dict[str, Any] = {}
        # Who left and when: step of removal (-1: present) and by what (-2: an open
        # face, k >= 0: outlet k), internal order; totals per outlet.
        self._removed_step = np.full(n, -1, np.int64)
        self._removed_by = np.full(n, -1, np.int64)
        self._outlets: list[Outlet] = []
        self._outlet_names: list[str] = []
        self._outlet_count = np.zeros(0, np.int64)
        self._outlet_mass = np.zeros(0, np.float64)
        for outlet in outlets:
            self.add_outlet(outlet)
        self._insertions: list[Insertion] = []
        self._insertion_names: list[str] = []
        for insertion in insertions:  # batches run once the state is complete
            self._attach_insertion(insertion)

        self.time = 0.0
        self.step_count = 0
        self.rebuilds = 0
        self.reorders = 0
        self.left = 0
        self.timings: dict[str, float] = {phase: 0.0 for phase in PHASES}

    # ---- construction helpers -------------------------------------------------------
    @classmethod
    def from_arrays(cls, positions: Any, radii: Any, velocities: Any = None,
                    angular_velocities: Any = None, **options: Any) -> Simulation:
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

    @staticmethod
    def _as_list(items: Any, kind: type, name: str) -> list:
        if isinstance(items, kind):
            items = [items]
        try:
            items = list(items)
        except TypeError:
            raise ValueError(f"{name} must be a sequence of grainsim.{kind.__name__}, got "
                             f"{items!r}") from None
        for k, item in enumerate(items):
            if not isinstance(item, kind):
                raise ValueError(f"{name}[{k}] is not a grainsim.{kind.__name__}: {item!r}")
        return items

    @staticmethod
    def _frozen_of(frozen: Any, n: int, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        if frozen is None:
            return np.zeros(n, np.bool_)
        mask = np.asarray(frozen)
        if mask.shape != (n,) or mask.dtype.kind not in "bi":
            raise ValueError(f"frozen must be a boolean mask of shape ({n},), got "
                             f"{mask.dtype} of shape {mask.shape}")
        if mask.dtype.kind == "i" and not np.isin(mask, (0, 1)).all():
            raise ValueError("frozen must hold booleans (or 0 and 1)")
        mask = mask.astype(np.bool_)
        moving = np.flatnonzero(mask & ((v != 0).any(axis=1) | (w != 0).any(axis=1)))
        if moving.size:
            raise ValueError(f"frozen particle {moving[0]} has a velocity or spin; frozen "
                             f"particles start and stay at rest")
        return np.ascontiguousarray(mask)

    @staticmethod
    def _types_of(types: Any, n: int, n_materials: int) -> np.ndarray:
        if types is None:
            if n_materials > 1:
                raise ValueError(f"{n_materials} materials given but no types: pass types=, "
                                 f"the material index of each particle")
            return np.zeros(n, np.int64)
        type_arr = np.asarray(types)
        if type_arr.shape != (n,):
            raise ValueError(f"types must have shape ({n},), got {type_arr.shape}")
        if type_arr.dtype.kind not in "iub":
            raise ValueError(f"types must be integers, got dtype {type_arr.dtype}")
        type_of = type_arr.astype(np.int64)
        bad = np.flatnonzero((type_of < 0) | (type_of >= n_materials))
        if bad.size:
            raise ValueError(f"types[{bad[0]}] = {type_of[bad[0]]} is not a material index "
                             f"in [0, {n_materials})")
        return type_of

    def _check_placement(self) -> None:
        """Initial positions inside the box; overlaps within ``max_overlap``."""
        x = self._x
        # (Periodic axes were wrapped into the box.)
        outside = np.flatnonzero(((x < self.box.lo) | (x > self.box.hi)).any(axis=1))
        if outside.size:
            k = outside[0]
            raise ValueError(f"particle {k} at {x[k].tolist()} is outside the box "
                             f"lo={self.box.lo.tolist()} hi={self.box.hi.tolist()}")
        contacts = find_contacts(self._x, self._radii, grid=self.grid,
                                 cell_size=self.cell_size, margin=self.skin,
                                 box=(self.box.lo, self.box.hi), periodic=self._periodic)
        # Frozen particles never meet each other (see _build): they may overlap.
        pairs, distances = _without_frozen_pairs(contacts.pairs, self._frozen,
                                                 contacts.pairs, contacts.distances)
        if len(pairs):
            ri = self._radii[pairs[:, 0]]
            rj = self._radii[pairs[:, 1]]
            ratio = ((ri + rj) - distances) / np.minimum(ri, rj)
            k = int(np.argmax(ratio))
            if ratio[k] > self.max_overlap:
                i, j = pairs[k]
                raise ValueError(f"particles {i} and {j} overlap by {ratio[k]:.3g} of the "
                                 f"smaller radius, beyond max_overlap={self.max_overlap}")
        self._meshes.check_placement(self._x, self._radii, self.max_overlap)
        for w, (axis, upper) in enumerate(zip(self._wall_axis, self._wall_upper)):
            if self.n == 0:
                break
            dist = (self.box.hi[axis] - self._x[:, axis]) if upper else \
                (self._x[:, axis] - self.box.lo[axis])
            ratio = (self._radii - dist) / self._radii
            k = int(np.argmax(ratio))
            if ratio[k] > self.max_overlap:
                raise ValueError(f"particle {k} overlaps wall {self.box.walls[w]!r} by "
                                 f"{ratio[k]:.3g} of its radius, beyond "
                                 f"max_overlap={self.max_overlap}")

    # ---- configuration and state as values --------------------------------------------
    def config(self) -> dict[str, Any]:
        """The keyword arguments that rebuild this simulation's configuration.

        ``Simulation(positions, radii, types=types, **sim.config())`` is this
        simulation at step 0 with those particles; :meth:`from_state_dict`
        takes the same keywords.  Values are plain: lists, floats, strings,
        :class:`Material` (``dataclasses.asdict`` makes them JSON-ready).
        ``threads`` is left out: it is a property of the machine, and results
        do not depend on it.
        """
        return {"box": (self.box.lo.tolist(), self.box.hi.tolist()),
                "walls": tuple(self.box.walls), "periodic": tuple(self.box.periodic),
                "material": list(self.materials),
                "wall_material": self.wall_material, "model": self.model,
                "rolling_model": self.rolling_model, "grid": self.grid,
                "cell_size": self.cell_size, "skin": self.skin, "dt": self.dt,
                "gravity": self.gravity.tolist(), "max_overlap": self.max_overlap,
                "reorder_every": self.reorder_every,
                "outlets": [Outlet(**o.config()) for o in self._outlets],
                "insertions": [Insertion(**i.config()) for i in self._insertions],
                "meshes": list(self._meshes.meshes)}

    @_on_host
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue this run exactly, as NumPy arrays and plain scalars.

        Particle arrays are in stable-id (input) order, shape (N, ...); the
        dict holds copies.  Keys:

        - ``format`` (int): :data:`STATE_FORMAT`;
        - ``ids`` (N,) int64: the stable ids, ``0 .. N-1``;
        - ``radii`` (N,) float64 (m), ``types`` (N,) int64, ``active`` (N,) bool;
        - ``positions``, ``velocities``, ``angular_velocities`` (N, 3) float64
          (m, m/s, rad/s); ``forces``, ``torques`` (N, 3) float64 (N, N m): those
          of the last step, which the next step's first half kick uses;
        - ``wall_springs`` (N, W, 3) float64 (m): tangential springs with each wall
          of ``sim.box.walls``;
        - ``pairs`` (M, 2) int64 and ``pair_springs`` (M, 3) float64 (m): the
          candidate pair list (stable ids ``i < j``, rows sorted), touching or
          not, with their tangential springs;
        - ``wall_rolling`` (N, W, H) and ``pair_rolling`` (M, H) float64: the
          rolling model's history (EPSD2: ``H = 3``, the last rolling torque in
          N m; ``H = 0`` without rolling history, and then a state may lack
          these two keys);
        - ``pair_shifts`` (M, 3) int64: each pair's periodic image shift now
          (separation ``(x_j + s L) - x_i``; zeros without periodic axes);
        - ``images`` (N, 3) int64: periodic image counters (:attr:`images`);
        - ``verlet_reference`` (N, 3) float64 (m) and ``verlet_reference_images``
          (N, 3) int64: positions and image counters at the last pair-list
          build (the next rebuild happens exactly when it would have);
        - ``internal_order`` (N,) int64: the stable id held in each internal row
          (the memory layout; it never changes results);
        - ``frozen`` (N,) bool; ``removed_step`` (N,) int64 (-1 while present) and
          ``removed_by`` (N,) int64 (-1 present, -2 an open face, k outlet k);
        - ``outlet_counts`` (K,) int64 and ``outlet_masses`` (K,) float64 (kg) per
          outlet; ``insertion_inserted``, ``insertion_missed``, ``insertion_batches``
          (J,) int64 and ``insertion_masses`` (J,) float64 (kg) per insertion;
        - ``mesh_contacts`` (C, 2) int64 (stable id, global triangle index: the
          mesh's offset in ``sim.meshes`` order plus its own index), sorted, with
          ``mesh_springs`` (C, 3) float64 (m) and ``mesh_results`` (C, 7) float64
          (force on the particle, contact point, touching) of the candidate
          particle–triangle contacts; ``mesh_reference`` (U, 3) float64 (m): every
          mesh's vertices where its triangles were last binned (a moving mesh's
          vertices now follow from ``time``, see :class:`grainsim.Mesh`);
        - ``time`` (s), ``step_count``, ``rebuilds``, ``reorders``, ``left``,
          ``dt`` (s), ``skin`` (m), and ``seconds_<phase>`` for each of :data:`PHASES`.

        Returns
        -------
        dict

        Examples
        --------
        >>> import grainsim
        >>> sim = grainsim.Simulation.from_arrays(
        ...     [[0.01, 0.01, 0.002]], [1e-3], box=([0, 0, 0], [0.02, 0.02, 0.02]),
        ...     material=grainsim.Material(density=2500.0, youngs_modulus=1e7,
        ...                                poisson_ratio=0.3, restitution=0.5, friction=0.5))
        >>> state = sim.run(10).state_dict()
        >>> state["step_count"], state["positions"].shape
        (10, (1, 3))
        >>> again = grainsim.Simulation.from_state_dict(state, **sim.config())
        >>> bool((again.run(5).positions == sim.run(5).positions).all())
        True
        """
        self._setup()
        pl = self._pairs
        order = pl.stable_order(self._ids)
        pairs = np.stack([self._ids[pl.first[order]], pl.key_second[order]], axis=1)
        state: dict[str, Any] = {
            "format": STATE_FORMAT, "ids": np.arange(self.n, dtype=np.int64),
            "radii": self.radii, "types": self.types, "active": self.active,
            "positions": self.positions, "velocities": self.velocities,
            "angular_velocities": self.angular_velocities, "forces": self.forces,
            "torques": self.torques, "wall_springs": self.wall_history,
            "wall_rolling": np.ascontiguousarray(
                self._stable(self._dense_wall_springs())[:, :, 3:]),
            "pairs": np.ascontiguousarray(pairs, dtype=np.int64),
            "pair_springs": np.ascontiguousarray(pl.history[order][:, :3]),
            "pair_rolling": np.ascontiguousarray(pl.history[order][:, 3:]),
            "pair_shifts": np.ascontiguousarray(pl.shifts[order]),
            "images": self.images,
            "verlet_reference": self._stable(pl.reference),
            "verlet_reference_images": self._stable(pl.reference_images),
            "internal_order": self._ids.copy(),
            "removed_step": self._stable(self._removed_step),
            "removed_by": self._stable(self._removed_by),
            "frozen": self.frozen,
            "outlet_counts": self._outlet_count.copy(),
            "outlet_masses": self._outlet_mass.copy(),
            "insertion_inserted": np.array([i.inserted for i in self._insertions], np.int64),
            "insertion_masses": np.array([i.inserted_mass for i in self._insertions],
                                         np.float64),
            "insertion_missed": np.array([i.missed for i in self._insertions], np.int64),
            "insertion_batches": np.array([i.batches for i in self._insertions], np.int64),
            "time": float(self.time), "step_count": int(self.step_count),
            "rebuilds": int(self.rebuilds), "reorders": int(self.reorders),
            "left": int(self.left), "dt": float(self.dt), "skin": float(self.skin)}
        for phase in PHASES:
            state[f"seconds_{phase}"] = float(self.timings.get(phase, 0.0))
        state.update(self._meshes.state_arrays())  # ---- meshes
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> Simulation:
        """Put this simulation in a state from :meth:`state_dict`; returns ``self``.

        The simulation must have the same particles (radii and types), walls,
        ``dt`` and ``skin`` as the one the state came from; use
        :meth:`from_state_dict` to build one.  Writers stay attached.  The
        state is copied.  Nothing is changed unless every check passes.

        Raises
        ------
        ValueError
            Naming the first bad key: missing or unknown keys, another
            ``format``, a wrong shape or dtype, non-finite values, active
            particles outside the box, pairs that are not valid sorted
            stable-id pairs, or radii, types, ``dt`` or ``skin`` that differ
            from this simulation's.
        """
        arrays, scalars = self._validated_state(state)
        n = self.n
        order = arrays["internal_order"]
        index = np.empty(n, np.int64)
        index[order] = np.arange(n, dtype=np.int64)
        # Per-particle constants into the saved internal order: ``rows`` are the
        # current internal rows of the stable ids ``order`` lists.
        rows = self._internal_index()[order]
        self._radii, self._mass = self._radii[rows], self._mass[rows]
        self._inv_mass, self._inv_inertia = self._inv_mass[rows], self._inv_inertia[rows]
        self._types, self._frozen = self._types[rows], self._frozen[rows]
        self._ids = order.copy()
        self._x = np.ascontiguousarray(arrays["positions"][order])
        self._images = np.ascontiguousarray(arrays["images"][order])
        self._v = np.ascontiguousarray(arrays["velocities"][order])
        self._w = np.ascontiguousarray(arrays["angular_velocities"][order])
        self._f = np.ascontiguousarray(arrays["forces"][order])
        self._t = np.ascontiguousarray(arrays["torques"][order])
        self._active = np.ascontiguousarray(arrays["active"][order])
        self._removed_step = np.ascontiguousarray(arrays["removed_step"][order])
        self._removed_by = np.ascontiguousarray(arrays["removed_by"][order])
        self._outlet_count = arrays["outlet_counts"].copy()
        self._outlet_mass = arrays["outlet_masses"].copy()
        for k, insertion in enumerate(self._insertions):
            insertion.inserted = int(arrays["insertion_inserted"][k])
            insertion.inserted_mass = float(arrays["insertion_masses"][k])
            insertion.missed = int(arrays["insertion_missed"][k])
            insertion.batches = int(arrays["insertion_batches"][k])
        springs = np.ascontiguousarray(np.concatenate(
            [arrays["wall_springs"], arrays["wall_rolling"]], axis=2)[order])
        self._wall_buf = springs
        self._wall_flag = np.ascontiguousarray(springs.reshape(n, -1).any(axis=1))
        # The pair list, in internal indices, with its springs matched by stable key.
        stable_pairs = arrays["pairs"]
        reference = np.ascontiguousarray(arrays["verlet_reference"][order])
        pl = build_pair_list(index[stable_pairs], np.arange(n, dtype=np.int64), self._ids,
                             reference, arrays["pair_shifts"],
                             np.ascontiguousarray(arrays["verlet_reference_images"][order]),
                             self._lengths, self._width)
        if len(pl):
            key = self._ids[pl.first] * n + pl.key_second
            saved_key = stable_pairs[:, 0] * n + stable_pairs[:, 1]
            saved = np.concatenate([arrays["pair_springs"], arrays["pair_rolling"]], axis=1)
            pl.history = np.ascontiguousarray(saved[np.searchsorted(saved_key, key)])
        self._pairs = pl
        self._meshes.load_state(arrays, self._ids, pl)  # ---- meshes
        self._history_buffers = [pl.history, np.empty((0, self._width))]
        self._history_current = 0
        self._ready = True
        # device="cuda": the host now holds the state; the next run uploads it.
        self._device, self._host_stale = None, False
        self._state_changed()
        self.time = scalars["time"]
        self.step_count = scalars["step_count"]
        self.rebuilds = scalars["rebuilds"]
        self.reorders = scalars["reorders"]
        self.left = scalars["left"]
        self.timings = {phase: scalars[f"seconds_{phase}"] for phase in PHASES}
        for entry in self._writers:
            entry.last_step = None
        return self

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any], **config: Any) -> Simulation:
        """A new simulation in the state ``state`` (from :meth:`state_dict`).

        Parameters
        ----------
        state : dict
            From :meth:`state_dict` (radii, types and, unless given in
            ``config``, ``dt`` and ``skin`` are taken from it).
        **config
            The configuration, as :meth:`config` returns it: ``material``,
            ``box``, ``walls``, ``model``, ... (and ``threads`` if wanted).

        Raises
        ------
        ValueError
            As :meth:`load_state_dict` and the constructor, before anything is built.
        """
        if not isinstance(state, Mapping):
            raise ValueError(f"state must be a dict from Simulation.state_dict(), got "
                             f"{type(state).__name__}")
        for key in ("positions", "radii", "types", "frozen", "dt", "skin"):
            if key not in state:
                raise ValueError(f"state lacks the key {key!r}")
        options = dict(config)
        options.setdefault("dt", _state_float(state, "dt"))
        options.setdefault("skin", _state_float(state, "skin"))
        for name in ("positions", "radii", "velocities", "angular_velocities", "types", "frozen"):
            if name in options:
                raise ValueError(f"{name} comes from the state; do not pass it in config")
        unknown = sorted(set(options) - set(_CONSTRUCTOR_DEFAULTS))
        if unknown:
            raise ValueError(f"unknown configuration keys {unknown}")
        settings = {**_CONSTRUCTOR_DEFAULTS, **options, "types": state["types"],
                    "frozen": state["frozen"]}
        sim = cls.__new__(cls)
        # Particles may have left the box (inactive): the placement checks of a
        # fresh start do not apply to a state reached by a run.
        sim._construct(state["positions"], state["radii"], **settings)
        return sim.load_state_dict(state)

    def _validated_state(self, state: Mapping[str, Any]
                         ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Check every key of a state dict; its arrays and scalars, converted.

        Nothing in the simulation is changed here.
        """
        if not isinstance(state, Mapping):
            raise ValueError(f"state must be a dict from Simulation.state_dict(), got "
                             f"{type(state).__name__}")
        fmt = state.get("format")
        format_1 = (isinstance(fmt, (int, np.integer)) and not isinstance(fmt, bool)
                    and int(fmt) == 1)
        if format_1 and not any(k in state for k in _STATE_FORMAT_2):
            # Format 1 had no periodic boundaries: its image counters and shifts are 0.
            if self._periodic.any():
                raise ValueError("state['format'] = 1 predates periodic boundaries; this "
                                 "simulation is periodic")
            pairs = np.asarray(state.get("pairs", np.empty((0, 2), np.int64)))
            m = pairs.shape[0] if pairs.ndim == 2 else 0
            state = {**state, "format": STATE_FORMAT, "images": np.zeros((self.n, 3), np.int64),
                     "verlet_reference_images": np.zeros((self.n, 3), np.int64),
                     "pair_shifts": np.zeros((m, 3), np.int64)}
        if not self._meshes.meshes and not any(k in state for k in MESH_STATE_ARRAYS):
            # A state of a simulation without meshes (or from before them): no mesh state.
            state = {**state, **{k: np.zeros((0, *shape[1:]),
                                              np.int64 if kind == "i" else np.float64)
                                 for k, (kind, shape) in MESH_STATE_ARRAYS.items()}}
        rolling = self._width - 3
        missing = [k for k in STATE_KEYS if k not in state
                   and not (rolling == 0 and k in _ROLLING_KEYS)]
        if missing:
            raise ValueError(f"state lacks the key {missing[0]!r}")
        unknown = sorted(set(state) - set(STATE_KEYS))
        if unknown:
            raise ValueError(f"state has unknown key {unknown[0]!r}")
        scalars = {key: _state_integer(state, key) for key in _STATE_INTEGERS}
        scalars.update({key: _state_float(state, key) for key in _STATE_FLOATS})
        if scalars["format"] != STATE_FORMAT:
            raise ValueError(f"state['format'] = {scalars['format']!r}; this grainsim reads "
                             f"state format {STATE_FORMAT}")
        if scalars["left"] > self.n:
            raise ValueError(f"state['left'] = {scalars['left']} exceeds the {self.n} particles")
        if scalars["time"] < 0.0:
            raise ValueError(f"state['time'] = {scalars['time']!r} is negative")
        for key, mine in (("dt", self.dt), ("skin", self.skin)):
            if scalars[key] != mine:
                raise ValueError(f"state[{key!r}] = {scalars[key]!r} differs from this "
                                 f"simulation's {key} = {mine!r}; build it with "
                                 f"Simulation.from_state_dict")
        sizes = {"N": self.n, "W": len(self.box.walls), "K": len(self._outlets),
                 "J": len(self._insertions), "H": rolling, "U": self._meshes.n_vertices}
        arrays: dict[str, np.ndarray] = {}
        for key, (kind, shape) in _STATE_ARRAYS.items():
            if key not in state:  # a rolling key of a state without rolling history (H = 0)
                arrays[key] = np.zeros(tuple(sizes.get(d, d) for d in shape))
                continue
            value = state[key]
            if not isinstance(value, np.ndarray):
                raise ValueError(f"state[{key!r}] must be a NumPy array, got "
                                 f"{type(value).__name__}")
            # A plain array in native byte order: no mask hides a value from the checks,
            # and the kernels get the layout they were compiled for.
            value = np.asarray(value)
            if not value.dtype.isnative:
                value = value.astype(value.dtype.newbyteorder("="))
            if value.dtype.kind != kind or (kind != "b" and value.dtype.itemsize != 8):
                wanted = {"i": "int64", "f": "float64", "b": "bool"}[kind]
                raise ValueError(f"state[{key!r}] has dtype {value.dtype}, needs {wanted}")
            if key == "pairs" and value.ndim == 2:
                sizes["M"] = value.shape[0]
            if key == "mesh_contacts" and value.ndim == 2:
                sizes["C"] = value.shape[0]
            expected = tuple(sizes.get(s, s) if isinstance(s, str) else s for s in shape)
            if value.shape != expected:
                raise ValueError(f"state[{key!r}] has shape {value.shape}, needs {expected}")
            if kind == "f" and not np.all(np.isfinite(value)):
                raise ValueError(f"state[{key!r}] holds non-finite values")
            arrays[key] = value
        if not np.array_equal(arrays["ids"], np.arange(self.n)):
            raise ValueError("state['ids'] must be 0 .. N-1 (rows are in stable-id order)")
        if not np.array_equal(arrays["radii"], self.radii):
            raise ValueError("state['radii'] differ from this simulation's radii; build it "
                             "with Simulation.from_state_dict")
        if not np.array_equal(arrays["types"], self.types):
            raise ValueError("state['types'] differ from this simulation's types")
        if not np.array_equal(arrays["frozen"], self.frozen):
            raise ValueError("state['frozen'] differs from this simulation's frozen particles")
        removed_by, removed_step = arrays["removed_by"], arrays["removed_step"]
        if np.any((removed_by < -2) | (removed_by >= len(self._outlets))):
            raise ValueError(f"state['removed_by'] must hold -1 (present), -2 (an open face) "
                             f"or an outlet index < {len(self._outlets)}")
        if np.any((removed_by == -1) != (removed_step == -1)) or \
                np.any(removed_step > scalars["step_count"]) or np.any(removed_step < -1):
            raise ValueError("state['removed_step'] must be -1 exactly where removed_by is -1, "
                             "else a step <= step_count")
        if np.any(arrays["active"] != (removed_by == -1)):
            raise ValueError("state['active'] disagrees with state['removed_by'] (a particle "
                             "is present exactly when it was not removed)")
        # A particle present is in the box (one that left may be anywhere): the first
        # step would otherwise blame the time step for the overlap with a wall.
        x = arrays["positions"]
        outside = np.flatnonzero(arrays["active"] & ((x < self.box.lo) | (x > self.box.hi))
                                 .any(axis=1))
        if outside.size:
            k = int(outside[0])
            raise ValueError(f"state['positions'][{k}] = {x[k].tolist()} is outside the box "
                             f"lo={self.box.lo.tolist()} hi={self.box.hi.tolist()}, and "
                             f"particle {k} is active (present)")
        for key in ("insertion_inserted", "insertion_missed", "insertion_batches"):
            if np.any(arrays[key] < 0):
                raise ValueError(f"state[{key!r}] must hold counts >= 0")
        if np.any(arrays["insertion_masses"] < 0):
            raise ValueError("state['insertion_masses'] must hold masses >= 0")
        order = arrays["internal_order"]
        if not np.array_equal(np.sort(order), np.arange(self.n)):
            raise ValueError("state['internal_order'] is not a permutation of 0 .. N-1")
        for key in ("images", "verlet_reference_images"):
            if np.any(arrays[key][:, ~self._periodic] != 0):
                raise ValueError(f"state[{key!r}] must be 0 along non-periodic axes")
        shifts = arrays["pair_shifts"]
        if np.any(np.abs(shifts) > 1) or np.any(shifts[:, ~self._periodic] != 0):
            raise ValueError("state['pair_shifts'] must hold -1, 0 or 1 along periodic axes "
                             "and 0 along the others")
        pairs = arrays["pairs"]
        if len(pairs):
            if pairs.min() < 0 or pairs.max() >= self.n or np.any(pairs[:, 0] >= pairs[:, 1]):
                raise ValueError("state['pairs'] must hold stable ids 0 <= i < j < N")
            key = pairs[:, 0] * self.n + pairs[:, 1]
            if np.any(np.diff(key) <= 0):
                raise ValueError("state['pairs'] rows must be unique and sorted by (i, j)")
        self._meshes.validate_state(arrays, self.n)  # ---- meshes
        return arrays, scalars

    # ---- public state (input order) -------------------------------------------------
    def _stable(self, internal: np.ndarray) -> np.ndarray:
        out = np.empty_like(internal)
        out[self._ids] = internal
        return out

    def _internal_index(self) -> np.ndarray:
        """Internal index of every stable id, shape (N,) (the inverse of ``_ids``)."""
        return self._stable(np.arange(self.n, dtype=np.int64))

    @property
    @_on_host
    def positions(self) -> np.ndarray:
        """Centres (m), shape (N, 3), input order (a copy); in ``[lo, hi)`` on periodic axes."""
        return self._stable(self._x)

    @property
    @_on_host
    def images(self) -> np.ndarray:
        """Periodic image counters, shape (N, 3) int64, input order (LAMMPS' image flags).

        How many box lengths each particle has crossed along each periodic
        axis (+1 through the upper face); 0 on the other axes.
        """
        return self._stable(self._images)

    @property
    @_on_host
    def unwrapped_positions(self) -> np.ndarray:
        """Centres with the periodic wraps undone, ``positions + images * L`` (m), shape (N, 3)."""
        return self._stable(self._unwrapped(self._x, self._images))

    def _unwrapped(self, x: np.ndarray, images: np.ndarray) -> np.ndarray:
        out = x.copy()
        for a in np.flatnonzero(self._periodic):
            out[:, a] = x[:, a] + images[:, a] * self._lengths[a]
        return out

    def _second_images(self, second: np.ndarray, shifts: np.ndarray) -> np.ndarray:
        """Centres of ``second`` at their pair's image, ``x + s L`` (skipped where s = 0)."""
        x = self._x[second].copy()
        for a in np.flatnonzero(self._periodic):
            s = shifts[:, a]
            moved = s != 0
            x[moved, a] = x[moved, a] + s[moved] * self._lengths[a]
        return x

    @property
    @_on_host
    def velocities(self) -> np.ndarray:
        """Velocities (m/s), shape (N, 3), input order (a copy)."""
        return self._stable(self._v)

    @property
    @_on_host
    def angular_velocities(self) -> np.ndarray:
        """Angular velocities (rad/s), shape (N, 3), input order (a copy)."""
        return self._stable(self._w)

    @property
    @_on_host
    def forces(self) -> np.ndarray:
        """Total force on each particle at the current state (N), shape (N, 3)."""
        return self._stable(self._f)

    @property
    @_on_host
    def torques(self) -> np.ndarray:
        """Total torque on each particle (N m), shape (N, 3)."""
        return self._stable(self._t)

    @property
    @_on_host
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
    def frozen(self) -> np.ndarray:
        """Whether each particle is frozen (in contacts, never moving), shape (N,) bool."""
        return self._stable(self._frozen)

    @_on_host
    def frozen_force(self) -> np.ndarray:
        """Force (N) of the contacts and walls on the frozen particles together, shape (3,).

        Gravity is left out; summed over active frozen particles in stable-id
        order, from the forces of the last step.  Zero without frozen particles.
        """
        order = self._internal_index()
        pick = (self._frozen & self._active)[order]
        rows = order[pick]
        return (self._f[rows] - self._mass[rows, None] * self.gravity).sum(axis=0)

    @property
    @_on_host
    def n_active(self) -> int:
        """Number of particles still in the simulation."""
        return int(np.count_nonzero(self._active))

    def _dense_wall_springs(self) -> np.ndarray:
        """Wall history as a dense (N, W, 3 + H) array, internal order (a copy)."""
        return np.where(self._wall_flag[:, None, None], self._wall_buf, 0.0)

    @property
    @_on_host
    def wall_history(self) -> np.ndarray:
        """Tangential springs of particle–wall contacts (m), shape (N, W, 3), input order."""
        return np.ascontiguousarray(self._stable(self._dense_wall_springs())[:, :, :3])

    # ---- observables ------------------------------------------------------------------
    @_on_host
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
        pairs, history = self._once_per_state("contacts", self._touching_pairs)
        return pairs.copy(), history.copy()

    def _touching_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        pl = self._pairs
        order = pl.stable_order(self._ids)
        a, b = pl.first[order], pl.second[order]
        touch = (touching(self._x, self._radii, a, b, shifts=pl.shifts[order],
                          lengths=self._lengths)
                 & self._active[a] & self._active[b])
        pairs = np.stack([self._ids[a[touch]], pl.key_second[order][touch]], axis=1)
        return pairs, pl.history[order][touch][:, :3]

    @_on_host
    def contact_forces(self) -> ContactForces:
        """Forces, overlaps, contact points and branch vectors of every touching pair.

        Evaluated at the current state with the step's own kernel
        (:func:`grainsim.physics.contact_models.pair_forces`) in read-only mode:
        the tangential springs are read, never advanced, so the force law is
        exactly the engine's.  Velocities are the full-step velocities held
        after a step, so damping terms differ from those the step itself used
        (half-step velocities) by O(dt).

        Returns
        -------
        ContactForces
            Pairs as :meth:`contacts` (stable ids ``i < j``, sorted); see
            :class:`grainsim.observables.ContactForces` for every field.
        """
        self._setup()
        pl = self._pairs
        order, result = self._once_per_state("pair_forces", self._read_only_pair_forces)
        touch = order[result[order, PAIR_RATIO] >= 0.0]
        first, second = pl.first[touch], pl.second[touch]
        force = result[touch, PAIR_FORCE:PAIR_FORCE + 3]
        # Towards the image of ``second`` the pair touches through (periodic axes).
        branch = self._x[first] - self._second_images(second, pl.shifts[touch])
        distance = np.sqrt(np.einsum("ij,ij->i", branch, branch))
        normal_dir = branch / distance[:, None]
        normal = np.einsum("ij,ij->i", force, normal_dir)[:, None] * normal_dir
        overlap = (self._radii[first] + self._radii[second]) - distance
        point = self._x[first] - (self._radii[first] - 0.5 * overlap)[:, None] * normal_dir
        pairs = np.stack([self._ids[first], pl.key_second[touch]], axis=1).astype(np.int64)
        return ContactForces(pairs, normal, force - normal, overlap, point, branch,
                             np.ascontiguousarray(pl.shifts[touch]))

    def _read_only_pair_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """The pair kernel at the current state, springs read only: (stable order, rows)."""
        pl = self._pairs
        m = len(pl)
        result = empty_pair_result(m)
        # Visited and read in stable-id order (any order gives the same rows).
        order = pl.stable_order(self._ids)
        pair_forces(self._model_code, order, pl.first, pl.second, self._x, self._v, self._w,
                    self._radii, self._pair_masses(self._mass, self._inv_mass), self._types,
                    self._active, self._props, self.dt,
                    False, pl.history, np.empty((m, self._width)), result, pl.shifts,
                    self._lengths, self._rolling_code)
        return order, result

    def _wall_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Force of each wall on each particle (W, N, 3), touching flags (W, N); internal order."""
        self._setup()
        return self._once_per_state("walls", self._wall_contacts_now)

    def _wall_contacts_now(self) -> tuple[np.ndarray, np.ndarray]:
        n, walls = self.n, len(self.box.walls)
        forces = np.zeros((walls, n, 3))
        touch = np.zeros((walls, n), np.bool_)
        torque = np.empty((n, 3))
        scratch = np.empty((n, 1, self._width))
        touched = np.empty(n, np.bool_)
        springs = self._dense_wall_springs()
        for w in range(walls):
            history = np.ascontiguousarray(springs[:, w:w + 1, :])
            force = np.zeros((n, 3))  # only particles touching the wall are written
            ratio = np.full(n, -1.0)
            wall_forces_sparse(self._model_code, self._x, self._v, self._w, self._radii,
                               self._mass, self._types, self._active, self.box.lo, self.box.hi,
                               np.ascontiguousarray(self._wall_axis[w:w + 1]),
                               np.ascontiguousarray(self._wall_upper[w:w + 1]), self._props,
                               self.dt, False, np.any(history != 0.0, axis=(1, 2)), history,
                               touched, scratch, force, torque, ratio, self._rolling_code)
            forces[w] = force
            touch[w] = ratio >= 0.0
        return forces, touch

    def _wall_points(self, w: int) -> np.ndarray:
        """Contact points on wall ``w`` of every particle: centres projected on its plane."""
        points = self._x.copy()
        axis = self._wall_axis[w]
        points[:, axis] = self.box.hi[axis] if self._wall_upper[w] else self.box.lo[axis]
        return points

    @_on_host
    def wall_forces(self) -> WallForces:
        """Force and torque the particles exert on each wall face, at the current state.

        Each wall's force is the negated sum, over active particles in stable-id
        order, of that wall's force on them (gravity excluded): a bed of weight
        ``W`` at rest pushes the floor ``z-`` with ``(0, 0, -W)``.  Torques are
        about each face's centre.  Evaluated like :meth:`contact_forces`.

        Returns
        -------
        WallForces
            See :class:`grainsim.observables.WallForces`.
        """
        forces, touch = self._wall_contacts()
        order = self._internal_index()
        lo, hi = self.box.lo, self.box.hi
        walls = self.box.walls
        centre = np.tile(0.5 * (lo + hi), (len(walls), 1))
        force = np.zeros((len(walls), 3))
        torque = np.zeros((len(walls), 3))
        for w in range(len(walls)):
            axis = self._wall_axis[w]
            centre[w, axis] = hi[axis] if self._wall_upper[w] else lo[axis]
            on_particles = forces[w][order]
            force[w] = -on_particles.sum(axis=0)
            on_wall = -on_particles
            arm = self._wall_points(w)[order] - centre[w]
            torque[w] = np.cross(arm, on_wall).sum(axis=0)
        counts = np.empty(self.n, np.int64)
        counts[self._ids] = touch.sum(axis=0)
        return WallForces(tuple(walls), force, torque, centre,
                          touch.sum(axis=1).astype(np.int64), counts)

    @_on_host
    def stress(self, region: Any = None) -> Stress:
        """Love–Weber contact stress and kinetic stress over the box or a region (Pa).

        Compression is positive, as in soil mechanics.  Every particle–particle
        and particle–wall contact counts with the fraction of its branch
        segment (centre to centre, or wall contact point to centre) inside the
        region, which makes the result the exact average of the contact stress
        over the region; see :mod:`grainsim.observables`.  A region is
        half-open, ``lo <= x < hi``, so regions that tile the box split every
        contact and particle once (``sum sigma_k V_k = sigma V``); the box
        itself (``region=None``) is closed.

        Parameters
        ----------
        region : (lo, hi), optional
            Corners of an axis-aligned box (m).  Default: the simulation box.

        Returns
        -------
        Stress
            ``contact`` and ``kinetic`` (3, 3) tensors, their ``total``, the
            ``volume`` and ``region``.

        Raises
        ------
        ValueError
            When ``region`` is not a pair of finite 3-vectors with ``lo < hi``.
        """
        bounds = validate_region(region, self.box.lo, self.box.hi)
        closed = region is None  # the box's upper faces belong to it; a region's do not
        volume = float(np.prod(bounds[1] - bounds[0]))
        pairs = self.contact_forces()
        # Everything in stable-id order, so the sums do not depend on the internal order.
        order = self._internal_index()
        x = self._x[order]
        weights = self._branch_weights(self._second_images(order[pairs.pairs[:, 1]], pairs.shifts),
                                       x[pairs.pairs[:, 0]], bounds, closed)
        sigma = contact_stress(pairs.force, pairs.branch, weights, volume)
        forces, touch = self._wall_contacts()
        for w in range(len(self.box.walls)):
            rows = np.flatnonzero(touch[w][order])
            points = self._wall_points(w)[order][rows]
            weights = segment_fraction_inside(points, x[rows], bounds, closed_upper=closed)
            sigma = sigma + contact_stress(forces[w][order][rows], x[rows] - points, weights,
                                           volume)
        upper = (x <= bounds[1]) if closed else (x < bounds[1])
        inside = self._active[order] & np.all((x >= bounds[0]) & upper, axis=1)
        kinetic = kinetic_stress(self._mass[order][inside], self._v[order][inside], volume)
        return Stress(sigma, kinetic, volume, bounds)

    def _branch_weights(self, start: np.ndarray, x_first: np.ndarray, bounds: np.ndarray,
                        closed: bool) -> np.ndarray:
        """Fraction of each branch segment ``start -> x_first`` inside ``bounds``.

        ``start`` is the pair's second centre at its image (``x_j + s L``).

        Along periodic axes a segment that crosses a face is counted with all
        its pieces: the segment shifted by a box length along every subset of
        the axes it crosses (at most two cells per axis, as ``|branch| < L/2``).
        """
        weights = segment_fraction_inside(start, x_first, bounds, closed_upper=closed)
        if not self._periodic.any() or not len(start):
            return weights
        lo, hi = self.box.lo, self.box.hi
        crossing = []
        for a in np.flatnonzero(self._periodic):
            # Which way the segment leaves the box along a: -1 below lo, +1 above hi.
            out = np.where(start[:, a] < lo[a], -1, np.where(start[:, a] > hi[a], 1, 0))
            crossing.append((a, out))
        for subset in range(1, 1 << len(crossing)):
            offset = np.zeros_like(start)
            eligible = np.ones(len(start), np.bool_)
            for k, (a, out) in enumerate(crossing):
                if subset >> k & 1:
                    offset[:, a] = -out * self._lengths[a]
                    eligible &= out != 0
            rows = np.flatnonzero(eligible)
            if rows.size:
                weights[rows] += segment_fraction_inside(
                    start[rows] + offset[rows], x_first[rows] + offset[rows], bounds,
                    closed_upper=closed)
        return weights
    # ---- meshes ------------------------------------------------------------------------
    @property
    def meshes(self) -> tuple[Mesh, ...]:
        """The triangle-mesh walls, in the order given."""
        return self._meshes.meshes

    @property
    def mesh_names(self) -> tuple[str, ...]:
        """Each mesh's name (``mesh<k>`` when it has none)."""
        return self._meshes.names

    @_on_host
    def mesh_forces(self) -> dict[str, dict[str, Any]]:
        """Force and torque the particles exert on each mesh, at the last step.

        Returns
        -------
        dict
            ``{name: {"force": (3,), "torque": (3,), "point": (3,), "contacts": int}}``:
            force (N), torque (N m) about ``point`` (m): the rotation point
            (moving with any translation) for a rotating mesh, else the
            origin moved with the mesh.  Each contact's force acts on the mesh
            at the contact point ``c - (r - delta / 2) en``, negated; sums run
            over contacts in (stable particle id, triangle) order.
        """
        self._setup()
        force, torque, points = self._meshes.forces_on_meshes(self.time)
        counts = self._meshes.contact_counts()
        return {name: {"force": force[k], "torque": torque[k], "point": points[k],
                       "contacts": int(counts[k])}
                for k, name in enumerate(self._meshes.names)}

    def mesh_vertices(self, k: int | str) -> np.ndarray:
        """Vertices (m) of mesh ``k`` (index or name) at the current time, (V, 3)."""
        if isinstance(k, str):
            k = self._meshes.names.index(k)
        return self._meshes.meshes[k].vertices_at(self.time)

    @_on_host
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
        # Unwrapped, so that the potential of tilted gravity is continuous across faces.
        x = self._unwrapped(self._x, self._images)[order][act]
        inertia = 0.4 * m * self._radii[order][act] ** 2
        kinetic = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v)))
        rotational = 0.5 * float(np.sum(inertia * np.einsum("ij,ij->i", w, w)))
        potential = -float(np.sum(m * (x @ self.gravity)))
        pl = self._pairs
        _check_pair_list(pl, self.n)
        elastic = pair_elastic_energy(self._model_code, pl.first, pl.second,
                                      pl.stable_order(self._ids),
                                      self._x, self._radii, self._types, self._active,
                                      self._props, pl.history, pl.shifts, self._lengths)
        elastic += wall_elastic_energy(self._model_code, order, self._x, self._radii,
                                       self._types, self._active, self.box.lo, self.box.hi,
                                       self._wall_axis, self._wall_upper, self._props,
                                       self._dense_wall_springs())
        elastic += self._meshes.elastic_energy(self._model_code, order, self._x, self._radii,
                                               self._types, self._active, self.time)
        return {"kinetic": kinetic, "rotational": rotational, "potential": potential,
                "elastic": float(elastic),
                "total": kinetic + rotational + potential + float(elastic)}

    @_on_host
    def coordination_number(self) -> float:
        """Mean particle–particle contacts per active particle, ``2 K / N_active``."""
        n_active = self.n_active
        return 2.0 * len(self.contacts()[0]) / n_active if n_active else 0.0

    @property
    @_on_host
    def stats(self) -> dict[str, Any]:
        """Counters: steps, rebuilds, reorders, particles left, candidate pairs, contacts."""
        return {"steps": self.step_count, "rebuilds": self.rebuilds, "reorders": self.reorders,
                "left": self.left, "active": self.n_active,
                "candidate_pairs": len(self._pairs) if self._pairs is not None else 0,
                "contacts": int(len(self.contacts()[0])), "dt": self.dt, "skin": self.skin}

    # ---- outlets and removed particles ------------------------------------------------
    def add_outlet(self, outlet: Outlet) -> Outlet:
        """Attach an :class:`grainsim.Outlet`; from the next step on it removes particles.

        Returns the outlet.  An outlet without a name is called ``outlet<k>``.

        Raises
        ------
        ValueError
            When ``outlet`` is not an Outlet or its name is taken.
        """
        if not isinstance(outlet, Outlet):
            raise ValueError(f"not a grainsim.Outlet: {outlet!r}")
        if self.device == "cuda":
            raise NotImplementedError(_cuda_refusal(self.grid, [outlet], (), ()))
        name = outlet.name or f"outlet{len(self._outlets)}"
        if name in self._outlet_names:
            raise ValueError(f"an outlet named {name!r} is already attached")
        self._outlets.append(outlet)
        self._outlet_names.append(name)
        self._outlet_count = np.append(self._outlet_count, 0).astype(np.int64)
        self._outlet_mass = np.append(self._outlet_mass, 0.0)
        return outlet

    @property
    def outlets(self) -> tuple[tuple[str, Outlet], ...]:
        """The attached outlets as ``(name, outlet)`` pairs, in the order attached."""
        return tuple(zip(self._outlet_names, self._outlets))

    @_on_host
    def outlet_totals(self) -> dict[str, dict[str, float]]:
        """Particles and mass each outlet has removed so far.

        Returns
        -------
        dict
            ``{name: {"count": int, "mass": float (kg)}}``, in the order attached.
        """
        return {name: {"count": int(self._outlet_count[k]), "mass": float(self._outlet_mass[k])}
                for k, name in enumerate(self._outlet_names)}

    @_on_host
    def removed(self) -> Removed:
        """Every particle that has left (open faces and outlets), with its final state.

        Returns
        -------
        Removed
            Sorted by stable id; see :class:`grainsim.outlets.Removed`.  Its
            length plus :attr:`n_active` is :attr:`n`.
        """
        order = self._internal_index()
        by = self._removed_by[order]
        ids = np.flatnonzero(by != -1)
        rows = order[ids]
        steps = self._removed_step[rows]
        where = []
        for k, x in zip(by[ids], self._x[rows]):
            if k >= 0:
                where.append(self._outlet_names[k])
            else:  # the open face it crossed
                below, above = x < self.box.lo, x > self.box.hi
                axis = int(np.flatnonzero(below | above)[0])
                where.append("xyz"[axis] + ("-" if below[axis] else "+"))
        return Removed(ids.astype(np.int64), steps, steps * self.dt, self._x[rows].copy(),
                       self._v[rows].copy(), self._w[rows].copy(), self._radii[rows].copy(),
                       self._mass[rows].copy(), tuple(where))

    def _removals(self, positions: np.ndarray, active: np.ndarray, left: int
                  ) -> tuple[np.ndarray, np.ndarray] | None:
        """Rows removed by this step's drift (open faces) and outlets (deactivated here).

        Returns ``(rows, codes)`` in this step's internal order before any
        reorder, or None when nobody left.
        """
        rows, codes = [], []
        if left:
            gone = np.flatnonzero(self._active & ~active)
            rows.append(gone)
            codes.append(np.full(len(gone), -2, np.int64))
        if self._outlets:
            inside = np.empty(self.n, np.bool_)
            # Frozen particles stay put, in an outlet too: outlets take moving ones only.
            movable = active & ~self._frozen if self._any_frozen else active
            for k, outlet in enumerate(self._outlets):
                if mark_inside(positions, movable, outlet.lo, outlet.hi, inside):
                    hit = np.flatnonzero(inside)
                    active[hit] = False
                    movable[hit] = False
                    rows.append(hit)
                    codes.append(np.full(len(hit), k, np.int64))
        if not rows:
            return None
        return np.concatenate(rows), np.concatenate(codes)

    # ---- insertion --------------------------------------------------------------------
    def add_insertion(self, insertion: Insertion) -> Insertion:
        """Attach an :class:`grainsim.Insertion`; returns it.

        A batch due at the current step runs at once; later ones after the
        steps they are due at.  The default ``dt`` and ``skin`` only account
        for insertions passed to the constructor: attach smaller or larger
        particles later and choose ``dt`` and ``skin`` yourself.

        Raises
        ------
        ValueError
            When it is not an Insertion, its type is not a material index, its
            name is taken, its region lies outside the box, or it is attached
            to another simulation.
        """
        if not isinstance(insertion, Insertion):
            raise ValueError(f"not a grainsim.Insertion: {insertion!r}")
        if self.device == "cuda":
            raise NotImplementedError(_cuda_refusal(self.grid, (), [insertion], ()))
        if insertion.type >= len(self.materials):
            raise ValueError(f"insertion type {insertion.type} is not a material index in "
                             f"[0, {len(self.materials)})")
        self._attach_insertion(insertion)
        self._run_insertion(insertion)
        return insertion

    def _attach_insertion(self, insertion: Insertion) -> None:
        owner = getattr(insertion, "_owner", None)
        if owner is not None and owner() is not None and owner() is not self:
            raise ValueError(f"{insertion!r} is attached to another simulation; make one "
                             f"Insertion per simulation")
        name = insertion.name or f"insertion{len(self._insertions)}"
        if name in self._insertion_names:
            raise ValueError(f"an insertion named {name!r} is already attached")
        # Batches place centres in the region clipped to the box: none outside it.
        if np.any(np.minimum(insertion.hi, self.box.hi) <= np.maximum(insertion.lo,
                                                                      self.box.lo)):
            raise ValueError(f"insertion {name!r}: its region lo={insertion.lo.tolist()} "
                             f"hi={insertion.hi.tolist()} lies outside the box "
                             f"lo={self.box.lo.tolist()} hi={self.box.hi.tolist()}")
        insertion._owner = weakref.ref(self)
        insertion.density = float(self._densities[insertion.type])
        self._insertions.append(insertion)
        self._insertion_names.append(name)

    @property
    def insertions(self) -> tuple[tuple[str, Insertion], ...]:
        """The attached insertions as ``(name, insertion)`` pairs, in the order attached."""
        return tuple(zip(self._insertion_names, self._insertions))

    @_on_host
    def insertion_totals(self) -> dict[str, dict[str, float]]:
        """Per insertion: particles and mass inserted, particles missed so far.

        Returns
        -------
        dict
            ``{name: {"count": int, "mass": float (kg), "missed": int}}``.
        """
        return {name: {"count": i.inserted, "mass": i.inserted_mass, "missed": i.missed}
                for name, i in zip(self._insertion_names, self._insertions)}

    def _run_insertion(self, insertion: Insertion) -> None:
        """Run the batch of ``insertion`` due at the current step, if any."""
        if not insertion.due(self.step_count, self.dt):
            return
        t0 = time.perf_counter()
        act = self._active
        x, r, v = insertion.batch(self.dt, self.box.lo, self.box.hi, self._wall_axis,
                                  self._wall_upper, self._x[act], self._radii[act],
                                  self._periodic)
        # The rebuild after a batch is timed by its own phases (grid_build, ...).
        self.timings["insertion"] += time.perf_counter() - t0
        if len(r):
            self._append_particles(x, r, v, insertion.type)

    def _append_particles(self, x: np.ndarray, r: np.ndarray, v: np.ndarray,
                          type_index: int) -> None:
        """Add particles with the next stable ids, at the end of the internal order.

        Every per-particle array grows in place when its buffer has room and
        by half its size when not (amortised growth: no copy per insertion).
        The pair list is rebuilt over all particles, springs carried.
        """
        n0, k = self.n, len(r)
        n1 = n0 + k
        for name in _PARTICLE_ARRAYS:
            setattr(self, name, _grown(getattr(self, name), n1))
        spare = self._spare
        for name in _StepBuffers.__dataclass_fields__:
            setattr(spare, name, _grown(getattr(spare, name), n1))
        new = slice(n0, n1)
        mass = sphere_mass(r, self._densities[type_index])
        self._ids[new] = np.arange(n0, n1, dtype=np.int64)
        self._radii[new] = r
        self._mass[new] = mass
        self._inv_mass[new] = 1.0 / mass
        self._inv_inertia[new] = 1.0 / (0.4 * mass * r * r)
        self._types[new] = type_index
        self._frozen[new] = False
        self._x[new] = x
        self._images[new] = 0
        self._v[new] = v
        self._w[new] = 0.0
        # Placed clear of everything: gravity is the only force on them.
        self._f[new] = mass[:, None] * self.gravity
        self._t[new] = 0.0
        self._active[new] = True
        self._wall_buf[new] = 0.0
        self._wall_flag[new] = False
        self._removed_step[new] = -1
        self._removed_by[new] = -1
        self.n = n1
        if self._ready:
            self._meshes.grow(self._ids[new])  # the mesh candidate list is per particle too
            old = self._pairs
            old.start = np.concatenate([old.start, np.full(k, old.start[-1])])
            self._pairs = self._build(self._x, self._active, self._ids, self._radii, old,
                                      self._images, self._frozen)
            self.rebuilds += 1
        self._state_changed()

    def _state_changed(self) -> None:
        """Forget the kernel passes computed for the previous state."""
        self._observed.clear()

    def _once_per_state(self, name: str, compute: Callable[[], Any]) -> Any:
        """``compute()`` at most once per state: writers at one step share it."""
        if name not in self._observed:
            self._observed[name] = compute()
        return self._observed[name]

    # ---- writers ----------------------------------------------------------------------
    def add_writer(self, writer: Callable[[Simulation], Any],
                   trigger: Trigger | int = 1) -> Callable[[Simulation], Any]:
        """Run ``writer(sim)`` after every step at which ``trigger`` is active.

        Parameters
        ----------
        writer : callable
            :class:`grainsim.VTKWriter`, :class:`grainsim.LogWriter`,
            :class:`grainsim.CheckpointWriter` or any ``f(sim)``.  The state it
            reads is the state after that step.
        trigger : Trigger or int
            When it runs: a :class:`grainsim.Periodic` (or any
            :class:`grainsim.triggers.Trigger`); an int ``k`` means
            ``Periodic(k)``.

        Returns
        -------
        The writer (so ``log = sim.add_writer(LogWriter(...), ...)`` works).

        Writers run in the order they were added.  One that raises stops
        :meth:`run` with a :class:`WriterError` chaining its exception; the
        simulation keeps the state of the step just completed.
        """
        if not callable(writer):
            raise ValueError(f"writer must be callable, got {writer!r}")
        if isinstance(trigger, (int, np.integer)) and not isinstance(trigger, bool):
            trigger = Periodic(int(trigger))
        if not isinstance(trigger, Trigger):
            raise ValueError(f"trigger must be a grainsim Trigger (e.g. grainsim.Periodic(100)) "
                             f"or an integer period, got {trigger!r}")
        if type(trigger).active is Trigger.active:
            raise ValueError(f"trigger {trigger!r} ({type(trigger).__name__}) does not define "
                             f"active(step): a Trigger subclass must say at which steps its "
                             f"writer runs")
        self._writers.append(WriterEntry(writer, trigger))
        return writer

    def remove_writer(self, writer: Callable[[Simulation], Any]) -> None:
        """Detach ``writer`` (every entry of it).

        Raises
        ------
        ValueError
            When it is not attached.
        """
        kept = [entry for entry in self._writers if entry.writer is not writer]
        if len(kept) == len(self._writers):
            raise ValueError(f"{writer!r} is not attached to this simulation")
        self._writers = kept

    @property
    def writers(self) -> tuple[WriterEntry, ...]:
        """The attached writers with their triggers, in the order they run."""
        return tuple(self._writers)

    def fire_writers(self, force: bool = False) -> None:
        """Run the writers whose trigger is active at the current step (all if ``force``).

        :meth:`run` calls this after every step.  Call it yourself for outputs
        at the start of a run (step 0) or at its end; with ``force``, a writer
        that already ran at this step is not run twice.

        Raises
        ------
        WriterError
            When a writer raises (its exception chained).
        TypeError
            When a trigger's ``active(step)`` returns something other than a
            bool (naming the trigger and its writer).
        """
        step = self.step_count
        t0 = time.perf_counter()
        try:
            for entry in self._writers:
                if entry.last_step == step or not (force or _trigger_active(entry, step)):
                    continue
                try:
                    entry.writer(self)
                except Exception as error:
                    raise WriterError(f"writer {entry.writer!r} raised at step {step}: "
                                      f"{error}; the simulation keeps the state of step "
                                      f"{step}", step, entry.writer) from error
                entry.last_step = step
        finally:
            self.timings["writers"] += time.perf_counter() - t0

    # ---- the loop ---------------------------------------------------------------------
    def run(self, steps: int) -> Simulation:
        """Advance ``steps`` time steps, running the writers after each; returns ``self``.

        Raises
        ------
        SimulationError
            When a step produces a non-finite state or an overlap beyond
            ``max_overlap``, or a sphere's centre passes through a mesh triangle
            in one step; the state before that step is kept.
        WriterError
            When a writer raises; the state of the step it ran after is kept.
        TypeError
            When a trigger's ``active(step)`` does not return a bool (the
            state of the step it was asked after is kept).
        """
        if isinstance(steps, bool) or not (isinstance(steps, (int, np.integer)) and steps >= 0):
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        count = self.threads
        if count is None and self.n < SERIAL_BELOW:
            count = 1
        if self.device == "cpu" and self._device is not None:
            # A DeviceStep ran this CPU simulation: continue from its state, here.
            if self._host_stale:
                self._sync_host()
            self._device = None
        with thread_count(count):
            self._setup()
            step = self._step if self.device == "cpu" else self._device_step().step
            writers = self._writers
            for _ in range(int(steps)):
                step()
                if writers:
                    self.fire_writers()
        return self

    def _build(self, positions: np.ndarray, active: np.ndarray, ids: np.ndarray,
               radii: np.ndarray, old: PairList | None, images: np.ndarray,
               frozen: np.ndarray,
               search: Callable[[np.ndarray, np.ndarray], Any] | None = None) -> PairList:
        """New pair list over the active particles, history carried from ``old``.

        Pairs of two frozen particles are left out (as LAMMPS' ``neigh_modify
        exclude``): neither moves, so their force would change nothing.
        ``search(x, r)`` finds the candidate pairs of the active particles
        (default :meth:`_search_pairs`; the device passes its own, which must
        give the same :class:`~grainsim.contact.Contacts`).
        """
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
            found = (search or self._search_pairs)(sub_x, sub_r)
            local_pairs, shifts = found.pairs, found.shifts
            build = float(found.stats.get("build_seconds", 0.0))
            if self._any_frozen:
                local_pairs, shifts = _without_frozen_pairs(local[local_pairs], frozen,
                                                            local_pairs, shifts)
        else:
            local_pairs, shifts = np.empty((0, 2), np.int64), np.empty((0, 3), np.int64)
            build = 0.0
        t1 = time.perf_counter()
        timings["grid_build"] += build
        timings["pair_search"] += (t1 - t0) - build
        pl = build_pair_list(local_pairs, local, ids, positions.copy(), shifts, images.copy(),
                             self._lengths, self._width)
        if old is not None and len(pl) and len(old):
            # The old list is in the internal order of before this step (self._ids).
            carry_history(old.start, old.key_second, old.history, self._internal_index(),
                          pl.start, pl.key_second, ids, pl.history)
        timings["history"] += time.perf_counter() - t1
        return pl

    def _search_pairs(self, positions: np.ndarray, radii: np.ndarray) -> Any:
        """Candidate pairs (within the skin) of these particles, on the CPU."""
        return find_contacts(positions, radii, grid=self.grid, cell_size=self.cell_size,
                             margin=self.skin, box=(self.box.lo, self.box.hi),
                             periodic=self._periodic)

    def _history_out(self, m: int) -> np.ndarray:
        """The history buffer not holding the committed history, at least ``m`` rows."""
        spare = 1 - self._history_current
        if self._history_buffers[spare].shape[0] < m:
            self._history_buffers[spare] = np.empty((max(m + m // 4, 64), self._width))
        return self._history_buffers[spare][:m]

    def _commit_history(self, pairs: PairList, history_out: np.ndarray) -> None:
        pairs.history = history_out
        self._history_current = 1 - self._history_current

    def _pair_masses(self, masses: np.ndarray, inv_mass: np.ndarray) -> np.ndarray:
        """Masses as the pair kernel sees them: infinite for frozen particles (``m*`` of a
        contact with one is the other's mass, as LAMMPS' and LIGGGHTS' ``fix freeze``)."""
        if not self._any_frozen:
            return masses
        return np.where(inv_mass == 0.0, np.inf, masses)

    def _forces(self, positions, velocities, omegas, active, ids, radii, masses, inv_mass,
                inv_inertia, types, pairs: PairList, history_out, wall_flag_in, wall_in,
                wall_flag_out, wall_out, update: bool, forces, torques, kick: bool,
                new_velocities, new_omegas, t: float = 0.0) -> int:
        """Wall forces, pair forces (each pair once), then the per-particle sum and kick.

        Returns the bad particle's stable id, or N.
        """
        timings = self.timings
        t0 = time.perf_counter()
        _check_pair_list(pairs, positions.shape[0])
        wall_forces_sparse(self._model_code, positions, velocities, omegas, radii, masses,
                           types, active, self.box.lo, self.box.hi, self._wall_axis,
                           self._wall_upper, self._props, self.dt, update, wall_flag_in,
                           wall_in, wall_flag_out, wall_out, self._wall_force,
                           self._wall_torque, self._wall_ratio, self._rolling_code)
        t1 = time.perf_counter()
        if self._meshes:  # ---- meshes, added to the walls' per-particle totals
            timings["walls"] += t1 - t0
            self._meshes.add_forces(self._model_code, positions, velocities, omegas, radii,
                                    masses, types, active, ids, pairs, t, self.dt, update,
                                    wall_flag_out, wall_out, self._wall_force,
                                    self._wall_torque, self._wall_ratio, timings)
            t0 = t1 = time.perf_counter()
        result, order = pairs.force_scratch(radii)
        pair_forces(self._model_code, order, pairs.first, pairs.second, positions, velocities,
                    omegas, radii, self._pair_masses(masses, inv_mass), types, active,
                    self._props, self.dt, update,
                    pairs.history, history_out, result, pairs.shifts, self._lengths,
                    self._rolling_code)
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
        self._pairs = self._build(self._x, self._active, self._ids, self._radii, None,
                                  self._images, self._frozen)
        self.rebuilds += 1
        spare = self._spare
        wall_out, flag_out = spare.wall_springs, spare.wall_flag
        history_out = self._history_out(len(self._pairs))
        bad = self._forces(self._x, self._v, self._w, self._active, self._ids, self._radii,
                           self._mass, self._inv_mass, self._inv_inertia, self._types,
                           self._pairs, history_out, self._wall_flag, self._wall_buf,
                           flag_out, wall_out, False, self._f, self._t, False, self._v,
                           self._w, t=self.time)
        if bad < self.n:
            self._meshes.discard()
            self._pairs = None
            raise SimulationError(f"the initial state is not sound at particle {bad}",
                                  0, bad)
        self._commit_history(self._pairs, history_out)
        self._meshes.commit()
        spare.wall_springs, spare.wall_flag = self._wall_buf, self._wall_flag
        self._wall_buf, self._wall_flag = wall_out, flag_out
        self._ready = True
        self._state_changed()

    def _step(self) -> None:
        timings = self.timings
        t0 = time.perf_counter()
        spare = self._spare
        x2, v2, w2, f2, t2 = (spare.positions, spare.velocities, spare.omegas, spare.forces,
                              spare.torques)
        active2, wall_out, flag_out = spare.active, spare.wall_springs, spare.wall_flag
        vh, wh, images2 = spare.half_velocities, spare.half_omegas, spare.images
        moved, left, wrapped = kick_drift(
            self._x, self._v, self._w, self._f, self._t, self._inv_mass, self._inv_inertia,
            self._active, self.dt, self.box.lo, self.box.hi, self._open, self._pairs.reference,
            x2, vh, wh, active2, self._periodic, self._lengths, self._images,
            self._pairs.reference_images, images2)
        if self._meshes:  # through a triangle in one step: no overlap would show it
            crossed = self._meshes.crossing(self._x, x2, self._radii, self._active, self._ids,
                                            self.max_overlap, (self.step_count + 1) * self.dt)
            if crossed is not None:
                row, tri, travel = crossed
                step = self.step_count + 1
                bad = int(self._ids[row])
                raise SimulationError(
                    f"step {step}: particle {bad} has passed through "
                    f"{self._meshes.triangle_name(tri)} in one step (it moved {travel:.3g} m, "
                    f"more than 2 * (1 - max_overlap={self.max_overlap}) of its radius; "
                    f"time step dt={self.dt:g} too large?); the simulation keeps the state "
                    f"before this step", step, bad)
        removals = self._removals(x2, active2, left) if (left or self._outlets) else None
        removed_step, removed_by = self._removed_step, self._removed_by
        outlet_count, outlet_mass = self._outlet_count, self._outlet_mass
        if removals is not None:
            rows, codes = removals
            removed_step, removed_by = removed_step.copy(), removed_by.copy()
            removed_step[rows] = self.step_count + 1
            removed_by[rows] = codes
            outlet_count, outlet_mass = outlet_count.copy(), outlet_mass.copy()
            for k in range(len(self._outlets)):
                taken = rows[codes == k]
                if taken.size:  # summed in stable-id order: independent of the layout
                    outlet_count[k] += taken.size
                    outlet_mass[k] += float(np.sum(self._mass[taken[np.argsort(
                        self._ids[taken])]]))
        timings["integration"] += time.perf_counter() - t0

        ids, radii, mass, types = self._ids, self._radii, self._mass, self._types
        frozen = self._frozen
        inv_mass, inv_inertia = self._inv_mass, self._inv_inertia
        wall_in, flag_in = self._wall_buf, self._wall_flag
        pairs = self._pairs
        reordered = False
        rebuild = self.skin == 0.0 or moved > (0.5 * self.skin) ** 2 * _SKIN_SLACK
        if rebuild:
            if self._reorder_due():
                t0 = time.perf_counter()
                perm = self._locality_order(x2, active2)
                ids, radii, mass, types = ids[perm], radii[perm], mass[perm], types[perm]
                frozen = frozen[perm]
                x2, vh, wh, active2 = x2[perm], vh[perm], wh[perm], active2[perm]
                images2 = images2[perm]
                inv_mass, inv_inertia = inv_mass[perm], inv_inertia[perm]
                wall_in, flag_in = wall_in[perm], flag_in[perm]
                removed_step, removed_by = removed_step[perm], removed_by[perm]
                reordered = True
                timings["reorder"] += time.perf_counter() - t0
            pairs = self._build(x2, active2, ids, radii, self._pairs, images2, frozen)
        elif wrapped:
            # The same pairs, seen from the wrapped positions (undone if the step fails).
            apply_wraps(self._images, images2, pairs.neighbor_start, pairs.neighbor_entry,
                        pairs.shifts)

        history_out = self._history_out(len(pairs))
        bad = self._forces(x2, vh, wh, active2, ids, radii, mass, inv_mass, inv_inertia, types,
                           pairs, history_out, flag_in, wall_in, flag_out, wall_out, True,
                           f2, t2, True, v2, w2, t=(self.step_count + 1) * self.dt)
        if bad < self.n:
            if wrapped and not rebuild:
                apply_wraps(images2, self._images, pairs.neighbor_start, pairs.neighbor_entry,
                            pairs.shifts)
            self._meshes.discard()
            raise self._failure(bad, x2, v2, w2, ids, active2)

        # ---- commit ----------------------------------------------------------------
        self._spare = _StepBuffers(self._x, self._v, self._w, self._f, self._t, self._active,
                                   self._wall_buf, self._wall_flag, vh, wh,
                                   self._images if not reordered else spare.images)
        self._x, self._v, self._w, self._f, self._t = x2, v2, w2, f2, t2
        self._images = images2
        self._active, self._wall_buf, self._wall_flag = active2, wall_out, flag_out
        if reordered:
            self._ids, self._radii, self._mass, self._types = ids, radii, mass, types
            self._frozen = frozen
            self._inv_mass, self._inv_inertia = inv_mass, inv_inertia
            self.reorders += 1
        self._removed_step, self._removed_by = removed_step, removed_by
        self._outlet_count, self._outlet_mass = outlet_count, outlet_mass
        self._commit_history(pairs, history_out)
        self._meshes.commit()
        self._pairs = pairs
        if rebuild:
            self.rebuilds += 1
        self.left += int(left)
        self.step_count += 1
        self.time = self.step_count * self.dt
        self._state_changed()
        for insertion in self._insertions:
            self._run_insertion(insertion)

    # ---- the device seam: what grainsim.gpu.step.DeviceStep reads and writes ---------
    # A device step keeps the state below on the device; the host keeps the
    # particle constants, the counters and the removal records up to date at
    # every commit, and gets the state back through _adopt_device_state.
    def _device_step(self) -> Any:
        """The :class:`~grainsim.gpu.step.DeviceStep` holding the state (made on first use)."""
        if self._device is None:
            from .gpu.step import DeviceStep

            DeviceStep(self)  # attaches itself
        return self._device

    def _attach_device(self, step: Any) -> None:
        """``step`` (a DeviceStep, the host's state uploaded) holds the state from now on."""
        self._device = step

    def _sync_host(self) -> None:
        """Bring the device's state to the host (``device="cuda"``, when behind)."""
        self._device.download()
        self._host_stale = False   # only once the download has succeeded

    def _reorder_due(self) -> bool:
        """Whether this rebuild renumbers the particles in cell order (CPU and device)."""
        return bool(self.reorder_every) and self.rebuilds % self.reorder_every == 0

    def _device_state(self) -> dict[str, np.ndarray]:
        """The state a step replaces, internal order (``f``, ``t``: the last step's)."""
        return {"x": self._x, "v": self._v, "w": self._w, "f": self._f, "t": self._t,
                "active": self._active, "images": self._images, "wall_buf": self._wall_buf,
                "wall_flag": self._wall_flag}

    def _device_particles(self, perm: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Per-particle constants in internal order (permuted by ``perm`` if given)."""
        out = {"ids": self._ids, "radii": self._radii, "mass": self._mass,
               "pair_mass": self._pair_masses(self._mass, self._inv_mass),
               "inv_mass": self._inv_mass, "inv_inertia": self._inv_inertia,
               "types": self._types}
        return out if perm is None else {k: v[perm] for k, v in out.items()}

    def _device_constants(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays and scalars every step reads, none of them per particle."""
        arrays = {"props": self._props, "lo": self.box.lo, "hi": self.box.hi,
                  "wall_axis": self._wall_axis, "wall_upper": self._wall_upper,
                  "open": self._open, "periodic": self._periodic, "lengths": self._lengths,
                  "gravity": self.gravity}
        scalars = {"model": self._model_code, "rolling": self._rolling_code, "dt": self.dt,
                   "max_overlap": self.max_overlap, "every_step": self.skin == 0.0,
                   "threshold": (0.5 * self.skin) ** 2 * _SKIN_SLACK,
                   "periodic": bool(self._periodic.any())}
        return arrays, scalars

    @_on_host
    def _device_pairs(self) -> PairList:
        """The pair list of the state, set up; the host's copy of the state made current
        (what a new DeviceStep uploads)."""
        self._setup()
        return self._pairs

    def _device_rebuild(self, x: np.ndarray, active: np.ndarray, images: np.ndarray,
                        search: Callable[[np.ndarray, np.ndarray], Any]
                        ) -> tuple[np.ndarray | None, PairList]:
        """The CPU step's rebuild, nothing committed: ``(perm, pairs)``.

        ``perm`` is the locality reorder due at this rebuild (None if none); the
        new list is over ``x[perm]`` (or ``x``), without history: the device
        carries it over.
        """
        ids, radii, frozen, perm = self._ids, self._radii, self._frozen, None
        if self._reorder_due():
            t0 = time.perf_counter()
            perm = self._locality_order(x, active)
            x, active, images = x[perm], active[perm], images[perm]
            ids, radii, frozen = ids[perm], radii[perm], frozen[perm]
            self.timings["reorder"] += time.perf_counter() - t0
        return perm, self._build(x, active, ids, radii, None, images, frozen, search=search)

    def _commit_device_step(self, perm: np.ndarray | None, left_rows: np.ndarray | None,
                            rebuilt: bool, left: int) -> None:
        """Commit a sound device step on the host: constants, removals, counters.

        ``left_rows``: internal rows (before ``perm``) that left through an open face.
        """
        removed_step, removed_by = self._removed_step, self._removed_by
        if left_rows is not None:
            removed_step, removed_by = removed_step.copy(), removed_by.copy()
            removed_step[left_rows] = self.step_count + 1
            removed_by[left_rows] = -2
        if perm is not None:
            removed_step, removed_by = removed_step[perm], removed_by[perm]
            self._ids, self._radii, self._mass = self._ids[perm], self._radii[perm], \
                self._mass[perm]
            self._types, self._frozen = self._types[perm], self._frozen[perm]
            self._inv_mass, self._inv_inertia = self._inv_mass[perm], self._inv_inertia[perm]
            self.reorders += 1
        self._removed_step, self._removed_by = removed_step, removed_by
        if rebuilt:
            self.rebuilds += 1
        self.left += int(left)
        self.step_count += 1
        self.time = self.step_count * self.dt
        self._host_stale = True
        self._state_changed()

    def _adopt_device_state(self, state: Mapping[str, np.ndarray],
                            wall_totals: Mapping[str, np.ndarray], pairs: PairList) -> None:
        """Take the device's state (host copies of :meth:`_device_state`'s arrays), the
        walls' per-particle totals (``force``, ``torque``, ``ratio``) and the pair list
        with its committed history and results."""
        self._x, self._v, self._w = state["x"], state["v"], state["w"]
        self._f, self._t, self._active = state["f"], state["t"], state["active"]
        self._images, self._wall_buf = state["images"], state["wall_buf"]
        self._wall_flag = state["wall_flag"]
        self._wall_force, self._wall_torque = wall_totals["force"], wall_totals["torque"]
        self._wall_ratio = wall_totals["ratio"]
        self._pairs = pairs
        self._history_buffers[self._history_current] = pairs.history
        self._state_changed()

    def _locality_order(self, positions: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Permutation sorting particles by grid cell (inactive ones last)."""
        if self.n == 0:
            return np.empty(0, np.int64)
        cell = 2.0 * float(self._radii.max()) + self.skin
        lo = self.box.lo
        shape = np.maximum(np.ceil((self.box.hi - lo) / cell).astype(np.int64), 1)
        keys = np.empty(self.n, np.int64)
        cell_keys_active(positions, active, lo, cell, shape[0], shape[1], shape[2], keys)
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


#: The constructor's keyword arguments with their defaults (``material``: None, which
#: the constructor refuses): what :meth:`Simulation.from_state_dict` fills in.
_CONSTRUCTOR_DEFAULTS = {
    name: (None if p.default is inspect.Parameter.empty else p.default)
    for name, p in inspect.signature(Simulation.__init__).parameters.items()
    if p.kind is inspect.Parameter.KEYWORD_ONLY}
