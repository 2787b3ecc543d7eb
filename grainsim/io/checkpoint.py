"""Checkpoints: a simulation's state dict and configuration in one ``.npz`` file.

A checkpoint holds

- :meth:`grainsim.Simulation.state_dict` (arrays as ``state_<key>`` entries,
  scalars in the JSON ``meta`` entry): everything needed to continue the run
  bit for bit, pending pair-list rebuild included;
- :meth:`grainsim.Simulation.config` (materials as plain tables): what
  :meth:`~grainsim.Simulation.from_state_dict` needs to rebuild the simulation;
- when the simulation runs a scene: the scene text (TOML, defaults explicit)
  and its initial particles, so the scene is rebuilt without its particle file;
- optionally a runner's own state (outputs written so far, the log text).

This module uses only the simulation's public state API.  The file is written
to a temporary name, flushed to disk and renamed over the previous checkpoint
(:func:`grainsim.io.files.atomic_path`), so a crash at any moment leaves the
last complete one.

Examples
--------
>>> import tempfile, pathlib, grainsim
>>> sim = grainsim.Simulation.from_arrays(
...     [[0.01, 0.01, 0.002]], [1e-3], box=([0, 0, 0], [0.02, 0.02, 0.02]),
...     material=grainsim.Material(density=2500.0, youngs_modulus=1e7,
...                                poisson_ratio=0.3, restitution=0.5, friction=0.5))
>>> path = pathlib.Path(tempfile.mkdtemp()) / "run.npz"
>>> _ = grainsim.save_checkpoint(path, sim.run(10))
>>> again = grainsim.load_checkpoint(path)
>>> again.step_count, bool((again.run(5).positions == sim.run(5).positions).all())
(10, True)
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

from ..insertion import Insertion
from ..mesh import Mesh
from ..outlets import Outlet
from ..physics.materials import Material
from ..simulation import Simulation
from .errors import SceneError
from .files import atomic_path
from .particles_file import ParticleData
from .scene import Scene, scene_from_config

__all__ = ["Checkpoint", "CheckpointWriter", "save_checkpoint", "load_checkpoint",
           "read_checkpoint", "CHECKPOINT_FORMAT"]

#: Version of the file layout.  3: the simulation's public state dict and config
#: (format 2 held private engine arrays, format 1 a pair list keyed by stable id;
#: both are refused).
CHECKPOINT_FORMAT = 3


@dataclass
class Checkpoint:
    """A checkpoint read back (see :func:`read_checkpoint`).

    Attributes
    ----------
    simulation : Simulation
        In the saved state, ready to ``run``.
    scene : Scene or None
        The scene it ran (particles: the initial ones, embedded), if any.
    runner : dict
        The runner's state (outputs written, log text, ...); empty if none.
    path : Path
    """

    simulation: Simulation
    scene: Scene | None
    runner: dict[str, Any]
    path: Path


def _config_to_json(config: dict[str, Any]) -> dict[str, Any]:
    out = dict(config)
    out["material"] = [asdict(m) for m in config["material"]]
    out["wall_material"] = asdict(config["wall_material"]) if config["wall_material"] else None
    out["box"] = [list(config["box"][0]), list(config["box"][1])]
    out["walls"] = list(config["walls"])
    out["outlets"] = [o.config() for o in config["outlets"]]
    out["insertions"] = [i.config() for i in config["insertions"]]
    out["meshes"] = [m.to_dict() for m in config.get("meshes", ())]
    return out


def _config_from_json(config: dict[str, Any]) -> dict[str, Any]:
    out = dict(config)
    out["material"] = [Material(**m) for m in config["material"]]
    out["wall_material"] = Material(**config["wall_material"]) if config["wall_material"] \
        else None
    out["box"] = (config["box"][0], config["box"][1])
    out["walls"] = tuple(config["walls"])
    out["outlets"] = [Outlet(**o) for o in config["outlets"]]
    out["insertions"] = [Insertion(**i) for i in config["insertions"]]
    out["meshes"] = [Mesh.from_dict(m) for m in config.get("meshes", ())]
    return out


def save_checkpoint(path: str | Path, sim: Simulation, scene: Scene | None = None,
                    runner: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint of ``sim`` atomically.

    Parameters
    ----------
    path : str or Path
        Destination ``.npz``; replaced only once the new file is complete.
    sim : Simulation
        Built in Python or from a scene.
    scene : Scene, optional
        The scene ``sim`` runs; its text and initial particles are stored.
    runner : dict, optional
        JSON-serialisable runner state, returned by :func:`read_checkpoint`.

    Returns
    -------
    Path
    """
    path = Path(path)
    state = sim.state_dict()
    arrays = {f"state_{k}": v for k, v in state.items() if isinstance(v, np.ndarray)}
    scalars = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    meta: dict[str, Any] = {"format": CHECKPOINT_FORMAT, "state": scalars,
                            "config": _config_to_json(sim.config()), "runner": runner or {},
                            "scene_toml": None, "scene_path": None}
    initial: dict[str, np.ndarray] = {}
    if scene is not None:
        meta["scene_toml"] = scene.to_toml()
        meta["scene_path"] = str(scene.path) if scene.path is not None else None
        p = scene.particles
        initial = {"initial_positions": p.positions, "initial_radii": p.radii}
        for name, value in (("velocities", p.velocities),
                            ("angular_velocities", p.angular_velocities), ("types", p.types)):
            if value is not None:
                initial[f"initial_{name}"] = value
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, meta=np.array(json.dumps(meta)), **arrays, **initial)
    return path


