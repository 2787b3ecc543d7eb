"""Sources: particles added during a run (insertions)."""

from .insertion import Insertion
from .sources import Sources

__all__ = ["Insertion", "Sources"]
