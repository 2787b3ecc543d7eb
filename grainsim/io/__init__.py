"""Input and output: scene files, particle files, ParaView output, logs, checkpoints, the runner.

- :mod:`~grainsim.io.scene` — TOML scene files: schema, validation, :func:`load_scene`
- :mod:`~grainsim.io.particles_file` — particles from CSV or NPZ
- :mod:`~grainsim.io.vtk` — :class:`VTKWriter`: ``.vtu`` files and ``.pvd`` series via meshio
- :mod:`~grainsim.io.log` — :class:`LogWriter`: the CSV log; the per-phase timing summary
- :mod:`~grainsim.io.checkpoint` — bit-exact checkpoints, :class:`CheckpointWriter`
- :mod:`~grainsim.io.files` — atomic file replacement
- :mod:`~grainsim.io.output_folder` — output folders: lock, files in the way, overwrite
- :mod:`~grainsim.io.npz` — reading ``.npz`` archives without pickles, clear errors
- :mod:`~grainsim.io.runner` — the run loop behind ``grainsim run``
- :mod:`~grainsim.io.demo` — the built-in demo behind ``grainsim demo``
"""

from .checkpoint import (
                         Checkpoint,
                         CheckpointWriter,
                         load_checkpoint,
                         read_checkpoint,
                         save_checkpoint,
)
from .errors import SceneError
from .log import LogWriter
from .output_folder import OutputFolderError
from .particles_file import ParticleData, load_particles, save_particles
from .runner import Runner, RunResult, resume_run, run_scene
from .scene import Scene, load_scene, parse_scene, read_scene
from .vtk import VTKWriter

__all__ = ["Checkpoint", "CheckpointWriter", "LogWriter", "OutputFolderError", "VTKWriter",
           "read_checkpoint",
           "ParticleData", "RunResult", "Runner", "Scene", "SceneError",
           "load_checkpoint", "load_particles", "load_scene", "parse_scene", "read_scene",
           "resume_run", "run_scene", "save_checkpoint", "save_particles"]
