"""grainsim: Discrete Element Method simulation on fast, exact uniform-grid contact detection."""

import os as _os

import numba as _numba

# Numba's TBB threading layer can deadlock in tbb::finalize at interpreter exit
# once a parallel kernel has run outside the main thread (numba issue #10556),
# which happens under Dask and in callbacks.  Unless the user chose a layer,
# prefer OpenMP, then Numba's own workqueue; results do not depend on the layer.
if not {"NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY"} & set(_os.environ):
    _numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

from .contact import (
    AutoGrid,
    BruteForce,
    CenterGrid,
    Contacts,
    HierarchicalGrid,
    OverlapGrid,
    build_grid,
    find_contacts,
)

__version__ = "0.1.0"

__all__ = ["AutoGrid", "BruteForce", "CenterGrid", "Contacts", "HierarchicalGrid",
           "OverlapGrid", "build_grid", "find_contacts", "__version__"]
import sys as _sys

from . import scenes
from .base.notices import GrainsimWarning
from .boundaries import mesh
from .boundaries.mesh import Mesh
from .engine.observables import ContactForces, Stress, WallForces
from .engine.triggers import Periodic, PeriodicTime, Trigger
from .physics import Material
from .simulation import Simulation, SimulationError, WriterError
from .sinks.outlets import Outlet, Removed
from .sources.insertion import Insertion

__all__ += ["ContactForces", "GrainsimWarning", "Insertion", "Material", "Mesh", "Outlet",
            "Periodic", "PeriodicTime", "Removed", "Simulation", "SimulationError", "Stress",
            "Trigger", "WallForces", "WriterError", "mesh", "scenes"]
# ``grainsim.mesh`` (Mesh and the generated shapes) is the public name of
# grainsim.boundaries.mesh: ``import grainsim.mesh`` and ``from grainsim.mesh import
# cylinder`` work as ``grainsim.mesh.cylinder`` does.
_sys.modules[__name__ + ".mesh"] = mesh
from .io import CheckpointWriter, LogWriter, VTKWriter, load_checkpoint, load_scene, save_checkpoint

__all__ += ["CheckpointWriter", "LogWriter", "VTKWriter", "load_checkpoint", "load_scene",
            "save_checkpoint"]
