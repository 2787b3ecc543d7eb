"""Chung & Ooi's benchmark tests of DEM codes at the particle impact level.

    python validation/chung_ooi.py [--steps-per-contact 2000] [--no-liggghts]
                                   [--out validation/chung_ooi-out]

A validation, not a unit test (``tests/test_chung_ooi.py`` asserts the
analytic part quickly).  Chung & Ooi, "Benchmark tests for verifying discrete
element modelling codes at particle impact level", Granular Matter 13 (2011)
643-656, define eight single-impact tests.  This script runs the first five
with grainsim's Hertz–Mindlin model (``model="hertz"``, LIGGGHTS' ``hertz
tangential history``), no gravity:

1. Elastic normal impact of two identical spheres: glass and limestone,
   R = 10 mm, each at 10 m/s towards the other.
2. Elastic normal impact of a sphere with a rigid plane: aluminium alloy and
   magnesium alloy, R = 0.1 m, 0.2 m/s.
3. Normal impact on a plane with restitution e = 0.2 ... 1.0: alumina and cast
   iron, R = 2.5 mm, 3.9 m/s.
4. Oblique impact on a plane at a constant speed of 3.9 m/s and impact angles
   5 ... 85 degrees from the normal: alumina and aluminium alloy, R = 2.5 mm,
   e = 0.98, mu = 0.092.
5. Oblique impact on a plane at a constant normal speed of 5 m/s and
   tangential speeds 0.1 ... 70 m/s: steel and polyethylene, e = 1, mu = 0.3.

Where the numbers come from.  The paper itself was not available here; its
parameters are taken from two public implementations that cite it: YADE's
benchmark scripts (V. Angelidakis, B. Chareyre, R. Caulk, 2023: ``Test1.py``
to ``Test4.py``: materials, radii, speeds, e and mu of tests 1-4) and PySPH's
DEM examples (test 5: steel E = 208 GPa, nu = 0.3, rho = 7850; polyethylene
E = 1 GPa, nu = 0.4, rho = 1400; vn = 5 m/s; vt from 0.1 to 70 m/s; e = 1,
mu = 0.3).  Test 5's radius (10 mm here) is not in that source; it does not
enter the normalised results, which for elastic Hertz–Mindlin depend on nu
and mu only.  Tests 6-8 (spinning spheres against a plane, two identical and
two different spheres) are not run: the public sources disagree on their
materials (PySPH gives aluminium alloy E = 700 GPa, YADE has no script), and
``tests/test_physics_liggghts.py`` already runs spinning sphere-plane and
sphere-sphere impacts against LIGGGHTS.

Rigid plane.  grainsim's box walls mix the wall's material with the
particle's as LIGGGHTS does (``1/E* = (1-nu1^2)/E1 + (1-nu2^2)/E2``); tests
1-2 give the wall a material 1e6 times stiffer, so E* is the rigid-plane
value to 1e-6, and the analytic results use the mixed E* itself.  Tests 3-5
use a plane of the particle's own material (as LIGGGHTS' ``fix wall/gran
primitive type 1`` does), which scales forces and times but leaves every
normalised result unchanged (the ratio of tangential to normal stiffness
does not change).

References compared with:

- **Hertz theory** (Johnson, Contact Mechanics, 1985, section 11.4; Chung &
  Ooi eqs. 3-5): with ``m*``, ``R*``, ``E*`` the effective mass, radius and
  modulus and ``v`` the relative impact speed,
  ``delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5)``,
  ``F_max = 4/3 E* sqrt(R*) delta_max^(3/2)`` and the contact duration
  ``t_c = 2 I delta_max / v``, ``I = int_0^1 dx / sqrt(1 - x^(5/2)) =
  sqrt(pi) Gamma(7/5) / Gamma(9/10) = 1.4716`` (``t_c = 2.9432 delta_max / v``).
  Measured: the largest sampled overlap and force, and the time between the
  instants (interpolated linearly between steps) where the overlap crosses 0.
- **Rigid-body sliding** (Maw, Barber & Fawcett, Wear 38, 1976; the
  asymptote of Thornton, Cummins & Cleary, Powder Technol. 233, 2013): an
  impact that slides throughout, ``vt / vn > 7/2 mu (1 + e)``, gives
  ``vt' = vt - mu (1 + e) vn`` and ``omega' R = 5/2 mu (1 + e) vn`` (e the
  measured normal restitution); the spin is lowered by ``J delta_max / (2 R)``
  (0.35 % for test 5's steel) because the model's torque acts at the contact
  radius ``R - delta / 2`` (:func:`sliding_limit`).  Below that limit (stick, then micro-slip)
  there is no closed form; there the reference is LIGGGHTS.
- **LIGGGHTS 3.8** (tests 3-5, when ``liggghts`` is installed): the same
  impacts, same time step, with ``tests/peers.py``; every rebound velocity and
  spin is compared.

Writes ``chung_ooi.csv`` (one row per impact: test, case, quantity, grainsim,
reference, relative difference), ``chung_ooi.md`` (the tables) and
``chung_ooi.png`` (tests 4 and 5 against the sliding limit and LIGGGHTS) to
``--out``; prints the tables.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import grainsim
from grainsim.physics import materials

#: sqrt(pi) Gamma(7/5) / Gamma(9/10): Hertz's duration integral, t_c = 2 I delta_max / v.
HERTZ_DURATION = math.sqrt(math.pi) * math.gamma(1.4) / math.gamma(0.9)
#: int_0^1 sqrt(1 - x^(5/2)) dx = 2/5 B(2/5, 3/2): the Hertz-force-weighted mean overlap
#: over delta_max (the integral of F delta dt is m times that of the squared overlap rate).
HERTZ_LEVER = 0.4 * math.gamma(0.4) * math.gamma(1.5) / math.gamma(1.9)


def material(density, youngs, poisson, restitution=1.0, friction=0.0) -> grainsim.Material:
    return grainsim.Material(density=density, youngs_modulus=youngs, poisson_ratio=poisson,
                             restitution=restitution, friction=friction)


# Materials of each test (sources: the module docstring).
TEST1 = {"glass": material(2800.0, 4.8e10, 0.20), "limestone": material(2500.0, 2.0e10, 0.25)}
TEST2 = {"aluminium alloy": material(2699.0, 7.0e10, 0.30),
         "magnesium alloy": material(1800.0, 4.0e10, 0.35)}
TEST3 = {"alumina": material(4000.0, 3.8e11, 0.23), "cast iron": material(7000.0, 1.0e11, 0.25)}
TEST4 = {"alumina": material(4000.0, 3.8e11, 0.23, 0.98, 0.092),
         "aluminium alloy": material(2700.0, 7.0e10, 0.33, 0.98, 0.092)}
TEST5 = {"steel": material(7850.0, 2.08e11, 0.30, 1.0, 0.3),
         "polyethylene": material(1400.0, 1.0e9, 0.40, 1.0, 0.3)}
RESTITUTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
ANGLES = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 85.0)
TANGENTIAL_SPEEDS = (0.1, 0.3, 0.5, 1.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 70.0)
#: Stiffness factor of the "rigid" plane of tests 1-2.
RIGID = 1e6


def effective_modulus(a: grainsim.Material, b: grainsim.Material) -> float:
    """E* (Pa): ``1 / ((1 - nu_a^2) / E_a + (1 - nu_b^2) / E_b)``, as LIGGGHTS mixes it."""
    return 1.0 / ((1.0 - a.poisson_ratio ** 2) / a.youngs_modulus
                  + (1.0 - b.poisson_ratio ** 2) / b.youngs_modulus)


def hertz_impact(m_eff: float, r_eff: float, y_eff: float, speed: float) -> dict[str, float]:
    """Hertz's elastic impact (Johnson 1985, section 11.4).

    Parameters
    ----------
    m_eff, r_eff, y_eff : float
        Effective mass (kg), radius (m) and modulus E* (Pa).
    speed : float
        Relative normal speed at impact (m/s).

    Returns
    -------
    dict
        ``overlap`` (m), ``force`` (N): their largest values; ``duration`` (s).
    """
    overlap = (15.0 * m_eff * speed ** 2 / (16.0 * y_eff * math.sqrt(r_eff))) ** 0.4
    force = 4.0 / 3.0 * y_eff * math.sqrt(r_eff) * overlap ** 1.5
    return {"overlap": overlap, "force": force, "duration": 2.0 * HERTZ_DURATION * overlap / speed}


def sphere_mass(mat: grainsim.Material, radius: float) -> float:
    """Mass of a sphere of ``mat``: the engine's own formula (``materials.sphere_mass``)."""
    return float(materials.sphere_mass(radius, mat.density))


