"""``grainsim demo``: a built-in scene run end to end in well under a minute.

About 1,000 polydisperse spheres poured into an open-top box settle under
gravity; the outputs (ParaView series with the contact network, log,
checkpoint, timing summary) go to ``./grainsim-demo`` or a chosen folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

from .output_folder import check_folder_path
from .runner import RunResult, run_scene
from .scene import parse_scene

__all__ = ["DEMO_SCENE", "run_demo", "DEFAULT_DEMO_DIRECTORY"]

DEFAULT_DEMO_DIRECTORY = "grainsim-demo"

#: The demo scene (written to ``scene.used.toml`` in the output folder).
DEMO_SCENE = """\
# grainsim demo: 1,000 glass beads poured into an open-top box.
[box]
lo = [0.0, 0.0, 0.0]
hi = [0.03, 0.03, 0.05]
walls = ["x-", "x+", "y-", "y+", "z-"]

[particles]
count = 1000
radius = { distribution = "uniform", min = 0.75e-3, max = 1.25e-3 }
seed = 0

[materials.glass]
density = 2500.0
youngs_modulus = 1.0e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5

[grid]
kind = "center"
skin = 0.5e-3

[run]
time = 0.1
dt = 1.0e-5

[output.vtk]
interval = 0.004
contacts = true

[output.log]
every = 100

[output.checkpoint]
every = 5000
"""


def run_demo(directory: str | Path | None = None, *, quiet: bool = False,
             stream: TextIO | None = None, overwrite: bool = False) -> RunResult:
    """Run the demo scene, writing into ``directory`` (default ``./grainsim-demo``).

    The folder is claimed like :func:`grainsim.io.run_scene`'s: a previous
    demo's outputs there are refused unless ``overwrite``, and an empty path
    is refused.
    """
    out = check_folder_path(directory) if directory is not None \
        else Path(DEFAULT_DEMO_DIRECTORY)
    scene = parse_scene(DEMO_SCENE, path=Path("demo.toml"))
    return run_scene(scene, directory=out, quiet=quiet, stream=stream, overwrite=overwrite)
