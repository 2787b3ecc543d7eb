"""A new boundary in about 50 lines: a frictionless vertical cylinder holding the particles.

The worked example of the engine guide ("Adding a boundary, a source or a contact
model"); ``tests/test_boundary_example.py`` runs it.  Attach it with
``sim.engine.add_boundary(CylinderWall(...))``.
"""

from __future__ import annotations

import numpy as np


class CylinderWall:
    """Particles stay inside ``hypot(x - cx, y - cy) <= radius`` (a linear spring-dashpot).

    Parameters: ``center`` (cx, cy) in m, ``radius`` in m, ``stiffness`` in N/m,
    ``damping`` in N s/m.  No tangential force, no state: ``state_keys`` is empty.
    """

    state_keys: dict = {}

    def __init__(self, center, radius, stiffness, damping=0.0):
        self.center = np.asarray(center, np.float64)
        self.radius, self.stiffness, self.damping = float(radius), float(stiffness), damping

    def _overlaps(self, positions, radii):
        d = positions[:, :2] - self.center
        rho = np.hypot(d[:, 0], d[:, 1])
        return d, rho, rho + radii - self.radius        # > 0: touching the wall

    def check_placement(self, positions, radii, max_overlap):
        _, _, delta = self._overlaps(positions, radii)
        if len(radii) and np.max(delta / radii) > max_overlap:
            raise ValueError(f"a particle overlaps the cylinder beyond max_overlap={max_overlap}")

    def add_forces(self, ev):
        d, rho, delta = self._overlaps(ev.positions, ev.radii)
        rows = np.flatnonzero(ev.active & (delta > 0.0))
        if not rows.size:
            return
        normal = np.zeros((rows.size, 3))               # outward, in the xy plane
        normal[:, :2] = d[rows] / rho[rows, None]
        vn = np.einsum("ij,ij->i", ev.velocities[rows], normal)
        push = np.maximum(self.stiffness * delta[rows] + self.damping * vn, 0.0)
        ev.claim(rows)                                  # rows now carry boundary totals
        ev.force[rows] -= push[:, None] * normal
        ev.ratio[rows] = np.maximum(ev.ratio[rows], delta[rows] / ev.radii[rows])

    def elastic_energy(self, particles, model, props, t, order):
        _, _, delta = self._overlaps(particles["x"][order], particles["radii"][order])
        touching = particles["active"][order] & (delta > 0.0)
        return float(np.sum(0.5 * self.stiffness * delta[touching] ** 2))

    def commit(self):        # nothing pending: the force has no history
        pass

    def discard(self):
        pass

    def state_arrays(self, particles):
        return {}

    def validate_state(self, arrays, n):
        pass

    def load_state(self, arrays, particles, pairs):
        pass
