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
compiled for a GPU: they are declared with :func:`grainsim.gpu.kernels.kernel`,
whose launches run inside :func:`grainsim.gpu.nofma.no_fma`, and
``tests/test_gpu_ptx.py`` compiles them for compute capability 9.0 and checks
their PTX.  Under numba-cuda's simulator they run as Python and the shared
functions must be plain Python too (``NUMBA_DISABLE_JIT=1``).

The signatures are those :class:`~grainsim.gpu.step.DeviceStep` launches with
(C-contiguous float64, int64 and boolean arrays; int64 codes, float64 scalars).
"""

from __future__ import annotations

from numba import cuda

from ..physics.contact_models import pair_row
from ..physics.history import carry_history_particle
from ..physics.integrator import gather_particle, kick_drift_particle
from ..physics.walls import walls_of_particle
from .kernels import kernel

__all__ = ["FLAG_EXCEEDED", "FLAG_LEFT", "FLAG_WRAPPED", "carry", "gather", "kick_drift", "pairs",
           "walls"]

#: Slots of the kick-drift kernel's integer ``flags`` (int64, 3): particles moved
#: beyond the skin threshold, particles that left through an open face, wrapped.
FLAG_EXCEEDED, FLAG_LEFT, FLAG_WRAPPED = 0, 1, 2

#: Shorthands of the signatures: C-contiguous arrays by dtype and rank.
_TYPES = {"f1": "float64[::1]", "f2": "float64[:, ::1]", "f3": "float64[:, :, ::1]",
          "i1": "int64[::1]", "i2": "int64[:, ::1]", "b1": "boolean[::1]",
          "b2": "boolean[:, ::1]"}


def _sig(short: str) -> str:
    """A numba signature string with the shorthands of :data:`_TYPES` spelled out."""
    inner = short[short.index("(") + 1:short.rindex(")")]
    args = [_TYPES.get(a.strip(), a.strip()) for a in inner.split(",")]
    return f"{short[:short.index('(')]}({', '.join(args)})"


@kernel(_sig("void(f2, f2, f2, f2, f2, f1, f1, b1, float64, f1, f1, b2, f2, f2, f2, f2, b1, "
             "b1, f1, i2, i2, i2, float64, i1)"))
def kick_drift(positions, velocities, omegas, forces, torques, inv_mass, inv_inertia, active,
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


@kernel(_sig("void(int64, f2, f2, f2, f1, f1, i1, b1, f1, f1, i1, b1, f3, float64, boolean, "
             "b1, f3, b1, f3, f2, f2, f1, int64)"))
def walls(model, positions, velocities, omegas, radii, masses, types, active, lo, hi,
          wall_axis, wall_upper, props, dt, update, flag_in, history_in, flag_out, history_out,
          force, torque, overlap_ratio, rolling):
    """:func:`~grainsim.physics.walls.wall_forces_sparse` per thread."""
    i = cuda.grid(1)
    if i < positions.shape[0]:
        walls_of_particle(i, model, positions, velocities, omegas, radii, masses, types, active,
                          lo, hi, wall_axis, wall_upper, props, dt, update, flag_in, history_in,
                          flag_out, history_out, force, torque, overlap_ratio, rolling)


@kernel(_sig("void(int64, i1, i1, f2, f2, f2, f1, f1, i1, b1, f3, float64, boolean, f2, f2, "
             "f2, i2, f1, int64)"))
def pairs(model, first, second, positions, velocities, omegas, radii, masses, types, active,
          props, dt, update, history_in, history_out, result, shifts, lengths, rolling):
    """:func:`~grainsim.physics.contact_models.pair_forces` per thread (pair ``p`` = thread)."""
    p = cuda.grid(1)
    if p < first.shape[0]:
        pair_row(p, model, first, second, positions, velocities, omegas, radii, masses, types,
                 active, props, dt, update, history_in, history_out, result, shifts, lengths,
                 rolling)


@kernel(_sig("void(i1, i1, f2, f2, f2, f2, f1, f1, f1, b1, i1, b1, f2, f2, f1, f1, float64, "
             "boolean, float64, f2, f2, f2, f2, i1)"), max_threads=1024)
def gather(neighbor_start, neighbor_entry, pair_result, positions, velocities, omegas, masses,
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


@kernel(_sig("void(i1, i1, f2, i1, i1, i1, i1, f2)"), max_threads=1024)
def carry(old_start, old_key_second, old_history, old_index_of_id, new_start, new_key_second,
          new_ids, new_history):
    """:func:`~grainsim.physics.history.carry_history` per thread (one first body each)."""
    i = cuda.grid(1)
    if i < new_start.shape[0] - 1:
        carry_history_particle(i, old_start, old_key_second, old_history, old_index_of_id,
                               new_start, new_key_second, new_ids, new_history)


