"""Scene files: a TOML description of a DEM run, validated before anything runs.

A scene names the box and its walls, the particles (generated, or read from a
CSV/NPZ file), the materials and contact model, the contact grid and skin, the
time step, how long to run and what to write.  SI units throughout.  Every
table and key, with its default, is listed below; ``examples/*.toml`` are
commented, runnable scenes.

Schema
------
``[box]`` (required)
    ``lo``, ``hi`` : 3 numbers (m), required, ``lo < hi`` on every axis.
    ``walls`` : list of faces from ``"x-" "x+" "y-" "y+" "z-" "z+"`` that are
    walls; the others are open (particles leaving through them are removed).
    Default: all six, less those of periodic axes.
    ``periodic`` : list of axes from ``"x" "y" "z"`` that are periodic
    (particles wrap around them; no walls there: naming one is an error).
    Default: none.
``[particles]`` (required; ``count = 0`` with insertions), either read from a file:
    ``file`` : path of a ``.csv`` or ``.npz`` particle file, relative to the
    scene file (columns: :mod:`grainsim.io.particles_file`).
or generated:
    ``count`` : int >= 0, required.
    ``radius`` : a number (m), or a table ``{ distribution = "uniform" |
    "bidisperse" | "volume", min = m, max = m, large_fraction = 0.01 }``
    (:func:`grainsim.packing.random_radii`), required.
    ``region`` : ``{ lo = [..], hi = [..] }`` (m), inside the box.  Default:
    the box.
    ``arrangement`` : ``"lattice"`` (a jittered simple cubic lattice of
    spacing ``2 r_max (1 + gap)``, filled x first, then y, then z from the
    bottom of the region; no two spheres touch), ``"random"`` (centres
    uniform in the region, spheres may overlap) or ``"dense"`` (a dense random
    packing of the whole region, :func:`grainsim.packing.dense_packing` with
    every face of the region a wall: each sphere wholly inside the region, no
    two overlapping by more than 0.005 of the smaller radius; the region's
    solid fraction, the spheres' volume over its volume, is what is reached,
    so size the region for it: up to about 0.6 for equal spheres, more for
    wide distributions; a region too small for its spheres is an error).
    Default ``"lattice"``.
    ``gap`` : lattice gap, > 0 (``"lattice"`` only).  Default 0.1.
    ``seed`` : int.  Default 0.
    ``velocity`` : 3 numbers (m/s), initial velocity of every particle.
    Default ``[0, 0, 0]``.
    ``type`` : int >= 0, the type of every generated particle.  Default 0.
``[materials.NAME]`` (at least one)
    ``density`` (kg/m^3), ``youngs_modulus`` (Pa), ``poisson_ratio``,
    ``restitution``, ``friction`` required; ``normal_stiffness``,
    ``tangential_stiffness`` (N/m) for the linear and hooke models,
    ``normal_damping``, ``tangential_damping`` (1/s) for the hooke model,
    ``rolling_friction`` (default 0) (:class:`grainsim.Material`).
``[physics]``
    ``model`` : ``"hertz"``, ``"linear"`` or ``"hooke"``.  Default ``"hertz"``.
    ``rolling_model`` : ``"epsd2"``, ``"cdt"`` or ``"none"`` (acts where a
    material has ``rolling_friction > 0``).  Default ``"epsd2"``.
    ``gravity`` : 3 numbers (m/s^2).  Default ``[0, 0, -9.81]``.
    ``types`` : list of material names; particle type ``k`` is made of
    ``types[k]``.  Default: the only material (required with several).
    ``wall_material`` : a material name.  Default: each particle meets walls
    of its own material.
    ``max_overlap`` : fraction of the radius, in (0, 1).  Default 0.25.
    ``frozen_types`` : list of type indices whose particles are frozen (in
    contacts, never moving; :class:`grainsim.Simulation` ``frozen``): the initial
    particles of those types; an insertion may not insert a frozen type.  Default ``[]``.
``[grid]``
    ``kind`` : contact grid, one of :data:`grainsim.contact.GRIDS` that the
    engine accepts (``"center"``, ``"overlap"``, ...).  Default ``"center"``.
    ``cell_size`` : m, or ``"auto"`` (the grid's default).  Default ``"auto"``.
    ``skin`` : Verlet skin (m) >= 0, or ``"auto"`` (0.4 r_max).  Default ``"auto"``.
    ``reorder_every`` : int >= 0.  Default 20.
``[run]`` (required)
    ``steps`` : int >= 0, or ``time`` : simulated seconds > 0 (one of the two).
    ``dt`` : s, or ``"auto"`` (:func:`grainsim.physics.default_time_step`).
    Default ``"auto"``.
    ``threads`` : Numba threads, 0 for all.  Default 0.
``[output]``
    ``directory`` : where outputs go, relative to the current folder; not
    empty (``"."`` is the current folder).  Default ``"<scene file stem>-out"``.
    A folder holding a previous run's outputs is refused unless ``grainsim
    run --overwrite`` (:mod:`grainsim.io.output_folder`).
    ``[output.vtk]`` : ``every`` (steps) or ``interval`` (s); ``contacts``
    (bool, also write the contact network; default false).  No VTK output
    without this table.
    ``[output.log]`` : ``every`` or ``interval``.  Default: 100 rows per run.
    ``[output.checkpoint]`` : ``every`` or ``interval``.  Default: none (the
    command line's ``--checkpoint-every`` also sets it).

``[[insertions]]`` (any number; :class:`grainsim.Insertion`)
    ``region = { lo = [..], hi = [..] }`` (m) and ``radius`` (a number, or
    ``{ distribution, min, max }``) required; ``rate`` (particles/s) or
    ``mass_rate`` (kg/s), one of them; ``count``, ``mass`` (kg), ``stop`` (s),
    ``name`` optional; ``velocity`` (default ``[0, 0, 0]``), ``velocity_spread``
    (0), ``type`` (0, an index into ``physics.types``), ``start`` (0 s),
    ``every`` (100 steps), ``seed`` (0), ``attempts`` (50).
``[[outlets]]`` (any number; :class:`grainsim.Outlet`)
    ``region = { lo = [..], hi = [..] }`` (m), required; ``name`` optional.
``[[meshes]]`` (any number; :class:`grainsim.Mesh`, triangle-mesh walls)
    ``file`` (an STL or any surface file meshio reads, relative to the scene
    file; ``scale`` multiplies its coordinates, e.g. 1e-3 for mm) or ``shape``
    (``"cylinder"``, ``"funnel"``, ``"plate_with_hole"``) with ``params`` (the
    keyword arguments of :func:`grainsim.mesh.cylinder`, ...), one of the two;
    ``name`` (default ``mesh<k>``), ``material`` (a ``[materials]`` name;
    default the walls'), ``move = [vx, vy, vz]`` (m/s), ``rotate = { point,
    axis, angular_velocity }`` (rad/s, right-hand rule), ``merge_tolerance`` (m).

Any unknown key, wrong type, missing required value or impossible geometry is
a :class:`~grainsim.io.errors.SceneError` naming the file, line and key.

This module is the home of :class:`Scene` and of reading scenes
(:func:`read_scene`, :func:`parse_scene`, :func:`load_scene`); the work is
split by concept: :mod:`~grainsim.io.scene_schema` checks the tables against
the schema above and fills in the defaults, :mod:`~grainsim.io.scene_particles`
generates or reads the particles, :mod:`~grainsim.io.toml_writer` writes a
config back as TOML (:meth:`Scene.to_toml`).
"""

