"""Simulation: determinism, conservation, open faces, history, failures, bad input."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

import grainsim
from grainsim.scenes import jittered_lattice

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
ELASTIC = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                            restitution=1.0, friction=0.0)


class _Scene:
    def __init__(self, positions, radii, box):
        self.positions, self.radii, self.box = positions, radii, box


def agitated_bed(n: int, seed: int = 1):
    """A compressed lattice (initial overlaps up to ~6 % of a radius) with random
    velocities and spins: thousands of contacts from step 1."""
    rng = np.random.default_rng(seed)
    side = int(math.ceil(n ** (1 / 3)))
    spacing = 2.0e-3
    x = jittered_lattice((side, side, side), spacing, np.full(3, 1.1e-3), 0.02e-3, rng, n)
    r = rng.uniform(0.98e-3, 1.04e-3, n)
    box = (np.zeros(3), np.array([side * spacing + 0.2e-3] * 2 + [(side + 2) * spacing]))
    scene = _Scene(x, r, box)
    v = rng.normal(0.0, 0.3, size=(n, 3))
    w = rng.normal(0.0, 100.0, size=(n, 3))
    return scene, v, w


def snapshot(sim):
    pairs, history = sim.contacts()
    return {"x": sim.positions, "v": sim.velocities, "w": sim.angular_velocities,
            "f": sim.forces, "wall": sim.wall_history, "pairs": pairs, "history": history}


def same_bits(a, b):
    for key in a:
        assert a[key].shape == b[key].shape, key
        assert a[key].tobytes() == b[key].tobytes(), key


@pytest.fixture(scope="module")
def deterministic_runs():
    n, steps = 5000, 250
    scene, v, w = agitated_bed(n)
    results = {}
    previous = numba.get_num_threads()
    try:
        for grid, skin, threads, reorder in [("center", 0.4e-3, 2, 3),
                                             ("overlap", 0.4e-3, 2, 3),
                                             ("center", 0.0, 2, 3),
                                             ("center", 0.4e-3, 1, 3),
                                             ("overlap", 0.2e-3, 1, 0),
                                             ("hierarchical", 0.4e-3, 2, 3),
                                             ("auto", 0.3e-3, 1, 3)]:
            numba.set_num_threads(threads)
            sim = grainsim.Simulation.from_arrays(
                scene.positions, scene.radii, v, w, box=scene.box,
                walls=("x-", "x+", "y-", "y+", "z-"), material=MAT, grid=grid, skin=skin,
                dt=1e-5, reorder_every=reorder)
            sim.run(steps)
            results[(grid, skin, threads, reorder)] = (snapshot(sim), sim)
    finally:
        numba.set_num_threads(previous)
    return results


def test_determinism_across_grid_skin_threads_reordering(deterministic_runs):
    (ref, sim), *others = deterministic_runs.values()
    # The run is not trivial: thousands of contacts, sticking and sliding history,
    # pair-list rebuilds and internal reorderings.
    assert len(ref["pairs"]) > 2000
    assert np.count_nonzero(np.abs(ref["history"]).sum(axis=1) > 0) > 1000
    assert np.abs(ref["wall"]).sum() > 0
    assert sim.rebuilds > 5 and sim.reorders >= 2
    for snap, _ in others:
        same_bits(ref, snap)
    skin0 = deterministic_runs[("center", 0.0, 2, 3)][1]
    assert skin0.rebuilds == skin0.step_count + 1


def test_run_in_pieces_equals_one_run():
    scene, v, w = agitated_bed(600, seed=3)
    kwargs = dict(box=scene.box, walls=("x-", "x+", "y-", "y+", "z-"), material=MAT, dt=1e-5)
    a = grainsim.Simulation.from_arrays(scene.positions, scene.radii, v, w, **kwargs).run(100)
    b = grainsim.Simulation.from_arrays(scene.positions, scene.radii, v, w, **kwargs)
    b.run(30).run(70)
    same_bits(snapshot(a), snapshot(b))
    assert a.time == b.time == pytest.approx(100 * 1e-5)


def elastic_gas(n, walls, box_size, seed=2, speed=0.5):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.8e-3, 1.2e-3, n)
    side = int(math.ceil(n ** (1 / 3)))
    spacing = box_size / side
    k = np.arange(n)
    x = (np.stack([k % side, (k // side) % side, k // side ** 2], axis=1) + 0.5) * spacing
    x += rng.uniform(-0.02, 0.02, x.shape) * spacing
    v = rng.normal(0.0, speed, (n, 3))
    return x, r, v


def test_energy_conserved_in_an_elastic_frictionless_gas():
    """e = 1, mu = 0, closed box, no gravity: kinetic + elastic energy is conserved.

    Documented tolerance: 2e-3 relative over 10^4 steps at dt = 1/40 of the
    collision time (velocity Verlet's energy error is O(dt^2) during contacts
    and bounded, not drifting)."""
    n = 300
    box = 0.016
    x, r, v = elastic_gas(n, "all", box)
    sim = grainsim.Simulation.from_arrays(x, r, v, box=((0, 0, 0), (box, box, box)),
                                          material=ELASTIC, gravity=(0.0, 0.0, 0.0),
                                          dt=1e-5)
    e0 = sim.energy()
    collisions = [0]
    last = [set()]

    def count(s):
        now = {tuple(p) for p in s.contacts()[0]}
        collisions[0] += len(now - last[0])
        last[0] = now

    sim.add_writer(count, grainsim.Periodic(1))
    totals = []
    sim.add_writer(lambda s: totals.append(s.energy()["total"]), grainsim.Periodic(500))
    sim.run(10_000)
    assert 2 * collisions[0] / n >= 10, collisions[0]
    drift = np.abs(np.array(totals) - e0["total"]).max() / e0["total"]
    assert drift < 2e-3, drift
    assert sim.energy()["rotational"] == 0.0   # no friction: no spin


def test_momentum_conserved_without_walls_and_gravity():
    n = 300
    box = 0.016
    x, r, v = elastic_gas(n, (), box)
    # Big open box: nobody leaves during the test, no wall is ever touched.
    sim = grainsim.Simulation.from_arrays(x, r, v, box=((-1, -1, -1), (1, 1, 1)), walls=(),
                                          material=MAT, gravity=(0.0, 0.0, 0.0), dt=1e-5)
    m = sim.masses[:, None]
    p0 = (m * sim.velocities).sum(axis=0)
    scale = (m * np.abs(sim.velocities)).sum()
    sim.run(2000)
    assert sim.n_active == n
    assert len(sim.contacts()[0]) > 0
    p1 = (m * sim.velocities).sum(axis=0)
    assert np.abs(p1 - p0).max() < 1e-13 * scale


def test_open_faces_deactivate_and_walls_keep_particles_in():
    x = np.array([[0.0, 0.0, 0.002], [-0.006, 0.004, 0.002], [0.004, -0.006, 0.002]])
    v = np.array([[2.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 0.0]])
    sim = grainsim.Simulation.from_arrays(x, np.full(3, 1e-3), v,
                                          box=((-0.01, -0.01, 0.0), (0.01, 0.01, 0.01)),
                                          walls=("x-", "y-", "y+", "z-"), material=MAT, dt=2e-6)
    sim.run(10_000)   # 0.02 s: particle 0 crosses the open x+ face at 0.01 m
    assert sim.active.tolist() == [False, True, True]
    assert sim.left == 1 and sim.stats["left"] == 1
    frozen = sim.positions[0].copy()
    assert frozen[0] > 0.01
    sim.run(100)
    assert np.array_equal(sim.positions[0], frozen)
    # Particle 1 bounced off the y- wall, particle 2 sits on the floor.
    assert sim.velocities[1, 1] > 0.0
    assert sim.positions[:, 2][1:].min() > 0.9e-3
    assert np.all(np.abs(sim.positions[1:]) < 0.01)


def test_history_kept_while_touching_and_dropped_after():
    """Two spheres pressed together sideways: a spring builds up, then is zeroed
    when they separate."""
    x = np.array([[0.0, 0.0, 0.0], [1.99e-3, 0.0, 0.0]])
    v = np.array([[0.0, 0.01, 0.0], [0.0, -0.01, 0.0]])
    sim = grainsim.Simulation.from_arrays(x, [1e-3, 1e-3], v, box=((-1,) * 3, (1,) * 3),
                                          walls=(), material=MAT, gravity=(0, 0, 0), dt=1e-6)
    sim.run(20)
    pairs, history = sim.contacts()
    assert pairs.tolist() == [[0, 1]]
    assert abs(history[0, 1]) > 0.0
    sim.run(4000)   # the elastic repulsion separates them
    assert len(sim.contacts()[0]) == 0
    assert not sim.state_dict()["pair_springs"].any()


def test_too_large_time_step_stops_with_the_state_before():
    x = np.array([[0.0, 0.0, 1.05e-3]])
    sim = grainsim.Simulation.from_arrays(x, [1e-3], [[0.0, 0.0, -5.0]],
                                          box=((-0.01, -0.01, 0.0), (0.01, 0.01, 0.01)),
                                          material=MAT, dt=1e-4)
    with pytest.raises(grainsim.SimulationError) as info:
        for _ in range(100):
            before = snapshot(sim)
            step = sim.step_count
            sim.run(1)
    assert info.value.particle == 0
    assert info.value.step == step + 1
    assert f"step {step + 1}" in str(info.value) and "particle 0" in str(info.value)
    assert sim.step_count == step
    same_bits(before, snapshot(sim))


def test_timings_and_counters():
    sim = grainsim.scenes.settle(300, dt=1e-5)
    sim.run(50)
    for phase in ("grid_build", "pair_search", "forces", "walls", "integration", "history"):
        assert phase in sim.timings and sim.timings[phase] >= 0.0
    assert sim.timings["integration"] > 0.0
    assert sim.rebuilds >= 1 and sim.step_count == 50
    assert sim.time == pytest.approx(50 * 1e-5)


GOOD = dict(box=((0, 0, 0), (0.01, 0.01, 0.01)), material=MAT)
X = np.array([[0.003, 0.003, 0.003], [0.007, 0.007, 0.007]])
R = np.array([1e-3, 1e-3])


@pytest.mark.parametrize("change, match", [
    (dict(model="dem"), "unknown model"),
    (dict(grid="octree"), "unknown grid"),
    (dict(walls=("x-", "top")), "unknown wall name"),
    (dict(walls=("x-", "x-")), "twice"),
    (dict(types=[0, 2]), "types"),
    (dict(types=[0.0, 1.0]), "integers"),
    (dict(material=[MAT, MAT]), "types"),
    (dict(material="steel"), "material"),
    (dict(dt=0.0), "dt"),
    (dict(dt=-1e-5), "dt"),
    (dict(skin=-1.0), "skin"),
    (dict(box=((0, 0, 0), (0.005, 0.01, 0.01))), "outside the box"),
    (dict(box=((0, 0, 0), (0.0, 0.01, 0.01))), "lo < hi"),
    (dict(model="linear"), "normal_stiffness"),
    (dict(gravity=(0, 0)), "gravity"),
    (dict(velocities=np.zeros((3, 3))), "velocities"),
    (dict(angular_velocities=np.zeros((2, 2))), "angular_velocities"),
    (dict(max_overlap=1.5), "max_overlap"),
])
def test_bad_input_raises_value_error(change, match):
    kwargs = dict(GOOD)
    kwargs.update(change)
    with pytest.raises(ValueError, match=match):
        grainsim.Simulation.from_arrays(X, R, **kwargs)


def test_bad_arrays_and_overlaps():
    with pytest.raises(ValueError, match="radii"):
        grainsim.Simulation.from_arrays(X, [1e-3], **GOOD)
    with pytest.raises(ValueError, match="radii"):
        grainsim.Simulation.from_arrays(X, [1e-3, -1e-3], **GOOD)
    with pytest.raises(ValueError, match="positions"):
        grainsim.Simulation.from_arrays(X[:, :2], R, **GOOD)
    with pytest.raises(ValueError, match="positions"):
        grainsim.Simulation.from_arrays([[np.nan, 0, 0], [1, 1, 1]], R, **GOOD)
    # Overlaps within max_overlap are accepted (settled beds load); beyond, rejected.
    near = np.array([[0.003, 0.003, 0.003], [0.003 + 1.9e-3, 0.003, 0.003]])
    grainsim.Simulation.from_arrays(near, R, **GOOD)
    deep = np.array([[0.003, 0.003, 0.003], [0.003 + 1.2e-3, 0.003, 0.003]])
    with pytest.raises(ValueError, match="particles 0 and 1 overlap"):
        grainsim.Simulation.from_arrays(deep, R, **GOOD)
    with pytest.raises(ValueError, match="overlaps wall 'z-'"):
        grainsim.Simulation.from_arrays([[0.005, 0.005, 0.0005]], [1e-3], **GOOD)
