"""grainsim's ``model="hooke"`` against the real peer, LAMMPS (``gran/hooke/history``).

Single-contact oblique impacts with friction, as the LIGGGHTS test does for
Hertz: spheres hitting the floor (``fix wall/gran hooke/history``) and
spheres hitting a resting sphere (``pair_style gran/hooke/history``) at
several impact angles, some spinning before impact.  Low angles stick, high
angles slide: LAMMPS' rescaling of spring plus dashpot onto the Coulomb limit
is at work.  Parameter sets: LAMMPS' defaults (``Kt = NULL``, ``gamma_t =
NULL``: ``2/7 Kn`` and ``gamma_n / 2``) and explicit ones with ``dampflag``
0 (no tangential damping).  Both programs run in SI units on the same numbers.

Tolerance: final velocity and spin of every sphere within 1e-6 of LAMMPS'
(relative to the impact speed, and to ``speed / R`` for spin), far inside the
issue's 1 %.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from peers import LAMMPS, NEEDS_LAMMPS, impact_scene, write_spheres

import grainsim

pytestmark = NEEDS_LAMMPS

ANGLES = (0.0, 10.0, 20.0, 30.0, 45.0, 60.0, 75.0)
RADIUS = 1e-3
SPEED = 1.0


def run_lammps(workdir: Path, x, v, w, radius, density, lo, hi, coeffs: str, dt, steps,
               frozen=None):
    """Run the scene in LAMMPS with ``gran/hooke/history coeffs``; final v and w.

    ``frozen``: indices of spheres held by ``fix freeze`` (and not integrated).
    """
    n = len(x)
    write_spheres(workdir / "data.in", x, v, w, radius, density, lo, hi,
                  atoms_header="Atoms # sphere")
    deck = f"""units si
atom_style sphere
atom_modify map array
boundary f f f
newton off
comm_modify vel yes
read_data data.in
neighbor {0.2 * radius!r} bin
neigh_modify delay 0 every 1 check yes
pair_style gran/hooke/history {coeffs}
pair_coeff * *
timestep {dt!r}
fix zw all wall/gran hooke/history {coeffs} zplane 0.0 NULL
{{freeze}}
run {steps}
write_dump all custom final.txt id vx vy vz omegax omegay omegaz modify format float %.17g
"""
    if frozen is None or len(frozen) == 0:
        freeze = "fix integr all nve/sphere"
    else:
        ids = " ".join(str(int(k) + 1) for k in frozen)
        freeze = (f"group base id {ids}\ngroup mobile subtract all base\n"
                  f"fix hold base freeze\nfix integr mobile nve/sphere")
    deck = deck.replace("{freeze}", freeze)
    (workdir / "deck.in").write_text(deck)
    out = subprocess.run([LAMMPS, "-in", "deck.in", "-log", "none", "-nocite"], cwd=workdir,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    text = (workdir / "final.txt").read_text().splitlines()
    start = next(k for k, line in enumerate(text) if line.startswith("ITEM: ATOMS")) + 1
    rows = {}
    for line in text[start:]:
        parts = line.split()
        rows[int(parts[0]) - 1] = [float(p) for p in parts[1:]]
    assert len(rows) == n, out.stdout[-2000:]
    data = np.array([rows[i] for i in range(n)])
    return data[:, :3], data[:, 3:]


#: name -> (Material, LAMMPS coefficients "Kn Kt gamma_n gamma_t xmu dampflag").
CASES = {
    # LAMMPS' defaults: Kt = 2/7 Kn, gamma_t = gamma_n / 2.
    "defaults": (grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                                   restitution=0.5, friction=0.5, normal_stiffness=1000.0,
                                   normal_damping=5000.0),
                 "1000.0 NULL 5000.0 NULL 0.5 1"),
    # Explicit Kt, no tangential damping (dampflag 0), lower friction.
    "explicit": (grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                                   restitution=0.5, friction=0.3, normal_stiffness=2000.0,
                                   tangential_stiffness=800.0, normal_damping=3000.0,
                                   tangential_damping=0.0),
                 "2000.0 800.0 3000.0 0.0 0.3 0"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_hooke_oblique_impacts_match_lammps(name, tmp_path):
    mat, coeffs = CASES[name]
    dt, steps = 2e-6, 600
    x, v, w, lo, hi = impact_scene(RADIUS, SPEED, ANGLES, offset=0.1 * RADIUS)
    v_ref, w_ref = run_lammps(tmp_path, x, v, w, RADIUS, mat.density, lo, hi, coeffs, dt,
                              steps)

    sim = grainsim.Simulation.from_arrays(x, np.full(len(x), RADIUS), v, w, box=(lo, hi),
                                          walls=("z-",), material=mat, model="hooke",
                                          dt=dt, gravity=(0.0, 0.0, 0.0), skin=0.2 * RADIUS)
    sim.run(steps)
    assert sim.n_active == len(x)
    # Every impact is over (no contacts left) and changed the motion.
    assert len(sim.contacts()[0]) == 0
    assert np.all(sim.positions[:, 2] > RADIUS)
    moved = np.linalg.norm(v_ref - v, axis=1)
    assert np.all(moved[0::3] > 0.1 * SPEED) and np.all(moved[2::3] > 0.1 * SPEED)
    # Friction produced spin at every oblique wall impact (sticking and sliding).
    assert np.all(np.abs(w_ref[3::3, 1]) > 0.01 * SPEED / RADIUS)

    dv = np.abs(sim.velocities - v_ref).max()
    dw = np.abs(sim.angular_velocities - w_ref).max()
    assert dv <= 1e-6 * SPEED, dv / SPEED
    assert dw <= 1e-6 * SPEED / RADIUS, dw * RADIUS / SPEED


def test_impacts_on_frozen_spheres_match_lammps_fix_freeze(tmp_path):
    """The resting spheres frozen (LAMMPS ``fix freeze``): ``m*`` of a contact with a
    frozen sphere is the moving sphere's mass, which changes the damping by 2x."""
    mat, coeffs = CASES["defaults"]
    dt, steps = 2e-6, 600
    x, v, w, lo, hi = impact_scene(RADIUS, SPEED, ANGLES, offset=0.1 * RADIUS)
    frozen = np.zeros(len(x), bool)
    frozen[1::3] = True
    v_ref, w_ref = run_lammps(tmp_path, x, v, w, RADIUS, mat.density, lo, hi, coeffs, dt,
                              steps, frozen=np.flatnonzero(frozen))
    results = {}
    for rule in ("frozen", "free"):
        sim = grainsim.Simulation.from_arrays(x, np.full(len(x), RADIUS), v, w, box=(lo, hi),
                                              walls=("z-",), material=mat, model="hooke",
                                              frozen=frozen if rule == "frozen" else None,
                                              dt=dt, gravity=(0.0, 0.0, 0.0),
                                              skin=0.2 * RADIUS)
        sim.run(steps)
        results[rule] = sim.velocities[2::3], sim.angular_velocities[2::3]
    np.testing.assert_array_equal(v_ref[1::3], 0.0)
    dv = np.abs(results["frozen"][0] - v_ref[2::3]).max()
    dw = np.abs(results["frozen"][1] - w_ref[2::3]).max()
    assert dv <= 1e-6 * SPEED, dv / SPEED
    assert dw <= 1e-6 * SPEED / RADIUS, dw * RADIUS / SPEED
    # A free resting sphere gives another rebound: the comparison can tell them apart.
    assert np.abs(results["free"][0] - v_ref[2::3]).max() > 1e-2 * SPEED
