"""When to publish ``/diagnostics``, without ROS: about once per ``period_s`` (the ROS convention
is ~1 Hz), and at once when the level changes (a WARN or ERROR is never held back a second).
Every cycle's own report goes on the node's cycle topic instead."""

from __future__ import annotations

import math

__all__ = ["DiagnosticsRate"]


class DiagnosticsRate:
    def __init__(self, period_s: float = 1.0):
        self.period_s = period_s
        self._last_s = -math.inf
        self._last_level: int | None = None

    def due(self, now_s: float, level: int) -> bool:
        """True when a status of ``level`` should be published now (and record that it is)."""
        if level != self._last_level or now_s - self._last_s >= self.period_s or now_s < self._last_s:
            self._last_s, self._last_level = now_s, level
            return True
        return False