def traced_impact(mat: grainsim.Material, radius: float, speed: float, *, wall: bool,
                  steps_per_contact: int, wall_material: grainsim.Material | None = None
                  ) -> dict[str, float]:
    """One normal impact, overlap and force sampled after every step.

    Two identical spheres each moving at ``speed / 2`` towards the other
    (``wall=False``), or one sphere at ``speed`` onto the floor z = 0
    (``wall=True``).  The time step is the Hertz duration over
    ``steps_per_contact``; contact starts about 5 steps after the start.

    Returns
    -------
    dict
        ``overlap``, ``force``: largest sampled values (m, N); ``duration``:
        time between the interpolated zero crossings of the overlap (s);
        ``restitution``: rebound over impact speed; ``dt`` (s); ``reference``:
        :func:`hertz_impact` of the same impact.
    """
    mass = sphere_mass(mat, radius)
    if wall:
        m_eff, r_eff = mass, radius
        y_eff = effective_modulus(mat, wall_material or mat)
    else:
        m_eff, r_eff = 0.5 * mass, 0.5 * radius
        y_eff = effective_modulus(mat, mat)
    reference = hertz_impact(m_eff, r_eff, y_eff, speed)
    dt = reference["duration"] / steps_per_contact
    gap = 5.5 * speed * dt
    if wall:
        x = np.array([[0.0, 0.0, radius + gap]])
        v = np.array([[0.0, 0.0, -speed]])
    else:
        x = np.array([[-radius - 0.5 * gap, 0.0, 2.0 * radius],
                      [radius + 0.5 * gap, 0.0, 2.0 * radius]])
        v = np.array([[0.5 * speed, 0.0, 0.0], [-0.5 * speed, 0.0, 0.0]])
    box = ((-4.0 * radius, -4.0 * radius, 0.0), (4.0 * radius, 4.0 * radius, 8.0 * radius))
    sim = grainsim.Simulation.from_arrays(x, np.full(len(x), radius), v, box=box,
                                          walls=("z-",) if wall else (), material=mat,
                                          wall_material=wall_material, model="hertz", dt=dt,
                                          gravity=(0.0, 0.0, 0.0), skin=0.1 * radius)
    overlaps, forces = [0.0], [0.0]

    def record(s):
        p = s.positions
        overlaps.append(radius - p[0, 2] if wall else 2.0 * radius - (p[1, 0] - p[0, 0]))
        forces.append(float(np.linalg.norm(s.forces[0])))

    sim.add_writer(record, grainsim.Periodic(1))
    sim.run(int(1.2 * steps_per_contact) + 20)
    d = np.array(overlaps)
    inside = np.flatnonzero(d > 0.0)
    first, last = int(inside[0]), int(inside[-1])
    if last + 1 >= len(d) or not np.all(d[first:last + 1] > 0.0):
        raise RuntimeError("the contact did not end cleanly within the run")
    # Zero crossings of the overlap, linear between the steps around them.
    t_in = (first - 1 + (-d[first - 1]) / (d[first] - d[first - 1])) * dt
    t_out = (last + d[last] / (d[last] - d[last + 1])) * dt
    vel = sim.velocities
    rebound = vel[0, 2] if wall else vel[1, 0] - vel[0, 0]
    return {"overlap": float(d.max()), "force": float(max(forces)), "duration": t_out - t_in,
            "restitution": float(rebound / speed), "dt": dt, "reference": reference}


