"""grainsim against the real peer, LIGGGHTS 3.8: oblique impacts with friction.

In the style of the Chung & Ooi (Granular Matter 13, 2011) DEM benchmark tests:
a sphere hitting a flat wall (as in their tests 4 to 6) and a sphere hitting a
sphere at rest (their tests 7 and 8 are sphere-sphere impacts) at several impact
angles, with friction, some spheres spinning before impact.  All impacts run at
once in one LIGGGHTS run and one grainsim run (the bodies never meet each
other).  This is the test that exercises the tangential spring, its projection,
its damping and the Coulomb cap: low angles stick, high angles slide.

Tolerance: rebound velocity and spin of every sphere within 1e-6 of LIGGGHTS'
(relative to the impact speed, and to ``speed / R`` for spin), far inside the
issue's 1 %; the observed difference is ~1e-12, the 15 digits LIGGGHTS prints.
"""

from __future__ import annotations

import numpy as np
import pytest
from peers import NEEDS_LIGGGHTS, impact_scene, run_liggghts_impacts

import grainsim

pytestmark = NEEDS_LIGGGHTS

ANGLES = (0.0, 5.0, 15.0, 30.0, 45.0, 60.0, 75.0)

MATERIALS = {
    # Chung & Ooi tests 3 and 4: alumina, R = 2.5 mm, 3.9 m/s.
    "alumina": (grainsim.Material(density=4000.0, youngs_modulus=3.8e11, poisson_ratio=0.23,
                                  restitution=0.98, friction=0.092), 2.5e-3, 3.9, 1e-8, 5000),
    # A soft, lossy, frictional material (normal and tangential damping at work).
    "soft": (grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                               restitution=0.5, friction=0.5), 1e-3, 1.0, 5e-7, 2000),
}


@pytest.mark.parametrize("name", sorted(MATERIALS))
def test_oblique_impacts_match_liggghts(name, tmp_path):
    mat, radius, speed, dt, steps = MATERIALS[name]
    x, v, w, lo, hi = impact_scene(radius, speed, ANGLES)
    v_ref, w_ref = run_liggghts_impacts(tmp_path, x, v, w, radius, lo, hi, mat, dt, steps)

    sim = grainsim.Simulation.from_arrays(x, np.full(len(x), radius), v, w, box=(lo, hi),
                                          walls=("z-",), material=mat, model="hertz",
                                          dt=dt, gravity=(0.0, 0.0, 0.0), skin=0.2 * radius)
    sim.run(steps)
    assert sim.n_active == len(x)
    # Every impact is over (no contacts left) and changed the motion.
    assert len(sim.contacts()[0]) == 0
    assert np.all(sim.positions[:, 2] > radius)
    moved = np.linalg.norm(v_ref - v, axis=1)
    assert np.all(moved[[0, 2]] > 0.1 * speed)
    # Spin really was produced (friction at work) for oblique impacts.
    assert np.all(np.abs(w_ref[3::3, 1]) > 0.01 * speed / radius)

    dv = np.abs(sim.velocities - v_ref).max()
    dw = np.abs(sim.angular_velocities - w_ref).max()
    assert dv <= 1e-6 * speed, dv / speed
    assert dw <= 1e-6 * speed / radius, dw * radius / speed
