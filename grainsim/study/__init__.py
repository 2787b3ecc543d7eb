"""The seed's experiment: compare the grids while varying rmin and rmax.

``grainsim compare`` runs :func:`run_sweep` over a :class:`SweepOptions` and
writes ``results.csv`` (:data:`~grainsim.study.results.COLUMNS`), ``report.md``
and PNG plots into its output folder.

- :mod:`~grainsim.study.cases` — options, validation, what is held constant, cases
- :mod:`~grainsim.study.placement` — initial states of the two scenes
- :mod:`~grainsim.study.engine` — the one adapter to the DEM engine
- :mod:`~grainsim.study.measure` — one case, every grid: timings, statistics, check
- :mod:`~grainsim.study.results` — the CSV schema, append and resume
- :mod:`~grainsim.study.sweep` — running a sweep locally
- :mod:`~grainsim.study.cluster` — running it on a Dask cluster
- :mod:`~grainsim.study.errors` — the errors a sweep raises
- :mod:`~grainsim.study.report`, :mod:`~grainsim.study.plots` — report.md and PNGs
"""

from .cases import Case, GridVariant, SweepOptions, expand_cases, grid_variants
from .errors import CaseFailedError, ContactMismatchError, SchedulerError
from .results import COLUMNS
from .sweep import SweepResult, prepare, run_sweep

__all__ = ["COLUMNS", "Case", "CaseFailedError", "ContactMismatchError", "GridVariant",
           "SchedulerError", "SweepOptions", "SweepResult", "expand_cases", "grid_variants",
           "prepare", "run_sweep"]
