"""Jumps of the node's clock, without ROS.

With ``use_sim_time`` the node's clock follows ``/clock``: a looped bag that restarts sets it
back, a paused replay that is resumed or seeked sets it forward. Times kept from before such a
jump (when states were received, the other arm's velocity window, when the running segment
started) then mean nothing. :class:`Timeline` tells a jump from the times it sees (and from the
clock's own jump callbacks, :meth:`Timeline.report`) and counts epochs: a time seen, or a plan
made, in one epoch is not used in the next.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

__all__ = ["TimeJump", "Timeline"]


@dataclass(frozen=True)
class TimeJump:
    """The clock went from ``before_s`` to ``after_s`` [s]; ``epoch``: the one it started."""

    before_s: float
    after_s: float
    epoch: int

    @property
    def delta_s(self) -> float:
        return self.after_s - self.before_s

    def describe(self) -> str:
        way = "back" if self.delta_s < 0 else "forward"
        return f"clock jumped {way} by {abs(self.delta_s):.2f} s ({self.before_s:.2f} s -> {self.after_s:.2f} s)"


class Timeline:
    """The latest time seen on one clock and the jumps of that clock. ``forward_jump_s``: a
    step forward of more than this is a jump (0: none is, as on the system clock, where a long
    step is a stalled process, not a jump); a step back of more than ``backward_tolerance_s`` is
    one (times read on several threads may arrive a little out of order). A clock that had no
    time yet (0: sim time before the first ``/clock``) does not jump when it gets one. Thread-safe."""

    def __init__(self, forward_jump_s: float = 0.0, backward_tolerance_s: float = 0.25):
        self.forward_jump_s = float(forward_jump_s)
        self.backward_tolerance_s = float(backward_tolerance_s)
        self.epoch = 0
        self.jumps: list[TimeJump] = []
        self._last_s = math.nan
        self._lock = threading.Lock()

    @property
    def last_s(self) -> float:
        with self._lock:
            return self._last_s

    def observe(self, t_s: float) -> TimeJump | None:
        """A time read on this clock; the jump it reveals, or None."""
        with self._lock:
            last = self._last_s
            if math.isnan(last):
                self._last_s = t_s
                return None
            d = t_s - last
            if d < -self.backward_tolerance_s or (self.forward_jump_s > 0 and d > self.forward_jump_s):
                return self._jump_locked(last, t_s)
            if d > 0:
                self._last_s = t_s
            return None

    def report(self, after_s: float, delta_s: float) -> TimeJump | None:
        """The clock says it jumped by ``delta_s`` to ``after_s``; the jump, or None when it was
        observed already (or the clock had no time before)."""
        with self._lock:
            if not math.isnan(self._last_s) and abs(after_s - self._last_s) < 0.5 * abs(delta_s):
                return None  # the latest time seen is on the new timeline already
            return self._jump_locked(after_s - delta_s, after_s)

    def _jump_locked(self, before_s: float, after_s: float) -> TimeJump | None:
        self._last_s = after_s
        if before_s <= 0.0:
            return None  # the clock had no time yet
        self.epoch += 1
        j = TimeJump(before_s, after_s, self.epoch)
        self.jumps.append(j)
        del self.jumps[:-16]
        return j
