"""Goal handling without ROS: a goal message (JointState or PoseStamped, either message flavour)
-> a validated goal configuration, or a rejection with its reason.

A goal is rejected when a joint is missing, a value is not finite, a joint lies outside its
limits, the pose is in a frame other than those of :class:`~pls_planner.ros.frames.GoalFrames`
(``base_link``, UR's ``base``, one configured extra frame), IK finds no solution, or the goal
collides with the static scene or the robot itself. A goal that only collides with the other arm
at its present state is accepted (the other arm moves), with a note.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pls_msgs_py import joint_goal_to_q, pose_to_matrix

from ..collision import CollisionWorld
from ..config import IkConfig
from ..errors import PlsError
from ..ik import solve_ik
from ..robot import Robot
from .frames import GoalFrames

__all__ = ["GoalDecision", "joint_goal", "pose_goal", "validate_goal_q"]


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


def joint_goal(msg: Any, robot: Robot, static_world: CollisionWorld, world: CollisionWorld | None = None) -> GoalDecision:
    """sensor_msgs/JointState goal (names with the robot's tf_prefix, any order, other joints
    ignored)."""
    try:
        q = joint_goal_to_q(msg, robot.joint_names)
    except PlsError as exc:
        return GoalDecision(False, None, str(exc), "joints")
    return validate_goal_q(robot, static_world, q, "joints", world)


def pose_goal(msg: Any, robot: Robot, static_world: CollisionWorld, current: np.ndarray | None, ik_cfg: IkConfig,
              tool_frame: str = "tool0", world: CollisionWorld | None = None, seed: int = 0,
              frames: GoalFrames | None = None) -> GoalDecision:
    """geometry_msgs/PoseStamped goal of ``tool_frame`` in one of ``frames`` (default: the
    robot's ``base_link`` and ``base``) -> the collision-free IK solution nearest ``current``."""
    frames = frames or GoalFrames(robot.tf_prefix)
    try:
        target = frames.to_base_link(msg.header.frame_id) @ pose_to_matrix(msg.pose)
    except PlsError as exc:
        return GoalDecision(False, None, str(exc), "pose")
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
