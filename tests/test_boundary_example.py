"""The engine guide's worked example: a new boundary (examples/cylinder_wall.py) plugged in."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import grainsim
from grainsim.base.threads import max_threads

_spec = importlib.util.spec_from_file_location(
    "cylinder_wall", Path(__file__).resolve().parent.parent / "examples" / "cylinder_wall.py")
cylinder_wall = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cylinder_wall)
CylinderWall = cylinder_wall.CylinderWall

MAT = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
R_CYL = 0.01
K = 2000.0


def _ball(speed, dt):
    """One sphere at the axis moving outward along +x, no gravity."""
    return grainsim.Simulation.from_arrays(
        [[0.0, 0.0, 0.005]], [1e-3], velocities=[[speed, 0.0, 0.0]],
        box=((-0.02, -0.02, 0.0), (0.02, 0.02, 0.02)), walls=(), material=MAT,
        gravity=(0.0, 0.0, 0.0), dt=dt, skin=2e-4)


def test_a_sphere_bounces_off_the_cylinder_elastically_in_the_spring_time():
    r = 1e-3
    mass = 2500.0 * 4.0 / 3.0 * np.pi * r ** 3
    contact_time = np.pi * np.sqrt(mass / K)
    speed = 0.1
    sim = _ball(speed, contact_time / 400)
    sim.engine.add_boundary(CylinderWall((0.0, 0.0), R_CYL, K))
    touching_steps = 0
    travel = (R_CYL - r) / speed
    for _ in range(int((2 * travel + contact_time) / sim.dt) + 10):
        sim.run(1)
        x = sim.positions[0]
        touching_steps += np.hypot(x[0], x[1]) + r > R_CYL
    v = sim.velocities[0]
    assert v[0] < 0.0                                   # it came back
    assert abs(np.linalg.norm(v) - speed) < 1e-4 * speed  # no damping: energy kept
    assert abs(touching_steps * sim.dt - contact_time) < 0.01 * contact_time
    assert np.all(np.abs(v[1:]) < 1e-12)


def test_damping_takes_energy_and_an_escape_is_caught_as_an_error():
    r = 1e-3
    sim = _ball(0.1, 2e-6)
    sim.engine.add_boundary(CylinderWall((0.0, 0.0), R_CYL, K, damping=0.05))
    sim.run(120_000)
    assert 0.0 < -sim.velocities[0, 0] < 0.1
    soft = _ball(30.0, 2e-6)   # far too fast for the spring: the overlap limit trips
    soft.engine.add_boundary(CylinderWall((0.0, 0.0), R_CYL, K))
    with pytest.raises(grainsim.SimulationError, match="overlap beyond max_overlap"):
        soft.run(2000)
    assert np.hypot(*soft.positions[0, :2]) + r - R_CYL < 0.25 * r


def _bed(threads=None):
    rng = np.random.default_rng(4)
    grid = np.stack(np.meshgrid(np.arange(-3, 4), np.arange(-3, 4), np.arange(4),
                                indexing="ij"), -1).reshape(-1, 3)
    x = grid * 2.3e-3 + np.array([0.0, 0.0, 1.2e-3]) + rng.uniform(-1e-4, 1e-4, grid.shape)
    keep = np.hypot(x[:, 0], x[:, 1]) < R_CYL - 1.2e-3
    sim = grainsim.Simulation.from_arrays(
        x[keep], rng.uniform(0.9e-3, 1.0e-3, int(keep.sum())),
        box=((-0.02, -0.02, 0.0), (0.02, 0.02, 0.05)), walls=("z-",), material=MAT,
        gravity=(20.0, 0.0, -9.81), dt=2e-6, skin=2e-4, reorder_every=2, threads=threads)
    sim.engine.add_boundary(CylinderWall((0.0, 0.0), R_CYL, 2e4, damping=0.05))
    return sim


def test_a_bed_leans_on_the_cylinder_and_its_energy_counts_the_wall():
    sim = _bed().run(9000)
    x, r = sim.positions, sim.radii
    assert np.max(np.hypot(x[:, 0], x[:, 1]) + r - R_CYL) > 0.0   # leaning on it
    assert np.max((np.hypot(x[:, 0], x[:, 1]) + r - R_CYL) / r) < 0.25
    wall = sim.engine.boundaries[-1]
    e = sim.energy()
    p = sim.engine.particles
    part = wall.elastic_energy(p, 0, None, sim.time, p.internal_index())
    assert part > 0.0 and e["elastic"] > part


def test_results_do_not_depend_on_threads_or_a_restart():
    one = _bed(threads=1).run(600)
    many = _bed(threads=max_threads()).run(600)
    np.testing.assert_array_equal(one.positions, many.positions)
    half = _bed().run(300)
    again = grainsim.Simulation.from_state_dict(half.state_dict(), **half.config())
    again.engine.add_boundary(CylinderWall((0.0, 0.0), R_CYL, 2e4, damping=0.05))
    np.testing.assert_array_equal(again.run(300).positions, one.positions)


def test_something_that_is_not_a_boundary_is_refused():
    sim = _ball(0.1, 1e-6)
    with pytest.raises(ValueError, match="is not a boundary: it lacks"):
        sim.engine.add_boundary(object())
