"""
Hopper discharge
================

A conical hopper (:func:`grainsim.mesh.funnel`, a triangle mesh with an open
circular orifice 5 sphere diameters across) is filled with spheres on a lattice
and drains under gravity into an :class:`grainsim.Outlet` below it.  The
discharged mass over time (:meth:`grainsim.Simulation.outlet_totals`) is the
discharge curve: after a start-up transient (the fill starts loose, not
settled) it is close to a straight line, the steady rate that Beverloo's
correlation describes.  ``validation/beverloo.py`` is the real comparison with
the correlation (a flat-bottomed silo, 5,000 spheres, three orifices).
"""

import matplotlib.pyplot as plt
import numpy as np

import grainsim
from grainsim.scenes import lattice_spacing, separated_lattice

r = 1.0e-3                                           # sphere radius (m)
top, orifice, height, wall = 0.012, 5 * r, 0.010, 0.008  # hopper (m)
rng = np.random.default_rng(0)
gap = 0.05
spacing = lattice_spacing(r, gap)
n_side = int(2 * top / spacing)
shape = (n_side, n_side, int((height + wall - 0.003) / spacing))
positions = separated_lattice((-n_side * spacing / 2, -n_side * spacing / 2, 0.002), shape, r,
                              gap, rng)
# Keep the sites inside the hopper, clear of its wall by one diameter.
z = positions[:, 2]
wall_radius = np.where(z < height, orifice + (top - orifice) * z / height, top)
positions = positions[np.hypot(positions[:, 0], positions[:, 1]) < wall_radius - 2 * r]
radii = rng.uniform(0.95 * r, 1.05 * r, len(positions))

material = grainsim.Material(density=2500.0, youngs_modulus=1e6, poisson_ratio=0.3,
                             restitution=0.5, friction=0.5)
hopper = grainsim.mesh.funnel(top, orifice, height, wall_height=wall, segments=32, name="hopper")
sim = grainsim.Simulation.from_arrays(
    positions, radii, box=((-1.05 * top, -1.05 * top, -0.02), (1.05 * top, 1.05 * top, 0.04)),
    walls=(), material=material, gravity=(0, 0, -9.81), meshes=[hopper])
sim.add_outlet(grainsim.Outlet(((-top, -top, -0.03), (top, top, -0.01)), name="below"))
total = float(sim.masses.sum())
curve = []
sim.add_writer(lambda s: curve.append((s.time, s.outlet_totals()["below"]["mass"])),
               grainsim.Periodic(100))
sim.run(round(0.4 / sim.dt))
t, mass = np.array(curve).T
print(f"{len(radii)} spheres ({total * 1e3:.2f} g), dt = {sim.dt:.2g} s; "
      f"{mass[-1] / total:.0%} discharged by t = {sim.time:.2f} s")

# %%
# The steady rate: a least-squares line through the discharged mass between
# 20 % and 60 % of the total (after the transient, before the hopper runs low).

steady = (mass > 0.2 * total) & (mass < 0.6 * total)
rate, offset = np.polyfit(t[steady], mass[steady], 1)
print(f"steady discharge rate {rate * 1e3:.1f} g/s")

fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(t, mass * 1e3, label="discharged")
ax.plot(t[steady], (rate * t[steady] + offset) * 1e3, "k--", label=f"{rate * 1e3:.1f} g/s")
ax.axhline(total * 1e3, color="0.6", lw=1, label="all spheres")
ax.set_xlabel("time (s)")
ax.set_ylabel("mass through the orifice (g)")
ax.set_title(f"Hopper discharge, orifice {2 * orifice * 1e3:g} mm")
ax.legend()
fig.tight_layout()
plt.show()
