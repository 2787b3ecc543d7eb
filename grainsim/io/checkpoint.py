"""Checkpoints: everything needed to continue a run bit for bit, in one ``.npz`` file.

A checkpoint holds

- the scene configuration (TOML text, defaults explicit) and the initial
  particles (so the same :class:`~grainsim.Simulation` is rebuilt without the
  original particle file);
- the engine state in its internal order: positions, velocities, angular
  velocities, forces and torques of the last step, active flags, the
  particle-wall tangential springs, the internal permutation (stable ids) and
  the per-particle constants in that order;
- the pair list with its tangential springs and the Verlet-skin reference
  positions (the pending rebuild state: the next rebuild happens exactly when
  it would have);
- the step counter, time step, skin, rebuild / reorder / left counters and
  phase timers;
- the runner's own state (outputs written so far, the log text).

The file is written to a temporary name, flushed to disk and renamed over the
previous checkpoint, so a crash at any moment leaves the last complete one.

PRIVATE STATE (``Simulation`` has no public save/restore yet; these are the
attributes read by :func:`simulation_state` and written by
:func:`restore_simulation_state`, all set in ``Simulation.__init__`` /
``_setup`` / ``_step``):

- ``_ids``: stable id of each internal row (internal order = locality order);
- ``_radii``, ``_mass``, ``_inv_mass``, ``_inv_inertia``, ``_types``: per-particle
  constants in internal order;
- ``_x``, ``_v``, ``_w``: state; ``_f``, ``_t``: forces and torques of the last
  step (the next step's first half kick uses them);
- ``_active``; ``_wall_history`` (N, W, 3): a property over the sparse wall
  springs ``_wall_buf`` (N, W, 3) and ``_wall_flag`` (N,) (flag False: all
  zero); reading gives the dense array, assigning sets both;
- ``_pairs`` (:class:`grainsim.physics.history.PairList`: ``first``, ``second``,
  ``key_second``, ``start``, ``neighbor_start``, ``neighbor_entry``,
  ``history``, ``reference``);
- ``_history_buffers``, ``_history_current``: the double buffer the committed
  history lives in;
- ``_ready``: set so the first ``run`` does not rebuild the pair list.

Public attributes restored: ``dt``, ``skin``, ``time``, ``step_count``,
``rebuilds``, ``reorders``, ``left``, ``timings``.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

from ..physics.history import PairList
from ..simulation import Simulation
from .errors import SceneError
from .particles_file import ParticleData
from .scene import Scene, scene_from_config

__all__ = ["Checkpoint", "save_checkpoint", "load_checkpoint", "simulation_state",
           "restore_simulation_state", "CHECKPOINT_FORMAT", "STATE_ATTRIBUTES"]

#: Version of the file layout.  2: the pair list's ``start`` is indexed by internal
#: particle index (format 1 indexed it by stable id; such files are refused).
CHECKPOINT_FORMAT = 2

#: Internal-order per-particle arrays saved and restored as they are.
_PARTICLE_ARRAYS = ("_ids", "_radii", "_mass", "_inv_mass", "_inv_inertia", "_types", "_x",
                    "_v", "_w", "_f", "_t", "_active", "_wall_history")
#: Fields of the pair list.
_PAIR_FIELDS = ("first", "second", "key_second", "start", "neighbor_start", "neighbor_entry",
                "history", "reference")
#: Public counters.
_COUNTERS = ("time", "step_count", "rebuilds", "reorders", "left", "dt", "skin")
#: Scratch and bookkeeping attributes this module sets on restore.
_SCRATCH = ("_pairs", "_history_buffers", "_history_current", "_wall_buf", "_wall_flag",
            "_ready", "timings")
#: Every Simulation attribute a checkpoint accounts for: saved, restored, or rebuilt
#: identically from the configuration (a test checks none is missing).
STATE_ATTRIBUTES = frozenset(_PARTICLE_ARRAYS + _COUNTERS + _SCRATCH)
#: Attributes rebuilt from the scene configuration by ``Simulation.__init__``.
CONFIG_ATTRIBUTES = frozenset((
    "model", "grid", "cell_size", "gravity", "max_overlap", "reorder_every", "materials",
    "wall_material", "tables", "_props", "_model_code", "_wall_axis", "_wall_upper", "_open",
    "box", "n", "_spare", "_wall_force", "_wall_torque", "_wall_ratio", "_callbacks",
    "threads"))


def simulation_state(sim: Simulation) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The engine state of ``sim`` as arrays and JSON-ready counters (copies)."""
    sim.contacts()  # public; makes sure the pair list of the current state exists
    arrays = {f"state{name}": np.array(getattr(sim, name)) for name in _PARTICLE_ARRAYS}
    pairs = sim._pairs  # PRIVATE: PairList
    arrays.update({f"pairs_{name}": np.array(getattr(pairs, name)) for name in _PAIR_FIELDS})
    counters = {name: getattr(sim, name) for name in _COUNTERS}
    counters = {k: (float(v) if isinstance(v, float) else int(v)) for k, v in counters.items()}
    counters["timings"] = {k: float(v) for k, v in sim.timings.items()}
    return arrays, counters


