"""Frozen particles: in contacts, never moving; the force on them is reported."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import grainsim
from grainsim.base.threads import max_threads

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.3, friction=0.5)
SMOOTH = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                           restitution=0.2, friction=0.0)


def base_and_pile(threads=1, frozen=True):
    """A frozen 6 x 6 layer with 20 spheres dropped on it; side walls, open below.

    Frictionless, so the side walls carry none of the weight: the base carries it all.
    """
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6), indexing="ij"), -1).reshape(-1, 2)
    base = np.column_stack([(g + 0.5) * 2.0e-3, np.full(len(g), 1.0e-3)])
    rng = np.random.default_rng(2)
    top = np.column_stack([rng.uniform(2e-3, 10e-3, (20, 2)), 3.5e-3 + 2.2e-3 * np.arange(20)])
    x = np.vstack([base, top])
    mask = np.r_[np.ones(len(base), bool), np.zeros(len(top), bool)] if frozen else None
    return grainsim.Simulation.from_arrays(x, np.full(len(x), 0.99e-3),
                                           box=((0.0, 0.0, -0.01), (0.012, 0.012, 0.06)),
                                           walls=("x-", "x+", "y-", "y+"),
                                           material=SMOOTH, frozen=mask,
                                           reorder_every=1, threads=threads)


@pytest.fixture(scope="module")
def settled():
    sim = base_and_pile()
    start = sim.positions
    sim.run(25_000)
    return sim, start


def test_frozen_particles_never_move_but_carry_the_pile(settled):
    sim, start = settled
    frozen = sim.frozen
    assert frozen.sum() == 36
    np.testing.assert_array_equal(sim.positions[frozen], start[frozen])
    assert np.all(sim.velocities[frozen] == 0) and np.all(sim.angular_velocities[frozen] == 0)
    # The pile rests on the base: everything mobile is above it, and the base holds it up.
    assert np.all(sim.positions[~frozen, 2] > 1.5e-3)
    weight = sim.masses[~frozen].sum() * 9.81
    force = sim.frozen_force()
    assert force[2] == pytest.approx(-weight, rel=0.01)
    # At rest the pile's forces balance: base + side walls + gravity = 0 (frozen particles
    # touch no wall).
    on_walls = sim.wall_forces().force.sum(axis=0)
    np.testing.assert_allclose(force + on_walls, [0.0, 0.0, -weight], rtol=0,
                               atol=0.01 * weight)
    pairs = sim.contacts()[0]
    assert np.any(frozen[pairs[:, 0]] != frozen[pairs[:, 1]]), "base-pile contacts"


def test_without_freezing_the_base_falls():
    sim = base_and_pile(frozen=False)
    sim.run(2000)
    assert sim.positions[:36, 2].max() < 1.0e-3 - 1e-4
    assert np.all(sim.frozen_force() == 0.0)


def test_frozen_state_round_trips_and_is_thread_independent(settled, tmp_path):
    sim, _ = settled
    threads = min(2, max_threads())
    other = base_and_pile(threads=threads)
    other.run(12_000)
    loaded = grainsim.load_checkpoint(grainsim.save_checkpoint(tmp_path / "f.npz", other))
    np.testing.assert_array_equal(loaded.frozen, other.frozen)
    loaded.run(13_000)
    np.testing.assert_array_equal(loaded.positions, sim.positions)
    state = other.state_dict()
    with pytest.raises(ValueError, match=r"state\['frozen'\] differs"):
        base_and_pile(frozen=False).load_state_dict(state)


def test_bad_frozen_masks():
    x = np.array([[0.0, 0.0, 0.0], [0.005, 0.0, 0.0]])
    kwargs = dict(box=((-0.01,) * 3, (0.01,) * 3), material=MAT)
    with pytest.raises(ValueError, match="frozen must be a boolean mask of shape"):
        grainsim.Simulation.from_arrays(x, [1e-3, 1e-3], frozen=[True], **kwargs)
    with pytest.raises(ValueError, match="frozen must hold booleans"):
        grainsim.Simulation.from_arrays(x, [1e-3, 1e-3], frozen=[2, 0], **kwargs)
    with pytest.raises(ValueError, match="frozen particle 1 has a velocity"):
        grainsim.Simulation.from_arrays(x, [1e-3, 1e-3], [[0, 0, 0], [0, 1.0, 0]],
                                        frozen=[False, True], **kwargs)


def test_frozen_types_in_scene_files(tmp_path):
    positions = np.array([[0.005, 0.005, 0.001], [0.005, 0.005, 0.0032]])
    grainsim.io.save_particles(tmp_path / "p.csv", positions, np.array([1e-3, 1e-3]),
                               types=np.array([1, 0]))
    (tmp_path / "s.toml").write_text("""\
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.01]
walls = []

[particles]
file = "p.csv"

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.3
friction = 0.5

[physics]
types = ["glass", "glass"]
frozen_types = [1]

[run]
steps = 3000

[output.log]
every = 1000
""")
    result = grainsim.io.run_scene(tmp_path / "s.toml", directory=tmp_path / "out", quiet=True)
    sim = result.simulation
    assert sim.frozen.tolist() == [True, False]
    np.testing.assert_array_equal(sim.positions[0], positions[0])
    with open(tmp_path / "out" / "log.csv") as handle:
        last = list(csv.DictReader(handle))[-1]
    assert float(last["frozen_force_z"]) < 0
    bad = (tmp_path / "s.toml").read_text().replace("frozen_types = [1]", "frozen_types = [2]")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(grainsim.io.SceneError, match="frozen_types"):
        grainsim.io.read_scene(tmp_path / "bad.toml")


def test_frozen_particles_may_overlap_each_other_and_never_interact():
    """A rough base may overlap itself (LAMMPS' chute base does): frozen-frozen pairs are
    left out of the pair list, as ``neigh_modify exclude group bottom bottom``."""
    base = np.array([[1.0e-3, 1.0e-3, 1.0e-3], [1.6e-3, 1.0e-3, 1.0e-3]])   # 70 % overlap
    ball = np.array([[1.3e-3, 1.0e-3, 2.967e-3]])                        # just touching
    radii = np.full(3, 1.0e-3)
    box = ((0.0, 0.0, -0.01), (0.01, 0.01, 0.02))
    sim = grainsim.Simulation.from_arrays(np.vstack([base, ball]), radii, box=box, walls=(),
                                          material=MAT, frozen=[True, True, False])
    assert not np.any(np.all(sim.contacts()[0] < 2, axis=1))
    sim.run(5000)                                         # comes to rest on the base
    pairs = sim.contact_forces().pairs
    assert not np.any(np.all(pairs < 2, axis=1))          # no base-base contact
    assert np.any(pairs[:, 1] == 2)                       # the ball rests on the base
    # At rest, the base carries the ball's weight.
    weight = sim.masses[2] * 9.81
    np.testing.assert_allclose(sim.frozen_force(), [0.0, 0.0, -weight], rtol=0,
                               atol=1e-3 * weight)
    # Without freezing the same overlap is refused before any work.
    with pytest.raises(ValueError, match="overlap by"):
        grainsim.Simulation.from_arrays(np.vstack([base, ball]), radii, box=box, walls=(),
                                        material=MAT)
