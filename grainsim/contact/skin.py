"""The Verlet skin: when a candidate list built with a margin must be rebuilt."""

from __future__ import annotations

__all__ = ["SKIN_SLACK", "SkinRule"]

#: Slack on the half-skin test, far above rounding, far below any skin in use.
SKIN_SLACK = 1.0 - 1e-6


class SkinRule:
    """When a Verlet list built with margin ``skin`` must be rebuilt.

    Every contact until the next rebuild is in a list built with margin
    ``skin`` as long as nothing (particle, or point of a moving mesh) has moved
    more than ``skin / 2`` since the build; ``skin == 0`` rebuilds every step.

    Parameters
    ----------
    skin : float
        Verlet skin (m), >= 0.

    Attributes
    ----------
    skin : float
    threshold : float
        Largest squared displacement (m^2) allowed before a rebuild.
    every_step : bool
        ``skin == 0``.
    """

    def __init__(self, skin: float) -> None:
        self.skin = float(skin)
        self.threshold = (0.5 * self.skin) ** 2 * SKIN_SLACK
        self.every_step = self.skin == 0.0

    def exceeded(self, moved_sq: float) -> bool:
        """Whether a largest squared displacement ``moved_sq`` (m^2) asks for a rebuild."""
        return self.every_step or moved_sq > self.threshold