def read_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint: the simulation in its saved state, its scene, the runner state.

    Raises
    ------
    SceneError
        When the file is missing, not a grainsim checkpoint, of another
        format, or holds a state the simulation refuses (naming the key).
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
    state: dict[str, Any] = dict(meta["state"])
    state.update({k[len("state_"):]: v for k, v in data.items() if k.startswith("state_")})
    try:
        sim = Simulation.from_state_dict(state, **_config_from_json(meta["config"]))
    except (KeyError, TypeError, ValueError) as error:
        raise SceneError(f"the checkpoint's state is refused: {error}", path=path) from None
    scene = None
    if meta.get("scene_toml") is not None:
        particles = ParticleData(
            positions=data["initial_positions"], radii=data["initial_radii"],
            velocities=data.get("initial_velocities"),
            angular_velocities=data.get("initial_angular_velocities"),
            types=data.get("initial_types"))
        config = _scene_config(meta["scene_toml"], path)
        scene = scene_from_config(config, particles, meta.get("scene_path"))
    return Checkpoint(sim, scene, meta.get("runner", {}), path)


def load_checkpoint(path: str | Path) -> Simulation:
    """The simulation saved in a checkpoint, in its saved state, ready to ``run``.

    Raises
    ------
    SceneError
        As :func:`read_checkpoint` (a subclass of ``ValueError``).
    """
    return read_checkpoint(path).simulation


def _scene_config(text: str, path: Path) -> dict:
    """The config of a checkpoint's scene text (validated when first read)."""
    config = tomllib.loads(text)
    if "particles" not in config or "file" not in config["particles"] and \
            "count" not in config["particles"]:
        raise SceneError("checkpoint scene has no particles table", path=path)
    return config


class CheckpointWriter:
    """A writer that saves a checkpoint each time it runs (``sim.add_writer``).

    Parameters
    ----------
    path : str or Path
        The checkpoint file, replaced atomically each time.
    scene : Scene, optional
        Stored with the state (see :func:`save_checkpoint`).
    runner_state : callable, optional
        Returns the JSON-serialisable runner state to store with it.

    Attributes
    ----------
    last_path : Path or None
        The file last written.
    last_step : int or None
        The step count it was written at.
    """

    def __init__(self, path: str | Path, *, scene: Scene | None = None,
                 runner_state: Callable[[], dict[str, Any]] | None = None) -> None:
        self.path = Path(path)
        self.scene = scene
        self.runner_state = runner_state
        self.last_path: Path | None = None
        self.last_step: int | None = None

    def __call__(self, sim: Simulation) -> Path:
        runner = self.runner_state() if self.runner_state is not None else None
        self.last_path = save_checkpoint(self.path, sim, self.scene, runner)
        self.last_step = sim.step_count
        return self.last_path

    def __repr__(self) -> str:
        return f"CheckpointWriter({str(self.path)!r})"
