"""Goal outcomes, without ROS: each goal a UUID and a status with action_msgs/GoalStatus codes.

ACCEPTED (a valid goal, the one the node now works on) -> EXECUTING (its first segment is
commanded) -> SUCCEEDED (reached), ABORTED (rejected on arrival, or given up) or CANCELED (by
``~/cancel``, or preempted by a newer accepted goal). Terminal goals stay listed (the latest
:attr:`GoalTracker.keep`), so a late subscriber to the transient-local topic sees how they ended.
"""

from __future__ import annotations

import threading
import uuid
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import Callable

__all__ = ["GoalStatus", "GoalRecord", "GoalTracker", "UNKNOWN", "ACCEPTED", "EXECUTING", "CANCELING", "SUCCEEDED", "CANCELED",
           "ABORTED", "STATUS_NAMES", "TERMINAL"]

class GoalStatus(IntEnum):
    """The codes of action_msgs/msg/GoalStatus."""

    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6


UNKNOWN, ACCEPTED, EXECUTING, CANCELING, SUCCEEDED, CANCELED, ABORTED = GoalStatus
STATUS_NAMES = {s: s.name for s in GoalStatus}
TERMINAL = frozenset({SUCCEEDED, CANCELED, ABORTED})


@dataclass(frozen=True)
class GoalRecord:
    """``uuid``: 16 bytes; ``accepted_s``: when the node took it (node clock); ``reason``: why it
    ended (or '' while active)."""

    uuid: bytes
    seq: int
    accepted_s: float
    status: int
    reason: str = ""

    @property
    def hex(self) -> str:
        return self.uuid.hex()


class GoalTracker:
    """See the module docstring. ``sink(records)`` is called after every change with the listed
    goals, oldest first (the node publishes them)."""

    def __init__(self, keep: int = 10, sink: Callable[[list[GoalRecord]], None] | None = None):
        self.keep = keep
        self.sink = sink
        self._goals: list[GoalRecord] = []
        self._lock = threading.Lock()

    def records(self) -> list[GoalRecord]:
        with self._lock:
            return list(self._goals)

    def active(self) -> GoalRecord | None:
        """The goal being worked on (ACCEPTED or EXECUTING), if any."""
        with self._lock:
            for g in reversed(self._goals):
                if g.status not in TERMINAL:
                    return g
        return None

    def add(self, seq: int, t_s: float, accepted: bool, reason: str = "") -> GoalRecord:
        """A new goal: ACCEPTED, or (rejected) ABORTED with ``reason``."""
        rec = GoalRecord(uuid.uuid4().bytes, seq, t_s, ACCEPTED if accepted else ABORTED, "" if accepted else reason)
        with self._lock:
            self._goals.append(rec)
            del self._goals[:-self.keep]
        self._changed()
        return rec

    def set_active(self, status: int, reason: str = "") -> GoalRecord | None:
        """Move the active goal to ``status`` (a no-op when there is none or it is there already);
        returns it as updated."""
        with self._lock:
            for i in range(len(self._goals) - 1, -1, -1):
                g = self._goals[i]
                if g.status in TERMINAL:
                    continue
                if g.status == status:
                    return g
                self._goals[i] = g = replace(g, status=status, reason=reason)
                break
            else:
                return None
        self._changed()
        return g

    def _changed(self) -> None:
        if self.sink is not None:
            self.sink(self.records())
