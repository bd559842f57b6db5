"""Goals and IK without ROS: a goal request (a joint configuration, or a tool pose in the robot
base frame, converted from its message by the node) -> a validated goal configuration, or a
rejection with its reason; and the goal the cycle pursues.

A goal is rejected when a joint is missing, a value is not finite, a joint lies outside its
limits, the pose is in a frame other than those of :class:`~.frames.GoalFrames` (``base_link``,
UR's ``base``, one configured extra frame), IK finds no solution, or the goal
collides with the static scene or the robot itself. A goal that only collides with the other arm
at its present state is accepted (the other arm moves), with a note.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from ..collision import CollisionWorld
from ..config import IkConfig
from ..errors import PlsError
from ..ik import solve_ik
from ..robot import Robot
from .frames import GoalFrames
from .report import Level

__all__ = ["GoalKind", "GoalRequest", "GoalDecision", "GoalInbox", "GoalState", "decide_goal", "joint_goal",
           "pose_goal", "validate_goal_q"]


class GoalKind(StrEnum):
    """``joints``: a joint configuration (``~/goal_joints``); ``pose``: a tool pose (``~/goal_pose``)."""

    JOINTS = "joints"
    POSE = "pose"


@dataclass(frozen=True)
class GoalRequest:
    """A goal as the node converted it: ``q`` (6,) [rad] for a joints goal, ``pose`` (4, 4) of
    the tool in ``frame`` for a pose goal; ``error``: why its message could not be converted (the
    goal is then rejected with that reason)."""

    kind: GoalKind
    q: np.ndarray | None = None
    pose: np.ndarray | None = None
    frame: str = ""
    error: str = ""


@dataclass(frozen=True)
class GoalDecision:
    """``accepted``: the goal ``q`` (6,) [rad] is valid; else ``reason`` says why not. ``note``:
    a remark on an accepted goal (blocked by the other arm for now, IK solution picked)."""

    accepted: bool
    q: np.ndarray | None
    reason: str = ""
    source: str = "joints"
    note: str = ""


def validate_goal_q(robot: Robot, static_world: CollisionWorld, q: Any, source: str = "joints",
                    world: CollisionWorld | None = None) -> GoalDecision:
    """Check a goal configuration: shape, finite, limits, static scene and self collisions;
    ``world`` (with the other arm): a collision there only adds a note."""
    try:
        qq = robot.check_q(q, "goal")
    except PlsError as exc:
        return GoalDecision(False, None, str(exc), source)
    if not static_world.is_valid(qq):
        pairs = static_world.colliding_pairs(qq)
        what = ", ".join(f"{a}-{b}" for a, b in pairs[:3]) or "self collision within padding"
        return GoalDecision(False, None, f"goal is in collision ({what})", source)
    note = ""
    if world is not None and not world.is_valid(qq):
        note = "goal currently blocked by the other arm"
    return GoalDecision(True, qq, "", source, note)


def joint_goal(req: GoalRequest, robot: Robot, static_world: CollisionWorld,
               world: CollisionWorld | None = None) -> GoalDecision:
    """A joints goal request (converted from sensor_msgs/JointState)."""
    if req.error:
        return GoalDecision(False, None, req.error, "joints")
    return validate_goal_q(robot, static_world, req.q, "joints", world)


def pose_goal(req: GoalRequest, robot: Robot, static_world: CollisionWorld, current: np.ndarray | None, ik_cfg: IkConfig,
              tool_frame: str = "tool0", world: CollisionWorld | None = None, seed: int = 0,
              frames: GoalFrames | None = None) -> GoalDecision:
    """A pose goal request of ``tool_frame`` in one of ``frames`` (default: the robot's
    ``base_link`` and ``base``; converted from geometry_msgs/PoseStamped) -> the collision-free
    IK solution nearest ``current``."""
    frames = frames or GoalFrames(robot.tf_prefix)
    try:
        to_base_link = frames.to_base_link(req.frame)
    except PlsError as exc:
        return GoalDecision(False, None, str(exc), "pose")
    if req.error:
        return GoalDecision(False, None, req.error, "pose")
    target = to_base_link @ req.pose
    if current is None:
        return GoalDecision(False, None, "no joint state received yet: a pose goal needs the current state", "pose")
    try:
        res = solve_ik(robot, target, current, ik_cfg, world=static_world, seed=seed, frame=tool_frame)
    except (PlsError, ValueError) as exc:
        return GoalDecision(False, None, f"IK failed: {exc}", "pose")
    if not res.solved:
        return GoalDecision(False, None, f"no valid IK solution ({res.status.value}): {res.reason}", "pose")
    d = validate_goal_q(robot, static_world, res.best, "pose", world)
    if d.accepted:
        return GoalDecision(True, d.q, "", "pose", "; ".join(x for x in (f"IK: {len(res.solutions)} solution(s), nearest taken", d.note) if x))
    return d


def decide_goal(req: GoalRequest, robot: Robot, static_world: CollisionWorld, world: CollisionWorld,
                current: np.ndarray | None, ik_cfg: IkConfig, tool_frame: str, seed: int = 0,
                frames: GoalFrames | None = None) -> GoalDecision:
    """Accept or reject a goal request (:func:`joint_goal`, :func:`pose_goal`)."""
    if req.kind == GoalKind.JOINTS:
        return joint_goal(req, robot, static_world, world)
    return pose_goal(req, robot, static_world, current, ik_cfg, tool_frame, world, seed=seed, frames=frames)


class GoalInbox:
    """Goal requests waiting for the next cycle (thread-safe: the subscriptions put, the cycle takes)."""

    def __init__(self) -> None:
        self._pending: list[tuple[GoalRequest, float]] = []
        self._lock = threading.Lock()

    def put(self, req: GoalRequest, t_s: float) -> None:
        if not isinstance(req, GoalRequest):
            raise TypeError(f"a goal must be a GoalRequest, got {type(req).__name__}")
        with self._lock:
            self._pending.append((req, t_s))

    def take(self) -> list[tuple[GoalRequest, float]]:
        with self._lock:
            pending, self._pending = self._pending, []
        return pending


class GoalState:
    """The goal the cycle pursues: ``q`` (None: no goal), where it came from, whether it is
    reached, how many goals arrived, and the status line of the latest one."""

    def __init__(self) -> None:
        self.q: np.ndarray | None = None
        self.source = ""
        self.reached = False
        self.seq = 0
        self.status: tuple[Level, str] = (Level.OK, "no goal")

    def apply(self, d: GoalDecision) -> bool:
        """Take a decision: an accepted goal replaces the current one; a rejected one is only
        reported. True when the goal changed."""
        self.seq += 1
        if d.accepted:
            self.q = d.q.copy()
            self.source = d.source
            self.reached = False
            self.status = (Level.OK, f"goal {self.seq} accepted ({d.source})" + (f": {d.note}" if d.note else ""))
            return True
        self.status = (Level.ERROR, f"goal {self.seq} rejected: {d.reason}")
        return False

    def supersede(self, n: int) -> str:
        """``n`` goals of a burst are left out unvalidated (only the latest is decided)."""
        self.seq += n
        return f"{n} goal(s) superseded by goal {self.seq + 1} before validation"

    def same_again(self, d: GoalDecision) -> bool:
        """``d`` accepts the goal already pursued: counted and reported, nothing else changes."""
        if not (d.accepted and self.q is not None and np.array_equal(d.q, self.q)):
            return False
        self.seq += 1
        self.status = (Level.OK, f"goal {self.seq} accepted ({d.source}): the current goal, kept")
        return True

    def drop(self) -> None:
        self.q = None
        self.source = ""
