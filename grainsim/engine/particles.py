"""The per-particle registry: every per-particle array of a simulation, registered once.

Every array whose first axis is the particle (positions, radii, wall springs,
removal records, ...) is registered in :class:`Particles` with its trailing
shape, dtype, the value new rows get, and its role:

``"constant"``
    Set when a particle is added (or a state loaded); follows reorders.
    Radii, masses, stable ids, types, frozen flags.
``"state"``
    The state a step replaces: double buffered (a step writes the spare
    buffer, the commit swaps them), follows reorders, grows with insertion.
``"record"``
    Written rarely (who left, and when), copied on write; follows reorders.
``"scratch"``
    Meaningless between evaluations (half-step velocities, the walls'
    per-particle totals); grown, never permuted or saved.

What owns a per-particle quantity registers it (as LAMMPS' ``Atom::add_callback``):
growth (insertion, amortised), the locality reorder (:meth:`Particles.permuted`),
the stable-order views of the state dict and the device upload then follow
without further code.  Adding a per-particle quantity is one
:meth:`Particles.register` call.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Field", "Particles", "ROLES"]

#: The roles a per-particle array can have (see the module docstring).
ROLES = ("constant", "state", "record", "scratch")


@dataclass(frozen=True)
class Field:
    """One registered per-particle array.

    Attributes
    ----------
    name : str
    trailing : tuple of int
        Shape after the particle axis (``()`` for one value per particle).
    dtype : numpy.dtype
    fill : object
        Value of rows added by :meth:`Particles.grow` (None: left for the caller).
    role : str
        One of :data:`ROLES`.
    device : bool
        Whether the CUDA stepper keeps a copy on the device.
    """

    name: str
    trailing: tuple[int, ...]
    dtype: np.dtype
    fill: Any
    role: str
    device: bool = False


def grown(array: np.ndarray, rows: int) -> np.ndarray:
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


class Particles:
    """Per-particle arrays in internal order (first axis ``n``), registered once.

    Parameters
    ----------
    n : int
        Number of particles (rows).

    Attributes
    ----------
    n : int
    fields : dict of str to Field
        In registration order.
    arrays : dict of str to ndarray
        The current arrays, shape ``(n, *trailing)``.
    spares : dict of str to ndarray
        The second buffer of each ``"state"`` array (a step writes it).
    """

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self.fields: dict[str, Field] = {}
        self.arrays: dict[str, np.ndarray] = {}
        self.spares: dict[str, np.ndarray] = {}
        #: Objects keeping per-particle structures outside the registry (a mesh's
        #: candidate list): ``particles_grown(old, new)`` is called after every growth.
        self.listeners: list[Any] = []
        self._names: dict[tuple[str, ...], tuple[str, ...]] = {}

    # ---- registration ------------------------------------------------------------
    def register(self, name: str, trailing: tuple[int, ...] = (), dtype: Any = np.float64,
                 fill: Any = 0, role: str = "constant", values: Any = None,
                 device: bool = False) -> np.ndarray:
        """Register a per-particle array and return it.

        Parameters
        ----------
        name : str
            Unique name (``positions`` is ``"x"``: see the engine for the names).
        trailing : tuple of int
            Shape after the particle axis.
        dtype : dtype
        fill : object
            Value of new rows (and of every row when ``values`` is None);
            None leaves new rows for the caller to set.
        role : str
            One of :data:`ROLES`.
        values : array_like, optional
            Initial contents, shape ``(n, *trailing)`` (copied unless already
            a contiguous array of that dtype).
        device : bool
            Whether the CUDA stepper uploads it.

        Raises
        ------
        ValueError
            On a taken name, an unknown role or values of the wrong shape.
        """
        if name in self.fields:
            raise ValueError(f"per-particle array {name!r} is already registered")
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}; choose one of {list(ROLES)}")
        trailing = tuple(int(t) for t in trailing)
        dtype = np.dtype(dtype)
        shape = (self.n, *trailing)
        if values is None:
            array = np.empty(shape, dtype) if fill is None else np.full(shape, fill, dtype)
        else:
            array = np.ascontiguousarray(values, dtype=dtype)
            if array.shape != shape:
                raise ValueError(f"per-particle array {name!r} needs shape {shape}, got "
                                 f"{array.shape}")
        self.fields[name] = Field(name, trailing, dtype, fill, role, device)
        self.arrays[name] = array
        if role == "state":
            self.spares[name] = np.empty(shape, dtype)
        self._names.clear()
        return array

    def names(self, *roles: str) -> tuple[str, ...]:
        """Registered names with one of ``roles`` (every name without any); cached, as
        the step asks every time."""
        found = self._names.get(roles)
        if found is None:
            found = self._names[roles] = tuple(
                k for k, f in self.fields.items() if not roles or f.role in roles)
        return found

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]

    # ---- reorder, growth, commit ---------------------------------------------------
    def permuted(self, perm: np.ndarray, arrays: Mapping[str, np.ndarray]
                 ) -> dict[str, np.ndarray]:
        """``arrays`` (per-particle, by name) with their rows put in the order ``perm``.

        Nothing registered changes: the caller commits the result (see
        :meth:`commit`).
        """
        return {name: np.ascontiguousarray(value[perm]) for name, value in arrays.items()}

    def commit(self, new: Mapping[str, np.ndarray]) -> None:
        """Make ``new`` (by name) the current arrays.

        The replaced arrays of ``"state"`` fields become their spare buffers
        (the next step writes them: swapped, never copied).
        """
        arrays, spares = self.arrays, self.spares
        for name, value in new.items():
            if name in spares:  # a "state" field: double buffered
                spares[name] = arrays[name]
            arrays[name] = value

    def grow(self, n: int) -> slice:
        """Extend every array (and spare) to ``n`` rows; returns the slice of new rows.

        Buffers grow by half their size when full (amortised: no copy per
        insertion).  New rows take each field's ``fill`` (where not None).
        """
        old = self.n
        for name, f in self.fields.items():
            array = grown(self.arrays[name], n)
            if f.fill is not None and f.role != "scratch":
                array[old:n] = f.fill
            self.arrays[name] = array
            if name in self.spares:
                self.spares[name] = grown(self.spares[name], n)
        self.n = int(n)
        for listener in self.listeners:
            listener.particles_grown(old, self.n)
        return slice(old, n)

    def load(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Replace arrays by name (each ``(n, *trailing)``; copied to contiguous)."""
        for name, value in arrays.items():
            f = self.fields[name]
            self.arrays[name] = np.ascontiguousarray(value, dtype=f.dtype)
            if name in self.spares and self.spares[name].shape != value.shape:
                self.spares[name] = np.empty(value.shape, f.dtype)

    # ---- views -----------------------------------------------------------------------
    def stable(self, name_or_array: str | np.ndarray) -> np.ndarray:
        """A copy of an array (by name, or any internal-order array) in stable-id order."""
        internal = self.arrays[name_or_array] if isinstance(name_or_array, str) \
            else name_or_array
        out = np.empty_like(internal)
        out[self.arrays["ids"]] = internal
        return out

    def internal_index(self) -> np.ndarray:
        """Internal row of every stable id, shape (n,) (the inverse of ``ids``)."""
        return self.stable(np.arange(self.n, dtype=np.int64))

    def device_arrays(self, perm: np.ndarray | None = None,
                      extra: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The ``"constant"`` arrays the CUDA stepper uploads (permuted by ``perm``)."""
        out = {name: self.arrays[name] for name, f in self.fields.items()
               if f.device and f.role == "constant"}
        out.update(extra or {})
        return out if perm is None else {k: v[perm] for k, v in out.items()}

    def select(self, names: Iterable[str]) -> dict[str, np.ndarray]:
        """The current arrays of ``names``."""
        return {name: self.arrays[name] for name in names}
