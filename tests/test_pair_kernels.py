"""The pair pass and the per-particle gather: order independence and the -0.0 rows."""

import numpy as np
from numba import njit

from grainsim.physics.contact_models import (
    HERTZ,
    PAIR_COLUMNS,
    PAIR_RATIO,
    empty_pair_result,
    pair_contact,
    pair_forces,
    touching_first,
)
from grainsim.physics.materials import Material, pair_tables


def _scene(n=400, seed=3):
    rng = np.random.default_rng(seed)
    positions = rng.random((n, 3)) * 0.02
    radii = rng.uniform(0.8e-3, 1.2e-3, n)
    masses = 2500.0 * 4.0 / 3.0 * np.pi * radii**3
    velocities = rng.normal(0.0, 0.05, (n, 3))
    omegas = rng.normal(0.0, 20.0, (n, 3))
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(positions[i] - positions[j], axis=1)
    near = d < (radii[i] + radii[j]) * 1.3
    first, second = i[near].astype(np.int64), j[near].astype(np.int64)
    history = rng.normal(0.0, 1e-6, (first.shape[0], 3))
    mat = Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5,
                   friction=0.5)
    props = pair_tables([mat], None).packed()
    active = np.ones(n, np.bool_)
    active[::37] = False
    return (positions, velocities, omegas, radii, masses, np.zeros(n, np.int64), active,
            props, first, second, history)


@njit
def _reference(first, second, positions, velocities, omegas, radii, masses, types, active,
               props, dt, history):
    """Row by row with the scalar definition of a contact."""
    m = first.shape[0]
    out = np.empty((m, PAIR_COLUMNS))
    springs = np.empty((m, 3))
    for p in range(m):
        (touch, f1, f2, f3, ta1, ta2, ta3, tb1, tb2, tb3, s1, s2, s3, ratio,
         _, _, _) = pair_contact(
            HERTZ, first[p], second[p], positions, velocities, omegas, radii, masses, types,
            active, props, dt, True, history[p, 0], history[p, 1], history[p, 2],
            0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0)
        springs[p, 0] = s1
        springs[p, 1] = s2
        springs[p, 2] = s3
        if touch:
            vals = (f1, f2, f3, ta1, ta2, ta3, -f1, -f2, -f3, tb1, tb2, tb3, ratio)
        else:
            vals = (-0.0, -0.0, -0.0, -0.0, -0.0, -0.0, -0.0, -0.0, -0.0, -0.0, -0.0, -0.0,
                    -1.0)
        for c in range(PAIR_COLUMNS):
            out[p, c] = vals[c]
    return out, springs


def _run(order, scene, result):
    positions, velocities, omegas, radii, masses, types, active, props, first, second, h = scene
    springs = np.empty_like(h)
    pair_forces(HERTZ, order, first, second, positions, velocities, omegas, radii, masses,
                types, active, props, 1e-5, True, h, springs, result,
                np.zeros((first.shape[0], 3), np.int64), np.zeros(3))
    return springs


def test_pair_pass_matches_the_scalar_contact_in_any_order():
    scene = _scene()
    positions, velocities, omegas, radii, masses, types, active, props, first, second, h = scene
    m = first.shape[0]
    expect, expect_springs = _reference(first, second, positions, velocities, omegas, radii,
                                        masses, types, active, props, 1e-5, h)
    touching = expect[:, PAIR_RATIO] >= 0.0
    assert 50 < touching.sum() < m - 50   # both kinds present
    partitioned = np.empty(m, np.int64)
    touching_first(first, second, positions, radii, partitioned,
                   np.zeros((m, 3), np.int64), np.zeros(3))
    assert sorted(partitioned) == list(range(m))
    for order in (np.arange(m), partitioned, np.random.default_rng(0).permutation(m)):
        result = empty_pair_result(m)
        springs = _run(order.astype(np.int64), scene, result)
        # Bit for bit, signed zeros included.
        assert result.tobytes() == expect.tobytes()
        assert springs.tobytes() == expect_springs.tobytes()


def test_rows_of_pairs_that_stop_touching_are_reset():
    scene = _scene()
    positions, velocities, omegas, radii, masses, types, active, props, first, second, h = scene
    m = first.shape[0]
    order = np.arange(m, dtype=np.int64)
    result = empty_pair_result(m)
    _run(order, scene, result)
    was_touching = result[:, PAIR_RATIO] >= 0.0
    # Pull every particle apart: no pair touches any more; the same rows are reused.
    apart = (positions * 100.0,) + scene[1:]
    _run(order, apart, result)
    assert was_touching.any()
    expect = empty_pair_result(m)
    assert result.tobytes() == expect.tobytes()
