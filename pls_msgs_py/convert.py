"""Messages -> core types. Duck-typed: read attributes only (``msg.name``, ``msg.position``,
``msg.header.stamp.sec``...), so rclpy and rosbags messages both work.

Units: radians, metres, seconds. Joint vectors come back in the order of ``joint_names``
(the robot's, usually ``Robot.joint_names``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import FrameError, MessageError, NonFiniteError, ShapeError, UnknownJointError

__all__ = ["JointSample", "misnamed_arm_joints", "stamp_to_s", "joint_state_to_q", "joint_state_sample", "joint_goal_to_q",
           "pose_to_matrix", "pose_stamped_to_matrix", "pose_stamped_to_se3", "prefixed",
           "trajectory_points"]


def prefixed(joint_names: Sequence[str], tf_prefix: str) -> tuple[str, ...]:
    """``tf_prefix`` put before each name that does not carry it yet."""
    return tuple(n if (tf_prefix and n.startswith(tf_prefix)) else tf_prefix + n for n in joint_names)


def stamp_to_s(stamp: Any) -> float:
    """builtin_interfaces/Time (or Duration) -> seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _select(msg: Any, field: str, names: Sequence[str], required: bool, what: str) -> np.ndarray | None:
    msg_names = list(msg.name)
    values = np.asarray(getattr(msg, field), dtype=float).reshape(-1)
    if len(values) == 0 and not required:
        return None
    if len(values) != len(msg_names):
        raise MessageError(f"{what}: {len(msg_names)} names but {len(values)} {field} values")
    lookup: dict[str, int] = {}
    for i, n in enumerate(msg_names):
        if n in lookup:
            raise MessageError(f"{what}: joint {n!r} appears twice")
        lookup[n] = i
    missing = [n for n in names if n not in lookup]
    if missing:
        raise UnknownJointError(f"{what}: missing joint(s) {missing}; the message has {msg_names}")
    out = values[[lookup[n] for n in names]]
    if not np.all(np.isfinite(out)):
        bad = [n for n, v in zip(names, out) if not math.isfinite(v)]
        raise NonFiniteError(f"{what}: {field} of {bad} is not finite: {out.tolist()}")
    return out


def joint_state_to_q(msg: Any, joint_names: Sequence[str], tf_prefix: str = "", what: str = "joint_states") -> np.ndarray:
    """sensor_msgs/JointState -> (len(joint_names),) positions [rad], picked by name.

    ``joint_names``: the wanted joints without or with ``tf_prefix`` (the prefix is added when
    missing). Other joints in the message (another arm's, a gripper's) are ignored. Raises
    :class:`UnknownJointError` when a wanted joint is missing, :class:`NonFiniteError` on NaN/inf,
    :class:`MessageError` when names and positions differ in length or a name repeats.
    """
    return _select(msg, "position", prefixed(joint_names, tf_prefix), True, what)


@dataclass(frozen=True)
class JointSample:
    """One joint state: ``stamp_s`` header time [s] (0 when unstamped), ``q`` (n,) [rad],
    ``v`` (n,) [rad/s] or None when the message carries no velocities."""

    stamp_s: float
    q: np.ndarray
    v: np.ndarray | None


ARM_JOINT_STEMS = ("shoulder_", "elbow_", "wrist_")  # what a UR arm joint's name starts with, after its prefix


def misnamed_arm_joints(msg_names: Sequence[str], joint_names: Sequence[str], tf_prefix: str = "") -> list[str]:
    """Names in a message that claim to be a joint of this arm -- ``tf_prefix`` followed by an
    arm joint stem (``shoulder_``, ``elbow_``, ``wrist_``) -- but are not one of
    ``joint_names``: misspelt or unknown joints of our arm. Other arms' joints (another prefix)
    and other devices' joints (a gripper's) are not ours and not listed."""
    want = set(prefixed(joint_names, tf_prefix))
    out = []
    for n in msg_names:
        n = str(n)
        if n in want or not n.startswith(tf_prefix):
            continue
        if n[len(tf_prefix):].startswith(ARM_JOINT_STEMS):
            out.append(n)
    return out


