"""Discharge rate of a flat-bottomed silo through a circular orifice vs the Beverloo correlation.

    python validation/beverloo.py [--n 6000] [--ratios 6 7.5 9] [--discharge 0.3]
                                  [--threads 2] [--out validation/beverloo-out]

A validation, not a unit test.  A cylindrical silo (an open ``cylinder``
mesh, radius 20 mm) stands on a flat annulus with a circular orifice of
diameter ``D`` (a ``funnel`` mesh of height 1 um: a flat plate with a round
hole), both triangle-mesh walls.  ``--n`` glass beads (d = 2 mm, radii
uniform in [0.95, 1.05] mm, Hertz–Mindlin, E = 5e6 Pa, nu = 0.3, e = 0.5,
mu = 0.5, density 2500 kg/m^3) are settled once on the box floor (a plane
wall at z = 0 closes the orifice), then, for every ``D = ratio * d``, the floor
is taken away (the settled bed continues in a new simulation without the
floor, the orifice open, an outlet 30 mm below) and the mass through the
orifice is recorded.  The rate is the slope of a least-squares line through the
discharged mass between 20 % and 80 % of ``--discharge`` seconds (after the
start-up transient, before the bed runs low).

Beverloo et al. (Chem. Eng. Sci. 15, 260, 1961), as written by Nedderman
(Statics and Kinematics of Granular Materials, 1992, eq. 10.1)::

    W = C rho_b sqrt(g) (D - k d)^(5/2),   C = 0.58, k = 1.5

with ``rho_b`` the bulk density of the settled bed (its mass over the volume
of the cylinder up to the bed's top, the mean of the top layer's centres plus
a radius).  C in 0.55–0.65 and k in 1–2 are the values reported for
different materials; the comparison is honest about that spread.

Writes ``beverloo.csv`` and ``beverloo.png`` (discharged mass over time, and
rate against (D - k d)^(5/2)) to ``--out``; prints the table.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

import grainsim
from grainsim.boundaries.mesh import cylinder, funnel

MAT = grainsim.Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.3,
                        restitution=0.5, friction=0.5)
D_PARTICLE = 2e-3
SILO_R = 0.02
C, K = 0.58, 1.5
G = 9.81


def lattice_in_silo(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    s = 1.1 * D_PARTICLE * 1.05
    xs = np.arange(-SILO_R + s, SILO_R - s / 2, s)
    pts = []
    z = 0.5 * s
    while len(pts) < n:
        for x in xs:
            for y in xs:
                if math.hypot(x, y) < SILO_R - 0.7 * s:
                    pts.append([x, y, z])
        z += s
    x = np.array(pts[:n]) + rng.uniform(-0.02, 0.02, (n, 3)) * s
    radii = rng.uniform(0.95, 1.05, n) * 0.5 * D_PARTICLE
    return x, radii


def silo_box(height: float, bottom: float = -0.035):
    """The domain: the silo, and below it (``bottom``) room for the falling stream."""
    return ([-SILO_R - 0.002, -SILO_R - 0.002, bottom], [SILO_R + 0.002, SILO_R + 0.002, height])


def settle(n: int, threads: int, seconds: float):
    rng = np.random.default_rng(7)
    x, r = lattice_in_silo(n, rng)
    top = float(x[:, 2].max()) + 0.01
    wall = cylinder(SILO_R, top, segments=64, rings=4, closed=False,
                    center=(0.0, 0.0, 0.5 * top), name="silo")
    # The box floor (a plane wall at z = 0) closes the orifice while the bed settles.
    sim = grainsim.Simulation.from_arrays(x, r, box=silo_box(top, bottom=0.0), walls=("z-",),
                                          material=MAT, meshes=[wall], threads=threads)
    sim.run(int(seconds / sim.dt))
    return sim, wall, top


def bulk_density(sim) -> float:
    x, r = sim.positions, sim.radii
    top = np.sort(x[:, 2])[-200:].mean() + r.mean()
    return float(sim.masses.sum() / (math.pi * SILO_R ** 2 * top))


def discharge(settled, wall, top, ratio, seconds, threads):
    d_orifice = ratio * D_PARTICLE
    floor = funnel(SILO_R * 1.02, 0.5 * d_orifice, 1e-6, segments=64, rings=2, name="floor")
    outlet = grainsim.Outlet(((-1.0, -1.0, -1.0), (1.0, 1.0, -0.03)), name="below")
    sim = grainsim.Simulation.from_arrays(
        settled.positions, settled.radii, settled.velocities, settled.angular_velocities,
        box=silo_box(top), walls=(), material=MAT, meshes=[wall, floor], outlets=[outlet],
        dt=settled.dt, skin=settled.skin, threads=threads)
    times, masses = [0.0], [0.0]
    chunk = max(1, int(0.005 / sim.dt))
    mass0 = float(sim.masses.sum())
    while sim.time < seconds:
        sim.run(chunk)
        # Mass below the orifice plane (falling or gone through the outlet).
        below = sim.active & (sim.positions[:, 2] < 0.0)
        gone = float(sim.masses[~sim.active].sum()) + float(sim.masses[below].sum())
        times.append(sim.time)
        masses.append(gone)
    t, m = np.array(times), np.array(masses)
    window = (t >= 0.2 * seconds) & (t <= 0.8 * seconds)
    rate = float(np.polyfit(t[window], m[window], 1)[0])
    return rate, t, m, mass0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=6000)
    parser.add_argument("--ratios", type=float, nargs="+", default=[6.0, 7.5, 9.0])
    parser.add_argument("--settle", type=float, default=0.25, help="seconds")
    parser.add_argument("--discharge", type=float, default=0.3, help="seconds")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("validation/beverloo-out"))
    a = parser.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    settled, wall, top = settle(a.n, a.threads, a.settle)
    rho_b = bulk_density(settled)
    ke = settled.energy()["kinetic"]
    print(f"settled {a.n} beads in {time.perf_counter() - t0:.0f} s: bulk density "
          f"{rho_b:.0f} kg/m^3 (solid fraction {rho_b / MAT.density:.3f}), kinetic {ke:.2e} J")
    rows, curves = [], []
    for ratio in a.ratios:
        t1 = time.perf_counter()
        rate, t, m, mass0 = discharge(settled, wall, top, ratio, a.discharge, a.threads)
        d = ratio * D_PARTICLE
        beverloo = C * rho_b * math.sqrt(G) * (d - K * D_PARTICLE) ** 2.5
        rows.append({"D/d": ratio, "D_mm": 1e3 * d, "rate_kg_s": rate,
                     "beverloo_kg_s": beverloo, "ratio": rate / beverloo,
                     "C_fitted": rate / (rho_b * math.sqrt(G) * (d - K * D_PARTICLE) ** 2.5),
                     "discharged_fraction": float(m[-1] / mass0)})
        curves.append((ratio, t, m))
        print(f"D = {ratio:4.1f} d: {rate * 1e3:7.2f} g/s, Beverloo {beverloo * 1e3:7.2f} g/s, "
              f"ratio {rate / beverloo:.3f}, C fitted {rows[-1]['C_fitted']:.3f} "
              f"({time.perf_counter() - t1:.0f} s)")
    with open(a.out / "beverloo.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for ratio, t, m in curves:
        ax1.plot(t, 1e3 * m, label=f"D = {ratio:g} d")
    ax1.axvspan(0.2 * a.discharge, 0.8 * a.discharge, color="0.9")
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("discharged mass (g)")
    ax1.legend()
    x = np.array([(r["D_mm"] * 1e-3 - K * D_PARTICLE) ** 2.5 for r in rows])
    ax2.plot(x * 1e6, [1e3 * r["rate_kg_s"] for r in rows], "o", label="grainsim")
    xs = np.linspace(0, x.max() * 1.1, 50)
    ax2.plot(xs * 1e6, 1e3 * C * rho_b * math.sqrt(G) * xs, "-",
             label=f"Beverloo C = {C}, k = {K}")
    ax2.set_xlabel("(D - k d)^(5/2)  (1e-6 m^(5/2))")
    ax2.set_ylabel("discharge rate (g/s)")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(a.out / "beverloo.png", dpi=120)
    print(f"wrote {a.out / 'beverloo.csv'} and {a.out / 'beverloo.png'}")


if __name__ == "__main__":
    main()
