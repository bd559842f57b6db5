"""The kinds of segments and commands, the command a cycle sends, and the segment the
controller executes."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from ..trajectory import Trajectory

__all__ = ["SegmentKind", "CommandKind", "Command", "ActiveSegment"]


class SegmentKind(StrEnum):
    """What a published segment moves to: a PLS ``subgoal``, the ``goal``, back to a state the
    arm rested at (``retreat``), out of the other arm's way (``escape``), or stay (``hold``)."""

    SUBGOAL = "subgoal"
    GOAL = "goal"
    RETREAT = "retreat"
    ESCAPE = "escape"
    HOLD = "hold"


class CommandKind(StrEnum):
    """``hold``: stay at ``q``; ``trajectory``: execute ``trajectory``."""

    HOLD = "hold"
    TRAJECTORY = "trajectory"


@dataclass(frozen=True)
class Command:
    """What to publish: ``kind`` hold (stay at ``q``) or trajectory (``trajectory``, starting
    at ``q``)."""

    kind: CommandKind
    q: np.ndarray
    trajectory: Trajectory | None = None
    reason: str = ""


@dataclass
class ActiveSegment:
    """The segment the controller executes: started at ``start_s`` (node clock); a hold is a
    one-sample trajectory."""

    trajectory: Trajectory
    start_s: float
    target: np.ndarray
    kind: SegmentKind

    @property
    def end_s(self) -> float:
        return self.start_s + self.trajectory.duration_s

    @property
    def is_hold(self) -> bool:
        return self.kind == SegmentKind.HOLD
