"""Triggers: when a writer attached to a :class:`~grainsim.Simulation` runs.

A trigger is asked once after every step, with the step count after that
step, whether its writer runs now (as HOOMD-blue's ``hoomd.trigger``).  Writers
are attached with :meth:`grainsim.Simulation.add_writer`.

- :class:`Periodic` ``(every, phase=0)``: at steps ``phase, phase + every, ...``;
- :class:`PeriodicTime` ``(interval, dt)``: every ``interval`` simulated seconds,
  rounded to whole steps;
- :class:`Trigger`: the base class; subclass it and define :meth:`Trigger.active`
  (returning a bool) for anything else (a condition on the state, a list of
  steps, ...).  :meth:`grainsim.Simulation.add_writer` refuses a subclass
  without ``active``, and a run stops with a ``TypeError`` naming the trigger
  when it answers with anything but a bool (an array, say).

Examples
--------
>>> from grainsim.engine.triggers import Periodic
>>> trigger = Periodic(100, phase=50)
>>> [step for step in range(0, 400) if trigger.active(step)]
[50, 150, 250, 350]
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..contact.validation import validate_real

__all__ = ["Trigger", "Periodic", "PeriodicTime"]


class Trigger:
    """Base class of triggers: decides at which step counts a writer runs."""

    def active(self, step: int) -> bool:
        """Whether the writer runs after the step that brought the count to ``step``."""
        raise NotImplementedError


def _whole(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


class Periodic(Trigger):
    """Active at step counts ``phase + k * every`` for ``k = 0, 1, 2, ...``.

    Parameters
    ----------
    every : int
        Steps between two activations, >= 1.
    phase : int
        First step count at which it is active, >= 0.  With the default 0 it
        is active at every multiple of ``every``, step 0 included (see
        :meth:`grainsim.Simulation.fire_writers`).
    """

    def __init__(self, every: int, phase: int = 0) -> None:
        self.every = _whole("every", every, 1)
        self.phase = _whole("phase", phase, 0)

    def active(self, step: int) -> bool:
        return step >= self.phase and (step - self.phase) % self.every == 0

    def __repr__(self) -> str:
        return f"Periodic(every={self.every}, phase={self.phase})"


class PeriodicTime(Periodic):
    """Every ``interval`` simulated seconds, as whole steps of ``dt``.

    ``interval / dt`` is rounded to the nearest step (at least 1), so the
    trigger is a :class:`Periodic` with ``every = max(1, round(interval / dt))``.

    Parameters
    ----------
    interval : float
        Simulated seconds between two activations, > 0.
    dt : float
        The simulation's time step (s), ``sim.dt``.
    phase : int
        As :class:`Periodic`.
    """

    def __init__(self, interval: float, dt: float, phase: int = 0) -> None:
        interval, dt = validate_real(interval, "interval"), validate_real(dt, "dt")
        if not (math.isfinite(interval) and interval > 0):
            raise ValueError(f"interval must be positive and finite, got {interval!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        self.interval = interval
        super().__init__(max(1, int(round(interval / dt))), phase)

    def __repr__(self) -> str:
        return f"PeriodicTime(interval={self.interval!r}, every={self.every}, phase={self.phase})"
