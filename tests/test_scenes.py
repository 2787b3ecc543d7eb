"""Built-in scenes: the settle scene's lattice is sound and it settles."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

import grainsim
from grainsim.scenes import (
    SETTLE_WALLS,
    jittered_lattice,
    lattice_shape,
    lattice_spacing,
    separated_lattice,
    settle_particles,
)


def test_settle_particles_are_separated_and_inside():
    scene = settle_particles(2000, r_min=0.75e-3, r_max=1.25e-3, seed=4)
    x, r = scene.positions, scene.radii
    lo, hi = scene.box
    assert x.shape == (2000, 3) and r.shape == (2000,)
    assert r.min() >= 0.75e-3 and r.max() <= 1.25e-3
    assert np.all(x - r[:, None] > lo) and np.all(x + r[:, None] < hi)
    assert len(grainsim.find_contacts(x, r)) == 0       # nobody touches at start
    again = settle_particles(2000, r_min=0.75e-3, r_max=1.25e-3, seed=4)
    assert np.array_equal(again.positions, x)            # seeded


def test_settle_particles_are_unchanged():
    """settle_particles(1000), bit for bit (digest of issue 12's code)."""
    scene = settle_particles(1000)
    digest = hashlib.sha256()
    for array in (scene.positions, scene.radii, *scene.box):
        digest.update(np.ascontiguousarray(array, dtype="<f8").tobytes())
    assert digest.hexdigest() == "950a95b512e2fe4fb0d8dd07e126f78abff65ca73db26906d07a4305ef3a87d6"


def test_separated_lattice_spheres_never_touch():
    rng = np.random.default_rng(1)
    r_max, gap = 1.0, 0.05
    shape = lattice_shape([9.0, 5.0, 4.3], r_max, gap)
    assert shape == (4, 2, 2)
    x = separated_lattice((1.0, -2.0, 0.5), shape, r_max, gap, rng, 15)
    assert x.shape == (15, 3)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(15, 1)]
    assert d.min() > 2 * r_max
    spacing = lattice_spacing(r_max, gap)
    corner = np.array([1.0, -2.0, 0.5])
    assert np.all(x - r_max > corner) and np.all(x + r_max < corner + np.array(shape) * spacing)


def test_jittered_lattice_bounds():
    rng = np.random.default_rng(0)
    p = jittered_lattice((3, 2, 2), 1.0, (0, 0, 0), 0.1, rng)
    sites = np.round(p)
    assert len(np.unique(sites, axis=0)) == 12
    assert np.abs(p - sites).max() <= 0.1
    with pytest.raises(ValueError, match="jitter"):
        jittered_lattice((2, 2, 2), 1.0, (0, 0, 0), 0.6, rng)


def test_settle_scene_falls_onto_the_floor_and_stays_in():
    sim = grainsim.scenes.settle(400, dt=1e-5, seed=1)
    assert sim.box.walls == SETTLE_WALLS
    z0 = sim.positions[:, 2].mean()
    sim.run(8000)
    z = sim.positions[:, 2]
    assert z.mean() < z0                                  # it fell
    assert sim.n_active == 400                            # nobody left the box
    assert (z - sim.radii).min() > -0.25 * 1.25e-3        # the floor holds
    assert len(sim.contacts()[0]) > 300                   # a bed has formed
