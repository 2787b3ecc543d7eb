"""
Contact network of a bidisperse packing
=======================================

A dense random packing of 400 spheres of two sizes (radius ratio 2) from
:func:`grainsim.packing.dense_packing`, its contacts from
:func:`grainsim.find_contacts` with a margin (a random packing at this
density is not jammed: it leaves small gaps between neighbours, so "contact"
here means "gap below 5 % of the small radius"),
and the network drawn as segments between the centres of a thin slab.
"""

import matplotlib.pyplot as plt
import numpy as np

import grainsim
from grainsim.packing import dense_packing

rng = np.random.default_rng(1)
small, large = 0.5e-3, 1.0e-3
radii = np.where(rng.random(400) < 0.5, small, large)
# Box sized for a solid fraction of 0.55 (dense_packing reaches the box's).
side = (np.sum(4 / 3 * np.pi * radii**3) / 0.55) ** (1 / 3)
positions = dense_packing(radii, ((0, 0, 0), (side, side, side)), seed=1)

contacts = grainsim.find_contacts(positions, radii, margin=0.05 * small)
i, j = contacts.pairs.T
degree = np.bincount(contacts.pairs.ravel(), minlength=len(radii))
print(f"{len(contacts.pairs)} contacts, mean coordination {degree.mean():.2f}")
print(f"large spheres: {degree[radii == large].mean():.2f}, "
      f"small: {degree[radii == small].mean():.2f}")

# %%
# A cut through the middle of the packing: each sphere the plane y = side/2
# cuts is drawn as its circle of intersection, and each contact between two
# spheres whose centres lie within one large radius of the plane as a segment
# between the centres (projected on the plane).

mid = side / 2
depth = positions[:, 1] - mid
cut = np.abs(depth) < radii
near = np.abs(depth) < large
both = near[i] & near[j]

fig, ax = plt.subplots(figsize=(5.5, 5.5))
for size, color in ((small, "tab:orange"), (large, "tab:blue")):
    for k in np.flatnonzero(cut & (radii == size)):
        ax.add_patch(plt.Circle(positions[k, [0, 2]] * 1e3,
                                np.sqrt(size**2 - depth[k] ** 2) * 1e3, color=color, alpha=0.45,
                                lw=0))
    ax.plot([], [], "o", color=color, alpha=0.6, label=f"r = {size * 1e3:g} mm")
for a, b in zip(i[both], j[both]):
    ax.plot(positions[[a, b], 0] * 1e3, positions[[a, b], 2] * 1e3, color="k", lw=1)
ax.set_xlim(0, side * 1e3)
ax.set_ylim(0, side * 1e3)
ax.set_aspect("equal")
ax.set_xlabel("x (mm)")
ax.set_ylabel("z (mm)")
ax.set_title("Contact network, cut through a bidisperse packing")
ax.legend(loc="upper right", framealpha=0.9)
fig.tight_layout()
plt.show()
