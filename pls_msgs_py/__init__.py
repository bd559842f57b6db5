"""ROS message adapters <-> core types, duck-typed: they work on rclpy message objects and on
rosbags message objects alike, and never import rclpy.

- :mod:`.convert`: messages -> numpy (joint states by name with tf_prefix, goal poses in the base
  frame, goal joints, trajectories);
- :mod:`.decoder`: joint states decoded at a bounded cost per message (the name lookup cached by
  the message's list of names);
- :mod:`.build`: numpy / core types -> messages through a factory (JointTrajectory segments and
  holds, MarkerArray, DiagnosticArray, GoalStatusArray, JointState, PoseStamped);
- :mod:`.factory`: the factories (rosidl-generated classes or a rosbags typestore);
- :mod:`.to_core`: messages -> the replanning core's inputs (joint states, goal requests).
"""

from .build import (ERROR, OK, STALE, WARN, diagnostic_array, diagnostic_status, diagnostic_values,
                    goal_results, goal_status_array, goal_statuses, hold_joint_trajectory, joint_state, joint_trajectory, marker_array, planner_diagnostics,
                    pose_stamped)
from .convert import (JointSample, misnamed_arm_joints, joint_goal_to_q, joint_state_sample, joint_state_to_q,
                      pose_stamped_to_matrix, pose_stamped_to_se3, pose_to_matrix, prefixed, stamp_to_s,
                      trajectory_points)
from .decoder import JointStateDecoder
from .errors import FrameError, MessageError
from .factory import GeneratedFactory, RosbagsFactory, as_factory, byte_value, msgtype_of
from .to_core import StateFeed, deliver_joint_state, goal_request

__all__ = [
    "OK", "WARN", "ERROR", "STALE", "diagnostic_array", "diagnostic_status", "diagnostic_values",
    "goal_results", "goal_status_array", "goal_statuses", "hold_joint_trajectory", "joint_state", "joint_trajectory", "marker_array",
    "planner_diagnostics", "pose_stamped", "JointSample", "JointStateDecoder", "misnamed_arm_joints", "joint_goal_to_q",
    "joint_state_sample", "joint_state_to_q", "pose_stamped_to_matrix",
    "pose_stamped_to_se3", "pose_to_matrix", "prefixed", "stamp_to_s", "trajectory_points",
    "FrameError", "MessageError", "GeneratedFactory", "RosbagsFactory", "as_factory", "byte_value", "msgtype_of",
    "StateFeed", "deliver_joint_state", "goal_request",
]
