"""The DEM step of a :class:`~grainsim.Simulation` on the device, state kept there.

:class:`DeviceStep` is what ``Simulation(..., device="cuda")`` steps with: it
copies the simulation's state to the device once, runs steps there with the
kernels of :mod:`grainsim.gpu.step_kernels` (the CPU physics source), and gives
the state back on :meth:`DeviceStep.download`, which the simulation calls
when its state is read (``sim.positions``, ``state_dict()``, observables,
writers, checkpoints).  A step copies back three integer flags (particles
beyond the Verlet-skin threshold, particles leaving, particles wrapped) and
the bad-particle id; nothing else crosses unless one of them asks for it.

It talks to the simulation's engine only through the seam of
:mod:`grainsim.engine.device` (the state a step replaces, the particle
constants of the registry, the constants, the rebuild, the commit and the
adoption of the device's state): the host keeps the particle constants,
counters and removal records, committed at every sound step.  It imports the
engine, never :mod:`grainsim.simulation`.

A pair-list rebuild (when the skin test asks for one) runs partly on the
host: the new positions come to the host; the locality reorder (every
``reorder_every`` rebuilds), the removal of frozen-frozen pairs and the pair
list's CSR assembly (:func:`~grainsim.physics.history.build_pair_list`) run
there, as on the CPU; the pair search itself runs on the device
(:func:`grainsim.find_contacts` with ``device="cuda"``, the same pairs as the
CPU's search, bit for bit) except with periodic axes, which the device search
does not handle yet (then the CPU's search runs).  The new list goes to the
device, where the ``carry`` kernel carries the history over.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from ..engine import device as seam
from ..engine.engine import Engine
from ..physics.contact_models import empty_pair_result
from ..physics.history import PairList, apply_wraps
from .arrays import as_device, empty
from .availability import require_cuda
from .kernels import launch_config
from .step_kernels import FLAG_EXCEEDED, FLAG_LEFT, FLAG_WRAPPED
from .step_kernels import carry as carry_kernel
from .step_kernels import gather as gather_kernel
from .step_kernels import kick_drift as kick_drift_kernel
from .step_kernels import pairs as pairs_kernel
from .step_kernels import walls as walls_kernel

__all__ = ["DeviceStep"]

#: Per-particle arrays of the step (internal order) kept on the device, double
#: buffered: a step writes the spare set and commits by swapping.
_STATE = seam.DEVICE_STATE
#: Phases :meth:`DeviceStep.phase_seconds` reports, in step order.
PHASES = ("integration", "rebuild", "walls", "pairs", "gather")
#: The kernels a step launches with ``threads_per_block``.
_KERNELS = (kick_drift_kernel, walls_kernel, pairs_kernel, gather_kernel, carry_kernel)
#: Pair-list arrays on the device.
_PAIRS = ("first", "second", "key_second", "start", "neighbor_start", "neighbor_entry",
          "shifts", "reference", "reference_images")


class DeviceStep:
    """A :class:`~grainsim.Simulation` stepped on the CUDA device (or its simulator).

    Parameters
    ----------
    sim : Simulation
        Set up here if it is not yet (its initial forces on the CPU).  The
        ``DeviceStep`` then holds its state: while it runs, the host copy is
        behind, and reading the simulation (its properties, ``state_dict()``,
        observables) downloads it first, as :meth:`download` does.  A
        ``device="cuda"`` simulation makes its own; running a CPU one
        (``sim.run``) continues on the CPU from the downloaded state.
    threads_per_block : int
        CUDA block size of every launch: at most the limit of each kernel of
        the step (:attr:`~grainsim.gpu.kernels.Kernel.max_threads`: 512 for
        ``kick_drift``, ``walls`` and ``pairs``, whose registers allow no more
        than 544 to 800 on a GPU; lower if the driver says so).  Every accepted
        value gives the same bits.

    Raises
    ------
    NotImplementedError
        For features not on the device yet: meshes, insertions, outlets, grids
        other than ``center`` and ``overlap``.
    ValueError
        If ``threads_per_block`` is not an integer in [1, 1024], or is more
        than a kernel of the step accepts (the message names the kernel and
        its limit).
    CudaUnavailableError
        Without numba-cuda, a driver or a GPU.
    """

    def __init__(self, sim: Any, threads_per_block: int = 128) -> None:
        engine = getattr(sim, "engine", None)
        if not isinstance(engine, Engine):
            raise ValueError(f"sim must be a Simulation, got {type(sim).__name__}")
        if isinstance(threads_per_block, bool) or not (
                isinstance(threads_per_block, (int, np.integer)) and
                1 <= threads_per_block <= 1024):
            raise ValueError(f"threads_per_block must be an integer in [1, 1024], got "
                             f"{threads_per_block!r}")
        refused = seam.cuda_refusal(sim.grid, sim.outlets, sim.insertions, sim.meshes)
        if refused:
            raise NotImplementedError(f"DeviceStep: {refused}")
        self._check_threads(int(threads_per_block), device=False)
        require_cuda("DeviceStep")
        self._check_threads(int(threads_per_block), device=True)
        from numba import cuda

        self._cuda = cuda
        self.sim = sim
        self.engine = engine
        self.threads_per_block = int(threads_per_block)
        seam.host_current(engine)  # (set up at construction: initial forces, CPU)
        pairs = engine.pairs
        self._d: dict[str, Any] = {}
        self._spare: dict[str, Any] = {}
        for name, value in seam.state(engine).items():
            self._d[name] = as_device(value)
            self._spare[name] = empty(value.shape, value.dtype)  # written before read
        self._upload_particles(seam.particle_constants(engine))
        n = engine.n
        for name, shape in (("half_v", (n, 3)), ("half_w", (n, 3)), ("wall_force", (n, 3)),
                            ("wall_torque", (n, 3)), ("wall_ratio", (n,))):
            self._d[name] = empty(shape, np.float64)
        arrays, self._scalars = seam.constants(engine)
        for name, value in arrays.items():
            self._d[name] = as_device(value)
        self._flags = as_device(np.zeros(3, np.int64))
        self._bad = as_device(np.zeros(1, np.int64))
        self._pairs = pairs
        self._upload_pairs(pairs, pairs.history)
        self._events: list[tuple[str, Any, Any]] | None = None
        engine.stepper = self

    @staticmethod
    def _check_threads(threads: int, device: bool) -> None:
        """Refuse ``threads`` per block above a step kernel's limit (see ``__init__``)."""
        for kernel in _KERNELS:
            try:
                kernel.check_threads(threads, device=device)
            except ValueError as error:
                raise ValueError(f"threads_per_block={threads}: {error}") from None

    # ---- timing (benchmarks) ----------------------------------------------------------
    def time_phases(self, enabled: bool = True) -> None:
        """Record CUDA events around each phase of every step from now on (or stop)."""
        self._events = [] if enabled else None

    @contextmanager
    def _phase(self, name: str) -> Iterator[None]:
        if self._events is None:
            yield
            return
        start, stop = self._cuda.event(), self._cuda.event()
        start.record()
        yield
        stop.record()
        self._events.append((name, start, stop))

    def phase_seconds(self) -> dict[str, float]:
        """Seconds per phase of :data:`PHASES` since :meth:`time_phases` (or the last
        call), from CUDA events; the host work of a rebuild is inside ``rebuild``."""
        out = dict.fromkeys(PHASES, 0.0)
        if self._events:
            self._events[-1][2].synchronize()
            for name, start, stop in self._events:
                out[name] += start.elapsed_time(stop) / 1e3
            self._events.clear()
        return out

    def device_bytes(self) -> int:
        """Bytes of every array the step keeps on the device (state, spares, pair list)."""
        return int(sum(a.nbytes for a in (*self._d.values(), *self._spare.values())))

    # ---- transfers --------------------------------------------------------------------
    def _upload_particles(self, particles: dict[str, np.ndarray]) -> None:
        self._ids = particles["ids"]  # host copy: the failure message's stable ids
        for name, value in particles.items():
            self._d[name] = as_device(value)

    def _upload_pairs(self, pairs: PairList, history: Any) -> None:
        """Make ``pairs`` the device's list; ``history`` (host or device) its history."""
        for name in _PAIRS:
            self._d[name] = as_device(getattr(pairs, name))
        self._d["history"] = as_device(history)
        self._d["history_out"] = empty(pairs.history.shape, pairs.history.dtype)
        self._d["result"] = as_device(empty_pair_result(len(pairs)))

    def download(self) -> Any:
        """Write the device state into the simulation and return it."""
        d = self._d
        state = {name: d[name].copy_to_host() for name in _STATE}
        walls = {name: d[f"wall_{name}"].copy_to_host() for name in ("force", "torque", "ratio")}
        pairs = self._pairs
        pairs.history = d["history"].copy_to_host()
        pairs.shifts = d["shifts"].copy_to_host()
        pairs.pair_result = d["result"].copy_to_host()
        seam.adopt_state(self.engine, state, walls, pairs)
        return self.sim

    # ---- stepping ---------------------------------------------------------------------
    def _launch(self, kernel: Any, count: int, *args: Any) -> None:
        if count:
            kernel[launch_config(count, self.threads_per_block)](*args)

    def run(self, steps: int) -> DeviceStep:
        """Advance ``steps`` time steps on the device; returns ``self``.

        Raises
        ------
        SimulationError
            As :meth:`Simulation.run`: the state before the failing step is kept
            (on the device; :meth:`download` gives it).
        """
        if isinstance(steps, bool) or not (isinstance(steps, (int, np.integer)) and steps >= 0):
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        for _ in range(int(steps)):
            self.step()
        return self

    def step(self) -> None:
        """One time step (the simulation's counters committed when it is sound)."""
        e, d, o, sc = self.engine, self._d, self._spare, self._scalars
        n = e.n
        with self._phase("integration"):
            self._flags.copy_to_device(np.zeros(3, np.int64))
            self._launch(kick_drift_kernel, n, d["x"], d["v"], d["w"], d["f"], d["t"],
                         d["inv_mass"], d["inv_inertia"], d["active"], sc["dt"], d["lo"],
                         d["hi"], d["open"], d["reference"], o["x"], d["half_v"], d["half_w"],
                         o["active"], d["periodic"], d["lengths"], d["images"],
                         d["reference_images"], o["images"], sc["threshold"], self._flags)
            flags = self._flags.copy_to_host()
        removed = None
        if flags[FLAG_LEFT]:
            # Rows that left in this step (the open-face code -2), internal order.
            removed = np.flatnonzero(d["active"].copy_to_host() & ~o["active"].copy_to_host())
        rebuild = sc["every_step"] or flags[FLAG_EXCEEDED] > 0
        wrapped = bool(flags[FLAG_WRAPPED])
        # A failing step keeps the state before it: what a rebuild replaces (arrays
        # are replaced, never written in place) is kept until the commit.
        before = (dict(d), dict(o), self._ids, self._pairs)
        perm = None
        with self._phase("rebuild"):
            if rebuild:
                perm = self._rebuild()
            elif wrapped:
                self._wraps(d["images"], o["images"])
        self._forces()
        bad = int(self._bad.copy_to_host()[0])
        if bad < n:
            if wrapped and not rebuild:
                self._wraps(o["images"], d["images"])
            x2, v2, w2, active2 = (o[k].copy_to_host() for k in ("x", "v", "w", "active"))
            ids = self._ids
            d.clear()
            d.update(before[0])
            o.clear()
            o.update(before[1])
            self._ids, self._pairs = before[2], before[3]
            raise e.failure(bad, x2, v2, w2, ids)
        # ---- commit: swap the state sets, the history buffers ----------------------
        for name in _STATE:
            d[name], o[name] = o[name], d[name]
        d["history"], d["history_out"] = d["history_out"], d["history"]
        seam.commit_step(e, perm, removed, rebuild, int(flags[FLAG_LEFT]))

    def _wraps(self, before: Any, after: Any) -> None:
        """The pair shifts of the wrapped particles (host: the CPU's serial pass)."""
        pairs = self._pairs
        shifts = self._d["shifts"].copy_to_host()
        apply_wraps(before.copy_to_host(), after.copy_to_host(), pairs.neighbor_start,
                    pairs.neighbor_entry, shifts)
        self._d["shifts"] = as_device(shifts)

    def _search(self, positions: np.ndarray, radii: np.ndarray) -> Any:
        """The rebuild's pair search: on the device, or the CPU's with periodic axes."""
        nb = self.engine.neighbours
        if self._scalars["periodic"]:
            return nb.search(positions, radii)
        from ..contact import find_contacts

        return find_contacts(positions, radii, grid=nb.grid, cell_size=nb.cell_size,
                             margin=nb.skin, device="cuda")

    def _rebuild(self) -> np.ndarray | None:
        """A new pair list (see the module notes), its history carried on the device.

        Returns the locality reorder's permutation (None without one); after a
        reorder every per-particle array on the device is replaced, permuted.
        """
        e, d, o = self.engine, self._d, self._spare
        x2, active2, images2 = (o[k].copy_to_host() for k in ("x", "active", "images"))
        old_index_of_id = e.particles.internal_index()
        perm, new = seam.rebuild(e, x2, active2, images2, self._search)
        if perm is not None:
            # This step's half-step velocities and the committed wall springs,
            # which this step's wall pass reads.
            for name in ("half_v", "half_w", "wall_buf", "wall_flag"):
                d[name] = as_device(d[name].copy_to_host()[perm])
            o["x"], o["active"] = as_device(x2[perm]), as_device(active2[perm])
            o["images"] = as_device(images2[perm])
            self._upload_particles(seam.particle_constants(e, perm))
        history = as_device(new.history)
        self._launch(carry_kernel, e.n, d["start"], d["key_second"], d["history"],
                     as_device(old_index_of_id), as_device(new.start), as_device(new.key_second),
                     d["ids"], history)
        self._pairs = new
        self._upload_pairs(new, history)
        return perm

    def _forces(self) -> None:
        """Walls, pairs (each once), then the per-particle sum and second half kick."""
        d, o, sc = self._d, self._spare, self._scalars
        n = self.engine.n
        self._bad.copy_to_device(np.full(1, n, np.int64))
        with self._phase("walls"):
            self._walls()
        with self._phase("pairs"):
            self._pair_forces()
        with self._phase("gather"):
            self._launch(gather_kernel, n, d["neighbor_start"], d["neighbor_entry"],
                         d["result"], o["x"], d["half_v"], d["half_w"], d["mass"],
                         d["inv_mass"], d["inv_inertia"], o["active"], d["ids"],
                         o["wall_flag"], d["wall_force"], d["wall_torque"], d["wall_ratio"],
                         d["gravity"], sc["dt"], True, sc["max_overlap"], o["f"], o["t"],
                         o["v"], o["w"], self._bad)

    def _walls(self) -> None:
        d, o, sc = self._d, self._spare, self._scalars
        self._launch(walls_kernel, self.engine.n, sc["model"], o["x"], d["half_v"], d["half_w"],
                     d["radii"], d["mass"], d["types"], o["active"], d["lo"], d["hi"],
                     d["wall_axis"], d["wall_upper"], d["props"], sc["dt"], True,
                     d["wall_flag"], d["wall_buf"], o["wall_flag"], o["wall_buf"],
                     d["wall_force"], d["wall_torque"], d["wall_ratio"], sc["rolling"])

    def _pair_forces(self) -> None:
        d, o, sc = self._d, self._spare, self._scalars
        self._launch(pairs_kernel, len(self._pairs), sc["model"], d["first"], d["second"],
                     o["x"], d["half_v"], d["half_w"], d["radii"], d["pair_mass"], d["types"],
                     o["active"], d["props"], sc["dt"], True, d["history"], d["history_out"],
                     d["result"], d["shifts"], d["lengths"], sc["rolling"])
