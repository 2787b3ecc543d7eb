"""Velocity Verlet with rotation, as LIGGGHTS' ``fix nve/sphere``.

One step of length ``dt`` (``src/fix_nve_sphere.cpp``, with ``dtf = dt / 2`` and
``I = 2/5 m r^2``)::

    v += dtf F / m;  w += dtf T / I;  x += dt v      (first half kick, drift)
    F, T = forces(x, v, w)                          (half-step velocities)
    v += dtf F / m;  w += dtf T / I                 (second half kick)

Second order, symplectic for conservative forces (velocity Verlet); spheres
need no orientation, so rotation is a kick of ``w`` only.

In :class:`grainsim.Simulation` every pair is evaluated once
(:func:`~grainsim.physics.contact_models.pair_forces`); the per-particle sum
and the second half kick are one pass, :func:`gather_kick` (after the wall
pass).

Forces are gathered per particle, never scattered: each particle sums its pair
contributions in increasing stable id of the partner, then its walls in the
fixed :data:`~grainsim.physics.walls.FACES` order, then gravity.  The sum
therefore has the same terms in the same order whatever the grid, the Verlet
skin, the thread count or the internal order of the particles.
"""

from __future__ import annotations

import math

from numba import njit, prange

from .contact_models import PAIR_FORCE, PAIR_FORCE_SECOND, PAIR_RATIO
from .selects import larger, smaller

__all__ = ["gather_kick", "gather_particle", "kick_drift", "kick_drift_particle"]


@njit(cache=True, parallel=True)
def kick_drift(positions, velocities, omegas, forces, torques, inv_mass, inv_inertia, active,
               dt, lo, hi, open_faces, reference, new_positions, new_velocities, new_omegas,
               new_active, periodic, length, images, reference_images, new_images):
    """First half kick and drift; wraps periodic axes; deactivates particles leaving.

    Along a periodic axis a centre that drifts out of ``[lo, hi)`` is wrapped
    back by one box length (``x -= L`` past ``hi``, ``x += L`` below ``lo``; as
    many lengths as needed in general) and its image counter moves by as
    many; an unwrapped centre is ``x + images * L``.

    Parameters
    ----------
    positions, velocities, omegas, forces, torques : (N, 3) float64
        State at the start of the step (internal order).
    inv_mass, inv_inertia : (N,) float64
    active : (N,) bool
    dt : float
    lo, hi : (3,) float64
        Box corners.
    open_faces : (3, 2) bool
        ``[axis, side]``: a centre beyond an open face leaves the simulation.
    reference : (N, 3) float64
        Positions at the last pair-list build (for the Verlet-skin test).
    new_positions, new_velocities, new_omegas : (N, 3) float64, out
        Positions at ``t + dt``, half-step velocities.
    new_active : (N,) bool, out
    periodic : (3,) bool
        Periodic axes.
    length : (3,) float64
        Box length along periodic axes.
    images, reference_images : (N, 3) int64
        Image counters now and at the last pair-list build: the displacement
        from ``reference`` is measured unwrapped, ``(x - reference) +
        (images - reference_images) * L``.
    new_images : (N, 3) int64, out
        Image counters after this step's wrapping.

    Returns
    -------
    max_displacement_sq : float
        Largest squared displacement from ``reference`` of an active particle.
    left : int
        Number of particles that left through an open face in this step.
    wrapped : int
        Number of particles wrapped across a periodic face in this step.
    """
    moved = 0.0
    left = 0
    wrapped = 0
    for i in prange(positions.shape[0]):
        d2, leaves, wraps = kick_drift_particle(
            i, positions, velocities, omegas, forces, torques, inv_mass, inv_inertia, active,
            dt, lo, hi, open_faces, reference, new_positions, new_velocities, new_omegas,
            new_active, periodic, length, images, reference_images, new_images)
        if wraps:
            wrapped += 1
        if leaves:
            left += 1
        else:
            moved = max(moved, d2)
    return moved, left, wrapped


