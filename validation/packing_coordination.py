"""Poured sphere packings: solid fraction and coordination number against friction.

    python validation/packing_coordination.py [--friction 0 0.05 0.1 0.3 1]
                                              [--spheres 2000] [--cell 10] [--workers 2]
                                              [--out validation/packing_coordination-out]

A validation, not a unit test (``tests/test_packing_coordination.py`` runs a
reduced version).  Frictionless spheres at rest under gravity form a random
close packing: solid fraction about 0.64 and, being isostatic, 6 contacts
per sphere (2 x 3 degrees of freedom per contact); friction lets a packing
stand with fewer contacts, down to 4 (the isostatic number with friction,
``d + 1``), and a looser one (Silbert, Ertas, Grest, Halsey, Levine,
"Geometry of frictionless and frictional sphere packings", Phys. Rev. E 65,
031304 (2002); the paper was not available here: the numbers checked are
those of its abstract as the issue that asked for this validation quotes it).

Setup: Silbert's reduced units and contact law, as ``silbert_chute.py``
(diameter d = 1, mass 1, g = 1, tau = sqrt(d / g); ``model="hooke"``,
kn = 2e5, kt = 2/7 kn, gamma_n = 50, no tangential damping, dt = 1e-4),
friction ``mu`` per run; a cell of ``--cell`` x ``--cell`` grid sites
(10: 10.5 d x 10.5 d), periodic in x and y, on ``silbert_chute``'s frozen
random base (so that the packing does not grow crystalline on a flat
floor); ``--spheres`` monodisperse spheres placed at random (no two closer
than 1.01 d) in a slab at solid fraction 0.3 above the base, poured under
vertical gravity until the bulk is at rest: every sphere in the slab
measured (below) slower than ``REST`` (d / tau), checked every tau (at most
``--max-time`` tau; a frictionless pile's surface keeps sliding long after
its bulk has jammed).

Measured in the bulk, the slab ``BULK`` d above the base's top to ``BULK``
d below the pile's surface (where the solid fraction falls to half its bulk
value), to stay clear of the base's and the free surface's layering:

- the solid fraction (each sphere's exact volume in the slab over the slab's
  volume);
- the coordination number ``Z``: contacts (``sim.contacts()``, pairs that
  overlap, the base included) per sphere whose centre is in the slab; and
  ``Z*`` without the rattlers, the spheres with fewer than two contacts
  (at rest under gravity a sphere needs at least one; they carry no stress
  through the packing), with their fraction.

Writes ``packing_coordination.csv`` and ``.md`` (the table) and
``packing_coordination.png`` to ``--out``; prints the table.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import grainsim

_spec = importlib.util.spec_from_file_location(
    "silbert_chute", Path(__file__).resolve().parent / "silbert_chute.py")
chute = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(chute)

REST = 1e-3            # d / tau: every bulk sphere slower than this: at rest
BULK = 3.0             # d kept clear of the base and of the surface
START_FRACTION = 0.3   # solid fraction of the slab the spheres start in


def base(cell: int) -> dict:
    """``silbert_chute``'s frozen random base (a function of this module, for the pool)."""
    return chute.base_state(cell)


def pour(job: dict) -> dict:
    """One friction: the spheres poured onto the base until at rest; the bulk's measures."""
    t0 = time.perf_counter()
    floor, mu, n = job["base"], job["friction"], job["spheres"]
    length, z0 = floor["length"], floor["z0"]
    top = float(floor["base"][:, 2].max())
    depth = n * (np.pi / 6.0) / (length * length * START_FRACTION)
    rng = np.random.default_rng([job["seed"], n])
    pile = chute.random_spheres(rng, n, length, top + 1.0, top + 1.0 + depth)
    x = np.vstack([floor["base"], pile])
    frozen = np.arange(len(x)) < len(floor["base"])
    sim = chute.simulation({"x": x, "v": np.zeros_like(x), "w": np.zeros_like(x),
                            "frozen": frozen, "length": length, "top": top + depth + 10.0},
                           0.0, friction=mu, dt=chute.DECK_DT)  # the deck's step
    # the highest sphere lands after sqrt(2 depth) tau: no measure before the pile is built
    sim.run(round(math.ceil(math.sqrt(2.0 * (depth + 1.0)) + 1.0) / chute.DECK_DT))
    steps = round(1.0 / chute.DECK_DT)
    while True:
        sim.run(steps)
        m = measure(sim, frozen, z0, length)
        if m["bulk_speed"] < REST or sim.time >= job["max_time"]:
            break
    m.update(friction=mu, time=sim.time, at_rest=bool(m["bulk_speed"] < REST),
             seconds=time.perf_counter() - t0, spheres=n)
    return m


