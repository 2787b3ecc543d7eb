"""Insertion over time: counts and rates, overlap-free placement, shortfalls, determinism."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

import grainsim
from grainsim.base.threads import max_threads

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
BOX = ((0.0, 0.0, 0.0), (0.02, 0.02, 0.04))
WALLS = ("x-", "x+", "y-", "y+", "z-")
RADIUS = {"distribution": "uniform", "min": 0.7e-3, "max": 1.0e-3}


def pour(threads=1, **options):
    spec = dict(region=((0.0, 0.0, 0.02), (0.02, 0.02, 0.04)), rate=20_000.0, count=400,
                radius=RADIUS, velocity=(0.0, 0.0, -0.3), velocity_spread=0.02, seed=7,
                every=50)
    spec.update(options)
    insertion = grainsim.Insertion(**spec)
    sim = grainsim.Simulation.from_arrays(np.empty((0, 3)), np.empty(0), box=BOX, walls=WALLS,
                                          material=MAT, insertions=[insertion],
                                          reorder_every=1, threads=threads)
    return sim, insertion


class InsertionWatch:
    """A writer checking, after every step, that particles new at it overlap nothing."""

    def __init__(self, sim):
        self.seen = sim.n  # the batch at step 0 ran when the simulation was made
        self.batches = [(0, sim.n)]

    def __call__(self, sim):
        if sim.n == self.seen:
            return
        new = np.arange(self.seen, sim.n)
        x, r = sim.positions, sim.radii
        pairs = grainsim.find_contacts(x[sim.active], r[sim.active], grid="brute").pairs
        ids = np.flatnonzero(sim.active)[pairs]
        assert not np.isin(ids, new).any(), f"new particles overlap at step {sim.step_count}"
        lo, hi = np.array(BOX[0]), np.array(BOX[1])
        gaps = np.concatenate([x[new] - lo, hi - x[new]], axis=1)[:, [0, 3, 1, 4, 2]]
        assert np.all(gaps > r[new, None]), "new particles touch a wall"
        assert np.all(sim.active[new])
        self.batches.append((sim.step_count, len(new)))
        self.seen = sim.n


@pytest.fixture(scope="module")
def poured():
    sim, insertion = pour()
    watch = sim.add_writer(InsertionWatch(sim), 1)
    sim.run(2500)
    return sim, insertion, watch


def test_particles_arrive_at_the_rate_until_the_count(poured):
    sim, insertion, watch = poured
    assert insertion.inserted == sim.n == 400 and insertion.missed == 0
    interval = insertion.every * sim.dt
    # Batch b = 0, 1, ... (every 50 steps from step 0) brings the total to
    # floor(rate * (b + 1) * interval), capped at the count.
    steps = [s for s, _ in watch.batches]
    assert steps == list(range(0, 50 * len(steps), 50))
    totals = np.cumsum([n for _, n in watch.batches])
    expected = [min(400, math.floor(20_000.0 * (b + 1) * interval + 1e-9))
                for b in range(len(totals))]
    assert totals.tolist() == expected
    assert insertion.finished and insertion.batches == len(steps)


def test_inserted_particles_get_the_next_ids_and_the_insertion_velocity():
    sim, insertion = pour(velocity_spread=0.0, count=100)
    assert sim.n == insertion.inserted > 0  # the first batch, at step 0
    np.testing.assert_array_equal(sim.velocities, np.tile([0.0, 0.0, -0.3], (sim.n, 1)))
    assert np.all(sim.angular_velocities == 0.0)
    assert np.all((sim.radii >= 0.7e-3) & (sim.radii <= 1.0e-3))
    np.testing.assert_array_equal(sim.forces, sim.masses[:, None] * np.array([0, 0, -9.81]))
    before = sim.positions
    sim.run(100)
    # They fall freely (no spin, no collision yet): x and y stay, later ids follow.
    np.testing.assert_array_equal(sim.positions[:len(before)][:, :2], before[:, :2])
    sim.run(900)
    assert sim.n == 100


def test_mass_targets():
    sim, insertion = pour(rate=None, mass_rate=0.5, count=None, mass=0.004)
    sim.run(3000)
    assert insertion.finished
    one = grainsim.physics.materials.sphere_mass(1.0e-3, 2500.0)
    assert 0.004 - one <= insertion.inserted_mass <= 0.004
    assert insertion.inserted_mass == pytest.approx(sim.masses.sum(), rel=1e-12)
    assert sim.insertion_totals()["insertion0"]["mass"] == insertion.inserted_mass


def test_a_full_region_reports_its_shortfall_and_retries():
    region = ((0.0, 0.0, 0.0), (0.006, 0.006, 0.006))  # room for a few dozen
    sim, insertion = pour(region=region, rate=1e6, count=None, radius=1.0e-3, every=20,
                          velocity=(0, 0, 0), velocity_spread=0.0, attempts=20)
    first = insertion.inserted
    assert insertion.missed > 0 and first > 0
    sim.run(400)
    due = math.floor(1e6 * insertion.batches * insertion.every * sim.dt + 1e-9)
    assert insertion.inserted < due  # behind schedule, and it says so
    assert insertion.missed >= insertion.batches  # every batch tried and fell short
    assert sim.n == insertion.inserted


def test_insertion_is_deterministic_across_threads_and_state_dicts(poured):
    sim, _, _ = poured
    threads = min(2, max_threads())
    other, _ = pour(threads=threads)
    other.run(1234)  # between two batches
    state = other.state_dict()
    resumed = grainsim.Simulation.from_state_dict(state, **other.config())
    assert resumed.insertion_totals() == other.insertion_totals()
    for s in (resumed.run(1266), other.run(1266)):
        np.testing.assert_array_equal(s.positions, sim.positions)
        np.testing.assert_array_equal(s.velocities, sim.velocities)
        assert s.insertion_totals() == sim.insertion_totals()


def test_insertion_survives_a_checkpoint_at_a_batch_step(tmp_path, poured):
    sim, _, _ = poured
    other, _ = pour()
    other.run(1200)  # a batch ran after this very step
    loaded = grainsim.load_checkpoint(grainsim.save_checkpoint(tmp_path / "c.npz", other))
    assert loaded.n == other.n
    loaded.run(1300)
    np.testing.assert_array_equal(loaded.positions, sim.positions)


def test_mass_balance_with_an_outlet(tmp_path):
    """Inserted = present + removed, to the particle; the log says the same."""
    outlet = grainsim.Outlet(((0.0, 0.0, -1.0), (0.01, 0.02, 0.004)), name="drain")
    sim, insertion = pour(count=400)
    sim.add_outlet(outlet)
    sim.add_writer(grainsim.LogWriter(tmp_path / "log.csv"), 250)
    sim.run(5000)
    removed = sim.removed()
    assert sim.outlet_totals()["drain"]["count"] > 0
    assert insertion.inserted == sim.n == sim.n_active + len(removed)
    mass_in = insertion.inserted_mass
    mass_now = sim.masses[sim.active].sum()
    assert mass_in == pytest.approx(mass_now + removed.masses.sum(), rel=1e-12)
    with open(tmp_path / "log.csv") as handle:
        last = list(csv.DictReader(handle))[-1]
    assert int(last["insertion_insertion0_count"]) == insertion.inserted
    assert int(last["active"]) + int(last["outlet_drain_count"]) + int(last["left"]) == \
        insertion.inserted


def test_starting_empty_needs_dt_and_skin_or_insertions():
    with pytest.raises(ValueError, match="needs dt and skin"):
        grainsim.Simulation.from_arrays(np.empty((0, 3)), np.empty(0), box=BOX, material=MAT)
    sim = grainsim.Simulation.from_arrays(np.empty((0, 3)), np.empty(0), box=BOX, material=MAT,
                                          dt=1e-5, skin=1e-4)
    sim.run(10)
    assert sim.n == 0 and sim.energy()["total"] == 0.0 and len(sim.contacts()[0]) == 0
    insertion = sim.add_insertion(grainsim.Insertion(BOX, rate=1e5, count=10, radius=1e-3,
                                                     every=5, start=2e-4))
    sim.run(30)
    assert sim.n == 10 == insertion.inserted


@pytest.mark.parametrize("change, match", [
    (dict(rate=None), "exactly one of rate"),
    (dict(mass_rate=1.0), "exactly one of rate"),
    (dict(rate=-1.0), "rate must be positive"),
    (dict(count=0), "count must be an integer"),
    (dict(radius={"distribution": "cubic", "min": 1e-3, "max": 2e-3}), "distribution"),
    (dict(radius={"min": 2e-3, "max": 1e-3}), "exceeds max"),
    (dict(radius=0.05), "too small"),
    (dict(velocity=(0, 0)), "velocity"),
    (dict(start=-1.0), "start"),
    (dict(start=1.0, stop=0.5), "stop"),
    (dict(every=0), "every"),
    (dict(seed=-3), "seed"),
    (dict(name="two words"), "name"),
])
def test_bad_insertions(change, match):
    spec = dict(region=((0, 0, 0), (0.02, 0.02, 0.02)), rate=100.0, radius=1e-3)
    spec.update(change)
    with pytest.raises(ValueError, match=match):
        grainsim.Insertion(**spec)


def test_an_insertion_belongs_to_one_simulation():
    sim, insertion = pour()
    with pytest.raises(ValueError, match="another simulation"):
        grainsim.Simulation.from_arrays(np.empty((0, 3)), np.empty(0), box=BOX, material=MAT,
                                        insertions=[insertion])
    with pytest.raises(ValueError, match="type 3 is not a material index"):
        sim.add_insertion(grainsim.Insertion(BOX, rate=1.0, radius=1e-3, type=3))


POUR_SCENE = """\
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.02, 0.02, 0.04]
walls = ["x-", "x+", "y-", "y+", "z-"]

