"""
A settling bed's energy
=======================

The ``settle`` scene (:func:`grainsim.scenes.settle`): 300 polydisperse
spheres on a lattice fall into an open-top box and come to rest.  A writer
called every 250 steps (:class:`grainsim.Periodic`) records
:meth:`grainsim.Simulation.energy`: gravitational potential turns into kinetic
energy, which the contacts dissipate (restitution 0.5) and store as elastic
energy while the bed comes to rest.
"""

import matplotlib.pyplot as plt
import numpy as np

import grainsim

sim = grainsim.scenes.settle(300, seed=0)
rows = []
sim.add_writer(lambda s: rows.append((s.time, s.energy())), grainsim.Periodic(250))
sim.run(25_000)
print(f"dt = {sim.dt:.3g} s, {sim.step_count} steps, t = {sim.time:.3f} s")

t = np.array([r[0] for r in rows])
energy = {k: np.array([r[1][k] for r in rows]) for k in rows[0][1]}
print("energies (J) at the end:", {k: f"{v[-1]:.3g}" for k, v in energy.items()})

# %%
# Potential energy relative to the resting bed, so all curves share an axis.

fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(t, energy["potential"] - energy["potential"][-1], label="potential (minus final)")
for key in ("kinetic", "rotational", "elastic"):
    ax.plot(t, energy[key], label=key)
ax.set_yscale("symlog", linthresh=1e-9)
ax.set_xlabel("time (s)")
ax.set_ylabel("energy (J)")
ax.set_title("Settling bed of 300 spheres")
ax.legend()
fig.tight_layout()
plt.show()
