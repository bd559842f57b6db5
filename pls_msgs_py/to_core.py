"""Messages -> the replanning core's inputs: the node (and the simulations and tests that feed
the core messages) convert here, so the core only sees numpy arrays and core types.

- :func:`deliver_joint_state`: a sensor_msgs/JointState of either arm -> a state sample of the
  core, or, when it is refused, the core's record of an input fault (and the typed error);
- :func:`goal_request`: a goal message -> :class:`pls_planner.replan.goals.GoalRequest`.
"""

from __future__ import annotations

from typing import Any

from pls_planner.errors import PlsError
from pls_planner.replan.goals import GoalKind, GoalRequest

from .convert import joint_goal_to_q, joint_state_sample, pose_stamped_to_matrix

__all__ = ["deliver_joint_state", "goal_request"]


def deliver_joint_state(core: Any, arm: Any, msg: Any, recv_s: float | None = None) -> None:
    """Give ``core`` (a :class:`~pls_planner.replan.cycle.PlannerCore`) the joint state
    ``msg`` of ``arm`` received at ``recv_s`` (node clock; None: now). A bad message (NaN/inf, a
    missing, repeated or misnamed joint of this arm) is recorded as the arm's input fault and
    raises the typed error of :func:`~.convert.joint_state_sample`."""
    t = core.clock() if recv_s is None else recv_s
    names, prefix, what = core.input_joints(arm)
    try:
        s = joint_state_sample(msg, names, prefix, what=what, strict=True)
    except PlsError as exc:
        core.on_bad_input(arm, str(exc), t)
        raise
    core.on_state(arm, s.q, recv_s=t, stamp_s=s.stamp_s, v=s.v)


def goal_request(kind: str, msg: Any, robot: Any) -> GoalRequest:
    """A goal message -> a goal request for ``robot`` (its ``joint_names``, ``base_frame`` and
    ``tf_prefix``): ``kind`` 'joints' (sensor_msgs/JointState, the robot's joints in any order,
    other joints ignored) or 'pose' (geometry_msgs/PoseStamped of the tool in the robot's base
    frame, or in ``base_link`` when the robot has no tf_prefix). A message that cannot be
    converted becomes a request carrying the reason (the cycle rejects it and reports why)."""
    k = GoalKind(kind)
    try:
        if k == GoalKind.JOINTS:
            return GoalRequest(k, q=joint_goal_to_q(msg, robot.joint_names))
        accept = ("base_link",) if not robot.tf_prefix else ()
        return GoalRequest(k, pose=pose_stamped_to_matrix(msg, robot.base_frame, accept=accept))
    except PlsError as exc:
        return GoalRequest(k, error=str(exc))