def measure(sim: grainsim.Simulation, frozen: np.ndarray, z0: float, length: float) -> dict:
    """Solid fraction and coordination in the bulk slab (see the module docstring)."""
    z = sim.positions[:, 2] - z0
    edges = np.arange(-0.5, z.max() + 2.0, 1.0)
    phi = chute.slab_volumes(z, 0.5, edges) / (length * length)
    h = chute.surface_height({"zp": 0.5 * (edges[:-1] + edges[1:]), "phi": phi})
    lo, hi = BULK, h - BULK
    fraction = chute.slab_volumes(z, 0.5, np.array([lo, hi]))[0] / (length * length * (hi - lo))
    pairs, _ = sim.contacts()  # stable ids: the input order of from_arrays
    counts = np.bincount(pairs.ravel(), minlength=len(z))
    inside = (z >= lo) & (z <= hi) & ~frozen
    c = counts[inside]
    loaded = c >= 2
    speeds = np.linalg.norm(sim.velocities[inside], axis=1)
    return {"h": h, "slab_lo": lo, "slab_hi": hi, "in_slab": int(inside.sum()),
            # (while the spheres still fall the slab may be empty or hold no loaded sphere)
            "bulk_speed": float(speeds.max()) if len(speeds) else math.inf,
            "max_speed": float(np.linalg.norm(sim.velocities[~frozen], axis=1).max()),
            "phi": float(fraction), "z": float(c.mean()) if len(c) else math.nan,
            "z_star": float(c[loaded].mean()) if loaded.any() else math.nan,
            "rattlers": float(1.0 - loaded.mean()) if len(c) else math.nan,
            "histogram": np.bincount(c, minlength=13)[:13].tolist()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--friction", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.3, 1.0])
    parser.add_argument("--spheres", type=int, default=2000)
    parser.add_argument("--cell", type=int, default=10)
    parser.add_argument("--max-time", type=float, default=60.0, help="tau")
    parser.add_argument("--seed", type=int, default=2002)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("validation/packing_coordination-out"))
    a = parser.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as pool:
        # built in a worker: the parent runs no simulation before the pool forks
        floor = pool.submit(base, a.cell).result()
        jobs = [{"base": floor, "friction": mu, "spheres": a.spheres, "seed": a.seed,
                 "max_time": a.max_time} for mu in a.friction]
        rows = list(pool.map(pour, jobs))
    report(a, rows, time.perf_counter() - t0)


def report(a: argparse.Namespace, rows: list[dict], seconds: float) -> None:
    lines = ["| mu | poured (tau) | at rest | h (d) | spheres in slab | phi | Z | Z* | rattlers | "
             "run (s) |", "|" + "---|" * 10]
    for r in rows:
        lines.append(f"| {r['friction']:g} | {r['time']:g} | {'yes' if r['at_rest'] else 'no'} | "
                     f"{r['h']:.2f} | {r['in_slab']} | {r['phi']:.4f} | {r['z']:.3f} | "
                     f"{r['z_star']:.3f} | {r['rattlers']:.1%} | {r['seconds']:.0f} |")
    lines += ["", f"{a.spheres} spheres on a {a.cell}-site frozen random base; bulk slab "
              f"{BULK:g} d clear of base and surface.  Total {seconds:.0f} s."]
    table = "\n".join(lines)
    print(table)
    (a.out / "packing_coordination.md").write_text(table + "\n")
    keys = ["friction", "time", "at_rest", "bulk_speed", "max_speed", "h", "slab_lo", "slab_hi",
            "in_slab", "phi", "z", "z_star", "rattlers", "seconds"]
    with open(a.out / "packing_coordination.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(keys + [f"contacts_{k}" for k in range(13)])
        for r in rows:
            writer.writerow([r[k] for k in keys] + r["histogram"])
    plot(a, rows)
    print(f"wrote {a.out}/packing_coordination.md, .csv, .png")


def plot(a: argparse.Namespace, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(13, 4))
    mu = np.array([r["friction"] for r in rows])
    shown = np.where(mu > 0, mu, 0.01)  # mu = 0 at the left edge of a log axis
    ax1.semilogx(shown, [r["z_star"] for r in rows], "o-", label="Z* (no rattlers)")
    ax1.semilogx(shown, [r["z"] for r in rows], "s--", label="Z")
    ax1.axhline(6.0, color="k", lw=0.8, ls=":")
    ax1.axhline(4.0, color="k", lw=0.8, ls=":")
    ax1.set_xlabel("friction mu (mu = 0 drawn at 0.01)")
    ax1.set_ylabel("contacts per sphere")
    ax1.legend()
    ax2.semilogx(shown, [r["phi"] for r in rows], "o-")
    ax2.axhline(0.64, color="k", lw=0.8, ls=":")
    ax2.set_xlabel("friction mu (mu = 0 drawn at 0.01)")
    ax2.set_ylabel("solid fraction (bulk)")
    for r in rows:
        hist = np.array(r["histogram"], float)
        ax3.plot(np.arange(len(hist)), hist / hist.sum(), "o-", ms=3, label=f"mu {r['friction']:g}")
    ax3.set_xlabel("contacts of a sphere")
    ax3.set_ylabel("fraction of the bulk's spheres")
    ax3.legend()
    fig.tight_layout()
    fig.savefig(a.out / "packing_coordination.png", dpi=110)


if __name__ == "__main__":
    main()