def plane_shots(radius: float, velocities: np.ndarray, dt: float, seconds: float):
    """Spheres side by side along y, each touching the floor about 5 steps after the start.

    Returns positions, box lo, box hi (room for ``seconds`` of travel along x).
    """
    k = len(velocities)
    vn = -velocities[:, 2]
    x = np.zeros((k, 3))
    x[:, 1] = 4.0 * radius * np.arange(k)
    x[:, 2] = radius + 5.5 * vn * dt
    lo = np.array([-4.0 * radius, -4.0 * radius, 0.0])
    hi = np.array([4.0 * radius + 1.1 * np.abs(velocities[:, 0]).max() * seconds,
                   4.0 * radius * k, 4.0 * radius])
    return x, lo, hi


def plane_impacts(mat: grainsim.Material, radius: float, velocities: np.ndarray,
                  steps_per_contact: int, liggghts: bool, materials=None):
    """Spheres hitting the floor (z = 0, the spheres' own material), grainsim and LIGGGHTS.

    ``velocities`` (K, 3): impact velocities (vz < 0).  ``materials``: one
    material per sphere (test 3's restitutions; LIGGGHTS then runs once per
    material).  The time step is the shortest Hertz duration over
    ``steps_per_contact``.  Returns grainsim's final velocities and spins, and
    LIGGGHTS' (or ``None``), (K, 3) each, plus dt.
    """
    mats = materials or [mat] * len(velocities)
    vn = -velocities[:, 2]
    durations = [hertz_impact(sphere_mass(m, radius), radius, effective_modulus(m, m),
                              float(s))["duration"] for m, s in zip(mats, vn)]
    dt = min(durations) / steps_per_contact
    steps = int(max(durations) / dt * 1.2) + 20
    x, lo, hi = plane_shots(radius, velocities, dt, 4 * steps * dt)
    w = np.zeros_like(velocities)
    unique = list(dict.fromkeys(mats))
    types = [unique.index(m) for m in mats]
    sim = grainsim.Simulation.from_arrays(x, np.full(len(x), radius), velocities, w,
                                          box=(lo, hi), walls=("z-",), material=unique,
                                          types=types, model="hertz", dt=dt,
                                          gravity=(0.0, 0.0, 0.0), skin=0.2 * radius)
    sim.run(steps)
    # Damped contacts last longer than Hertz's: go on until every impact is over.
    while len(sim.contacts()[0]) or sim.wall_forces().contacts.any():
        if sim.step_count > 4 * steps:
            raise RuntimeError("an impact had not ended after 4 Hertz durations")
        sim.run(steps // 10)
    if sim.n_active != len(x):
        raise RuntimeError("a sphere left the box")
    steps = sim.step_count
    peer = None
    if liggghts:
        from peers import run_liggghts_impacts

        peer_v, peer_w = np.empty_like(velocities), np.empty_like(velocities)
        for k, m in enumerate(unique):
            rows = [i for i, t in enumerate(types) if t == k]
            with tempfile.TemporaryDirectory() as tmp:
                pv, pw = run_liggghts_impacts(Path(tmp), x[rows], velocities[rows], w[rows],
                                              radius, lo, hi, m, dt, steps)
            peer_v[rows], peer_w[rows] = pv, pw
        peer = (peer_v, peer_w)
    return sim.velocities, sim.angular_velocities, peer, dt


def sliding_limit(vt: float, vn: float, e: float, mu: float, radius: float,
                  overlap: float):
    """An impact on a plane that slides throughout: ``(vt', omega_y')`` or ``None``.

    Rigid-body sliding (Maw, Barber & Fawcett 1976): the tangential impulse is
    ``mu (1 + e) m vn``, so ``vt' = vt - mu (1 + e) vn``.  Its torque acts at
    the model's contact radius ``R - delta / 2`` (LIGGGHTS' ``cr``), not at
    ``R``; weighted by the Hertz force the mean overlap is ``J delta_max``,
    ``J = int_0^1 sqrt(1 - x^(5/2)) dx = 0.8176`` (exact for e = 1, to first
    order otherwise), so ``omega' R = 5/2 mu (1 + e) vn (1 - J delta_max / (2 R))``.
    ``None`` where the impact does not slide throughout, ``vt / vn <= 7/2 mu (1 + e)``.
    """
    if vt <= 3.5 * mu * (1.0 + e) * vn:
        return None
    arm = 1.0 - HERTZ_LEVER * overlap / (2.0 * radius)
    return vt - mu * (1.0 + e) * vn, 2.5 * mu * (1.0 + e) * vn * arm / radius


def run_tests(steps_per_contact: int, liggghts: bool) -> tuple[list[dict], dict]:
    rows: list[dict] = []
    curves: dict = {}

    def add(test, case, quantity, value, reference, source, scale=None):
        diff = abs(value - reference) / (abs(reference) if scale is None else scale)
        rows.append({"test": test, "case": case, "quantity": quantity, "grainsim": value,
                     "reference": reference, "source": source, "rel_diff": diff})

    labels = {"overlap": ("max overlap (um)", 1e6), "force": ("max force (kN)", 1e-3),
              "duration": ("contact duration (us)", 1e6)}
    normal = [(1, name, mat, 0.010, 20.0, None) for name, mat in TEST1.items()]
    normal += [(2, name, mat, 0.10, 0.2,
                dataclasses.replace(mat, youngs_modulus=RIGID * mat.youngs_modulus))
               for name, mat in TEST2.items()]
    for test, name, mat, radius, speed, wall_material in normal:
        r = traced_impact(mat, radius, speed, wall=wall_material is not None,
                          steps_per_contact=steps_per_contact, wall_material=wall_material)
        for q, (label, unit) in labels.items():
            add(test, name, label, r[q] * unit, r["reference"][q] * unit, "Hertz")
        add(test, name, "restitution", r["restitution"], 1.0, "elastic")

    for name, base in TEST3.items():
        mats = [dataclasses.replace(base, restitution=e) for e in RESTITUTIONS]
        v = np.zeros((len(mats), 3))
        v[:, 2] = -3.9
        gv, _, peer, _ = plane_impacts(base, 2.5e-3, v, steps_per_contact, liggghts, mats)
        for k, e in enumerate(RESTITUTIONS):
            add(3, f"{name}, e = {e}", "restitution", gv[k, 2] / 3.9, e, "input e")
            if peer is not None:
                add(3, f"{name}, e = {e}", "restitution", gv[k, 2] / 3.9,
                    peer[0][k, 2] / 3.9, "LIGGGHTS")

    for name, mat in TEST4.items():
        a = np.radians(ANGLES)
        v = np.stack([3.9 * np.sin(a), np.zeros_like(a), -3.9 * np.cos(a)], axis=1)
        gv, gw, peer, _ = plane_impacts(mat, 2.5e-3, v, steps_per_contact // 2, liggghts)
        curves[(4, name)] = (np.array(ANGLES), v, gv, gw, peer)
        tangential(add, 4, name, mat, 2.5e-3, v, gv, gw, peer, ANGLES, "deg")

    for name, mat in TEST5.items():
        vt = np.array(TANGENTIAL_SPEEDS)
        v = np.stack([vt, np.zeros_like(vt), np.full_like(vt, -5.0)], axis=1)
        gv, gw, peer, _ = plane_impacts(mat, 0.010, v, steps_per_contact // 2, liggghts)
        curves[(5, name)] = (vt / (mat.friction * 5.0), v, gv, gw, peer)
        tangential(add, 5, name, mat, 0.010, v, gv, gw, peer, TANGENTIAL_SPEEDS, "m/s")
    return rows, curves


def tangential(add, test, name, mat, radius, v, gv, gw, peer, labels, unit):
    """Rows of an oblique test: rebound against the sliding limit and LIGGGHTS."""
    for k, label in enumerate(labels):
        vt, vn = v[k, 0], -v[k, 2]
        case = f"{name}, {label:g} {unit}"
        e = gv[k, 2] / vn
        overlap = hertz_impact(sphere_mass(mat, radius), radius, effective_modulus(mat, mat),
                               vn)["overlap"]
        limit = sliding_limit(vt, vn, e, mat.friction, radius, overlap)
        if limit is not None:
            add(test, case, "vt' (m/s)", gv[k, 0], limit[0], "sliding", scale=vn)
            add(test, case, "omega' R (m/s)", gw[k, 1] * radius, limit[1] * radius, "sliding",
                scale=vn)
        if peer is not None:
            add(test, case, "vt' (m/s)", gv[k, 0], peer[0][k, 0], "LIGGGHTS", scale=vn)
            add(test, case, "omega' R (m/s)", gw[k, 1] * radius, peer[1][k, 1] * radius,
                "LIGGGHTS", scale=vn)
            add(test, case, "vn' (m/s)", gv[k, 2], peer[0][k, 2], "LIGGGHTS", scale=vn)


def markdown(rows: list[dict]) -> str:
    """Tests 1-2 in full; for tests 3-5 the largest difference per test, case and source."""
    out = ["| test | case | quantity | grainsim | reference | source | rel. difference |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["test"] <= 2:
            out.append(f"| {r['test']} | {r['case']} | {r['quantity']} | {r['grainsim']:.6g} | "
                       f"{r['reference']:.6g} | {r['source']} | {r['rel_diff']:.1e} |")
    out += ["", "| test | material | source | impacts | largest difference |",
            "|---|---|---|---|---|"]
    groups: dict = {}
    for r in rows:
        if r["test"] >= 3:
            key = (r["test"], r["case"].split(",")[0], r["source"])
            groups.setdefault(key, []).append(r)
    for (test, mat, source), rs in groups.items():
        cases = len({r["case"] for r in rs})
        worst = max(rs, key=lambda r: r["rel_diff"])
        out.append(f"| {test} | {mat} | {source} | {cases} | {worst['rel_diff']:.1e} "
                   f"({worst['quantity']}, {worst['case'].split(', ')[1]}) |")
    return "\n".join(out)


def figure(curves: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for (test, name), (xs, v, gv, gw, peer) in curves.items():
        ax = axes[test - 4]
        vn = -v[:, 2]
        mu = (TEST4 if test == 4 else TEST5)[name].friction
        radius = 2.5e-3 if test == 4 else 0.010
        # Thornton's normalised spin: omega' R / (mu vn).
        y = gw[:, 1] * radius / (mu * vn)
        line, = ax.plot(xs, y, "o-", label=f"grainsim, {name}")
        if peer is not None:
            ax.plot(xs, peer[1][:, 1] * radius / (mu * vn), "x", color=line.get_color(),
                    label=f"LIGGGHTS, {name}")
        mat = (TEST4 if test == 4 else TEST5)[name]
        limit = []
        for k in range(len(xs)):
            overlap = hertz_impact(sphere_mass(mat, radius), radius,
                                   effective_modulus(mat, mat), vn[k])["overlap"]
            sl = sliding_limit(v[k, 0], vn[k], gv[k, 2] / vn[k], mu, radius, overlap)
            limit.append(np.nan if sl is None else sl[1] * radius / (mu * vn[k]))
        ax.plot(xs, limit, "-", color="0.5", lw=4, alpha=0.4, zorder=0,
                label=f"rigid-body sliding, {name}")
    axes[0].set_xlabel("impact angle from the normal (deg)")
    axes[1].set_xlabel("vt / (mu vn)")
    for ax, title in zip(axes, ("test 4: 3.9 m/s at varying angles",
                                "test 5: vn = 5 m/s, varying vt")):
        ax.set_ylabel("omega' R / (mu vn)")
        ax.set_title(title)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps-per-contact", type=int, default=2000,
                        help="time steps per Hertz contact duration (tests 1-3; half in 4-5)")
    parser.add_argument("--no-liggghts", action="store_true", help="skip the LIGGGHTS runs")
    parser.add_argument("--out", type=Path, default=Path("validation/chung_ooi-out"))
    a = parser.parse_args()
    if a.steps_per_contact < 20:
        parser.error("--steps-per-contact must be at least 20")
    import shutil

    liggghts = not a.no_liggghts and shutil.which("liggghts") is not None
    if liggghts:
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    elif not a.no_liggghts:
        print("liggghts not found: LIGGGHTS comparisons skipped")
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows, curves = run_tests(a.steps_per_contact, liggghts)
    with open(a.out / "chung_ooi.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    table = markdown(rows)
    (a.out / "chung_ooi.md").write_text(
        f"# Chung & Ooi benchmark tests 1-5\n\n`python validation/chung_ooi.py "
        f"--steps-per-contact {a.steps_per_contact}`\n\n{table}\n")
    figure(curves, a.out / "chung_ooi.png")
    print(table)
    print(f"({time.perf_counter() - t0:.0f} s) wrote {a.out}/chung_ooi.csv, chung_ooi.md, "
          "chung_ooi.png")


if __name__ == "__main__":
    main()