from __future__ import annotations

import copy
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

from ..physics import Material
from ..simulation import Simulation
from .errors import SceneError, not_utf8
from .particles_file import ParticleData
from .scene_particles import generate_particles, initial_particles
from .scene_schema import (
    DEFAULT_GAP,
    DEFAULT_LOG_ROWS,
    SceneContext,
    insertion_from_spec,
    key_lines,
    mesh_from_spec,
    outlet_from_spec,
    validate_config,
)
from .toml_writer import dump_toml

__all__ = ["Scene", "SceneError", "load_scene", "parse_scene", "read_scene", "scene_from_config",
           # at home in the modules this one is made of, importable from here too
           "DEFAULT_GAP", "DEFAULT_LOG_ROWS", "dump_toml", "generate_particles", "key_lines"]


# ---- the scene -------------------------------------------------------------------------
@dataclass
class Scene:
    """A validated scene: its configuration (defaults filled in) and its particles.

    Attributes
    ----------
    config : dict
        The scene as nested tables, every default explicit (``"auto"`` where
        the engine chooses); :meth:`to_toml` writes it back.
    particles : ParticleData
        The initial particles, in input order (stable ids).
    path : Path or None
        The scene file, if read from one.
    """

    config: dict
    particles: ParticleData
    path: Path | None = None

    # ---- the simulation ------------------------------------------------------------
    def simulation_options(self) -> dict[str, Any]:
        """Keyword arguments of :class:`grainsim.Simulation` for this scene."""
        c = self.config
        materials = {name: Material(**values) for name, values in c["materials"].items()}
        physics, grid = c["physics"], c["grid"]
        types = self.particles.types
        options: dict[str, Any] = {
            "box": (np.array(c["box"]["lo"]), np.array(c["box"]["hi"])),
            "walls": tuple(c["box"]["walls"]),
            "periodic": tuple(c["box"].get("periodic", ())),
            "model": physics["model"],
            "rolling_model": physics["rolling_model"],
            "gravity": tuple(physics["gravity"]),
            "max_overlap": physics["max_overlap"],
            "grid": grid["kind"],
            "cell_size": None if grid["cell_size"] == "auto" else grid["cell_size"],
            "skin": None if grid["skin"] == "auto" else grid["skin"],
            "reorder_every": grid["reorder_every"],
            "dt": None if c["run"]["dt"] == "auto" else c["run"]["dt"],
        }
        if types is None:
            types = np.zeros(len(self.particles), np.int64)
        if physics["frozen_types"]:
            options["frozen"] = np.isin(types, physics["frozen_types"])
        if len(physics["types"]) == 1:
            options["material"] = materials[physics["types"][0]]
        else:
            options["material"] = [materials[name] for name in physics["types"]]
            options["types"] = types
        if "wall_material" in physics:
            options["wall_material"] = materials[physics["wall_material"]]
        options["outlets"] = [outlet_from_spec(o) for o in c.get("outlets", [])]
        options["insertions"] = [insertion_from_spec(i) for i in c.get("insertions", [])]
        options["meshes"] = [mesh_from_spec(m, c["materials"]) for m in c.get("meshes", [])]
        return options

    def build_simulation(self) -> Simulation:
        """A fresh :class:`grainsim.Simulation` at step 0 of this scene.

        Raises
        ------
        SceneError
            When the engine rejects the scene (e.g. initial overlaps beyond
            ``physics.max_overlap``), before any step runs.
        """
        p = self.particles
        try:
            return Simulation.from_arrays(p.positions, p.radii, velocities=p.velocities,
                                          angular_velocities=p.angular_velocities,
                                          **self.simulation_options())
        except ValueError as error:
            raise SceneError(f"the engine rejects this scene: {error}", path=self.path) from None

    # ---- run length and output intervals ---------------------------------------------
    def total_steps(self, dt: float) -> int:
        """Steps to run: ``run.steps``, or ``run.time / dt`` rounded to the nearest step."""
        run = self.config["run"]
        return run["steps"] if "steps" in run else max(1, int(round(run["time"] / dt)))

    def every(self, stream: str, dt: float) -> int:
        """Steps between two writes of ``stream`` (``"vtk"``, ``"log"``, ``"checkpoint"``).

        0 means never.  ``interval`` (s) is rounded to the nearest step (at least 1).
        """
        spec = self.config["output"].get(stream)
        if spec is None:
            if stream == "log":
                return max(1, -(-self.total_steps(dt) // DEFAULT_LOG_ROWS))
            return 0
        if "every" in spec:
            return int(spec["every"])
        return max(1, int(round(spec["interval"] / dt)))

    @property
    def output_directory(self) -> Path:
        """``output.directory``, relative to the current folder."""
        return Path(self.config["output"]["directory"])

    # ---- writing back ----------------------------------------------------------------
    def to_toml(self) -> str:
        """The scene as TOML text, every default explicit; :func:`parse_scene` reads it back."""
        return dump_toml(self.config)


def _validated_scene(raw: dict, ctx: SceneContext) -> Scene:
    config = validate_config(ctx, raw)
    return Scene(config, initial_particles(ctx, config), ctx.path)


def parse_scene(text: str, path: str | Path | None = None) -> Scene:
    """Validate a scene given as TOML text.

    Parameters
    ----------
    text : str
        TOML.
    path : str or Path, optional
        Where the text came from: named in errors; particle files are relative
        to its folder (default: the current folder).

    Raises
    ------
    SceneError
    """
    path = Path(path) if path is not None else None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        match = re.search(r"line (\d+)", str(error))
        raise SceneError(f"not valid TOML: {error}", path=path,
                         line=int(match.group(1)) if match else None) from None
    return _validated_scene(raw, SceneContext(path, key_lines(text)))


def scene_from_config(config: dict, particles: ParticleData, path: str | Path | None = None
                      ) -> Scene:
    """A scene from an already validated config and its particles (checkpoints)."""
    return Scene(copy.deepcopy(config), particles, Path(path) if path is not None else None)


def read_scene(path: str | Path) -> Scene:
    """Read and validate a scene file.

    Parameters
    ----------
    path : str or Path
        A TOML scene file (schema: :mod:`grainsim.io.scene`).

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        Naming the file, line and key of the first problem.
    """
    path = Path(path)
    if path.is_dir():
        raise SceneError("is a folder, not a scene file", path=path)
    if not path.is_file():
        raise SceneError("scene file not found", path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise SceneError(not_utf8(path, error), path=path) from None
    return parse_scene(text, path)


def load_scene(path: str | Path) -> Simulation:
    """The :class:`grainsim.Simulation` a scene file describes, at step 0.

    The same simulation ``grainsim run`` runs; advance it with
    ``sim.run(steps)``.  For the run length and outputs of the file, use
    :func:`read_scene` and :func:`grainsim.io.run_scene`.

    Examples
    --------
    >>> sim = grainsim.load_scene("examples/settle.toml")   # doctest: +SKIP
    >>> sim.run(100)                                         # doctest: +SKIP
    """
    return read_scene(path).build_simulation()
