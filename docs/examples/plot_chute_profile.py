"""
Velocity profile of a periodic chute
====================================

A small version of LAMMPS' granular benchmark ``bench/in.chute`` (the full one
is ``benchmarks/chute.py``, run against LAMMPS itself): LJ-like units
(diameter 1, mass 1), a rough base of frozen spheres on a jittered square
grid, flowing spheres above it, periodic in x and y, gravity 1 tilted 26
degrees, the ``hooke`` model with LAMMPS' ``gran/hooke/history`` parameters
(kn = 200,000, gamma_n = 50, no tangential damping, mu = 0.5, dt = 1e-4).

The flow starts from rest; the profile of the mean downslope velocity
``vx(z)``, sampled at three times, shows it accelerating from the base.
"""

import math

import matplotlib.pyplot as plt
import numpy as np

import grainsim
from grainsim.scenes import separated_lattice

rng = np.random.default_rng(0)
side = 8                                     # periodic cell, diameters
bx, by = np.meshgrid(np.arange(side) + 0.5, np.arange(side) + 0.5, indexing="ij")
base = np.column_stack([bx.ravel(), by.ravel(), rng.uniform(0.0, 0.3, side * side)])
layers = 8
spacing = side / math.floor(side / 1.1)      # the lattice fits the periodic cell exactly
flow = separated_lattice((0.0, 0.0, 1.0), (round(side / spacing),) * 2 + (layers,), 0.5,
                         spacing - 1.0, rng)
positions = np.vstack([base, flow])
radii = np.full(len(positions), 0.5)
frozen = np.arange(len(positions)) < len(base)

material = grainsim.Material(density=6 / math.pi, youngs_modulus=1.0, poisson_ratio=0.3,
                             restitution=0.5, friction=0.5, normal_stiffness=2e5,
                             normal_damping=50.0, tangential_damping=0.0)
tilt = math.radians(26.0)
sim = grainsim.Simulation.from_arrays(
    positions, radii, box=((0, 0, -1.0), (side, side, 40.0)), periodic=("x", "y"), walls=(),
    material=material, frozen=frozen, model="hooke", skin=0.1, dt=1e-4,
    gravity=(math.sin(tilt), 0.0, -math.cos(tilt)))
print(f"{int(frozen.sum())} frozen base spheres, {int((~frozen).sum())} flowing")

# %%
# Run, and bin the flowing spheres' vx by height (bins of one diameter above
# the mean height of the base).

bins = np.arange(0.0, layers + 2.0)
profiles = {}
for t_end in (2.0, 4.0, 6.0):
    sim.run(round((t_end - sim.time) / sim.dt))
    z = sim.positions[~frozen, 2] - base[:, 2].mean()
    vx = sim.velocities[~frozen, 0]
    which = np.digitize(z, bins) - 1
    profiles[t_end] = [vx[which == k].mean() if np.any(which == k) else np.nan
                       for k in range(len(bins) - 1)]
    print(f"t = {sim.time:.1f}: mean vx = {vx.mean():.3f}")

fig, ax = plt.subplots(figsize=(5, 4.5))
for t_end, profile in profiles.items():
    ax.plot(profile, bins[:-1] + 0.5, marker="o", label=f"t = {t_end:g}")
ax.set_xlabel("mean downslope velocity vx (d / tau)")
ax.set_ylabel("height above the base (d)")
ax.set_title("Periodic chute, 26 degrees")
ax.legend()
fig.tight_layout()
plt.show()
