"""Particle packings: random radii and positions, dense (jammed) and poured beds.

- :mod:`~grainsim.packing.random`: radius distributions and random loose packings;
- :mod:`~grainsim.packing.dense`: :func:`dense_packing`, jammed by growth and relaxation;
- :mod:`~grainsim.packing.poured`: :func:`poured_packing`, dropped one at a time.
"""

from .dense import PackingError, dense_packing
from .poured import poured_packing
from .random import DISTRIBUTIONS, cube_side, random_packing, random_radii

__all__ = ["DISTRIBUTIONS", "PackingError", "cube_side", "dense_packing", "poured_packing",
           "random_packing", "random_radii"]
