"""Steps of a CPU :class:`~grainsim.Simulation` run on the device, state kept there.

:class:`DeviceStep` copies a simulation's arrays to the device once, runs steps
there with the kernels of :mod:`grainsim.gpu.step_kernels` (the CPU physics
source), and writes the state back into the simulation on :meth:`DeviceStep.download`,
so that ``sim.state_dict()``, observables and checkpoints see exactly what the
CPU would have computed.  A step copies back three integer flags (particles
beyond the Verlet-skin threshold, particles leaving, particles wrapped) and the
bad-particle id; nothing else crosses unless one of them asks for it.

For now the pair list is the CPU's: when the skin test asks for a rebuild, the
positions come to the host, the simulation's own pair search and list build
(with its locality reorder, every ``reorder_every`` rebuilds) run there, and
the new list goes to the device, where the ``carry`` kernel carries the
history over.  The device pair search replaces this at merge.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..physics.contact_models import empty_pair_result
from ..physics.history import PairList, apply_wraps
from ..simulation import _SKIN_SLACK, Simulation
from .step_kernels import FLAG_EXCEEDED, FLAG_LEFT, FLAG_WRAPPED, kernel, no_fma

__all__ = ["DeviceStep"]

#: Per-particle arrays of the step (internal order) kept on the device, double
#: buffered: a step writes the spare set and commits by swapping.
_STATE = ("x", "v", "w", "f", "t", "active", "images", "wall_buf", "wall_flag")
#: Per-particle constants (change only with a reorder).
_CONSTANTS = ("ids", "radii", "mass", "pair_mass", "inv_mass", "inv_inertia", "types")
#: Simulation attributes a reorder permutes (the removal records: at the commit).
_REORDERED = ("_ids", "_radii", "_mass", "_types", "_frozen", "_inv_mass", "_inv_inertia")
#: Pair-list arrays on the device.
_PAIRS = ("first", "second", "key_second", "start", "neighbor_start", "neighbor_entry",
          "shifts", "reference", "reference_images")


class DeviceStep:
    """A :class:`~grainsim.Simulation` stepped on the CUDA device (or its simulator).

    Parameters
    ----------
    sim : Simulation
        Set up here if it is not yet (its initial forces on the CPU).  While a
        ``DeviceStep`` runs it, ``sim`` is stale; :meth:`download` brings it up
        to date.
    threads_per_block : int
        CUDA block size of every launch (any value gives the same bits).

    Raises
    ------
    NotImplementedError
        For features not on the device yet: meshes, insertions, outlets.
    ValueError
        If ``threads_per_block`` is not an integer in [1, 1024].
    """

    def __init__(self, sim: Simulation, threads_per_block: int = 128) -> None:
        if not isinstance(sim, Simulation):
            raise ValueError(f"sim must be a Simulation, got {type(sim).__name__}")
        if isinstance(threads_per_block, bool) or not (
                isinstance(threads_per_block, (int, np.integer)) and
                1 <= threads_per_block <= 1024):
            raise ValueError(f"threads_per_block must be an integer in [1, 1024], got "
                             f"{threads_per_block!r}")
        for feature, present in (("meshes", bool(sim._meshes.meshes)),
                                 ("insertions", bool(sim._insertions)),
                                 ("outlets", bool(sim._outlets))):
            if present:
                raise NotImplementedError(f"DeviceStep: {feature} are not on the device yet")
        from numba import cuda
        self._cuda = cuda
        self.sim = sim
        self.threads_per_block = int(threads_per_block)
        sim._setup()
        self._d: dict[str, Any] = {}
        self._spare: dict[str, Any] = {}
        self._upload_constants()
        for name, value in self._host_state().items():
            self._d[name] = self._to(value)
            self._spare[name] = self._to(np.empty_like(value))
        for name in ("half_v", "half_w"):
            self._d[name] = self._to(np.empty((sim.n, 3)))
        for name, shape in (("wall_force", (sim.n, 3)), ("wall_torque", (sim.n, 3)),
                            ("wall_ratio", (sim.n,))):
            self._d[name] = self._to(np.empty(shape))
        s = sim
        for name, value in (("props", s._props), ("lo", s.box.lo), ("hi", s.box.hi),
                            ("wall_axis", s._wall_axis), ("wall_upper", s._wall_upper),
                            ("open", s._open), ("periodic", s._periodic),
                            ("lengths", s._lengths), ("gravity", s.gravity)):
            self._d[name] = self._to(value)
        self._flags = self._to(np.zeros(3, np.int64))
        self._bad = self._to(np.zeros(1, np.int64))
        self._pairs = sim._pairs
        self._upload_pairs(sim._pairs, sim._pairs.history)

    # ---- transfers --------------------------------------------------------------------
    def _to(self, array: np.ndarray) -> Any:
        return self._cuda.to_device(np.ascontiguousarray(array))

    def _host_state(self) -> dict[str, np.ndarray]:
        s = self.sim
        return {"x": s._x, "v": s._v, "w": s._w, "f": s._f, "t": s._t, "active": s._active,
                "images": s._images, "wall_buf": s._wall_buf, "wall_flag": s._wall_flag}

    def _upload_constants(self) -> None:
        s = self.sim
        for name, value in (("ids", s._ids), ("radii", s._radii), ("mass", s._mass),
                            ("pair_mass", s._pair_masses(s._mass, s._inv_mass)),
                            ("inv_mass", s._inv_mass), ("inv_inertia", s._inv_inertia),
                            ("types", s._types)):
            self._d[name] = self._to(value)

    def _upload_pairs(self, pairs: PairList, history: Any) -> None:
        """Make ``pairs`` the device's list; ``history`` (host or device) its history."""
        for name in _PAIRS:
            self._d[name] = self._to(getattr(pairs, name))
        self._d["history"] = history if hasattr(history, "copy_to_host") else self._to(
            history)
        self._d["history_out"] = self._to(np.empty_like(pairs.history))
        self._d["result"] = self._to(empty_pair_result(len(pairs)))

    def download(self) -> Simulation:
        """Write the device state into the simulation and return it."""
        s, d = self.sim, self._d
        for name, attr in (("x", "_x"), ("v", "_v"), ("w", "_w"), ("f", "_f"), ("t", "_t"),
                           ("active", "_active"), ("images", "_images"),
                           ("wall_buf", "_wall_buf"), ("wall_flag", "_wall_flag"),
                           ("wall_force", "_wall_force"), ("wall_torque", "_wall_torque"),
                           ("wall_ratio", "_wall_ratio")):
            setattr(s, attr, d[name].copy_to_host())
        pairs = self._pairs
        pairs.history = d["history"].copy_to_host()
        pairs.shifts = d["shifts"].copy_to_host()
        pairs.pair_result = d["result"].copy_to_host()
        s._history_buffers[s._history_current] = pairs.history
        s._pairs = pairs
        s._state_changed()
        return s

    # ---- stepping ---------------------------------------------------------------------
    def _launch(self, name: str, count: int, *args: Any) -> None:
        if count == 0:
            return
        tpb = self.threads_per_block
        with no_fma():
            kernel(name)[(count + tpb - 1) // tpb, tpb](*args)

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
            self._step()
        return self

    def _step(self) -> None:
        s, d, o = self.sim, self._d, self._spare
        n = s.n
        self._flags.copy_to_device(np.zeros(3, np.int64))
        threshold = (0.5 * s.skin) ** 2 * _SKIN_SLACK
        self._launch("kick_drift", n, d["x"], d["v"], d["w"], d["f"], d["t"], d["inv_mass"],
                     d["inv_inertia"], d["active"], s.dt, d["lo"], d["hi"], d["open"],
                     d["reference"], o["x"], d["half_v"], d["half_w"], o["active"],
                     d["periodic"], d["lengths"], d["images"], d["reference_images"],
                     o["images"], threshold, self._flags)
        flags = self._flags.copy_to_host()
        removed = None
        if flags[FLAG_LEFT]:
            # Rows that left in this step (the open-face code -2), internal order.
            removed = np.flatnonzero(d["active"].copy_to_host() & ~o["active"].copy_to_host())
        rebuild = s.skin == 0.0 or flags[FLAG_EXCEEDED] > 0
        wrapped = bool(flags[FLAG_WRAPPED])
        # A failing step keeps the state before it: what a rebuild replaces (arrays
        # are replaced, never written in place) is kept until the commit.
        before = (dict(d), dict(o), {a: getattr(s, a) for a in _REORDERED}, self._pairs)
        perm = None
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
            ids = s._ids
            d.clear()
            d.update(before[0])
            o.clear()
            o.update(before[1])
            for attr, value in before[2].items():
                setattr(s, attr, value)
            self._pairs = before[3]
            raise s._failure(bad, x2, v2, w2, ids, active2)
        # ---- commit: swap the state sets, the history buffers ----------------------
        for name in _STATE:
            d[name], o[name] = o[name], d[name]
        d["history"], d["history_out"] = d["history_out"], d["history"]
        if removed is not None or perm is not None:
            removed_step, removed_by = s._removed_step.copy(), s._removed_by.copy()
            if removed is not None:
                removed_step[removed] = s.step_count + 1
                removed_by[removed] = -2
            if perm is not None:
                removed_step, removed_by = removed_step[perm], removed_by[perm]
                s.reorders += 1
            s._removed_step, s._removed_by = removed_step, removed_by
        if rebuild:
            s.rebuilds += 1
        s.left += int(flags[FLAG_LEFT])
        s.step_count += 1
        s.time = s.step_count * s.dt

    def _wraps(self, before: Any, after: Any) -> None:
        """The pair shifts of the wrapped particles (host: the CPU's serial pass)."""
        pairs = self._pairs
        shifts = self._d["shifts"].copy_to_host()
        apply_wraps(before.copy_to_host(), after.copy_to_host(), pairs.neighbor_start,
                    pairs.neighbor_entry, shifts)
        self._d["shifts"] = self._to(shifts)

    def _rebuild(self) -> np.ndarray | None:
        """The CPU's rebuild on the host: reorder (every ``reorder_every``), list, history.

        The new positions, images and flags come to the host; after a reorder
        every per-particle array goes back permuted.  Returns the permutation
        (None without a reorder).
        """
        s, d, o = self.sim, self._d, self._spare
        x2, active2, images2 = (o[k].copy_to_host() for k in ("x", "active", "images"))
        old_index_of_id = s._internal_index()
        perm = None
        if s.reorder_every and (s.rebuilds % s.reorder_every == 0):
            perm = s._locality_order(x2, active2)
            x2, active2, images2 = x2[perm], active2[perm], images2[perm]
            for attr in _REORDERED:
                setattr(s, attr, getattr(s, attr)[perm])
            # This step's half-step velocities and the committed wall springs,
            # which this step's wall pass reads.
            for name in ("half_v", "half_w", "wall_buf", "wall_flag"):
                d[name] = self._to(d[name].copy_to_host()[perm])
            o["x"], o["active"], o["images"] = self._to(x2), self._to(active2), self._to(images2)
            self._upload_constants()
        new = s._build(x2, active2, s._ids, s._radii, None, images2, s._frozen)
        history = self._to(new.history)
        self._launch("carry", s.n, d["start"], d["key_second"], d["history"],
                     self._to(old_index_of_id), self._to(new.start), self._to(new.key_second),
                     d["ids"], history)
        self._pairs = new
        self._upload_pairs(new, history)
        return perm

    def _forces(self) -> None:
        """Walls, pairs (each once), then the per-particle sum and second half kick."""
        s, d, o = self.sim, self._d, self._spare
        n = s.n
        self._bad.copy_to_device(np.full(1, n, np.int64))
        self._launch("walls", n, s._model_code, o["x"], d["half_v"], d["half_w"], d["radii"],
                     d["mass"], d["types"], o["active"], d["lo"], d["hi"], d["wall_axis"],
                     d["wall_upper"], d["props"], s.dt, True, d["wall_flag"], d["wall_buf"],
                     o["wall_flag"], o["wall_buf"], d["wall_force"], d["wall_torque"],
                     d["wall_ratio"], s._rolling_code)
        self._launch("pairs", len(self._pairs), s._model_code, d["first"], d["second"], o["x"],
                     d["half_v"], d["half_w"], d["radii"], d["pair_mass"], d["types"],
                     o["active"], d["props"], s.dt, True, d["history"], d["history_out"],
                     d["result"], d["shifts"], d["lengths"], s._rolling_code)
        self._launch("gather", n, d["neighbor_start"], d["neighbor_entry"], d["result"], o["x"],
                     d["half_v"], d["half_w"], d["mass"], d["inv_mass"], d["inv_inertia"],
                     o["active"], d["ids"], o["wall_flag"], d["wall_force"], d["wall_torque"],
                     d["wall_ratio"], d["gravity"], s.dt, True, s.max_overlap, o["f"], o["t"],
                     o["v"], o["w"], self._bad)
