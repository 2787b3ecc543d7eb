"""Janssen's silo: vertical stress against depth in a poured column with frictional walls.

    python validation/janssen.py [--side 8] [--height 32] [--wall-friction 0.5]
                                 [--settle 12] [--samples 13] [--every 0.5]
                                 [--floor-speed 0.01] [--out validation/janssen-out]

A validation, not a unit test (``tests/test_janssen.py`` runs a reduced
version).  Reduced units and contact law of Silbert et al.'s chute (and of
Landry et al. 2003, who did this in LAMMPS): diameter d = 1, density 6/pi
(mass 1 for d = 1), g = 1, ``model="hooke"`` with kn = 2e5, kt = 2/7 kn,
gamma_n = 50, gamma_t = 0, mu = 0.5, dt = 1e-4.  Radii are uniform in
[0.45, 0.55] (a little polydispersity, so that the column does not
crystallise against the flat walls; Landry et al. used one size).

A square silo of side ``--side`` d (box walls x-, x+, y-, y+; open top) is
filled by :func:`grainsim.packing.poured_packing` (spheres dropped one at a
time, each rolling to rest: a loose random packing) to about ``--height`` d
and settles under gravity for ``--settle`` tau; then ``--samples``
snapshots ``--every`` tau apart are averaged.  The walls are of a material
with friction ``--wall-friction``; grainsim mixes the particle and wall
coefficients as their mean, so ``mu_w = (0.5 + wall_friction) / 2``.  Two
cases, run side by side (two processes):

- *poured, static floor*: the column stands on the box floor (``z-``);
- *floor sinking*: it stands on a floor mesh (a square plate at z = 1) that
  sinks at ``--floor-speed`` d/tau from the start, so that the column slides
  down the walls and their friction is mobilised, as Janssen assumes.

Measured, all from the public API:

- ``sim.stress(region=slice)``: the Love–Weber stress averaged over
  horizontal slices of 2 d spanning the whole section; sigma_zz and the mean
  horizontal stress (sigma_xx + sigma_yy) / 2 against the depth below the
  free surface (the mean top of the 20 highest spheres).  ``sim.stress``
  does not count mesh contacts, so the slice on the floor mesh is low; the
  fit leaves out the 4 d above the floor.
- Janssen (1895; as in Nedderman, Statics and Kinematics of Granular
  Materials, 1992, ch. 3):
  ``sigma_zz(z) = rho_b g lambda (1 - exp(-(z - z0) / lambda))`` with
  ``lambda = D / (4 mu_w K)`` (``D / 4`` is the hydraulic radius, area over
  perimeter, of a square of side D as of a circle of diameter D).  ``rho_b``
  is the bulk density measured over the fitted slices; ``lambda`` and the
  offset ``z0`` are fitted by least squares, over slices whose centre is at
  least 2 d below the surface and 4 d above the floor.  Reported:
  ``K = D / (4 mu_w lambda)``, and for comparison the stress ratio
  ``sigma_h / sigma_zz`` measured in the same slices (Janssen's K is the
  ratio at the wall, with the wall friction at its Coulomb limit).
- The weight check: ``sim.wall_forces()`` and ``sim.mesh_forces()`` (the
  side walls carry weight by friction, the floor the rest) against the
  weight ``sum m g``, within 1 % (mean over the snapshots; the worst single
  snapshot is reported too).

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
from concurrent.futures import ProcessPoolExecutor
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
           threads: int, floor_speed: float = 0.0) -> grainsim.Simulation:
    """The poured column settled for ``seconds`` tau.

    ``floor_speed`` 0: on the box floor (``z-``).  Otherwise on a floor mesh
    (``"floor"``, a square plate of the wall material at z = 1) that sinks at
    ``floor_speed`` d/tau from the start, so that the column slides down the
    walls and their friction is mobilised (Janssen's assumption).
    """
    x, r = column(side, height)
    lift = 0.0 if floor_speed == 0.0 else 1.0
    x = x + np.array([0.0, 0.0, lift])
    top = float((x[:, 2] + r).max()) + 5.0
    meshes = []
    if floor_speed:
        plate = grainsim.Mesh([[0.0, 0.0, lift], [side, 0.0, lift], [side, side, lift],
                               [0.0, side, lift]], [[0, 1, 2], [0, 2, 3]],
                              material=material(wall_friction), name="floor")
        meshes.append(plate.translating((0.0, 0.0, -floor_speed)))
    sim = grainsim.Simulation.from_arrays(
        x, r, box=((0.0, 0.0, 0.0), (side, side, top)), walls=("x-", "x+", "y-", "y+", "z-"),
        material=material(MU), wall_material=material(wall_friction), model="hooke",
        skin=SKIN, dt=DT, gravity=(0.0, 0.0, -G), threads=threads, meshes=meshes)
    sim.run(round(seconds / DT))
    return sim


def janssen(z, lam, z0, rho_g):
    return rho_g * lam * (1.0 - np.exp(-(z - z0) / lam))


def snapshot(sim: grainsim.Simulation, side: float) -> dict:
    """Slices (2 d, the whole section, from the floor up) and wall forces at one state."""
    x, r, m = sim.positions, sim.radii, sim.masses
    surface = float(np.sort(x[:, 2] + r)[-20:].mean())
    meshes = sim.mesh_forces()
    floor = float(sim.mesh_vertices("floor")[:, 2].mean()) if "floor" in meshes else 0.0
    edges = np.arange(floor, surface, SLICE)
    szz, sh, dens = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        s = sim.stress(region=((0.0, 0.0, lo), (side, side, hi))).total
        inside = (x[:, 2] >= lo) & (x[:, 2] < hi)
        szz.append(float(s[2, 2]))
        sh.append(float(0.5 * (s[0, 0] + s[1, 1])))
        dens.append(float(m[inside].sum() / (side * side * SLICE)))
    walls = sim.wall_forces()
    fz = {name: float(f[2]) for name, f in zip(walls.walls, walls.force)}
    return {"height": surface - floor, "depth": surface - 0.5 * (edges[:-1] + edges[1:]),
            "above_floor": edges[:-1] - floor, "sigma_zz": np.array(szz),
            "sigma_h": np.array(sh), "density": np.array(dens),
            "side_walls": -sum(v for k, v in fz.items() if k != "z-"),
            "base": -fz["z-"] - sum(float(f["force"][2]) for f in meshes.values()),
            "kinetic": sim.energy()["kinetic"] / len(m)}


def measure(snaps: list[dict], weight: float, side: float, mu_w: float) -> dict:
    """Averages of the snapshots (slices counted by their height above the floor); the fit."""
    k = min(len(s["depth"]) for s in snaps)

    def mean(key):
        return np.mean([s[key][:k] for s in snaps], axis=0)

    depth, above = mean("depth"), snaps[-1]["above_floor"][:k]
    szz, sh, dens = mean("sigma_zz"), mean("sigma_h"), mean("density")
    fit = (depth >= SLICE) & (above >= 4.0)
    rho_b = float(dens[fit].mean())
    (lam, z0), _ = curve_fit(lambda z, lam, z0: janssen(z, lam, z0, rho_b * G),
                             depth[fit], szz[fit], p0=(side, 0.0))
    model = janssen(depth[fit], lam, z0, rho_b * G)
    r2 = 1.0 - np.sum((szz[fit] - model) ** 2) / np.sum((szz[fit] - szz[fit].mean()) ** 2)
    side_walls = float(np.mean([s["side_walls"] for s in snaps]))
    base = float(np.mean([s["base"] for s in snaps]))
    each = [(s["side_walls"] + s["base"]) / weight - 1.0 for s in snaps]
    return {"depth": depth, "sigma_zz": szz, "sigma_h": sh, "density": dens, "fit": fit,
            "height": float(np.mean([s["height"] for s in snaps])), "rho_b": rho_b,
            "phi_b": rho_b / DENSITY, "lambda": float(lam), "z0": float(z0), "r2": float(r2),
            "K": side / (4.0 * mu_w * lam), "ratio": float(np.median(sh[fit] / szz[fit])),
            "weight": weight, "side_walls": side_walls, "base": base,
            "balance": (side_walls + base) / weight - 1.0,
            "balance_worst": float(max(each, key=abs)),
            "kinetic_per_particle": float(np.mean([s["kinetic"] for s in snaps])),
            "snapshots": len(snaps), "mu_w": mu_w}


def run_case(job: dict) -> dict:
    """Settle, then average ``samples`` snapshots ``every`` tau apart."""
    t0 = time.perf_counter()
    sim = settle(job["side"], job["height"], job["wall_friction"], job["settle"], 1,
                 job["floor_speed"])
    snaps = [snapshot(sim, job["side"])]
    for _ in range(job["samples"] - 1):
        sim.run(round(job["every"] / DT))
        snaps.append(snapshot(sim, job["side"]))
    res = measure(snaps, float(sim.masses.sum() * G), job["side"],
                  0.5 * (MU + job["wall_friction"]))
    res.update(n=len(sim.radii), floor_speed=job["floor_speed"],
               seconds=time.perf_counter() - t0, cpu_seconds=time.process_time())
    return res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--side", type=float, default=8.0, help="silo side D (d)")
    parser.add_argument("--height", type=float, default=32.0, help="column height (d)")
    parser.add_argument("--wall-friction", type=float, default=0.5,
                        help="wall material's friction (mixed with 0.5 as the mean)")
    parser.add_argument("--settle", type=float, default=12.0, help="tau before averaging")
    parser.add_argument("--samples", type=int, default=13, help="snapshots averaged")
    parser.add_argument("--every", type=float, default=0.5, help="tau between snapshots")
    parser.add_argument("--floor-speed", type=float, default=0.01,
                        help="d/tau, the sinking floor's speed")
    parser.add_argument("--out", type=Path, default=Path("validation/janssen-out"))
    a = parser.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = [{"side": a.side, "height": a.height, "wall_friction": a.wall_friction,
             "settle": a.settle, "samples": a.samples, "every": a.every, "floor_speed": speed}
            for speed in (0.0, a.floor_speed)]
    with ProcessPoolExecutor(2) as pool:
        results = list(pool.map(run_case, jobs))
    mu_w = 0.5 * (MU + a.wall_friction)
    names = ["poured, static floor", f"floor sinking at {a.floor_speed:g} d/tau"]
    rows = [("spheres", "{n}"), ("column height (d)", "{height:.1f}"),
            ("bulk solid fraction", "{phi_b:.3f}"), ("lambda fitted (d)", "{lambda:.2f}"),
            ("surface offset z0 (d)", "{z0:.2f}"), ("fit R^2", "{r2:.4f}"),
            ("K = D / (4 mu_w lambda)", "{K:.3f}"),
            ("sigma_h / sigma_zz (median, fitted slices)", "{ratio:.3f}"),
            ("weight sum m g", "{weight:.1f}"), ("side walls (friction)", "{side_walls:.1f}"),
            ("floor", "{base:.1f}"), ("(walls + floor) / weight - 1, mean", "{balance:+.2e}"),
            ("(walls + floor) / weight - 1, worst snapshot", "{balance_worst:+.2e}"),
            ("kinetic energy per sphere (m g d)", "{kinetic_per_particle:.1e}"),
            ("run (s wall / s CPU)", "{seconds:.0f} / {cpu_seconds:.0f}")]
    lines = [f"Square silo D = {a.side:g} d, mu = {MU}, mu_w = {mu_w:g}; settled {a.settle:g} "
             f"tau, then {a.samples} snapshots {a.every:g} tau apart averaged.", "",
             "| quantity | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for label, fmt in rows:
        lines.append(f"| {label} | " + " | ".join(fmt.format(**r) for r in results) + " |")
    for name, r in zip(names, results):
        lines.append(f"\n{name}: the side walls carry {r['side_walls'] / r['weight']:.1%} of "
                     f"the weight, the floor {r['base'] / r['weight']:.1%}.")
    lines.append(f"\nTotal {time.perf_counter() - t0:.0f} s.")
    text = "\n".join(lines)
    print(text)
    (a.out / "janssen.md").write_text(text + "\n")
    with open(a.out / "janssen.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["case", "depth", "sigma_zz", "sigma_h", "bulk_density", "fitted"])
        for name, r in zip(names, results):
            for row in zip(r["depth"], r["sigma_zz"], r["sigma_h"], r["density"], r["fit"]):
                writer.writerow([name, *(f"{v:.6g}" for v in row[:4]), bool(row[4])])
    plot(a, names, results)
    print(f"wrote {a.out}/janssen.md, janssen.csv, janssen.png")


def plot(a, names, results) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(11, 4.5), sharey=True)
    for ax, name, res in zip(axes, names, results):
        depth, szz = res["depth"], res["sigma_zz"]
        ax.plot(szz, depth, "o", label="sigma_zz, sim.stress(slice)")
        ax.plot(res["sigma_h"], depth, "s", mfc="none", label="(sigma_xx + sigma_yy) / 2")
        z = np.linspace(res["z0"], depth.max(), 100)
        ax.plot(janssen(z, res["lambda"], res["z0"], res["rho_b"] * G), z, "-",
                label=f"Janssen, lambda = {res['lambda']:.1f} d, K = {res['K']:.2f}")
        ax.plot(res["rho_b"] * G * (z - res["z0"]), z, ":", color="0.5", label="hydrostatic")
        ax.set_xlim(0.0, 1.3 * szz.max())
        ax.set_xlabel("stress (m g / d^2)")
        ax.set_title(name)
        ax.legend(fontsize=8)
    axes[0].invert_yaxis()
    axes[0].set_ylabel("depth below the surface (d)")
    fig.suptitle(f"Square silo D = {a.side:g} d, mu_w = {results[0]['mu_w']:g}")
    fig.tight_layout()
    fig.savefig(a.out / "janssen.png", dpi=110)


if __name__ == "__main__":
    main()
