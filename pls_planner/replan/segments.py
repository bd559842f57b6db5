"""The kinds of segments and commands, the command a cycle sends, the segment the controller
executes, and what planning a segment returns (a :class:`Segment` or a :class:`Failure`)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from ..trajectory import Trajectory

__all__ = ["SegmentKind", "CommandKind", "Command", "ActiveSegment", "Segment", "Failure", "MIN_PLAN_S"]

MIN_PLAN_S = 0.002  # a plan budget left below this [s] is not started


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
    path: np.ndarray | None = None  # (N, 6) the polyline it follows [rad] (None: a hold)

    @property
    def end_s(self) -> float:
        return self.start_s + self.trajectory.duration_s

    @property
    def is_hold(self) -> bool:
        return self.kind == SegmentKind.HOLD


@dataclass(frozen=True)
class Segment:
    """A segment planned, time-parameterized and checked over time, ready for the publish gate:
    ``traj`` from the start to ``target`` (6,) [rad], of ``kind``, with its plan
    (:class:`~pls_planner.planning.PlanResult`), its check (:class:`~.motion_check.MotionCheck`)
    and the PLS step (None in fallback mode and for recovery)."""

    traj: Trajectory
    target: np.ndarray
    kind: SegmentKind
    plan: Any
    check: Any
    step: Any = None
    path: np.ndarray | None = None  # (N, 6) the polyline ``traj`` follows [rad]


@dataclass(frozen=True)
class Failure:
    """No segment: why each try failed (latest last)."""

    reasons: tuple[str, ...] = ()

    def describe(self, last: int = 2) -> str:
        return "; ".join(self.reasons[-last:]) or "no plan"