[particles]
count = 0

[[insertions]]
name = "pour"
region = {{ lo = [0.0, 0.0, 0.02], hi = [0.02, 0.02, 0.04] }}
rate = 20000.0
count = 300
radius = {{ distribution = "uniform", min = 0.7e-3, max = 1.0e-3 }}
velocity = [0.0, 0.0, -0.3]
every = 50
seed = 7

[[outlets]]
name = "drain"
region = {{ lo = [0.0, 0.0, -0.01], hi = [0.01, 0.02, 0.003] }}

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[grid]
reorder_every = 1

[run]
steps = {steps}
threads = 1

[output.log]
every = 100
{extra}"""


def test_scene_files_with_insertions_and_outlets(tmp_path):
    path = tmp_path / "pour.toml"
    path.write_text(POUR_SCENE.format(steps=5000, extra=""))
    scene = grainsim.io.read_scene(path)
    again = grainsim.io.parse_scene(scene.to_toml())
    assert again.config == scene.config  # defaults written out, read back the same
    sim = scene.build_simulation()
    assert [n for n, _ in sim.insertions] == ["pour"] and [n for n, _ in sim.outlets] == ["drain"]
    whole = grainsim.io.run_scene(path, directory=tmp_path / "whole", quiet=True)
    split = grainsim.io.run_scene(path, directory=tmp_path / "split", quiet=True, stop_at=2222,
                                  checkpoint_every=1000)
    resumed = grainsim.io.resume_run(split.checkpoint, quiet=True)
    a, b = whole.simulation, resumed.simulation
    assert a.n == b.n == 300
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.outlet_totals() == b.outlet_totals() and a.outlet_totals()["drain"]["count"] > 0
    log = (tmp_path / "whole" / "log.csv").read_text().splitlines()
    assert log[0] == (tmp_path / "split" / "log.csv").read_text().splitlines()[0]
    assert "insertion_pour_missed" in log[0] and "outlet_drain_mass_rate" in log[0]


@pytest.mark.parametrize("extra, match", [
    ("[[insertions]]\nregion = { lo = [0, 0, 0], hi = [0.02, 0.02, 0.02] }\nrate = 10.0\n",
     "insertions.*radius"),
    ("[[insertions]]\nregion = { lo = [0, 0, 0], hi = [0.02, 0.02, 0.02] }\nradius = 1e-3\n"
     "rate = 10.0\nmass_rate = 1.0\n", "exactly one of rate"),
    ("[[insertions]]\nregion = { lo = [0, 0, 0], hi = [0.02, 0.02, 0.02] }\nradius = 1e-3\n"
     "rate = 10.0\ntype = 2\n", "type 2 is not an index"),
    ("[[insertions]]\nregion = { lo = [0.05, 0, 0], hi = [0.07, 0.02, 0.02] }\n"
     "radius = 1e-3\nrate = 10.0\n",
     r":\d+: insertions\[1\]\.region: region lo=\[0\.05, 0\.0, 0\.0\] "
     r"hi=\[0\.07, 0\.02, 0\.02\] lies outside the box"),
    ("[[outlets]]\nregion = { lo = [0, 0, 1], hi = [1, 1, 0] }\n", "lo < hi"),
    ("[[outlets]]\nregion = { lo = [0, 0, 0], hi = [1, 1, 1] }\nsize = 3\n", "unknown key"),
])
def test_bad_insertion_and_outlet_tables(tmp_path, extra, match):
    path = tmp_path / "bad.toml"
    path.write_text(POUR_SCENE.format(steps=10, extra=extra))
    with pytest.raises(grainsim.io.SceneError, match=match) as raised:
        grainsim.io.read_scene(path)
    assert str(path) in str(raised.value)


def test_the_pour_example_loads_and_pours():
    from pathlib import Path

    sim = grainsim.load_scene(Path(__file__).parents[1] / "examples" / "pour.toml")
    assert sim.n > 0 and sim.n == sim.insertion_totals()["pour"]["count"]
    n0 = sim.n
    sim.run(400)
    assert sim.n > n0


def test_particle_arrays_grow_without_copying_while_there_is_room():
    """The README's amortised growth: a longer view of the same buffer, a copy only when full."""
    from grainsim.engine.particles import grown as _grown

    start = np.arange(12.0).reshape(4, 3)
    first = _grown(start, 6)  # no room yet: one copy into a larger buffer
    assert not np.shares_memory(first, start) and first.base.shape[0] > 6
    np.testing.assert_array_equal(first[:4], start)
    second = _grown(first, 9)
    assert second.base is first.base  # room left: nothing copied
    np.testing.assert_array_equal(second[:4], start)
    full = _grown(second, first.base.shape[0] + 1)
    assert full.base is not first.base and full.base.shape[0] >= 1.5 * first.base.shape[0]


