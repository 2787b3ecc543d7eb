"""Janssen's silo: vertical stress against depth in a poured column with frictional walls.

    python validation/janssen.py [--side 8] [--height 32] [--wall-friction 0.5]
                                 [--settle 12] [--out validation/janssen-out]

A validation, not a unit test (``tests/test_janssen.py`` runs a reduced
version).  Reduced units and contact law of Silbert et al.'s chute (and of
Landry et al. 2003, who did this in LAMMPS): diameter d = 1, density 6/pi
(mass 1 for d = 1), g = 1, ``model="hooke"`` with kn = 2e5, kt = 2/7 kn,
gamma_n = 50, gamma_t = 0, mu = 0.5, dt = 1e-4.  Radii are uniform in
[0.45, 0.55] (a little polydispersity, so that the column does not
crystallise against the flat walls; Landry et al. used one size).

A square silo of side ``--side`` d (box walls x-, x+, y-, y+ and the floor z-;
open top) is filled by :func:`grainsim.packing.poured_packing` (spheres
dropped one at a time, each rolling to rest: a loose random packing) to about
``--height`` d, then settles under gravity for ``--settle`` tau.  The walls
are of a material with friction ``--wall-friction``; grainsim mixes the
particle and wall coefficients as their mean, so the wall friction
``mu_w = (0.5 + wall_friction) / 2``.

Measured at the end, all from the public API:

- ``sim.stress(region=slice)``: the Love–Weber stress averaged over
  horizontal slices of 2 d spanning the whole section; sigma_zz and the mean
  horizontal stress (sigma_xx + sigma_yy) / 2 against the depth below the
  free surface (the mean top of the 20 highest spheres).
- Janssen (1895; as in Nedderman, Statics and Kinematics of Granular
  Materials, 1992, ch. 3, and Landry et al. eq. 2):
  ``sigma_zz(z) = rho_b g lambda (1 - exp(-(z - z0) / lambda))`` with
  ``lambda = D / (4 mu_w K)`` (``D / 4`` is the hydraulic radius, area over
  perimeter, of a square of side D as of a circle of diameter D).  ``rho_b``
  is the bulk density measured over the fitted slices; ``lambda`` and the
  offset ``z0`` are fitted by least squares, over slices whose centre is at
  least 2 d below the surface and 4 d above the floor.  Reported:
  ``K = D / (4 mu_w lambda)``, and for comparison the stress ratio
  ``sigma_xx / sigma_zz`` measured in the same slices (Janssen's K is the
  ratio at the wall; the slice average is over the whole section).
- The weight check: ``sim.wall_forces()`` (every wall's force; the side
  walls carry the weight by friction, the floor the rest) against the
  weight ``sum m g``, within 1 %.

Landry, Grest, Silbert and Plimpton, "Confined granular packings: structure,
stress, and forces", Phys. Rev. E 67, 041303 (2003).  The paper was not
available here; the range quoted for K (0.3-1) is that of the issue that
asked for this validation, citing it.

Writes ``janssen.csv`` (the slices), ``janssen.md`` (the results) and
``janssen.png`` to ``--out``; prints them.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

import grainsim
from grainsim.packing import poured_packing

DENSITY = 6.0 / math.pi
KN, GAMMA_N, MU = 2e5, 50.0, 0.5
DT, SKIN, G = 1e-4, 0.1, 1.0
SLICE = 2.0


def material(friction: float) -> grainsim.Material:
    return grainsim.Material(density=DENSITY, youngs_modulus=1.0, poisson_ratio=0.3,
                             restitution=0.5, friction=friction, normal_stiffness=KN,
                             normal_damping=GAMMA_N, tangential_damping=0.0)


def column(side: float, height: float, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A poured column of about ``height`` d in a square of ``side`` d."""
    rng = np.random.default_rng(seed)
    n = int(0.58 * side * side * height / (math.pi / 6.0))
    radii = rng.uniform(0.45, 0.55, n)
    x = poured_packing(radii, ((0.0, 0.0, 0.0), (side, side, 2.0 * height + 10.0)), seed=seed)
    return x, radii


def settle(side: float, height: float, wall_friction: float, seconds: float,
           threads: int) -> grainsim.Simulation:
    x, r = column(side, height)
    top = float((x[:, 2] + r).max()) + 5.0
    sim = grainsim.Simulation.from_arrays(
        x, r, box=((0.0, 0.0, 0.0), (side, side, top)), walls=("x-", "x+", "y-", "y+", "z-"),
        material=material(MU), wall_material=material(wall_friction), model="hooke",
        skin=SKIN, dt=DT, gravity=(0.0, 0.0, -G), threads=threads)
    sim.run(round(seconds / DT))
    return sim


def janssen(z, lam, z0, rho_g):
    return rho_g * lam * (1.0 - np.exp(-(z - z0) / lam))