def restore_simulation_state(sim: Simulation, arrays: dict[str, np.ndarray],
                             counters: dict[str, Any]) -> None:
    """Put a saved engine state into a freshly built ``sim`` of the same scene."""
    for name in _PARTICLE_ARRAYS:
        saved = arrays[f"state{name}"]
        current = getattr(sim, name)
        if saved.shape != current.shape or saved.dtype != current.dtype:
            raise SceneError(f"checkpoint array {name} has shape {saved.shape} {saved.dtype}, "
                             f"the scene needs {current.shape} {current.dtype}")
        setattr(sim, name, np.ascontiguousarray(saved))  # PRIVATE
    pair_list = PairList(*(np.ascontiguousarray(arrays[f"pairs_{name}"])
                           for name in _PAIR_FIELDS))
    sim._pairs = pair_list  # PRIVATE
    # The committed history lives in one of two buffers (PRIVATE double buffer).
    sim._history_buffers = [pair_list.history, np.empty((0, 3))]
    sim._history_current = 0
    sim._ready = True  # PRIVATE: the pair list and forces of this state exist
    for name in ("time", "dt", "skin"):
        setattr(sim, name, float(counters[name]))
    for name in ("step_count", "rebuilds", "reorders", "left"):
        setattr(sim, name, int(counters[name]))
    sim.timings.update({k: float(v) for k, v in counters["timings"].items()})


@dataclass
class Checkpoint:
    """A loaded checkpoint.

    Attributes
    ----------
    scene : Scene
        The scene (particles: the initial ones, embedded).
    simulation : Simulation
        Rebuilt and put in the saved state, ready to ``run``.
    runner : dict
        The runner's state (outputs written, log text, ...).
    path : Path
    """

    scene: Scene
    simulation: Simulation
    runner: dict[str, Any]
    path: Path


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def save_checkpoint(path: str | Path, scene: Scene, sim: Simulation,
                    runner: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint of ``sim`` (running ``scene``) atomically.

    Parameters
    ----------
    path : str or Path
        Destination ``.npz``; replaced only once the new file is complete.
    scene : Scene
        The scene ``sim`` was built from (its initial particles are embedded).
    sim : Simulation
    runner : dict, optional
        JSON-serialisable runner state, returned by :func:`load_checkpoint`.

    Returns
    -------
    Path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays, counters = simulation_state(sim)
    p = scene.particles
    initial = {"initial_positions": p.positions, "initial_radii": p.radii}
    for name, value in (("velocities", p.velocities),
                        ("angular_velocities", p.angular_velocities), ("types", p.types)):
        if value is not None:
            initial[f"initial_{name}"] = value
    meta = {"format": CHECKPOINT_FORMAT, "scene_toml": scene.to_toml(),
            "scene_path": str(scene.path) if scene.path is not None else None,
            "counters": counters, "runner": runner or {}}
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        np.savez(handle, meta=np.array(json.dumps(meta)), **arrays, **initial)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    _fsync_directory(path.parent)
    return path


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint: the scene, the simulation in its saved state, the runner state.

    Raises
    ------
    SceneError
        When the file is missing, not a grainsim checkpoint, or of another format.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError("checkpoint not found", path=path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            data = {name: archive[name] for name in archive.files}
    except Exception as error:  # a truncated or foreign file: numpy raises several types
        raise SceneError(f"not a readable checkpoint: {error}", path=path) from None
    if "meta" not in data:
        raise SceneError("not a grainsim checkpoint (no 'meta' entry)", path=path)
    meta = json.loads(str(data["meta"]))
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise SceneError(f"checkpoint format {meta.get('format')!r}, this grainsim reads "
                         f"{CHECKPOINT_FORMAT}", path=path)
    particles = ParticleData(
        positions=data["initial_positions"], radii=data["initial_radii"],
        velocities=data.get("initial_velocities"),
        angular_velocities=data.get("initial_angular_velocities"),
        types=data.get("initial_types"))
    config = _config_from_toml(meta["scene_toml"], path)
    scene = scene_from_config(config, particles, meta.get("scene_path"))
    sim = scene.build_simulation()
    restore_simulation_state(sim, data, meta["counters"])
    return Checkpoint(scene, sim, meta.get("runner", {}), path)


def _config_from_toml(text: str, path: Path) -> dict:
    """The config of a checkpoint's scene text (validated when first read)."""
    config = tomllib.loads(text)
    if "particles" not in config or "file" not in config["particles"] and \
            "count" not in config["particles"]:
        raise SceneError("checkpoint scene has no particles table", path=path)
    return config
