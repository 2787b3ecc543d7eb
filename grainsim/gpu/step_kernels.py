"""CUDA kernels of the DEM step: one thread per pair or per particle, CPU physics source.

Every kernel is a thin shell: it takes its thread's index and calls the same
``@njit(inline="always")`` function the CPU's ``prange`` loop calls, so the two
targets compute every value from one source:

=================  ==============================================================
kernel             body (shared with the CPU kernel named in brackets)
=================  ==============================================================
``kick_drift``     :func:`~grainsim.physics.integrator.kick_drift_particle`
                   (:func:`~grainsim.physics.integrator.kick_drift`)
``walls``          :func:`~grainsim.physics.walls.walls_of_particle`
                   (:func:`~grainsim.physics.walls.wall_forces_sparse`)
``pairs``          :func:`~grainsim.physics.contact_models.pair_row`
                   (:func:`~grainsim.physics.contact_models.pair_forces`)
``gather``         :func:`~grainsim.physics.integrator.gather_particle`
                   (:func:`~grainsim.physics.integrator.gather_kick`)
``carry``          :func:`~grainsim.physics.history.carry_history_particle`
                   (:func:`~grainsim.physics.history.carry_history`)
=================  ==============================================================

Same bits as the CPU, by construction: a thread writes only its own rows; a
particle sums its pairs' stored rows in the order of the pair list's CSR
(increasing partner stable id, non-touching pairs adding ``-0.0``), then its
walls, then gravity, exactly as on the CPU; there are no floating-point
atomics.  The CPU loops' reductions become integer atomics whose results do
not depend on their order: counts (particles beyond the Verlet-skin
threshold, particles leaving, particles wrapped) and the smallest stable id
of a bad particle.  Fused multiply-add must be off when the kernels are
compiled for a GPU (:func:`no_fma`); under numba-cuda's simulator they run as
Python and the shared functions must be plain Python too
(``NUMBA_DISABLE_JIT=1``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any
from unittest import mock

from numba import cuda

from ..physics.contact_models import pair_row
from ..physics.history import carry_history_particle
from ..physics.integrator import gather_particle, kick_drift_particle
from ..physics.walls import walls_of_particle

__all__ = ["FLAG_EXCEEDED", "FLAG_LEFT", "FLAG_WRAPPED", "KERNELS", "kernel", "no_fma"]

#: Slots of the kick-drift kernel's integer ``flags`` (int64, 3): particles moved
#: beyond the skin threshold, particles that left through an open face, wrapped.
FLAG_EXCEEDED, FLAG_LEFT, FLAG_WRAPPED = 0, 1, 2


def _kick_drift(positions, velocities, omegas, forces, torques, inv_mass, inv_inertia, active,
                dt, lo, hi, open_faces, reference, new_positions, new_velocities, new_omegas,
                new_active, periodic, length, images, reference_images, new_images,
                threshold, flags):
    """:func:`~grainsim.physics.integrator.kick_drift` per thread.

    Instead of the largest squared displacement it counts the staying particles
    whose squared displacement exceeds ``threshold`` (the CPU rebuilds iff the
    largest one does: the same test); ``flags`` (3,) int64 must start at zero.
    """
    i = cuda.grid(1)
    if i >= positions.shape[0]:
        return
    d2, leaves, wraps = kick_drift_particle(
        i, positions, velocities, omegas, forces, torques, inv_mass, inv_inertia, active, dt,
        lo, hi, open_faces, reference, new_positions, new_velocities, new_omegas, new_active,
        periodic, length, images, reference_images, new_images)
    if leaves:
        cuda.atomic.add(flags, FLAG_LEFT, 1)
    elif d2 > threshold:
        cuda.atomic.add(flags, FLAG_EXCEEDED, 1)
    if wraps:
        cuda.atomic.add(flags, FLAG_WRAPPED, 1)


def _walls(model, positions, velocities, omegas, radii, masses, types, active, lo, hi,
           wall_axis, wall_upper, props, dt, update, flag_in, history_in, flag_out, history_out,
           force, torque, overlap_ratio, rolling):
    """:func:`~grainsim.physics.walls.wall_forces_sparse` per thread."""
    i = cuda.grid(1)
    if i < positions.shape[0]:
        walls_of_particle(i, model, positions, velocities, omegas, radii, masses, types, active,
                          lo, hi, wall_axis, wall_upper, props, dt, update, flag_in, history_in,
                          flag_out, history_out, force, torque, overlap_ratio, rolling)


def _pairs(model, first, second, positions, velocities, omegas, radii, masses, types, active,
           props, dt, update, history_in, history_out, result, shifts, lengths, rolling):
    """:func:`~grainsim.physics.contact_models.pair_forces` per thread (pair ``p`` = thread)."""
    p = cuda.grid(1)
    if p < first.shape[0]:
        pair_row(p, model, first, second, positions, velocities, omegas, radii, masses, types,
                 active, props, dt, update, history_in, history_out, result, shifts, lengths,
                 rolling)


def _gather(neighbor_start, neighbor_entry, pair_result, positions, velocities, omegas, masses,
            inv_mass, inv_inertia, active, ids, wall_flag, wall_force, wall_torque, wall_overlap,
            gravity, dt, kick, max_overlap, forces, torques, new_velocities, new_omegas, bad):
    """:func:`~grainsim.physics.integrator.gather_kick` per thread.

    ``bad`` (1,) int64 must start at N; it ends as the smallest stable id of a
    bad particle (an integer atomic minimum: any order gives the same).
    """
    i = cuda.grid(1)
    if i < positions.shape[0]:
        if gather_particle(i, neighbor_start, neighbor_entry, pair_result, positions,
                           velocities, omegas, masses, inv_mass, inv_inertia, active,
                           wall_flag, wall_force, wall_torque, wall_overlap, gravity, dt, kick,
                           max_overlap, forces, torques, new_velocities, new_omegas):
            cuda.atomic.min(bad, 0, ids[i])


def _carry(old_start, old_key_second, old_history, old_index_of_id, new_start, new_key_second,
           new_ids, new_history):
    """:func:`~grainsim.physics.history.carry_history` per thread (one first body each)."""
    i = cuda.grid(1)
    if i < new_start.shape[0] - 1:
        carry_history_particle(i, old_start, old_key_second, old_history, old_index_of_id,
                               new_start, new_key_second, new_ids, new_history)


#: Kernel name -> its Python function (what :func:`kernel` compiles, and what a
#: PTX check passes to ``cuda.compile_ptx``).
KERNELS: dict[str, Callable[..., None]] = {
    "kick_drift": _kick_drift, "walls": _walls, "pairs": _pairs, "gather": _gather,
    "carry": _carry}

_compiled: dict[str, Any] = {}


def kernel(name: str) -> Any:
    """The CUDA kernel ``name`` of :data:`KERNELS` (made once per process).

    Launch it under :func:`no_fma` on a GPU: it compiles on its first launch
    for each argument type signature.
    """
    if name not in _compiled:
        _compiled[name] = cuda.jit(KERNELS[name])
    return _compiled[name]


@contextlib.contextmanager
def no_fma() -> Iterator[None]:
    """Compile CUDA code with fused multiply-add off while inside (NVVM option ``-fma=0``).

    The CPU rounds ``a * b + c`` twice, a fused multiply-add once; bit equality
    with the CPU needs separate roundings.  numba-cuda has no public switch
    (NVIDIA/numba-cuda#118, PR #839): this passes ``fma=False`` to
    ``numba.cuda.cudadrv.nvvm.compile_ir``, the one place options reach NVVM.
    A no-op under the simulator (nothing is compiled there).
    """
    try:
        from numba.cuda.cudadrv import nvvm
    except ImportError:  # the simulator has no NVVM
        yield
        return
    original = nvvm.compile_ir

    def compile_ir(llvmir: Any, **options: Any) -> Any:
        options["fma"] = False
        return original(llvmir, **options)

    with mock.patch.object(nvvm, "compile_ir", compile_ir):
        yield