def measure(sim: grainsim.Simulation, side: float, mu_w: float) -> dict:
    x, r, m = sim.positions, sim.radii, sim.masses
    surface = float(np.sort(x[:, 2] + r)[-20:].mean())
    edges = np.arange(0.0, surface, SLICE)
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        s = sim.stress(region=((0.0, 0.0, lo), (side, side, hi))).total
        inside = (x[:, 2] >= lo) & (x[:, 2] < hi)
        rows.append({"z_lo": lo, "z_hi": hi, "depth": surface - 0.5 * (lo + hi),
                     "sigma_zz": float(s[2, 2]), "sigma_h": float(0.5 * (s[0, 0] + s[1, 1])),
                     "density": float(m[inside].sum() / (side * side * SLICE))})
    depth = np.array([row["depth"] for row in rows])
    szz = np.array([row["sigma_zz"] for row in rows])
    sh = np.array([row["sigma_h"] for row in rows])
    dens = np.array([row["density"] for row in rows])
    fit = (depth >= SLICE) & (np.array([row["z_lo"] for row in rows]) >= 4.0)
    rho_b = float(dens[fit].mean())
    (lam, z0), _ = curve_fit(lambda z, lam, z0: janssen(z, lam, z0, rho_b * G),
                             depth[fit], szz[fit], p0=(side, 0.0))
    model = janssen(depth[fit], lam, z0, rho_b * G)
    r2 = 1.0 - np.sum((szz[fit] - model) ** 2) / np.sum((szz[fit] - szz[fit].mean()) ** 2)
    walls = sim.wall_forces()
    fz = {name: float(f[2]) for name, f in zip(walls.walls, walls.force)}
    weight = float(m.sum() * G)
    side_walls = -sum(v for k, v in fz.items() if k != "z-")
    base = -fz["z-"]
    ke = sim.energy()["kinetic"]
    return {"rows": rows, "surface": surface, "rho_b": rho_b, "phi_b": rho_b / DENSITY,
            "lambda": float(lam), "z0": float(z0), "r2": float(r2),
            "K": side / (4.0 * mu_w * lam), "ratio": float(np.median(sh[fit] / szz[fit])),
            "weight": weight, "side_walls": side_walls, "base": base,
            "balance": (side_walls + base) / weight - 1.0, "kinetic_per_particle": ke / len(m),
            "n": len(m), "fit": fit, "mu_w": mu_w}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--side", type=float, default=8.0, help="silo side D (d)")
    parser.add_argument("--height", type=float, default=32.0, help="column height (d)")
    parser.add_argument("--wall-friction", type=float, default=0.5,
                        help="wall material's friction (mixed with 0.5 as the mean)")
    parser.add_argument("--settle", type=float, default=12.0, help="tau")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("validation/janssen-out"))
    a = parser.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    sim = settle(a.side, a.height, a.wall_friction, a.settle, a.threads)
    mu_w = 0.5 * (MU + a.wall_friction)
    res = measure(sim, a.side, mu_w)
    seconds = time.perf_counter() - t0
    text = "\n".join([
        f"{res['n']} spheres, square silo D = {a.side:g} d, column {res['surface']:.1f} d high, "
        f"mu = {MU}, mu_w = {mu_w:g}, settled {a.settle:g} tau ({seconds:.0f} s)",
        "",
        "| quantity | value |", "|---|---|",
        f"| bulk solid fraction | {res['phi_b']:.3f} |",
        f"| lambda fitted (d) | {res['lambda']:.2f} |",
        f"| surface offset z0 (d) | {res['z0']:.2f} |",
        f"| fit R^2 | {res['r2']:.4f} |",
        f"| K = D / (4 mu_w lambda) | {res['K']:.3f} |",
        f"| sigma_h / sigma_zz (median over the fitted slices) | {res['ratio']:.3f} |",
        f"| saturation stress rho_b g lambda | {res['rho_b'] * G * res['lambda']:.2f} |",
        f"| weight sum m g | {res['weight']:.1f} |",
        f"| carried by the side walls (friction) | {res['side_walls']:.1f} "
        f"({res['side_walls'] / res['weight']:.1%}) |",
        f"| carried by the floor | {res['base']:.1f} ({res['base'] / res['weight']:.1%}) |",
        f"| (walls + floor) / weight - 1 | {res['balance']:+.2e} |",
        f"| kinetic energy per sphere (m g d) | {res['kinetic_per_particle']:.1e} |",
    ])
    print(text)
    (a.out / "janssen.md").write_text(text + "\n")
    with open(a.out / "janssen.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(res["rows"][0]) + ["fitted"])
        writer.writeheader()
        for row, used in zip(res["rows"], res["fit"]):
            writer.writerow({**row, "fitted": bool(used)})
    plot(a, res)
    print(f"wrote {a.out}/janssen.md, janssen.csv, janssen.png")


def plot(a, res) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depth = np.array([row["depth"] for row in res["rows"]])
    szz = np.array([row["sigma_zz"] for row in res["rows"]])
    sh = np.array([row["sigma_h"] for row in res["rows"]])
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(szz, depth, "o", label="sigma_zz, sim.stress(slice)")
    ax.plot(sh, depth, "s", mfc="none", label="(sigma_xx + sigma_yy) / 2")
    z = np.linspace(res["z0"], depth.max(), 100)
    ax.plot(janssen(z, res["lambda"], res["z0"], res["rho_b"] * G), z, "-",
            label=f"Janssen, lambda = {res['lambda']:.1f} d, K = {res['K']:.2f}")
    ax.plot(res["rho_b"] * G * (z - res["z0"]), z, ":", color="0.5", label="hydrostatic")
    ax.set_xlim(0.0, 1.3 * szz.max())
    ax.invert_yaxis()
    ax.set_xlabel("stress (m g / d^2)")
    ax.set_ylabel("depth below the surface (d)")
    ax.set_title(f"Square silo D = {a.side:g} d, mu_w = {res['mu_w']:g}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out / "janssen.png", dpi=110)


if __name__ == "__main__":
    main()
