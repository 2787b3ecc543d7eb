"""Writers with triggers: when they run, in which order, what a failing one leaves."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import grainsim
from grainsim.engine.triggers import Periodic, PeriodicTime, Trigger

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)


def falling_pair():
    x = np.array([[0.005, 0.005, 0.001], [0.005, 0.0071, 0.004]])  # one on the floor
    return grainsim.Simulation.from_arrays(x, [1e-3, 1e-3], box=((0, 0, 0), (0.01,) * 3),
                                           walls=("x-", "x+", "y-", "y+", "z-"), material=MAT)


def test_periodic_trigger():
    trigger = Periodic(5)
    assert [s for s in range(21) if trigger.active(s)] == [0, 5, 10, 15, 20]
    shifted = Periodic(4, phase=3)
    assert [s for s in range(16) if shifted.active(s)] == [3, 7, 11, 15]
    timed = PeriodicTime(1e-3, dt=3e-4)
    assert timed.every == 3
    for bad in (0, -2, 1.5, True, "3"):
        with pytest.raises(ValueError, match="every"):
            Periodic(bad)
    with pytest.raises(ValueError, match="phase"):
        Periodic(3, phase=-1)
    with pytest.raises(ValueError, match="interval"):
        PeriodicTime(0.0, dt=1e-3)


def test_writers_run_after_the_steps_their_trigger_names_in_order():
    sim = falling_pair()
    calls = []
    sim.add_writer(lambda s: calls.append(("a", s.step_count)), Periodic(3))
    sim.add_writer(lambda s: calls.append(("b", s.step_count)), 2)
    sim.add_writer(lambda s: calls.append(("c", s.step_count)), Periodic(4, phase=1))
    sim.run(6)
    assert calls == [("c", 1), ("b", 2), ("a", 3), ("b", 4), ("c", 5), ("a", 6), ("b", 6)]
    assert [type(e.trigger).__name__ for e in sim.writers] == ["Periodic"] * 3
    assert sim.timings["writers"] > 0.0


def test_fire_writers_at_start_and_end_runs_each_once():
    sim = falling_pair()
    calls = []
    first = sim.add_writer(lambda s: calls.append(("a", s.step_count)), Periodic(4))
    sim.add_writer(lambda s: calls.append(("b", s.step_count)), Periodic(5))
    sim.fire_writers(force=True)   # step 0, as a runner does
    sim.run(4)
    sim.fire_writers(force=True)   # the last step: "a" already ran at 4
    assert calls == [("a", 0), ("b", 0), ("a", 4), ("b", 4)]
    sim.remove_writer(first)
    assert len(sim.writers) == 1
    with pytest.raises(ValueError, match="not attached"):
        sim.remove_writer(first)


def test_a_custom_trigger():
    class Once(Trigger):
        def __init__(self, step):
            self.step = step

        def active(self, step):
            return step == self.step

    sim = falling_pair()
    seen = []
    sim.add_writer(lambda s: seen.append(s.step_count), Once(7))
    sim.run(10)
    assert seen == [7]


@pytest.mark.parametrize("writer, trigger, match", [
    ("log.csv", 1, "writer must be callable"),
    (print, 0, "every must be"),
    (print, "often", "trigger must be"),
    (print, 2.5, "trigger must be"),
])
def test_bad_writers_and_triggers(writer, trigger, match):
    with pytest.raises(ValueError, match=match):
        falling_pair().add_writer(writer, trigger)


def test_a_trigger_without_active_is_refused_when_attached():
    # It escaped run() as a raw NotImplementedError from Trigger.active.
    class Lazy(Trigger):
        def __repr__(self):
            return "Lazy()"

    sim = falling_pair()
    with pytest.raises(ValueError, match=r"trigger Lazy\(\) \(Lazy\) does not define "
                                         r"active\(step\)"):
        sim.add_writer(print, Lazy())
    assert sim.writers == ()


def test_a_trigger_answering_with_an_array_is_named():
    # NumPy's "truth value of an array ... is ambiguous" escaped run() before.
    class Steps(Trigger):
        def active(self, step):
            return np.array([step, step]) == 3

        def __repr__(self):
            return "Steps()"

    sim = falling_pair()
    sim.add_writer(print, Steps())
    with pytest.raises(TypeError, match=r"trigger Steps\(\) of writer .*print.*: active\(1\) "
                                        r"returned ndarray .*, not a bool"):
        sim.run(5)
    assert sim.step_count == 1  # the step it was asked after is kept


def test_a_failing_writer_stops_the_run_with_the_last_step_intact():
    sim = falling_pair()

    def broken(s):
        if s.step_count == 7:
            raise OSError("disk full")

    sim.add_writer(broken, 1)
    with pytest.raises(grainsim.WriterError, match="at step 7") as raised:
        sim.run(20)
    assert isinstance(raised.value.__cause__, OSError)
    assert raised.value.step == 7 and raised.value.writer is broken
    assert sim.step_count == 7
    straight = falling_pair().run(7)
    np.testing.assert_array_equal(sim.positions, straight.positions)
    np.testing.assert_array_equal(sim.velocities, straight.velocities)
    # Without the writer the run goes on exactly as one never stopped.
    sim.remove_writer(broken)
    sim.run(13)
    np.testing.assert_array_equal(sim.positions, straight.run(13).positions)


def test_io_writers_on_a_python_simulation(tmp_path):
    sim = falling_pair()
    vtk = sim.add_writer(grainsim.VTKWriter(tmp_path / "vtk", contacts=True), Periodic(50))
    log = sim.add_writer(grainsim.LogWriter(tmp_path / "log.csv"), Periodic(20))
    checkpoint = sim.add_writer(grainsim.CheckpointWriter(tmp_path / "run.npz"), Periodic(60))
    sim.run(120)
    assert [step for _, step in vtk.entries] == [50, 100]
    assert (tmp_path / "vtk" / "particles.pvd").exists()
    assert (tmp_path / "vtk" / "contacts_00000100.vtu").exists()
    with open(tmp_path / "log.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["step"]) for r in rows] == [20, 40, 60, 80, 100, 120]
    assert float(rows[-1]["force_z-_z"]) < 0  # the pair rests on the floor
    assert log.text == (tmp_path / "log.csv").read_text()
    assert checkpoint.last_step == 120
    resumed = grainsim.load_checkpoint(checkpoint.last_path)
    assert resumed.writers == ()  # writers are not part of the state
    np.testing.assert_array_equal(resumed.run(30).positions, sim.run(30).positions)