@njit(cache=True, inline="always")
def kick_drift_particle(i, positions, velocities, omegas, forces, torques, inv_mass,
                        inv_inertia, active, dt, lo, hi, open_faces, reference, new_positions,
                        new_velocities, new_omegas, new_active, periodic, length, images,
                        reference_images, new_images):
    """Particle ``i``'s first half kick and drift: the body of :func:`kick_drift`.

    Writes only row ``i`` of the outputs: the CPU kernel runs it per particle
    in a ``prange``, the CUDA kernel (:mod:`grainsim.gpu.step_kernels`) per
    thread.  Arguments as :func:`kick_drift`.

    Returns
    -------
    d2 : float
        Squared displacement from ``reference`` (0 for an inactive particle).
    leaves, wraps : bool
        Whether it left through an open face, and whether it was wrapped.
    """
    dtf = 0.5 * dt
    for c in range(3):
        new_images[i, c] = images[i, c]
    if not active[i]:
        for c in range(3):
            new_positions[i, c] = positions[i, c]
            new_velocities[i, c] = velocities[i, c]
            new_omegas[i, c] = omegas[i, c]
        new_active[i] = False
        return 0.0, False, False
    d2 = 0.0
    leaves = False
    wraps = False
    for c in range(3):
        v = velocities[i, c] + dtf * forces[i, c] * inv_mass[i]
        x = positions[i, c] + dt * v
        new_velocities[i, c] = v
        new_omegas[i, c] = omegas[i, c] + dtf * torques[i, c] * inv_inertia[i]
        if (open_faces[c, 0] and x < lo[c]) or (open_faces[c, 1] and x > hi[c]):
            leaves = True
        d = x - reference[i, c]
        if periodic[c]:
            # Unwrapped displacement since the build (the reference is in the
            # build's frame), then the wrap itself.
            k = images[i, c] - reference_images[i, c]
            if k != 0:
                d += k * length[c]
            if x >= hi[c] or x < lo[c]:
                x, shift = wrap_coordinate(x, lo[c], hi[c], length[c])
                new_images[i, c] = images[i, c] + shift
                wraps = True
        new_positions[i, c] = x
        d2 += d * d
    new_active[i] = not leaves
    return d2, leaves, wraps


@njit(cache=True, inline="always")
def wrap_coordinate(x, lo, hi, length):
    """``x`` moved by whole box lengths into ``[lo, hi)``, and the lengths taken off.

    One subtraction or addition of ``length`` in the usual case of a step
    across a face; the same result as :func:`grainsim.contact.periodic.wrap_positions`.
    """
    k = float(math.floor((x - lo) / length))
    y = x - k * length
    if y >= hi:
        k += 1.0
        y -= length
    if y < lo:
        k -= 1.0
        y += length
    y = smaller(larger(y, lo), math.nextafter(hi, lo))
    return y, int(k)


@njit(cache=True, parallel=True)
def gather_kick(neighbor_start, neighbor_entry, pair_result, positions, velocities, omegas,
                masses, inv_mass, inv_inertia, active, ids, wall_flag, wall_force, wall_torque,
                wall_overlap, gravity, dt, kick, max_overlap, forces, torques, new_velocities,
                new_omegas):
    """Per-particle sum of forces stored per pair, then the second half kick.

    Every pair was evaluated once, in its canonical orientation (first body =
    smaller stable id), by :func:`~grainsim.physics.contact_models.pair_forces`;
    each particle adds its pairs' stored terms in increasing partner stable id
    (non-touching pairs add exactly nothing), then the walls' total (from
    :func:`~grainsim.physics.walls.wall_forces_sparse`, run before), then
    gravity.  The force on a pair's second body is the exact negation of the
    first's, so both see the same bits (adding ``-f`` is subtracting ``f``).

    Parameters
    ----------
    neighbor_start : (N + 1,) int64
        CSR offsets into ``neighbor_entry`` per internal particle.
    neighbor_entry : (2M,) int64
        Pair index ``p`` where the particle is the pair's first body, ``~p``
        where it is the second; sorted by the partner's stable id.
    pair_result : (M, PAIR_COLUMNS) float64
        Rows of :func:`~grainsim.physics.contact_models.pair_forces`: force and
        torque on the first body, force and torque on the second, overlap
        ratio (-0.0 terms and ratio -1 for pairs that do not touch).
    positions, velocities, omegas : (N, 3) float64
        Positions at ``t + dt`` and half-step velocities (read only).
    masses, inv_mass, inv_inertia : (N,) float64
    active : (N,) bool
    ids : (N,) int64
        Stable id of each internal particle.
    wall_flag : (N,) bool
        Whether the particle touches a wall (then ``wall_force[i]``,
        ``wall_torque[i]``, ``wall_overlap[i]`` hold the walls' total).
    wall_force, wall_torque : (N, 3) float64
    wall_overlap : (N,) float64
    gravity : (3,) float64
    dt : float
    kick : bool
        Apply the second half kick (False in the setup evaluation).
    max_overlap : float
        Overlap ratio beyond which a particle is reported bad.
    forces, torques : (N, 3) float64, out
    new_velocities, new_omegas : (N, 3) float64, out
        Velocities after the second half kick (written only when ``kick``;
        never the same arrays as ``velocities``, ``omegas``).

    Returns
    -------
    bad : int
        Smallest stable id of a particle with a non-finite state or an overlap
        beyond ``max_overlap``; ``N`` if none.
    """
    n = positions.shape[0]
    bad = n
    for i in prange(n):
        if gather_particle(i, neighbor_start, neighbor_entry, pair_result, positions,
                           velocities, omegas, masses, inv_mass, inv_inertia, active,
                           wall_flag, wall_force, wall_torque, wall_overlap, gravity, dt, kick,
                           max_overlap, forces, torques, new_velocities, new_omegas):
            bad = min(bad, ids[i])
    return bad


