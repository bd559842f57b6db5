"""Input faults: bad and stale joint states of either arm, and what the cycle does about them.

The node converts each JointState message before it calls the core: a good one becomes a state
sample of :class:`~.prediction.ArmStateEstimator`, a refused one an :class:`InputFault` here.
The cycle then asks :func:`assess_own` and :func:`assess_other` whether it may plan.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from enum import StrEnum

from .report import Level

__all__ = ["Arm", "InputFault", "InputFaults", "InputVerdict", "assess_own", "assess_other"]


class Arm(StrEnum):
    """``own``: the planned arm; ``other``: the second arm beside it."""

    OWN = "own"
    OTHER = "other"


@dataclass(frozen=True)
class InputFault:
    """The latest bad input message of one arm: ``arm``, where it came from, why it was
    refused, when (node clock) and how many bad messages so far."""

    arm: Arm
    topic: str
    reason: str
    t_s: float
    count: int


class InputFaults:
    """The latest fault of each arm and the count of bad messages (thread-safe: the
    subscriptions record, the cycle reads)."""

    def __init__(self) -> None:
        self._faults: dict[Arm, InputFault] = {}
        self._lock = threading.Lock()
        self.count = 0

    def record(self, arm: Arm, topic: str, reason: str, t_s: float) -> InputFault:
        with self._lock:
            arm = Arm(arm)
            n = self._faults[arm].count + 1 if arm in self._faults else 1
            f = self._faults[arm] = InputFault(arm, topic, reason, t_s, n)
            self.count += 1
            return f

    def clear(self) -> None:
        """Forget the faults (the clock jumped: their times are on the old timeline)."""
        with self._lock:
            self._faults.clear()

    def latest(self, arm: Arm) -> InputFault | None:
        with self._lock:
            return self._faults.get(Arm(arm))

    def recent(self, arm: Arm, now_s: float, hold_s: float) -> InputFault | None:
        """The arm's latest bad input when it is at most ``hold_s`` old, else None."""
        f = self.latest(arm)
        if f is None or now_s - f.t_s > hold_s:
            return None
        return f


@dataclass(frozen=True)
class InputVerdict:
    """The inputs do not allow a plan: report ``level`` and ``message``; ``hold``: hold a
    running segment (``why`` is the hold's reason)."""

    level: Level
    message: str
    hold: bool = False
    why: str = ""


def assess_own(has_state: bool, age_s: float, fault: InputFault | None, topic: str, timeout_s: float,
               now_s: float, has_goal: bool) -> InputVerdict | None:
    """The planned arm's inputs: None when its joint states are fresh and good, else what to
    report (no state yet: STALE, or ERROR after a bad message; a recent bad message: ERROR; older
    than ``timeout_s``: STALE) and whether to hold."""
    if not has_state:
        if fault is not None:
            return InputVerdict(Level.ERROR, f"bad joint states on {fault.topic}: {fault.reason}")
        return InputVerdict(Level.STALE, "waiting for joint states on " + topic)
    if fault is not None:
        why = (f"bad joint states on {fault.topic} ({now_s - fault.t_s:.2f} s ago, "
               f"{fault.count} so far): {fault.reason}")
        level = Level.ERROR
    elif age_s > timeout_s:
        why = f"joint states on {topic} are stale ({age_s:.2f} s old)"
        level = Level.STALE
    else:
        return None
    return InputVerdict(level, why + (": holding, no new segment" if has_goal else ""), True, why)


def assess_other(has_state: bool, age_s: float, fault: InputFault | None, topic: str, timeout_s: float,
                 now_s: float) -> tuple[str, Level]:
    """The other arm's inputs: ('', OK) when fresh and good, else why not and the level (a
    recent bad message: ERROR; none yet or older than ``timeout_s``: WARN)."""
    if fault is not None:
        return (f"bad other arm joint states on {fault.topic} ({now_s - fault.t_s:.2f} s ago): "
                f"{fault.reason}"), Level.ERROR
    if not has_state:
        return "waiting for the other arm's joint states on " + topic, Level.WARN
    if age_s > timeout_s:
        return f"the other arm's joint states are stale ({age_s:.2f} s old)", Level.WARN
    return "", Level.OK


def age_s(now_s: float, last_receipt_s: float, has_state: bool) -> float:
    """Seconds since the last state arrived (inf without one)."""
    return now_s - last_receipt_s if has_state else math.inf
