"""What a cycle reports: the diagnostic level, the cycle's output, and its marker geometry.

:class:`Level` is the one definition of the diagnostic levels (the values of
diagnostic_msgs/DiagnosticStatus); :mod:`pls_msgs_py` builds messages from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

__all__ = ["Level", "worse", "MarkerData", "CycleOutput", "markers", "cycle_values", "DiagnosticsRate"]


class Level(IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels; severity order OK < WARN < STALE < ERROR."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3

    @property
    def severity(self) -> int:
        return _SEVERITY[self]


_SEVERITY = {Level.OK: 0, Level.WARN: 1, Level.STALE: 2, Level.ERROR: 3}


def worse(a: int, b: int) -> Level:
    """The more severe of two diagnostic levels (OK < WARN < STALE < ERROR)."""
    a, b = Level(a), Level(b)
    return a if a.severity >= b.severity else b


@dataclass(frozen=True)
class MarkerData:
    """Marker geometry of a cycle [m, base frame]."""

    candidates: np.ndarray | None = None  # (N, 3) tool positions
    subgoal_segments: np.ndarray | None = None  # (S, 2, 3)
    subgoal_tool: np.ndarray | None = None  # (3,)
    tool_path: np.ndarray | None = None  # (M, 3)
    goal_tool: np.ndarray | None = None  # (3,)


@dataclass
class CycleOutput:
    """What one cycle did and reports. ``commands``: the commands the cycle sent (the record for
    the diagnostics; they left the cycle through its ``send`` argument as they were issued)."""

    commands: list[Any] = field(default_factory=list)
    level: Level = Level.OK
    message: str = ""
    values: dict[str, Any] = field(default_factory=dict)
    markers: MarkerData | None = None
    predicted_t95_s: float = math.nan
    planning_time_s: float = math.nan
    cycle_s: float = 0.0
    events: list[str] = field(default_factory=list)

    def add_message(self, text: str) -> None:
        """Append ``text`` to the message ('; '-separated)."""
        self.message = f"{self.message}; {text}" if self.message else text

    def warn(self, text: str) -> None:
        """Raise the level to at least WARN and append ``text``."""
        self.level = worse(self.level, Level.WARN)
        self.add_message(text)


def markers(robot: Any, tool_frame: str, step: Any, traj: Any, goal: np.ndarray | None) -> MarkerData:
    """Marker geometry for a PLS ``step`` (candidates, the subgoal) and a trajectory ``traj``
    (the tool path, subsampled to <= 40 points); either may be None. Positions of ``tool_frame``."""

    def tool(q: np.ndarray) -> np.ndarray:
        return robot.fk(q, tool_frame)[:3, 3].copy()

    cands = sub_seg = sub_tool = path = None
    if step is not None:
        if len(step.candidates):
            cands = np.array([tool(q) for q in step.candidates])
        sub_seg = robot.segment_points(step.target)
        sub_tool = tool(step.target)
    if traj is not None:
        idx = np.unique(np.linspace(0, len(traj) - 1, min(len(traj), 40)).astype(int))
        path = np.array([tool(traj.positions[k]) for k in idx])
        if step is None:
            sub_seg = robot.segment_points(traj.positions[-1])
            sub_tool = tool(traj.positions[-1])
    goal_tool = tool(goal) if goal is not None else None
    return MarkerData(cands, sub_seg, sub_tool, path, goal_tool)


def cycle_values(stats: dict[str, int], faults: dict[str, Any], goals: Any, mode: str) -> dict[str, Any]:
    """The diagnostic values every cycle reports: the recent input faults of each arm (by arm
    name), the counters in ``stats``, the goal (a :class:`~.state.GoalState`) and the mode."""
    values: dict[str, Any] = {f"{a}_input_fault": f"{f.topic}: {f.reason}" for a, f in faults.items()}
    values.update({
        "bad_inputs": stats["bad_inputs"],
        "goal_status": goals.status[1],
        "goal": goals.q if goals.q is not None else "none",
        "goal_reached": goals.reached,
        "segments": stats["segments"], "holds": stats["holds"],
        "rejected_segments": stats["rejected_segments"],
        "time_jumps": stats["time_jumps"],
        "cycle": stats["cycles"],  # its number: a gap in it is a diagnostic lost, not a cycle
        "mode": mode,
    })
    return values


class DiagnosticsRate:
    """When to publish ``/diagnostics``: about once per ``period_s`` (the ROS convention is
    ~1 Hz), and at once when the level changes (a WARN or ERROR is never held back a second).
    Every cycle's own report goes on the node's cycle topic instead."""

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
