"""Silbert's chute (``validation/silbert_chute.py``), reduced: the measurements and a short flow.

The full validation runs 90-180 tau per angle; here the pieces it rests on
are checked quickly: the exact slab volumes behind the packing fraction, the
Bagnold fit and the surface height on profiles with known answers, the drift
between whole windows, the window run in legs (each leg a run from the state
it began in, the legs' profiles pooling to the window's), a small pile that
flows at 26 degrees and slows down steadily at 10 degrees, and (with LAMMPS
installed) the same short flow in LAMMPS, sphere for sphere.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from peers import NEEDS_LAMMPS

import grainsim

spec = importlib.util.spec_from_file_location(
    "silbert_chute", Path(__file__).resolve().parent.parent / "validation" / "silbert_chute.py")
chute = importlib.util.module_from_spec(spec)
spec.loader.exec_module(chute)


def test_slab_volumes_are_exact():
    rng = np.random.default_rng(0)
    z = rng.uniform(0.0, 5.0, 50)
    edges = np.linspace(-1.0, 6.0, 15)
    v = chute.slab_volumes(z, 0.5, edges)
    assert v.sum() == pytest.approx(50 * math.pi / 6.0, rel=1e-12)
    # one sphere cut through its centre: half in each slab
    assert chute.slab_volumes(np.array([1.0]), 0.5, np.array([0.0, 1.0, 2.0])) == \
        pytest.approx([math.pi / 12.0] * 2, rel=1e-12)


def synthetic(h=12.0, c=0.07, slip=0.1, phi=0.56):
    zv = np.arange(0.25, 20.0, 0.5)
    vx = np.where(zv < h, slip + c * (h ** 1.5 - np.clip(h - zv, 0.0, None) ** 1.5), np.nan)
    zp = np.arange(0.0, 20.0, 1.0)
    ph = np.where(zp < h, phi, 0.0)
    ph[(zp > h - 1) & (zp < h)] = 0.45 * phi
    return {"zv": zv, "vx": vx, "zp": zp, "phi": ph, "per_sample": np.isfinite(vx) * 50.0}


def test_bagnold_fit_and_surface_on_known_profiles():
    res = synthetic()
    h = chute.surface_height(res)
    assert 10.0 < h < 12.0
    fit = chute.bagnold_fit(res, 12.0)
    assert fit["r2"] == pytest.approx(1.0, abs=1e-12)
    assert fit["c"] == pytest.approx(0.07, rel=1e-10)
    assert fit["slip"] == pytest.approx(0.1, rel=1e-10)
    assert fit["exponent"] == pytest.approx(1.5, abs=0.005)
    # a linear profile (the slow regime near theta_r): R^2 alone barely tells, the exponent does
    lin = chute.bagnold_fit(dict(res, vx=0.2 * res["zv"]), 12.0)
    assert lin["exponent"] == pytest.approx(1.0, abs=0.005) and lin["r2_linear"] == 1.0
    assert fit["r2_linear"] < 1.0 and lin["r2"] < 1.0
    flat = chute.density_flatness(res, 12.0)
    assert flat["phi"] == pytest.approx(0.56) and flat["phi_dev"] < 1e-12


def short_flow(theta, seconds, state=None):
    state = state or chute.initial_state(5, 6)
    return chute.run_flow({"state": state, "theta": theta, "time": seconds,
                           "window": min(seconds, 1.0)})


def test_small_pile_flows_then_slows_below_repose():
    flowing = short_flow(26.0, 3.0)
    t, v = flowing["series"].T
    # from rest it gains speed down the slope (at 2 tau this thin pile levels off)
    assert v[-1] > 0.3 and np.all(np.diff(v[:4]) > 0.05)
    # Continued at 10 degrees it slows down steadily (it does not stop within
    # these 5 tau: the validation reports how far from rest its flows get).
    slowed = short_flow(10.0, 5.0, flowing["final"])["series"][:, 1]
    assert np.all(np.diff(slowed) < 0) and slowed[-1] < 0.3 * v[-1]
    phi = flowing["phi"][(flowing["zp"] >= 1.0) & (flowing["zp"] <= 3.0)]
    assert np.all((phi > 0.45) & (phi < 0.65))


def test_window_legs_restart_from_their_states_and_pool_to_the_window():
    """The compare angle's window in legs: each leg is a run from the state it began in."""
    state = short_flow(24.0, 1.0)["final"]
    legs = chute.run_flow({"state": state, "theta": 24.0, "time": 2.0, "window": 1.0, "legs": 2})
    assert len(legs["leg_states"]) == 2 and legs["leg_time"] == 0.5
    t = legs["series"][:, 0]
    np.testing.assert_allclose(t, 0.5 * np.arange(1, 5), rtol=1e-12)   # time runs on
    # the second leg, rerun alone from its state, ends in the same bits
    alone = [chute.run_flow({"state": leg, "theta": 24.0, "time": 0.5, "window": 0.5})
             for leg in legs["leg_states"]]
    for name in ("x", "v", "w"):
        assert np.array_equal(alone[1]["final"][name], legs["final"][name])
    assert np.array_equal(alone[0]["final"]["x"], legs["leg_states"][1]["x"])
    # and the legs' profiles pooled (as LAMMPS's are) are the window's profile
    both = chute.pooled(alone)
    np.testing.assert_allclose(both["vx"], legs["vx"], rtol=1e-12, equal_nan=True)
    np.testing.assert_allclose(both["phi"], legs["phi"], rtol=1e-12)
    assert both["seconds"] == pytest.approx(alone[0]["seconds"] + alone[1]["seconds"])


