"""Built-in scenes and particle generators.

- :func:`jittered_lattice` — centres on a simple cubic lattice, each moved at random
  by a bounded amount.
- :func:`separated_lattice`, :func:`lattice_spacing`, :func:`lattice_shape` — the
  lattice of spheres a gap apart that the settle scene and generated scene
  files (:mod:`grainsim.io.scene`) start from: spacing ``2 r_max (1 + gap)``,
  jitter below half the free gap, so no two spheres touch.
- :func:`settle_particles` / :func:`settle` — polydisperse spheres on a jittered
  lattice above the floor of an open-top box, falling and settling under gravity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .physics.materials import Material
from .simulation import Simulation

__all__ = ["SettleScene", "jittered_lattice", "lattice_shape", "lattice_spacing",
           "separated_lattice", "settle_particles", "settle", "LATTICE_JITTER",
           "SETTLE_MATERIAL", "SETTLE_WALLS"]

#: The settle scene's default material (the LIGGGHTS peer deck's values).
SETTLE_MATERIAL = Material(density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3,
                           restitution=0.5, friction=0.5)
#: Walls of the settle box: floor and four sides; the top is open.
SETTLE_WALLS = ("x-", "x+", "y-", "y+", "z-")
#: Largest jitter per axis of :func:`separated_lattice`, as a fraction of the free gap
#: ``spacing - 2 r_max`` between neighbouring spheres (below 1/2: none ever touch).
LATTICE_JITTER = 0.45


def jittered_lattice(shape: tuple[int, int, int], spacing: float, origin: Any, jitter: float,
                     rng: np.random.Generator, count: int | None = None) -> np.ndarray:
    """Points of a simple cubic lattice, each displaced uniformly by up to ``jitter``.

    Parameters
    ----------
    shape : (nx, ny, nz)
        Lattice sites per axis; filled x fastest, then y, then z (bottom up).
    spacing : float
        Lattice constant (m).
    origin : (3,) float
        Centre of the first site (m).
    jitter : float
        Largest displacement per axis (m), ``0 <= jitter < spacing / 2``.
    rng : numpy.random.Generator
    count : int, optional
        Number of points to return (the first ``count`` sites); default all.

    Returns
    -------
    (count, 3) float64
    """
    nx, ny, nz = (int(v) for v in shape)
    if min(nx, ny, nz) < 1:
        raise ValueError(f"lattice shape must be positive, got {shape}")
    if not (0.0 <= jitter < 0.5 * spacing):
        raise ValueError(f"jitter must lie in [0, spacing / 2), got {jitter!r}")
    total = nx * ny * nz
    count = total if count is None else int(count)
    if not (0 <= count <= total):
        raise ValueError(f"count={count} does not fit a lattice of {total} sites")
    k = np.arange(count)
    sites = np.stack([k % nx, (k // nx) % ny, k // (nx * ny)], axis=1).astype(np.float64)
    points = np.asarray(origin, dtype=np.float64) + spacing * sites
    return points + rng.uniform(-jitter, jitter, size=points.shape)


def lattice_spacing(r_max: float, gap: float) -> float:
    """Lattice constant of spheres of radius up to ``r_max`` a ``gap`` apart: ``2 r_max (1 + gap)``.

    Parameters
    ----------
    r_max : float
        Largest radius (m).
    gap : float
        Free gap between neighbouring spheres of radius ``r_max``, as a
        fraction of their diameter, > 0.

    Returns
    -------
    float
        Spacing (m).

    Examples
    --------
    >>> lattice_spacing(1.0, 0.1)
    2.2
    """
    return 2.0 * r_max * (1.0 + gap)


def lattice_shape(extent: Any, r_max: float, gap: float) -> tuple[int, int, int]:
    """Sites per axis of the lattice of :func:`lattice_spacing` that fit in ``extent``.

    Parameters
    ----------
    extent : (3,) float
        Size of the region per axis (m).
    r_max, gap : float
        As for :func:`lattice_spacing`.

    Returns
    -------
    (nx, ny, nz)
        ``floor(extent / spacing)`` per axis (0 where not one site fits).

    Examples
    --------
    >>> lattice_shape([10.0, 4.5, 2.2], 1.0, 0.1)
    (4, 2, 1)
    """
    spacing = lattice_spacing(r_max, gap)
    nx, ny, nz = (int(v) for v in np.floor(np.asarray(extent, dtype=np.float64) / spacing))
    return nx, ny, nz


def separated_lattice(corner: Any, shape: tuple[int, int, int], r_max: float, gap: float,
                      rng: np.random.Generator, count: int | None = None) -> np.ndarray:
    """Centres of spheres of radius up to ``r_max`` on a jittered lattice; none touch.

    The lattice of :func:`lattice_spacing` ``(r_max, gap)`` starts half a
    spacing from ``corner``; each centre moves by up to :data:`LATTICE_JITTER`
    of the free gap ``spacing - 2 r_max`` per axis (:func:`jittered_lattice`,
    one draw of ``rng.uniform`` for all points).  Spheres stay inside the box
    ``[corner, corner + shape * spacing]``.

    Parameters
    ----------
    corner : (3,) float
        Lower corner of the lattice's region (m).
    shape : (nx, ny, nz)
        Sites per axis; filled x fastest, then y, then z.
    r_max, gap : float
        As for :func:`lattice_spacing`.
    rng : numpy.random.Generator
    count : int, optional
        Number of centres (the first ``count`` sites); default all.

    Returns
    -------
    (count, 3) float64

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = separated_lattice((0.0, 0.0, 0.0), (2, 2, 2), 1.0, 0.1, rng)
    >>> x.shape
    (8, 3)
    >>> d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(8, 1)]
    >>> bool(d.min() > 2.0) and bool(x.min() > 1.0) and bool(x.max() < 2 * 2.2 - 1.0)
    True
    """
    spacing = lattice_spacing(r_max, gap)
    jitter = LATTICE_JITTER * (spacing - 2.0 * r_max)
    origin = np.asarray(corner, dtype=np.float64) + 0.5 * spacing
    return jittered_lattice(shape, spacing, origin, jitter, rng, count)


@dataclass(frozen=True)
class SettleScene:
    """Arrays of a settle scene, ready for :class:`~grainsim.Simulation` or a peer.

    Attributes
    ----------
    positions : (N, 3) float64
    radii : (N,) float64
    box : (lo, hi)
        Corners of the box (m); walls on :data:`SETTLE_WALLS`, the top open.
    """

    positions: np.ndarray
    radii: np.ndarray
    box: tuple[np.ndarray, np.ndarray]


def settle_particles(n: int = 1000, *, r_min: float = 0.75e-3, r_max: float = 1.25e-3,
                     columns: int | None = None, gap: float = 0.1, seed: int = 0
                     ) -> SettleScene:
    """Polydisperse spheres on a jittered lattice above the floor of a square box.

    Parameters
    ----------
    n : int
        Number of spheres, >= 1.
    r_min, r_max : float
        Radii are uniform in ``[r_min, r_max]`` (m).
    columns : int, optional
        Lattice sites per horizontal axis; default ``ceil(cbrt(n))`` (a cube).
    gap : float
        Lattice spacing ``2 r_max (1 + gap)``; centres are jittered by less
        than half the free gap (:func:`separated_lattice`), so no two spheres
        touch and none touches a wall.
    seed : int
        Seed of the random radii and jitter.

    Returns
    -------
    SettleScene
        The box spans ``[0, L]^2`` horizontally (``L = columns * spacing``) and
        ``[0, H]`` vertically with one spacing of head room above the lattice.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not (0.0 < r_min <= r_max and math.isfinite(r_max)):
        raise ValueError(f"need 0 < r_min <= r_max, got r_min={r_min!r} r_max={r_max!r}")
    if not gap > 0.0:
        raise ValueError(f"gap must be positive, got {gap!r}")
    rng = np.random.default_rng(seed)
    columns = int(math.ceil(round(n ** (1.0 / 3.0), 9))) if columns is None else int(columns)
    if columns < 1:
        raise ValueError(f"columns must be >= 1, got {columns!r}")
    layers = -(-int(n) // (columns * columns))
    spacing = lattice_spacing(r_max, gap)
    positions = separated_lattice(np.zeros(3), (columns, columns, layers), r_max, gap, rng, n)
    radii = rng.uniform(r_min, r_max, size=int(n))
    lo = np.zeros(3)
    hi = np.array([columns * spacing, columns * spacing, (layers + 1) * spacing])
    return SettleScene(positions, radii, (lo, hi))


def settle(n: int = 1000, *, r_min: float = 0.75e-3, r_max: float = 1.25e-3,
           columns: int | None = None, seed: int = 0, material: Material | None = None,
           **options: Any) -> Simulation:
    """The settle scene as a ready :class:`~grainsim.Simulation`.

    Spheres from :func:`settle_particles` fall under gravity onto the floor of a
    box with four side walls and an open top.  ``options`` go to
    :class:`~grainsim.Simulation` (``model``, ``grid``, ``skin``, ``dt``, ...);
    the material defaults to :data:`SETTLE_MATERIAL`.

    Examples
    --------
    >>> import grainsim
    >>> sim = grainsim.scenes.settle(200, dt=1e-5)
    >>> _ = sim.run(10)
    >>> sim.step_count
    10
    """
    scene = settle_particles(n, r_min=r_min, r_max=r_max, columns=columns, seed=seed)
    options.setdefault("walls", SETTLE_WALLS)
    return Simulation.from_arrays(scene.positions, scene.radii, box=scene.box,
                                  material=SETTLE_MATERIAL if material is None else material,
                                  **options)
