"""
Free surface in a rotating drum
===============================

A closed drum (:func:`grainsim.mesh.cylinder`, a triangle mesh) half filled
with 400 spheres rotates about its horizontal axis at 3 rad/s
(:meth:`grainsim.Mesh.rotating`).  The bed is carried up the rising wall until
it avalanches: its free surface tilts to a dynamic angle of repose.  The
picture shows the spheres (cut through the drum's axis, coloured by speed)
at the end and a line fitted through the surface, and the drive torque
(:meth:`grainsim.Simulation.mesh_forces`) over time.
"""

import matplotlib.pyplot as plt
import numpy as np

import grainsim
from grainsim.scenes import lattice_spacing, separated_lattice

radius, length, r = 0.02, 0.008, 1.0e-3          # drum and spheres (m)
rng = np.random.default_rng(0)
gap = 0.05
spacing = lattice_spacing(r, gap)
shape = (int(1.3 * radius / spacing), int(length * 0.95 / spacing), 12)
corner = (-shape[0] * spacing / 2, -shape[1] * spacing / 2, -0.85 * radius)
positions = separated_lattice(corner, shape, r, gap, rng)
# keep the lattice sites well inside the drum's circle
inside = np.hypot(positions[:, 0], positions[:, 2]) < radius - 2 * r
positions = positions[inside][:400]
radii = np.full(len(positions), r)

# Soft (E = 1 MPa), so that the time step is large.
material = grainsim.Material(density=2500.0, youngs_modulus=1e6, poisson_ratio=0.3,
                             restitution=0.5, friction=0.5)
omega = 3.0
drum = grainsim.mesh.cylinder(radius, length, segments=48, axis=(0, 1, 0), name="drum")
sim = grainsim.Simulation.from_arrays(
    positions, radii, box=((-1.05 * radius, -0.6 * length, -1.05 * radius),
                           (1.05 * radius, 0.6 * length, 1.05 * radius)),
    walls=(), material=material, gravity=(0, 0, -9.81),
    meshes=[drum.rotating((0, 0, 0), (0, 1, 0), omega)])
torque = []
sim.add_writer(lambda s: torque.append((s.time, s.mesh_forces()["drum"]["torque"][1])),
               grainsim.Periodic(200))
sim.run(round(0.7 / sim.dt))
print(f"{len(radii)} spheres, dt = {sim.dt:.2g} s, t = {sim.time:.2f} s")

# %%
# The surface: the highest sphere in each of 10 bins along x, fitted with a
# line away from the wall.

x, z = sim.positions[:, 0], sim.positions[:, 2]
speed = np.linalg.norm(sim.velocities, axis=1)
edges = np.linspace(-0.6 * radius, 0.6 * radius, 11)
centres, tops = [], []
for a, b in zip(edges[:-1], edges[1:]):
    sel = (x >= a) & (x < b)
    if sel.any():
        centres.append((a + b) / 2)
        tops.append(z[sel].max())
slope = np.polyfit(centres, tops, 1)[0]
angle = np.degrees(np.arctan(abs(slope)))
print(f"free surface at {angle:.1f} degrees")

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.5, 4.2))
ax1.add_patch(plt.Circle((0, 0), radius * 1e3, fill=False, color="k"))
sc = ax1.scatter(x * 1e3, z * 1e3, c=speed, s=18, cmap="viridis")
fit = np.poly1d(np.polyfit(centres, tops, 1))
ax1.plot(edges * 1e3, fit(edges) * 1e3, "r--", label=f"surface, {angle:.0f} deg")
ax1.set_aspect("equal")
ax1.set_xlabel("x (mm)")
ax1.set_ylabel("z (mm)")
ax1.set_title(f"Drum at {omega:g} rad/s, t = {sim.time:.1f} s")
ax1.legend(loc="upper right")
fig.colorbar(sc, ax=ax1, label="speed (m/s)")
t, ty = np.array(torque).T
ax2.plot(t, ty * 1e3)
ax2.set_xlabel("time (s)")
ax2.set_ylabel("torque on the drum about its axis (mN m)")
ax2.set_title("Drive torque")
fig.tight_layout()
plt.show()