@njit(cache=True, inline="always")
def gather_particle(i, neighbor_start, neighbor_entry, pair_result, positions, velocities,
                    omegas, masses, inv_mass, inv_inertia, active, wall_flag, wall_force,
                    wall_torque, wall_overlap, gravity, dt, kick, max_overlap, forces, torques,
                    new_velocities, new_omegas):
    """Particle ``i``'s sum and second half kick: the body of :func:`gather_kick`.

    Writes only row ``i`` of the outputs: the CPU kernel runs it per particle
    in a ``prange``, the CUDA kernel (:mod:`grainsim.gpu.step_kernels`) per
    thread.  Arguments as :func:`gather_kick` (without ``ids``).

    Returns
    -------
    bad : bool
        Whether the particle has a non-finite state or an overlap beyond
        ``max_overlap``.
    """
    dtf = 0.5 * dt
    if not active[i]:
        for c in range(3):
            forces[i, c] = 0.0
            torques[i, c] = 0.0
        if kick:
            for c in range(3):
                new_velocities[i, c] = velocities[i, c]
                new_omegas[i, c] = omegas[i, c]
        return False
    f1 = 0.0
    f2 = 0.0
    f3 = 0.0
    t1 = 0.0
    t2 = 0.0
    t3 = 0.0
    worst = -1.0
    # ---- pairs, in increasing partner stable id ----
    for k in range(neighbor_start[i], neighbor_start[i + 1]):
        e = neighbor_entry[k]
        p = e if e >= 0 else ~e
        # The first body's force and torque, or the second body's: six
        # consecutive columns.  A pair that does not touch holds -0.0 there,
        # which adds nothing (not even to the sign of a zero): no branch on
        # whether it touches.
        o = PAIR_FORCE if e >= 0 else PAIR_FORCE_SECOND
        row = pair_result[p]
        f1 += row[o]
        f2 += row[o + 1]
        f3 += row[o + 2]
        t1 += row[o + 3]
        t2 += row[o + 4]
        t3 += row[o + 5]
        worst = larger(worst, row[PAIR_RATIO])
    # ---- the walls' total (wall_forces_sparse), then gravity ----
    wf1 = 0.0
    wf2 = 0.0
    wf3 = 0.0
    wt1 = 0.0
    wt2 = 0.0
    wt3 = 0.0
    if wall_flag[i]:
        wf1 = wall_force[i, 0]
        wf2 = wall_force[i, 1]
        wf3 = wall_force[i, 2]
        wt1 = wall_torque[i, 0]
        wt2 = wall_torque[i, 1]
        wt3 = wall_torque[i, 2]
        worst = larger(worst, wall_overlap[i])
    f1 += wf1
    f2 += wf2
    f3 += wf3
    t1 += wt1
    t2 += wt2
    t3 += wt3
    m = masses[i]
    f1 += m * gravity[0]
    f2 += m * gravity[1]
    f3 += m * gravity[2]
    forces[i, 0] = f1
    forces[i, 1] = f2
    forces[i, 2] = f3
    torques[i, 0] = t1
    torques[i, 1] = t2
    torques[i, 2] = t3
    v1 = velocities[i, 0]
    v2 = velocities[i, 1]
    v3 = velocities[i, 2]
    w1 = omegas[i, 0]
    w2 = omegas[i, 1]
    w3 = omegas[i, 2]
    if kick:
        im = dtf * inv_mass[i]
        ii = dtf * inv_inertia[i]
        v1 += im * f1
        v2 += im * f2
        v3 += im * f3
        w1 += ii * t1
        w2 += ii * t2
        w3 += ii * t3
        new_velocities[i, 0] = v1
        new_velocities[i, 1] = v2
        new_velocities[i, 2] = v3
        new_omegas[i, 0] = w1
        new_omegas[i, 1] = w2
        new_omegas[i, 2] = w3
    finite = (math.isfinite(positions[i, 0]) and math.isfinite(positions[i, 1])
              and math.isfinite(positions[i, 2]) and math.isfinite(v1)
              and math.isfinite(v2) and math.isfinite(v3) and math.isfinite(w1)
              and math.isfinite(w2) and math.isfinite(w3))
    return not finite or worst > max_overlap
