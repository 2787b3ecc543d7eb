"""The exceptions a run raises."""

from __future__ import annotations

from typing import Any

__all__ = ["SimulationError", "WriterError"]


class SimulationError(RuntimeError):
    """A step failed: a non-finite state, an overlap beyond ``max_overlap``, a mesh crossed.

    Attributes
    ----------
    step : int
        The step that failed (``step_count + 1`` at the time); the simulation
        still holds the state before it.
    particle : int
        Stable id (input index) of the first bad particle.
    """

    def __init__(self, message: str, step: int, particle: int) -> None:
        super().__init__(message)
        self.step = step
        self.particle = particle


class WriterError(RuntimeError):
    """A writer raised; the run stopped after the last completed step.

    The writer's own exception is chained (``__cause__``).

    Attributes
    ----------
    step : int
        Step count at which the writer ran (that step is complete and kept).
    writer : object
        The writer that raised.
    """

    def __init__(self, message: str, step: int, writer: Any) -> None:
        super().__init__(message)
        self.step = step
        self.writer = writer