def test_a_backlog_is_retried_at_most_twice_a_batch_at_once():
    region = ((0.0, 0.0, 0.0), (0.006, 0.006, 0.006))
    sim, insertion = pour(region=region, rate=1e6, count=None, radius=1.0e-3, every=20,
                          velocity=(0, 0, 0), velocity_spread=0.0, attempts=20)
    sim.run(200)
    per_batch = 1e6 * insertion.every * sim.dt
    cap = 2 * math.ceil(per_batch) + 1
    # Each batch tried at most ``cap`` particles: placed plus missed.
    assert insertion.inserted + insertion.missed <= cap * insertion.batches
    assert insertion.inserted + insertion.missed > per_batch * insertion.batches  # backlog


def test_errors_in_a_later_insertion_table_name_its_line(tmp_path):
    extra = ("[[insertions]]\nname = \"second\"\n"
             "region = { lo = [0, 0, 0], hi = [0.02, 0.02, 0.02] }\nradius = 1e-3\n"
             "rate = 10.0\nbogus = 1\n")
    path = tmp_path / "two.toml"
    path.write_text(POUR_SCENE.format(steps=10, extra=extra))
    with pytest.raises(grainsim.io.SceneError, match="unknown key") as raised:
        grainsim.io.read_scene(path)
    line = path.read_text().splitlines().index("bogus = 1") + 1
    assert raised.value.line == line and raised.value.key == "insertions[1].bogus"


def test_an_insertion_of_a_frozen_type_is_refused(tmp_path):
    text = POUR_SCENE.format(steps=10, extra="").replace(
        "[grid]", "[physics]\nfrozen_types = [0]\n\n[grid]")
    path = tmp_path / "frozen.toml"
    path.write_text(text)
    with pytest.raises(grainsim.io.SceneError, match="frozen"):
        grainsim.io.read_scene(path)
