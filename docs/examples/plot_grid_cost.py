"""
Grid cost against the radius ratio
==================================

The seed's question in miniature: how do the 1-Particle:1-Cell grid
(``center``) and the 1-Particle:N-Cells grid (``overlap``) fare as the ratio of
largest to smallest radius grows?  Radii are uniform in ``[rmax/ratio, rmax]``
and the box is sized for a solid fraction of 0.3, so N stays fixed while the
small spheres multiply per cell of the ``center`` grid (whose cells must hold
the largest sphere).

Two measures: distance tests per particle (``stats["candidates"]``, exact and
the same on every machine) and the time of :func:`grainsim.find_contacts`
(median of 3 runs at N = 10,000: small and on a shared machine, so only the
trend means anything; ``benchmarks/contacts.py`` and ``grainsim compare`` are
the real measurements).
"""

import time

import matplotlib.pyplot as plt
import numpy as np

import grainsim

n = 10_000
ratios = [1, 2, 4, 8, 16]
grids = ["center", "overlap"]
rng = np.random.default_rng(0)
tests = {g: [] for g in grids}
seconds = {g: [] for g in grids}
for ratio in ratios:
    radii = rng.uniform(1.0 / ratio, 1.0, n)
    side = (np.sum(4 / 3 * np.pi * radii**3) / 0.3) ** (1 / 3)
    positions = rng.random((n, 3)) * side
    found = None
    for grid in grids:
        grainsim.find_contacts(positions, radii, grid=grid)  # compile and warm up
        runs = []
        for _ in range(3):
            start = time.perf_counter()
            contacts = grainsim.find_contacts(positions, radii, grid=grid)
            runs.append(time.perf_counter() - start)
        # Every grid finds exactly the same contacts.
        assert found is None or np.array_equal(found, contacts.pairs)
        found = contacts.pairs
        tests[grid].append(contacts.stats["candidates"] / n)
        seconds[grid].append(np.median(runs))
    print(f"ratio {ratio:2d}: {len(found)} contacts; tests per particle "
          + ", ".join(f"{g} {tests[g][-1]:.1f}" for g in grids))

# %%

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.8))
for grid, marker in zip(grids, "os"):
    ax1.plot(ratios, tests[grid], marker=marker, label=grid)
    ax2.plot(ratios, np.array(seconds[grid]) / n * 1e9, marker=marker, label=grid)
for ax in (ax1, ax2):
    ax.set_xscale("log", base=2)
    ax.set_xlabel("rmax / rmin")
    ax.legend()
ax1.set_yscale("log")
ax1.set_ylabel("distance tests per particle")
ax2.set_ylabel("find_contacts time per particle (ns)")
ax1.set_title("Work")
ax2.set_title(f"Time, N = {n:,}")
fig.tight_layout()
plt.show()