def head_on_restitution(dt):
    """Two of the chute's spheres meeting head on at 1 d / tau: the restitution at ``dt``."""
    x = np.array([[5.0, 5.0, 5.0], [6.0001, 5.0, 5.0]])
    sim = grainsim.Simulation.from_arrays(
        x, np.full(2, 0.5), velocities=np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]),
        box=((0.0, 0.0, 0.0), (20.0, 20.0, 20.0)), walls=(), material=chute.material(),
        model="hooke", grid="center", skin=chute.SKIN, dt=dt, gravity=(0.0, 0.0, 0.0),
        threads=1)
    sim.run(round(0.05 / dt))                         # ten contact times
    return float(sim.velocities[1, 0] - sim.velocities[0, 0])


def test_the_larger_time_step_keeps_the_contact_law():
    """The validation's dt (25 steps per contact) against the deck's (50): the restitution."""
    meff, gamma = 0.5, chute.GAMMA_N                  # hooke: damping meff * gamma_n
    omega = math.sqrt(chute.KN / meff - (gamma / 2.0) ** 2)
    exact = math.exp(-gamma / 2.0 * math.pi / omega)  # 0.8831
    at_dt, at_deck = head_on_restitution(chute.DT), head_on_restitution(chute.DECK_DT)
    assert at_dt == pytest.approx(exact, rel=5e-3)    # 0.8806
    assert at_deck == pytest.approx(exact, rel=5e-3)  # 0.8863
    assert at_dt == pytest.approx(at_deck, rel=1e-2)


def test_drift_compares_whole_windows():
    t = 0.5 * np.arange(1, 161)                      # 80 tau
    v = np.where(t > 40.0, 1.1, 1.0)
    assert chute.drift({"series": np.column_stack([t, v])}, 40.0) == pytest.approx(0.1)


@NEEDS_LAMMPS
def test_lammps_runs_the_same_flow():
    """1,000 steps from a flowing state: LAMMPS's profile equals grainsim's before chaos acts."""
    state = short_flow(24.0, 1.0)["final"]
    saved = chute.SAMPLE
    chute.SAMPLE = 0.1
    try:
        g = chute.run_flow({"state": state, "theta": 24.0, "time": 0.1, "window": 0.1})
        lam = chute.run_lammps_window(state, 24.0, 0.1)
    finally:
        chute.SAMPLE = saved
    ok = g["per_sample"] > 0
    assert np.array_equal(ok, lam["per_sample"] > 0)
    np.testing.assert_allclose(g["vx"][ok], lam["vx"][ok], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(g["phi"], lam["phi"], rtol=1e-6, atol=1e-9)
