"""Sinks: where particles leave a simulation (open faces of the box, outlets)."""

from .outlets import Outlet, Removed, mark_inside
from .sinks import OPEN_FACE, Sinks

__all__ = ["OPEN_FACE", "Outlet", "Removed", "Sinks", "mark_inside"]
