"""Cost of periodic boundaries: find_contacts and Simulation steps, with and without.

Run by hand: ``python benchmarks/periodic.py [N]``.  Prints the median of 5
repeats (after a warm-up) of each case, measured side by side in one run.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

import grainsim


def _median(fn, repeats: int = 5) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(n: int = 100_000) -> None:
    rng = np.random.default_rng(0)
    r = rng.uniform(0.5, 1.0, n)
    side = (4.0 / 3.0 * np.pi * np.sum(r ** 3) / 0.5) ** (1 / 3)
    x = rng.random((n, 3)) * side
    box = ([0.0] * 3, [side] * 3)
    print(f"find_contacts, N = {n}, solid fraction 0.5, radii in [0.5, 1], "
          f"{grainsim.contact.sorting.thread_count()} threads")
    for grid in ("center", "overlap", "hierarchical"):
        plain = _median(lambda grid=grid: grainsim.find_contacts(x, r, grid=grid))
        periodic = _median(lambda grid=grid: grainsim.find_contacts(
            x, r, grid=grid, box=box, periodic=(True, True, True)))
        print(f"  {grid:13s} open {1e9 * plain / n:7.1f} ns/particle   periodic xyz "
              f"{1e9 * periodic / n:7.1f} ns/particle   ratio {periodic / plain:.2f}")

    mat = grainsim.Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                            restitution=0.5, friction=0.5)
    m = min(n, 20_000)
    k = int(np.ceil(m ** (1 / 3)))
    idx = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)[:m]
    xs = (idx + 0.5) * 2.2e-3
    rs = np.full(m, 1e-3)
    vs = rng.normal(0.0, 0.3, (m, 3))
    lo, hi = np.zeros(3), np.full(3, k * 2.2e-3)
    steps = 200
    print(f"Simulation steps, N = {m} (gas, no gravity), {steps} steps")
    for label, periodic in (("walls", ()), ("periodic xyz", ("x", "y", "z"))):
        def run(periodic=periodic):
            grainsim.Simulation.from_arrays(xs, rs, velocities=vs, box=(lo, hi), material=mat,
                                            gravity=(0, 0, 0), periodic=periodic,
                                            dt=2e-6).run(steps)
        t = _median(run, repeats=3)
        print(f"  {label:13s} {1e9 * t / (m * steps):7.1f} ns/particle-step")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
