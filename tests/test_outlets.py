"""Outlets and removed particles: who leaves, when, with what; mass balance; determinism."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import grainsim
from grainsim.base.threads import max_threads

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
SIDE = 0.011


def column(threads=1, outlets=None):
    """125 spheres falling in a 5 x 5 column; an outlet fills the bottom, the top is open."""
    index = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(1)
    x = (index + 0.5) * 2.2e-3 + [0.0, 0.0, 0.004]
    x = x[rng.permutation(len(x))]
    v = rng.normal(0.0, 0.05, x.shape)
    v[np.argsort(x[:, 2])[-5:], 2] = 0.6  # the top five rise: the open top takes them
    if outlets is None:
        outlets = [grainsim.Outlet(((0, 0, -1), (SIDE, SIDE, 0.002)), name="bottom")]
    return grainsim.Simulation.from_arrays(
        x, rng.uniform(0.95e-3, 1e-3, len(x)), v, box=((0, 0, 0), (SIDE, SIDE, 0.016)),
        walls=("x-", "x+", "y-", "y+"), material=MAT, reorder_every=1, threads=threads,
        outlets=outlets)


@pytest.fixture(scope="module")
def drained():
    sim = column()
    sim.run(3000)
    return sim


def test_outlet_removes_and_accounts_for_every_particle(drained):
    sim = drained
    totals = sim.outlet_totals()["bottom"]
    removed = sim.removed()
    assert totals["count"] >= 25 and sim.left >= 1
    # Mass balance to the particle: present + removed = all; by outlet + by faces = removed.
    assert sim.n_active + len(removed) == sim.n
    assert totals["count"] + sim.left == len(removed)
    assert totals["count"] == removed.where.count("bottom")
    assert sim.left == removed.where.count("z+")
    np.testing.assert_allclose(totals["mass"], removed.masses[np.array(removed.where) ==
                                                              "bottom"].sum(), rtol=1e-12)
    np.testing.assert_array_equal(removed.ids, np.flatnonzero(~sim.active))
    # Their final state: in the outlet, or past the open top, and kept as it was.
    bottom = np.array(removed.where) == "bottom"
    assert np.all(removed.positions[bottom, 2] <= 0.002)
    assert np.all(removed.positions[~bottom, 2] > 0.016)
    np.testing.assert_array_equal(removed.positions, sim.positions[removed.ids])
    assert np.all((removed.step > 0) & (removed.step <= sim.step_count))
    np.testing.assert_allclose(removed.time, removed.step * sim.dt)


def test_removed_particles_take_no_part(drained):
    sim = drained
    pairs = sim.contacts()[0]
    assert np.all(sim.active[pairs])
    assert sim.wall_forces().particle_contacts[~sim.active].sum() == 0


def test_outlets_are_deterministic_across_threads_and_state_dicts(drained):
    threads = min(2, max_threads())
    sim = column(threads=threads)
    sim.run(1700)
    state = sim.state_dict()
    resumed = grainsim.Simulation.from_state_dict(state, **sim.config())
    assert resumed.outlet_totals() == sim.outlet_totals()
    resumed.run(1300)
    for other in (resumed, sim.run(1300)):
        np.testing.assert_array_equal(other.positions, drained.positions)
        np.testing.assert_array_equal(other.removed().step, drained.removed().step)
        assert other.outlet_totals() == drained.outlet_totals()


def test_outlets_survive_a_checkpoint(tmp_path, drained):
    sim = column()
    sim.run(1500)
    path = grainsim.save_checkpoint(tmp_path / "run.npz", sim)
    loaded = grainsim.load_checkpoint(path)
    assert [name for name, _ in loaded.outlets] == ["bottom"]
    loaded.run(1500)
    np.testing.assert_array_equal(loaded.positions, drained.positions)
    assert loaded.outlet_totals() == drained.outlet_totals()


def test_log_reports_outlet_totals_and_rates(tmp_path):
    sim = column()
    sim.add_writer(grainsim.LogWriter(tmp_path / "log.csv"), grainsim.Periodic(300))
    sim.run(3000)
    with open(tmp_path / "log.csv") as handle:
        rows = list(csv.DictReader(handle))
    count = np.array([int(r["outlet_bottom_count"]) for r in rows])
    mass = np.array([float(r["outlet_bottom_mass"]) for r in rows])
    t = np.array([float(r["time"]) for r in rows])
    assert count[-1] == sim.outlet_totals()["bottom"]["count"]
    rates = np.array([float(r["outlet_bottom_rate"]) for r in rows])
    mass_rates = np.array([float(r["outlet_bottom_mass_rate"]) for r in rows])
    np.testing.assert_allclose(rates[1:] * np.diff(t), np.diff(count), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(mass_rates[1:] * np.diff(t), np.diff(mass), rtol=1e-9,
                               atol=1e-15)
    assert rates[0] == pytest.approx(count[0] / t[0])


def test_two_outlets_and_default_names():
    low = grainsim.Outlet(((0, 0, -1), (SIDE / 2, SIDE, 0.002)))
    sim = column(outlets=[low, grainsim.Outlet(((SIDE / 2, 0, -1), (SIDE, SIDE, 0.002)))])
    sim.run(3000)
    totals = sim.outlet_totals()
    assert list(totals) == ["outlet0", "outlet1"]
    assert totals["outlet0"]["count"] > 0 and totals["outlet1"]["count"] > 0
    assert sum(t["count"] for t in totals.values()) + sim.left == len(sim.removed())
    with pytest.raises(ValueError, match="already attached"):
        sim.add_outlet(grainsim.Outlet(((0, 0, 0), (1, 1, 1)), name="outlet0"))


@pytest.mark.parametrize("region, name, match", [
    (((0, 0, 0), (1, 1)), None, "pair"),
    (((0, 0, 1), (1, 1, 0)), None, "lo < hi"),
    (None, None, "needs a region"),
    (((0, 0, 0), (1, 1, 1)), "a b", "name"),
    (((0, 0, 0), (1, 1, 1)), "", "name"),
    # removed().where names the open face a particle crossed: "z-" would be ambiguous.
    (((0, 0, 0), (1, 1, 1)), "z-", "outlet name 'z-' is the name of a box face"),
    (((0, 0, 0), (1, 1, 1)), "y-", "outlet name 'y-' is the name of a box face"),
])
def test_bad_outlets(region, name, match):
    with pytest.raises(ValueError, match=match):
        grainsim.Outlet(region, name=name)


def test_outlets_must_be_outlets():
    with pytest.raises(ValueError, match="outlets\\[0\\] is not a grainsim.Outlet"):
        column(outlets=[((0, 0, 0), (1, 1, 1))])
