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
    Default: all six.
``[particles]`` (required), either read from a file:
    ``file`` : path of a ``.csv`` or ``.npz`` particle file, relative to the
    scene file (columns: :mod:`grainsim.io.particles_file`).
or generated:
    ``count`` : int >= 1, required.
    ``radius`` : a number (m), or a table ``{ distribution = "uniform" |
    "bidisperse" | "volume", min = m, max = m, large_fraction = 0.01 }``
    (:func:`grainsim.packing.random_radii`), required.
    ``region`` : ``{ lo = [..], hi = [..] }`` (m), inside the box.  Default:
    the box.
    ``arrangement`` : ``"lattice"`` (a jittered simple cubic lattice of
    spacing ``2 r_max (1 + gap)``, filled x first, then y, then z from the
    bottom of the region; no two spheres touch) or ``"random"`` (centres
    uniform in the region, spheres may overlap).  Default ``"lattice"``.
    ``gap`` : lattice gap, > 0.  Default 0.1.
    ``seed`` : int.  Default 0.
    ``velocity`` : 3 numbers (m/s), initial velocity of every particle.
    Default ``[0, 0, 0]``.
    ``type`` : int >= 0, the type of every generated particle.  Default 0.
``[materials.NAME]`` (at least one)
    ``density`` (kg/m^3), ``youngs_modulus`` (Pa), ``poisson_ratio``,
    ``restitution``, ``friction`` required; ``normal_stiffness``,
    ``tangential_stiffness`` (N/m) for the linear model
    (:class:`grainsim.Material`).
