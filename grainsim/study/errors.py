"""The study's errors, in a module of their own so that every part of the study can raise them.

:mod:`~grainsim.study.sweep` and :mod:`~grainsim.study.cluster` both raise
:class:`CaseFailedError`; neither imports the other for it.  Both errors are
also importable from :mod:`grainsim.study` and :mod:`grainsim.study.sweep`.
"""

from __future__ import annotations

__all__ = ["CaseFailedError", "ContactMismatchError", "SchedulerError"]


class ContactMismatchError(RuntimeError):
    """Two grids found different contacts for the same particles."""


class CaseFailedError(RuntimeError):
    """A case could not finish (e.g. its Dask worker died); rerun with ``--resume``."""


class SchedulerError(RuntimeError):
    """The Dask scheduler cannot be used: ``distributed`` missing, or no answer in time."""
