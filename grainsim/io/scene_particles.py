"""The particles a scene starts from: generated from its ``[particles]`` table, or read.

:func:`generate_particles` makes the particles of a generation table (seeded
radii, a jittered lattice, random centres or a dense packing); :func:`initial_particles` reads
a particle file (:mod:`grainsim.io.particles_file`) or generates them, then
checks them against the scene (inside the box, known types).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..packing import dense_packing, poured_packing, random_radii
from ..scenes import lattice_shape, separated_lattice
from .errors import SceneError
from .particles_file import ParticleData, load_particles
from .scene_schema import SceneContext
from .scene_tables import DEFAULT_LARGE_FRACTION

__all__ = ["check_particles", "generate_particles", "initial_particles"]


def generate_particles(spec: dict, ctx: SceneContext | None = None) -> ParticleData:
    """Particles of a validated ``[particles]`` generation table.

    Radii come from :func:`grainsim.packing.random_radii` with ``seed``; lattice
    jitter (:func:`grainsim.scenes.separated_lattice`) and random centres from
    ``numpy.random.default_rng(seed + 1)``; a dense packing is
    :func:`grainsim.packing.dense_packing` of the region, every face a wall,
    and a poured bed :func:`grainsim.packing.poured_packing` into the region,
    both with seed ``seed + 1``.

    Parameters
    ----------
    spec : dict
        The ``particles`` table of a validated config (no ``file`` key).
    ctx : SceneContext, optional
        Where the scene came from: a failed dense packing then names its file,
        line and key.

    Returns
    -------
    ParticleData
        In generation order; no angular velocities.

    Raises
    ------
    ValueError
        From :func:`~grainsim.packing.dense_packing` when the region is too
        small for a dense packing of the spheres (a ``SceneError`` on
        ``particles.arrangement`` with ``ctx``).
    """
    if spec["count"] == 0 and "radius" not in spec:
        return ParticleData(positions=np.empty((0, 3)), radii=np.empty(0),
                            velocities=None, angular_velocities=None,
                            types=np.empty(0, np.int64))
    count, radius, seed = spec["count"], spec["radius"], spec["seed"]
    radii = random_radii(count, radius["min"], radius["max"], radius["distribution"],
                         radius.get("large_fraction", DEFAULT_LARGE_FRACTION), seed=seed)
    r_max = radius["max"]
    lo, hi = np.array(spec["region"]["lo"]), np.array(spec["region"]["hi"])
    rng = np.random.default_rng(seed + 1)
    if spec["arrangement"] == "lattice":
        shape = lattice_shape(hi - lo, r_max, spec["gap"])
        positions = separated_lattice(lo, shape, r_max, spec["gap"], rng, count)
    elif spec["arrangement"] in ("dense", "poured"):
        pack = dense_packing if spec["arrangement"] == "dense" else poured_packing
        try:
            positions = pack(radii, (lo, hi), seed=seed + 1)
        except ValueError as error:
            if ctx is None:
                raise
            raise ctx.error("particles.arrangement",
                            f"no {spec['arrangement']} packing of {count} particles in the "
                            f"region lo={spec['region']['lo']} hi={spec['region']['hi']}: "
                            f"{error}") from None
    else:
        positions = rng.uniform(lo + r_max, hi - r_max, size=(count, 3))
    velocities = np.tile(np.asarray(spec["velocity"], dtype=np.float64), (count, 1))
    return ParticleData(positions=positions, radii=radii, velocities=velocities,
                        angular_velocities=None, types=np.full(count, spec["type"], np.int64))


def check_particles(ctx: SceneContext, particles: ParticleData, config: dict,
                    source: Path | None) -> None:
    """Particles inside the box, types known: errors name the particle file and line.

    Parameters
    ----------
    ctx : SceneContext
    particles : ParticleData
    config : dict
        The validated config.
    source : Path or None
        The particle file they were read from (None: generated).

    Raises
    ------
    SceneError
        For the first particle outside the box or of an unknown type.
    """
    n_types = len(config["physics"]["types"])

    def where(k: int) -> dict:
        if source is None:
            return {"path": ctx.path, "key": "particles"}
        line = int(particles.lines[k]) if particles.lines is not None else None
        return {"path": source, "line": line}

    lo, hi = np.array(config["box"]["lo"]), np.array(config["box"]["hi"])
    outside = np.flatnonzero(((particles.positions < lo) | (particles.positions > hi)).any(1))
    if outside.size:
        k = int(outside[0])
        raise SceneError(f"particle {k} at {particles.positions[k].tolist()} is outside the box "
                         f"lo={lo.tolist()} hi={hi.tolist()}", **where(k))
    if particles.types is not None:
        bad = np.flatnonzero(particles.types >= n_types)
        if bad.size:
            k = int(bad[0])
            raise SceneError(f"particle {k} has type {int(particles.types[k])} but "
                             f"physics.types has {n_types} entries", **where(k))


def initial_particles(ctx: SceneContext, config: dict) -> ParticleData:
    """The particles of a validated config: read from its file or generated, then checked.

    Parameters
    ----------
    ctx : SceneContext
    config : dict
        The validated config (:func:`grainsim.io.scene_schema.validate_config`).

    Returns
    -------
    ParticleData

    Raises
    ------
    SceneError
        For a bad particle file (naming file and line), particles outside
        the box or of unknown types, or a region too small for a dense
        packing of its spheres.
    """
    spec = config["particles"]
    if "file" in spec:
        source = Path(spec["file"])
        particles = load_particles(source)
    else:
        source = None
        particles = generate_particles(spec, ctx)
    check_particles(ctx, particles, config, source)
    return particles
