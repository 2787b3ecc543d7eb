"""Coincident centres: the same failure on the CPU, the simulator (Python) and a GPU.

``1.0 / r`` of a pair with coincident centres gave inf in the compiled CPU loop
and on a GPU, but raised ZeroDivisionError where the shared body runs as Python
(numba-cuda's simulator, ``NUMBA_DISABLE_JIT``).  The shared bodies now select
NaN for ``r == 0`` explicitly: NaN forces, so the step fails on the two
particles (a non-finite velocity) the same way everywhere, keeping the state
before it.
"""

from __future__ import annotations

import numpy as np
import pytest

import grainsim
from grainsim.engine import device as seam
from grainsim.physics.contact_models import empty_pair_result, pair_row


def _coincident() -> grainsim.Simulation:
    """Three spheres, the first two moved onto one centre (at rest, no gravity)."""
    x = np.array([[2e-3, 2e-3, 2e-3], [3.99e-3, 2e-3, 2e-3], [6e-3, 2e-3, 2e-3]])
    material = grainsim.Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.3,
                                 restitution=0.5, friction=0.5)
    sim = grainsim.Simulation(x, np.full(3, 1e-3), box=(np.zeros(3), np.full(3, 8e-3)),
                              dt=1e-6, material=material, gravity=(0.0, 0.0, 0.0), walls=())
    sim.run(1)
    state = sim.state_dict()
    state["positions"] = state["positions"].copy()
    state["positions"][1] = state["positions"][0]
    for key in ("velocities", "angular_velocities", "forces", "torques"):
        state[key] = np.zeros_like(state[key])
    return grainsim.Simulation.from_state_dict(state, **sim.config())


def _row(sim: grainsim.Simulation, python: bool) -> np.ndarray:
    e = sim.engine
    arrays, scalars = seam.constants(e)
    const = seam.particle_constants(e)
    st = seam.state(e)
    pairs = e.pairs
    result = empty_pair_result(len(pairs))
    history_out = np.empty_like(pairs.history)
    body = pair_row.py_func if python else pair_row
    body(0, scalars["model"], pairs.first, pairs.second, st["x"], st["v"], st["w"],
         const["radii"], const["pair_mass"], const["types"], st["active"], arrays["props"],
         scalars["dt"], True, pairs.history, history_out, result, pairs.shifts,
         arrays["lengths"], scalars["rolling"])
    return result[0]


def test_the_pair_body_gives_nan_forces_compiled_and_as_python() -> None:
    sim = _coincident()
    compiled, python = _row(sim, python=False), _row(sim, python=True)
    assert np.isnan(compiled[:6]).all()
    assert np.array_equal(compiled, python, equal_nan=True)


def test_the_step_fails_on_the_pair() -> None:
    sim = _coincident()
    with pytest.raises(grainsim.SimulationError, match="non-finite") as error:
        sim.run(1)
    assert error.value.particle == 0 and error.value.step == sim.step_count + 1