``[physics]``
    ``model`` : ``"hertz"`` or ``"linear"``.  Default ``"hertz"``.
    ``gravity`` : 3 numbers (m/s^2).  Default ``[0, 0, -9.81]``.
    ``types`` : list of material names; particle type ``k`` is made of
    ``types[k]``.  Default: the only material (required with several).
    ``wall_material`` : a material name.  Default: each particle meets walls
    of its own material.
    ``max_overlap`` : fraction of the radius, in (0, 1).  Default 0.25.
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
    ``directory`` : where outputs go, relative to the current folder.
    Default ``"<scene file stem>-out"``.
    ``[output.vtk]`` : ``every`` (steps) or ``interval`` (s); ``contacts``
    (bool, also write the contact network; default false).  No VTK output
    without this table.
    ``[output.log]`` : ``every`` or ``interval``.  Default: 100 rows per run.
    ``[output.checkpoint]`` : ``every`` or ``interval``.  Default: none (the
    command line's ``--checkpoint-every`` also sets it).

Any unknown key, wrong type, missing required value or impossible geometry is
a :class:`~grainsim.io.errors.SceneError` naming the file, line and key.
"""

from __future__ import annotations

import copy
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

from ..contact import GRIDS
from ..packing import DISTRIBUTIONS, random_radii
from ..physics import FACES, MODELS, Material
from ..scenes import lattice_shape, lattice_spacing, separated_lattice
from ..simulation import Simulation
from .errors import SceneError
from .particles_file import ParticleData, load_particles

__all__ = ["Scene", "read_scene", "parse_scene", "load_scene", "SceneError"]

_TABLES = ("box", "particles", "materials", "physics", "grid", "run", "output")
_MATERIAL_KEYS = ("density", "youngs_modulus", "poisson_ratio", "restitution", "friction",
                  "normal_stiffness", "tangential_stiffness")
_MATERIAL_REQUIRED = _MATERIAL_KEYS[:5]
_GENERATE_KEYS = ("count", "radius", "region", "arrangement", "gap", "seed", "velocity", "type")
_ARRANGEMENTS = ("lattice", "random")
_OUTPUT_STREAMS = ("vtk", "log", "checkpoint")
#: Rows of the CSV log over a run when ``[output.log]`` is not given.
DEFAULT_LOG_ROWS = 100
DEFAULT_GAP = 0.1


# ---- where keys are: dotted key -> line ------------------------------------------------
_HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-\"'. ]+?)\s*=")
_INLINE_KEY = re.compile(r"([A-Za-z0-9_\-]+)\s*=")


def _clean_key(raw: str) -> str:
    return ".".join(part.strip().strip("\"'") for part in raw.split("."))


def key_lines(text: str) -> dict[str, int]:
    """Line (1-based) of each table header and key of a TOML text, by dotted key.

    A light scan, enough for error messages: keys of an inline table map to
    the line of the table's key.
    """
    lines: dict[str, int] = {}
    prefix = ""
    for number, line in enumerate(text.splitlines(), start=1):
        header = _HEADER.match(line)
        if header:
            prefix = _clean_key(header.group(1))
            lines.setdefault(prefix, number)
            continue
        key = _KEY.match(line)
        if key:
            dotted = _clean_key(key.group(1))
            full = f"{prefix}.{dotted}" if prefix else dotted
            lines.setdefault(full, number)
            rest = line[key.end():]
            if rest.lstrip().startswith("{"):
                for sub in _INLINE_KEY.finditer(rest):
                    lines.setdefault(f"{full}.{sub.group(1)}", number)
    return lines


@dataclass
class _Context:
    """Where a scene came from, to name file and line in errors."""

    path: Path | None
    lines: dict[str, int] = field(default_factory=dict)

    def error(self, key: str | None, message: str) -> SceneError:
        line = None
        if key:
            parts = re.sub(r"\[\d+\]", "", key).split(".")
            while parts and line is None:
                line = self.lines.get(".".join(parts))
                parts.pop()
        return SceneError(message, path=self.path, line=line, key=key)


# ---- value checks ----------------------------------------------------------------------
def _type_name(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(value), type(value).__name__)


def _number(ctx: _Context, key: str, value: Any, *, positive: bool = False,
            nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ctx.error(key, f"expected a number, got {_type_name(value)} ({value!r})")
    value = float(value)
    if not math.isfinite(value):
        raise ctx.error(key, f"must be finite, got {value!r}")
    if positive and value <= 0:
        raise ctx.error(key, f"must be positive, got {value!r}")
    if nonnegative and value < 0:
        raise ctx.error(key, f"must be >= 0, got {value!r}")
    return value


def _integer(ctx: _Context, key: str, value: Any, *, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ctx.error(key, f"expected an integer, got {_type_name(value)} ({value!r})")
    if minimum is not None and value < minimum:
        raise ctx.error(key, f"must be >= {minimum}, got {value!r}")
    return int(value)


def _string(ctx: _Context, key: str, value: Any, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(value, str):
        raise ctx.error(key, f"expected a string, got {_type_name(value)} ({value!r})")
    if choices is not None and value not in choices:
        raise ctx.error(key, f"unknown value {value!r}; choose one of {list(choices)}")
    return value


def _vector(ctx: _Context, key: str, value: Any) -> list[float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ctx.error(key, f"expected a list of 3 numbers, got {value!r}")
    return [_number(ctx, f"{key}[{k}]", v) for k, v in enumerate(value)]


def _table(ctx: _Context, key: str, value: Any, allowed: tuple[str, ...],
           required: tuple[str, ...] = ()) -> dict:
    if not isinstance(value, dict):
        raise ctx.error(key, f"expected a table, got {_type_name(value)} ({value!r})")
    for name in value:
        if name not in allowed:
            raise ctx.error(f"{key}.{name}" if key else name,
                            f"unknown key {name!r}; allowed here: {list(allowed)}")
    for name in required:
        if name not in value:
            raise ctx.error(key, f"missing required key {(key + '.') if key else ''}{name}")
    return value


def _auto_or_number(ctx: _Context, key: str, value: Any, **checks: bool) -> float | str:
    if value == "auto":
        return "auto"
    if isinstance(value, str):
        raise ctx.error(key, f"expected a number or \"auto\", got {value!r}")
    return _number(ctx, key, value, **checks)


# ---- sections --------------------------------------------------------------------------
def _box(ctx: _Context, raw: Any) -> dict:
    box = _table(ctx, "box", raw, ("lo", "hi", "walls"), ("lo", "hi"))
    lo = _vector(ctx, "box.lo", box["lo"])
    hi = _vector(ctx, "box.hi", box["hi"])
    for axis in range(3):
        if not lo[axis] < hi[axis]:
            raise ctx.error("box.hi", f"box needs lo < hi on every axis; axis {'xyz'[axis]}: "
                                      f"lo={lo[axis]!r}, hi={hi[axis]!r}")
    walls = box.get("walls", list(FACES))
    if not isinstance(walls, list):
        raise ctx.error("box.walls", f"expected a list of face names, got {walls!r}")
    for k, wall in enumerate(walls):
        _string(ctx, f"box.walls[{k}]", wall, FACES)
    if len(set(walls)) != len(walls):
        raise ctx.error("box.walls", f"a face is named twice: {walls}")
    return {"lo": lo, "hi": hi, "walls": [f for f in FACES if f in walls]}


def _radius(ctx: _Context, raw: Any) -> dict:
    key = "particles.radius"
    if not isinstance(raw, dict):
        value = _number(ctx, key, raw, positive=True)
        return {"distribution": "uniform", "min": value, "max": value}
    spec = _table(ctx, key, raw, ("distribution", "min", "max", "large_fraction"),
                  ("min", "max"))
    out = {"distribution": _string(ctx, f"{key}.distribution",
                                   spec.get("distribution", "uniform"), DISTRIBUTIONS),
           "min": _number(ctx, f"{key}.min", spec["min"], positive=True),
           "max": _number(ctx, f"{key}.max", spec["max"], positive=True)}
    if out["min"] > out["max"]:
        raise ctx.error(f"{key}.min", f"min={out['min']!r} exceeds max={out['max']!r}")
    if "large_fraction" in spec:
        fraction = _number(ctx, f"{key}.large_fraction", spec["large_fraction"])
        if not 0.0 <= fraction <= 1.0:
            raise ctx.error(f"{key}.large_fraction", f"must lie in [0, 1], got {fraction!r}")
        out["large_fraction"] = fraction
    return out


def _particles(ctx: _Context, raw: Any, box: dict) -> dict:
    spec = _table(ctx, "particles", raw, ("file",) + _GENERATE_KEYS)
    if "file" in spec:
        extra = [k for k in spec if k != "file"]
        if extra:
            raise ctx.error(f"particles.{extra[0]}", "particles come from a file or are "
                            "generated, not both: remove 'file' or the generation keys")
        name = _string(ctx, "particles.file", spec["file"])
        base = ctx.path.parent if ctx.path is not None else Path.cwd()
        return {"file": str((base / name).resolve())}
    if "count" not in spec:
        raise ctx.error("particles", "missing required key: give particles.file, or "
                                     "particles.count and particles.radius to generate them")
    if "radius" not in spec:
        raise ctx.error("particles", "missing required key particles.radius")
    out: dict[str, Any] = {"count": _integer(ctx, "particles.count", spec["count"], minimum=1),
                           "radius": _radius(ctx, spec["radius"])}
    region = spec.get("region", {"lo": box["lo"], "hi": box["hi"]})
    region = _table(ctx, "particles.region", region, ("lo", "hi"), ("lo", "hi"))
    lo = _vector(ctx, "particles.region.lo", region["lo"])
    hi = _vector(ctx, "particles.region.hi", region["hi"])
    for axis in range(3):
        if not lo[axis] < hi[axis]:
            raise ctx.error("particles.region", f"region needs lo < hi; axis {'xyz'[axis]}: "
                                                f"lo={lo[axis]!r}, hi={hi[axis]!r}")
        if lo[axis] < box["lo"][axis] or hi[axis] > box["hi"][axis]:
            raise ctx.error("particles.region", f"region lo={lo} hi={hi} is not inside the box "
                                                f"lo={box['lo']} hi={box['hi']}")
    out["region"] = {"lo": lo, "hi": hi}
    out["arrangement"] = _string(ctx, "particles.arrangement",
                                 spec.get("arrangement", "lattice"), _ARRANGEMENTS)
    out["gap"] = _number(ctx, "particles.gap", spec.get("gap", DEFAULT_GAP), positive=True)
    out["seed"] = _integer(ctx, "particles.seed", spec.get("seed", 0), minimum=0)
    out["velocity"] = _vector(ctx, "particles.velocity", spec.get("velocity", [0.0, 0.0, 0.0]))
    out["type"] = _integer(ctx, "particles.type", spec.get("type", 0), minimum=0)
    # Geometry: does the requested count fit?
    r_max = out["radius"]["max"]
    extent = np.subtract(hi, lo)
    if out["arrangement"] == "lattice":
        spacing = lattice_spacing(r_max, out["gap"])
        sites = np.array(lattice_shape(extent, r_max, out["gap"]))
        if sites.min() < 1 or int(np.prod(sites)) < out["count"]:
            raise ctx.error("particles.count",
                            f"{out['count']} particles do not fit the region: a lattice of "
                            f"spacing {spacing:g} m has {sites[0]} x {sites[1]} x {sites[2]} = "
                            f"{int(np.prod(np.maximum(sites, 0)))} sites; enlarge the region or "
                            f"reduce count, radius or gap")
    elif extent.min() <= 2.0 * r_max:
        raise ctx.error("particles.region", f"region extent {extent.tolist()} is not larger "
                                            f"than a particle diameter {2 * r_max:g}")
    return out


def _materials(ctx: _Context, raw: Any) -> dict:
    if not isinstance(raw, dict) or not raw:
        raise ctx.error("materials", "expected at least one [materials.NAME] table")
    out = {}
    for name, spec in raw.items():
        key = f"materials.{name}"
        spec = _table(ctx, key, spec, _MATERIAL_KEYS, _MATERIAL_REQUIRED)
        values = {k: _number(ctx, f"{key}.{k}", spec[k]) for k in _MATERIAL_KEYS if k in spec}
        try:
            Material(**values)
        except ValueError as error:
            bad = next((k for k in values if str(error).startswith(k)), None)
            raise ctx.error(f"{key}.{bad}" if bad else key, str(error)) from None
        out[name] = values
    return out


def _physics(ctx: _Context, raw: Any, materials: dict) -> dict:
    spec = _table(ctx, "physics", raw, ("model", "gravity", "types", "wall_material",
                                        "max_overlap"))
    out: dict[str, Any] = {
        "model": _string(ctx, "physics.model", spec.get("model", "hertz"), tuple(MODELS)),
        "gravity": _vector(ctx, "physics.gravity", spec.get("gravity", [0.0, 0.0, -9.81])),
    }
    names = tuple(materials)
    if "types" in spec:
        types = spec["types"]
        if not isinstance(types, list) or not types:
            raise ctx.error("physics.types", f"expected a non-empty list of material names, "
                                             f"got {types!r}")
        out["types"] = [_string(ctx, f"physics.types[{k}]", t, names)
                        for k, t in enumerate(types)]
    elif len(names) == 1:
        out["types"] = [names[0]]
    else:
        raise ctx.error("physics.types", f"several materials {list(names)}: physics.types must "
                                         f"say which material each particle type is")
    if "wall_material" in spec:
        out["wall_material"] = _string(ctx, "physics.wall_material", spec["wall_material"],
                                       names)
    max_overlap = _number(ctx, "physics.max_overlap", spec.get("max_overlap", 0.25))
    if not 0.0 < max_overlap < 1.0:
        raise ctx.error("physics.max_overlap", f"must lie in (0, 1), got {max_overlap!r}")
    out["max_overlap"] = max_overlap
    if out["model"] == "linear":
        used = set(out["types"]) | ({out["wall_material"]} if "wall_material" in out else set())
        for name in sorted(used):
            for k in ("normal_stiffness", "tangential_stiffness"):
                if k not in materials[name]:
                    raise ctx.error(f"materials.{name}",
                                    f"physics.model = \"linear\" needs materials.{name}.{k}")
    return out


def _grid(ctx: _Context, raw: Any) -> dict:
    spec = _table(ctx, "grid", raw, ("kind", "cell_size", "skin", "reorder_every"))
    return {"kind": _string(ctx, "grid.kind", spec.get("kind", "center"), tuple(GRIDS)),
            "cell_size": _auto_or_number(ctx, "grid.cell_size", spec.get("cell_size", "auto"),
                                         positive=True),
            "skin": _auto_or_number(ctx, "grid.skin", spec.get("skin", "auto"),
                                    nonnegative=True),
            "reorder_every": _integer(ctx, "grid.reorder_every", spec.get("reorder_every", 20),
                                      minimum=0)}


def _run(ctx: _Context, raw: Any) -> dict:
    spec = _table(ctx, "run", raw, ("steps", "time", "dt", "threads"))
    if ("steps" in spec) == ("time" in spec):
        raise ctx.error("run", "give exactly one of run.steps (number of steps) and run.time "
                               "(simulated seconds)")
    out: dict[str, Any] = {}
    if "steps" in spec:
        out["steps"] = _integer(ctx, "run.steps", spec["steps"], minimum=0)
    else:
        out["time"] = _number(ctx, "run.time", spec["time"], positive=True)
    out["dt"] = _auto_or_number(ctx, "run.dt", spec.get("dt", "auto"), positive=True)
    out["threads"] = _integer(ctx, "run.threads", spec.get("threads", 0), minimum=0)
    return out


def _interval(ctx: _Context, key: str, raw: Any, extra: tuple[str, ...] = ()) -> dict:
    spec = _table(ctx, key, raw, ("every", "interval") + extra)
    if ("every" in spec) == ("interval" in spec):
        raise ctx.error(key, f"give exactly one of {key}.every (steps) and {key}.interval "
                             f"(simulated seconds)")
    if "every" in spec:
        return {"every": _integer(ctx, f"{key}.every", spec["every"], minimum=1)}
    return {"interval": _number(ctx, f"{key}.interval", spec["interval"], positive=True)}


def _output(ctx: _Context, raw: Any) -> dict:
    spec = _table(ctx, "output", raw, ("directory",) + _OUTPUT_STREAMS)
    stem = ctx.path.stem if ctx.path is not None else "scene"
    out: dict[str, Any] = {"directory": _string(ctx, "output.directory",
                                                spec.get("directory", f"{stem}-out"))}
    if "vtk" in spec:
        vtk = _interval(ctx, "output.vtk", spec["vtk"], ("contacts",))
        contacts = spec["vtk"].get("contacts", False)
        if not isinstance(contacts, bool):
            raise ctx.error("output.vtk.contacts", f"expected a boolean, got {contacts!r}")
        vtk["contacts"] = contacts
        out["vtk"] = vtk
    if "log" in spec:
        out["log"] = _interval(ctx, "output.log", spec["log"])
    if "checkpoint" in spec:
        out["checkpoint"] = _interval(ctx, "output.checkpoint", spec["checkpoint"])
    return out


def _validate(ctx: _Context, raw: dict) -> dict:
    _table(ctx, "", raw, _TABLES, ("box", "particles", "materials", "run"))
    box = _box(ctx, raw["box"])
    materials = _materials(ctx, raw["materials"])
    config = {"box": box,
              "particles": _particles(ctx, raw["particles"], box),
              "materials": materials,
              "physics": _physics(ctx, raw.get("physics", {}), materials),
              "grid": _grid(ctx, raw.get("grid", {})),
              "run": _run(ctx, raw["run"]),
              "output": _output(ctx, raw.get("output", {}))}
    return config


# ---- particles -------------------------------------------------------------------------
def generate_particles(spec: dict) -> ParticleData:
    """Particles of a validated ``[particles]`` generation table.

    Radii come from :func:`grainsim.packing.random_radii` with ``seed``; lattice
    jitter (:func:`grainsim.scenes.separated_lattice`) and random centres from
    ``numpy.random.default_rng(seed + 1)``.
    """
    count, radius, seed = spec["count"], spec["radius"], spec["seed"]
    radii = random_radii(count, radius["min"], radius["max"], radius["distribution"],
                         radius.get("large_fraction", 0.01), seed=seed)
    r_max = radius["max"]
    lo, hi = np.array(spec["region"]["lo"]), np.array(spec["region"]["hi"])
    rng = np.random.default_rng(seed + 1)
    if spec["arrangement"] == "lattice":
        shape = lattice_shape(hi - lo, r_max, spec["gap"])
        positions = separated_lattice(lo, shape, r_max, spec["gap"], rng, count)
    else:
        positions = rng.uniform(lo + r_max, hi - r_max, size=(count, 3))
    velocities = np.tile(np.asarray(spec["velocity"], dtype=np.float64), (count, 1))
    return ParticleData(positions=positions, radii=radii, velocities=velocities,
                        angular_velocities=None, types=np.full(count, spec["type"], np.int64))


def _check_particles(ctx: _Context, particles: ParticleData, config: dict, source: Path | None
                     ) -> None:
    """Particles inside the box, types known: errors name the particle file and line."""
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
            "model": physics["model"],
            "gravity": tuple(physics["gravity"]),
            "max_overlap": physics["max_overlap"],
            "grid": grid["kind"],
            "cell_size": None if grid["cell_size"] == "auto" else grid["cell_size"],
            "skin": None if grid["skin"] == "auto" else grid["skin"],
            "reorder_every": grid["reorder_every"],
            "dt": None if c["run"]["dt"] == "auto" else c["run"]["dt"],
        }
        if len(physics["types"]) == 1:
            options["material"] = materials[physics["types"][0]]
        else:
            options["material"] = [materials[name] for name in physics["types"]]
            options["types"] = (np.zeros(len(self.particles), np.int64) if types is None
                                else types)
        if "wall_material" in physics:
            options["wall_material"] = materials[physics["wall_material"]]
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


def _validated_scene(raw: dict, ctx: _Context) -> Scene:
    config = _validate(ctx, raw)
    spec = config["particles"]
    if "file" in spec:
        source = Path(spec["file"])
        particles = load_particles(source)
    else:
        source = None
        particles = generate_particles(spec)
    _check_particles(ctx, particles, config, source)
    return Scene(config, particles, ctx.path)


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
    return _validated_scene(raw, _Context(path, key_lines(text)))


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
    if not path.is_file():
        raise SceneError("scene file not found", path=path)
    return parse_scene(path.read_text(encoding="utf-8"), path)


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


# ---- a small TOML writer for scene configs ---------------------------------------------
def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as a TOML value")


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_\-]+", key) else json.dumps(key)


def dump_toml(config: dict, prefix: str = "") -> str:
    """TOML text of nested dicts of numbers, strings, booleans and lists."""
    scalars = [(k, v) for k, v in config.items() if not isinstance(v, dict)]
    tables = [(k, v) for k, v in config.items() if isinstance(v, dict)]
    lines = []
    if prefix and (scalars or not tables):
        lines.append(f"[{prefix}]")
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars]
    text = "\n".join(lines) + ("\n" if lines else "")
    for key, table in tables:
        name = f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key)
        text += ("\n" if text else "") + dump_toml(table, name)
    return text
