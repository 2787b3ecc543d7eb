"""Read-only views a façade builds over its engine: properties, observables, host reads.

Used by :class:`grainsim.Simulation` to expose the engine's state without
copying code per property.  Every reader first makes the host's copy of the
state current (``self._sync_host()``: with ``device="cuda"`` the device's
state comes to the host once per state).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["engine_value", "observable", "on_host", "particle_property"]


def on_host(method: Callable[..., Any]) -> Callable[..., Any]:
    """A reader of the state: with ``device="cuda"`` the device's state comes to the host
    first (once per state; nothing crosses while the host copy is current)."""
    @functools.wraps(method)
    def reader(self: Any, *args: Any, **kwargs: Any) -> Any:
        self._sync_host()
        return method(self, *args, **kwargs)

    return reader


def particle_property(name: str, doc: str, on_host: bool = True) -> property:
    """A read-only property: the registry array ``name`` in input order (a copy)."""
    def get(self: Any) -> np.ndarray:
        if on_host:
            self._sync_host()
        return self.engine.particles.stable(name)

    return property(get, doc=doc)


def observable(function: Callable[..., Any]) -> Callable[..., Any]:
    """A method reading ``function(engine, ...)`` (on the host), with its documentation."""
    def method(self: Any, *args: Any, **kwargs: Any) -> Any:
        self._sync_host()
        return function(self.engine, *args, **kwargs)

    signature = inspect.signature(function)
    params = list(signature.parameters.values())
    method.__signature__ = signature.replace(  # type: ignore[attr-defined]
        parameters=[inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD),
                    *params[1:]])
    method.__name__ = method.__qualname__ = function.__name__
    method.__doc__ = function.__doc__
    return method


def engine_value(path: str, doc: str) -> property:
    """A read-only property reading ``engine.<path>`` (dots allowed)."""
    def get(self: Any) -> Any:
        value: Any = self.engine
        for part in path.split("."):
            value = getattr(value, part)
        return value

    return property(get, doc=doc)
