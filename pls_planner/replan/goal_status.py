"""Goal outcomes, without ROS: each goal a UUID and a status with action_msgs/GoalStatus codes.

ACCEPTED (a valid goal, the one the node now works on) -> EXECUTING (its first segment is
commanded) -> SUCCEEDED (reached), ABORTED (rejected on arrival, or given up) or CANCELED (by
``~/cancel``, or preempted by a newer accepted goal). Terminal goals stay listed (the latest
:attr:`GoalTracker.keep`), so a late subscriber to the transient-local topic sees how they ended.

Each goal carries the stamp of its message (``stamp_ns``; the receive time when the message's
stamp is zero): a client finds its own goal by the stamp it sent. :meth:`GoalRecord.result` is
what the node publishes per goal on ``~/goal_results``: its state, the reason, the time to the goal.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import Callable

__all__ = ["GoalStatus", "GoalRecord", "GoalTracker", "goal_values", "UNKNOWN", "ACCEPTED", "EXECUTING", "CANCELING", "SUCCEEDED", "CANCELED",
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
    ended (or '' while active); ``stamp_ns``: its message's header stamp [ns] (the receive time
    when that was zero); ``rejected``: refused on arrival (never pursued); ``ended_s``: when it
    reached a terminal state (node clock; nan before); ``note``: what happened after it ended
    (the arm moved away from the other arm at rest, WARN)."""

    uuid: bytes
    seq: int
    accepted_s: float
    status: int
    reason: str = ""
    stamp_ns: int = 0
    rejected: bool = False
    ended_s: float = math.nan
    note: str = ""

    @property
    def hex(self) -> str:
        return self.uuid.hex()

    @property
    def state(self) -> str:
        return STATUS_NAMES[GoalStatus(self.status)]

    def result(self) -> tuple[int, str, dict[str, object]]:
        """(level 0-2 as in diagnostic_msgs, message, values) of this goal's result: ABORTED is
        an ERROR, a note a WARN, else OK; values ``state``, ``reason``, ``time_to_goal_s``
        (accepted -> SUCCEEDED; empty otherwise), ``stamp`` (sec.nanosec of the goal message),
        ``seq`` (the goal's number)."""
        level = 2 if self.status == ABORTED else (1 if self.note else 0)
        t = self.ended_s - self.accepted_s if self.status == SUCCEEDED and math.isfinite(self.ended_s) else None
        sec, nsec = divmod(int(self.stamp_ns), 1_000_000_000)
        values: dict[str, object] = {"state": self.state, "reason": self.reason,
                                     "time_to_goal_s": "" if t is None else round(t, 3),
                                     "stamp": f"{sec}.{nsec:09d}", "seq": self.seq}
        message = self.state.lower() + (f": {self.reason}" if self.reason else "")
        if self.note:
            values["note"] = self.note
            message += f"; {self.note}"
        return level, message, values


class GoalTracker:
    """See the module docstring. ``sink(records)`` is called after every change with the listed
    goals, oldest first (the node publishes them)."""

    def __init__(self, keep: int = 10, sink: Callable[[list[GoalRecord]], None] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.keep = keep
        self.sink = sink
        self.clock = clock  # when goals end (the node's clock)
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

    def pursued(self) -> GoalRecord | None:
        """The latest goal that was accepted (the one pursued, whatever its state now), if any."""
        with self._lock:
            for g in reversed(self._goals):
                if not g.rejected:
                    return g
        return None

    def add(self, seq: int, t_s: float, accepted: bool, reason: str = "", stamp_ns: int = 0,
            status: int | None = None) -> GoalRecord:
        """A new goal, received at ``t_s`` and stamped ``stamp_ns`` (0: ``t_s``): ACCEPTED, or
        (rejected) ABORTED with ``reason``; ``status``: another terminal state it starts in (a
        goal superseded in a burst: CANCELED)."""
        code = status if status is not None else (ACCEPTED if accepted else ABORTED)
        rec = GoalRecord(uuid.uuid4().bytes, seq, t_s, code, "" if accepted else reason,
                         int(stamp_ns) if stamp_ns else int(round(t_s * 1e9)), rejected=not accepted,
                         ended_s=t_s if code in TERMINAL else math.nan)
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
                self._goals[i] = g = replace(g, status=status, reason=reason,
                                             ended_s=self.clock() if status in TERMINAL else math.nan)
                break
            else:
                return None
        self._changed()
        return g

    def note(self, text: str) -> GoalRecord | None:
        """Note ``text`` on the pursued goal after it ended (the arm moved again while no goal
        runs); None when there is none or it has not ended."""
        with self._lock:
            for i in range(len(self._goals) - 1, -1, -1):
                g = self._goals[i]
                if g.rejected:
                    continue
                if g.status not in TERMINAL or g.note == text:
                    return None
                self._goals[i] = g = replace(g, note=text)
                break
            else:
                return None
        self._changed()
        return g

    def _changed(self) -> None:
        if self.sink is not None:
            self.sink(self.records())


def goal_values(tracker: GoalTracker, pursuing: bool) -> dict[str, str]:
    """The goal values of the node's status: ``goal_id``, ``goal_state`` and ``goal_reason`` of the
    goal its message is about -- the goal pursued while there is one, else the latest -- and, when
    a later goal was refused or superseded, that one as ``latest_goal_*`` (so that "goal reached"
    never sits beside the state of another goal)."""
    latest = tracker.records()[-1:] or [None]
    latest = latest[0]
    rec = tracker.pursued() if pursuing else latest
    rec = rec or latest
    out: dict[str, str] = {}
    if rec is None:
        return out
    out.update({"goal_id": rec.hex, "goal_state": rec.state})
    if rec.reason:
        out["goal_reason"] = rec.reason
    if latest is not None and latest.uuid != rec.uuid:
        out.update({"latest_goal_id": latest.hex, "latest_goal_state": latest.state})
        if latest.reason:
            out["latest_goal_reason"] = latest.reason
    return out
