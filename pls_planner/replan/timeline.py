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
from typing import Any

__all__ = ["TimeJump", "Timeline", "Receipt", "ClockJumps", "FRESH_OTHER_SAMPLES"]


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


FRESH_OTHER_SAMPLES = 3  # the other arm's states after a jump before planning again (a velocity needs 2+)


@dataclass(frozen=True)
class Receipt:
    """When a message arrived: ``t_s`` on the node's clock, in ``epoch`` of its timeline."""

    epoch: int
    t_s: float


class ClockJumps:
    """What the cycle keeps about jumps of the clock. A jump (seen in a receipt time or a cycle's
    time, or reported by the clock) resets both arms' estimators and the input faults at once;
    the next cycle reports it, holds where the arm was last measured (``q_before``) and waits for
    fresh states; a segment planned in an epoch the clock has left since is dropped. Thread-safe."""

    def __init__(self, own: Any, other: Any, faults: Any, timeline: Timeline | None = None):
        self.timeline = timeline or Timeline()
        self.own, self.other, self.faults = own, other, faults
        self.lock = threading.Lock()
        self._pending: list[TimeJump] = []
        self.q_before: Any = None
        self.awaiting_fresh = False
        self.cycle_epoch = 0

    def observe(self, t_s: float) -> TimeJump | None:
        """A time read on the node's clock; a jump it reveals is applied (:meth:`jumped`)."""
        j = self.timeline.observe(t_s)
        if j is not None:
            self.jumped(j)
        return j

    def report(self, after_s: float, delta_s: float) -> TimeJump | None:
        """The clock's own jump callback; None when the jump was seen already."""
        j = self.timeline.report(after_s, delta_s)
        if j is not None:
            self.jumped(j)
        return j

    def jumped(self, j: TimeJump) -> None:
        """Forget what was timed on the old timeline: both arms' state estimates (the stale-input
        timers, the other arm's velocity window and extrapolation) and the input faults."""
        with self.lock:
            latest = self.own.latest()
            if latest is not None:
                self.q_before = latest[1]
            self.own.reset()
            self.other.reset()
            self.faults.clear()
            self._pending.append(j)

    def update(self, est: Any, receipt: Receipt, q: Any, stamp_s: float, v: Any) -> None:
        """A state received at ``receipt`` into ``est``, unless it was received on a timeline that
        has been left since (or across a jump, which comes with fresh states next)."""
        if receipt.epoch != self.timeline.epoch:
            return  # its time was read on the old timeline: not a jump of its own
        if self.observe(receipt.t_s) is not None:
            return
        with self.lock:
            if receipt.epoch == self.timeline.epoch:
                est.update(receipt.t_s, q, stamp_s, v)

    def begin_cycle(self, now_s: float) -> TimeJump | None:
        """At the start of a cycle: the latest jump since the last cycle (None: none)."""
        self.observe(now_s)
        with self.lock:
            jumps, self._pending = self._pending, []
            self.cycle_epoch = self.timeline.epoch
        if jumps:
            self.awaiting_fresh = True
            return jumps[-1]
        return None

    @property
    def stale(self) -> bool:
        """The clock jumped since this cycle started: what it planned is on an old timeline."""
        return self.timeline.epoch != self.cycle_epoch

    def fresh(self, other_enabled: bool) -> tuple[bool, str]:
        """After a jump: (True, '') once the own arm has a state and the other arm (when enabled)
        enough states for its velocity again; else (False, what the cycle waits for)."""
        other_n = self.other.samples if other_enabled else FRESH_OTHER_SAMPLES
        if self.own.has_state and other_n >= FRESH_OTHER_SAMPLES:
            self.awaiting_fresh = False
            return True, ""
        return False, (f"after the clock jump: waiting for fresh joint states ({int(self.own.has_state)} own, "
                       f"{other_n} of {FRESH_OTHER_SAMPLES} of the other arm's)")