def joint_state_sample(msg: Any, joint_names: Sequence[str], tf_prefix: str = "",
                       what: str = "joint_states", strict: bool = False) -> JointSample:
    """Positions and (when present) velocities of ``joint_names`` with the header stamp.
    ``strict``: also raise :class:`UnknownJointError` when the message names an unknown joint of
    this arm (see :func:`misnamed_arm_joints`)."""
    names = prefixed(joint_names, tf_prefix)
    if strict:
        bad = misnamed_arm_joints(list(msg.name), names, tf_prefix)
        if bad:
            raise UnknownJointError(f"{what}: unknown joint(s) {bad} of this arm; expected {list(names)}")
    q = _select(msg, "position", names, True, what)
    try:
        v = _select(msg, "velocity", names, False, what)
    except MessageError:
        v = None  # a velocity array of the wrong length: treat as absent
    return JointSample(stamp_to_s(msg.header.stamp), q, v)


def joint_goal_to_q(msg: Any, joint_names: Sequence[str], tf_prefix: str = "") -> np.ndarray:
    """A goal given as sensor_msgs/JointState -> (n,) [rad]; every joint must be named."""
    return _select(msg, "position", prefixed(joint_names, tf_prefix), True, "goal_joints")


def pose_to_matrix(pose: Any) -> np.ndarray:
    """geometry_msgs/Pose -> (4, 4) homogeneous matrix; the quaternion is normalized."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=float)
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], dtype=float)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise NonFiniteError(f"pose must be finite, got position {p.tolist()} orientation {q.tolist()}")
    n = float(np.linalg.norm(q))
    if n < 1e-6:
        raise MessageError("pose: the orientation quaternion has zero norm")
    x, y, z, w = q / n
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = p
    return m


def pose_stamped_to_matrix(msg: Any, base_frame: str, accept: Sequence[str] = ()) -> np.ndarray:
    """geometry_msgs/PoseStamped -> (4, 4) pose in ``base_frame``.

    The message must be stamped in ``base_frame`` (or one of ``accept``, frames known to
    coincide with it); no TF lookup is done, so any other frame (an empty one included) raises
    :class:`FrameError`.
    """
    frame = str(msg.header.frame_id).lstrip("/")
    allowed = {base_frame.lstrip("/"), *(a.lstrip("/") for a in accept)}
    if frame not in allowed:
        raise FrameError(f"goal pose is in frame {frame!r}; expected {sorted(allowed)} (no TF lookup is done)")
    return pose_to_matrix(msg.pose)


def trajectory_points(msg: Any, joint_names: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """trajectory_msgs/JointTrajectory -> (times (P,) [s], positions (P, n), velocities (P, n) or
    None), columns in the order of ``joint_names`` (default: the message's)."""
    names = list(msg.joint_names)
    order = list(range(len(names)))
    if joint_names is not None:
        lookup = {n: i for i, n in enumerate(names)}
        missing = [n for n in joint_names if n not in lookup]
        if missing:
            raise UnknownJointError(f"trajectory: missing joint(s) {missing}; it has {names}")
        order = [lookup[n] for n in joint_names]
    pts = list(msg.points)
    if not pts:
        raise ShapeError("trajectory has no points")
    times = np.array([stamp_to_s(p.time_from_start) for p in pts])
    pos = np.empty((len(pts), len(order)))
    vel = np.empty_like(pos)
    has_vel = True
    for k, p in enumerate(pts):
        a = np.asarray(p.positions, dtype=float)
        if a.shape != (len(names),):
            raise MessageError(f"trajectory point {k}: {a.size} positions for {len(names)} joints")
        pos[k] = a[order]
        v = np.asarray(p.velocities, dtype=float)
        if v.size == len(names):
            vel[k] = v[order]
        else:
            has_vel = False
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(pos)) and (not has_vel or np.all(np.isfinite(vel)))):
        raise NonFiniteError("trajectory holds non-finite values")
    return times, pos, (vel if has_vel else None)


def pose_stamped_to_se3(msg: Any, base_frame: str, accept: Sequence[str] = ()):
    """As :func:`pose_stamped_to_matrix`, as a ``pinocchio.SE3`` (what the IK takes)."""
    import pinocchio as pin

    m = pose_stamped_to_matrix(msg, base_frame, accept)
    return pin.SE3(m[:3, :3].copy(), m[:3, 3].copy())
