"""Core types -> messages. Every builder takes a message factory first (see :mod:`.factory`):
:func:`~pls_msgs_py.factory.as_factory` of None builds the rosidl-generated classes rclpy
publishes, of a rosbags typestore the dataclasses rosbags serializes.

Units: radians, metres, seconds.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pls_planner.replan.report import Level

from .errors import MessageError, NonFiniteError, ShapeError
from .factory import as_factory

__all__ = ["OK", "WARN", "ERROR", "STALE", "time_msg", "duration_msg", "header", "joint_state",
           "joint_trajectory", "hold_joint_trajectory", "pose_stamped", "marker_array", "diagnostic_status",
           "diagnostic_array", "planner_diagnostics", "diagnostic_values", "goal_status_array", "goal_statuses", "COLORS"]

OK, WARN, ERROR, STALE = Level.OK, Level.WARN, Level.ERROR, Level.STALE  # diagnostic_msgs/DiagnosticStatus levels

COLORS = {  # (r, g, b, a), as in the paper's Fig. 3
    "candidate": (0.3, 0.5, 1.0, 0.6),
    "subgoal": (1.0, 0.85, 0.0, 0.9),
    "path": (0.2, 0.8, 1.0, 1.0),
    "goal": (0.1, 0.8, 0.2, 0.9),
    "other": (1.0, 0.4, 0.7, 0.8),
}


def _split_s(t_s: float) -> tuple[int, int]:
    if not math.isfinite(t_s):
        raise NonFiniteError(f"time must be finite, got {t_s}")
    ns = int(round(t_s * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def time_msg(factory: Any, t_s: float = 0.0) -> Any:
    """builtin_interfaces/Time at ``t_s`` seconds (0: the zero stamp)."""
    sec, nsec = _split_s(t_s)
    return as_factory(factory)("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)


def time_msg_ns(factory: Any, t_ns: int) -> Any:
    """builtin_interfaces/Time of ``t_ns`` nanoseconds, exactly."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return as_factory(factory)("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)


def goal_results(factory: Any, results: Iterable[tuple[str, int, str, Mapping[str, Any]]], stamp_s: float = 0.0,
                 node_name: str = "pls_planner") -> Any:
    """diagnostic_msgs/DiagnosticArray with one status per goal, named ``<node_name>: goal <uuid
    hex>``, from ``(uuid hex, level, message, values)`` per goal."""
    f = as_factory(factory)
    return diagnostic_array(f, [diagnostic_status(f, level, f"{node_name}: goal {hx}", message, values,
                                                  hardware_id="ur10e") for hx, level, message, values in results],
                            stamp_s)


def duration_msg(factory: Any, t_s: float) -> Any:
    sec, nsec = _split_s(t_s)
    return as_factory(factory)("builtin_interfaces/msg/Duration", sec=sec, nanosec=nsec)


def header(factory: Any, frame_id: str = "", stamp_s: float = 0.0) -> Any:
    f = as_factory(factory)
    return f("std_msgs/msg/Header", stamp=time_msg(f, stamp_s), frame_id=frame_id)


def _vec(x: Any, n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ShapeError(f"{what}: expected {n} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{what}: must be finite, got {a.tolist()}")
    return a


def joint_state(factory: Any, names: Sequence[str], q: Any, v: Any = None, stamp_s: float = 0.0,
                frame_id: str = "") -> Any:
    """sensor_msgs/JointState with positions ``q`` and (optional) velocities ``v``."""
    f = as_factory(factory)
    n = len(names)
    kw = dict(header=header(f, frame_id, stamp_s), name=list(names), position=_vec(q, n, "q").tolist())
    if v is not None:
        kw["velocity"] = _vec(v, n, "v").tolist()
    return f("sensor_msgs/msg/JointState", **kw)


def _point(f: Any, q: np.ndarray, v: np.ndarray | None, a: np.ndarray | None, t: float) -> Any:
    kw = dict(positions=q.tolist(), time_from_start=duration_msg(f, t))
    if v is not None:
        kw["velocities"] = v.tolist()
    if a is not None:
        kw["accelerations"] = a.tolist()
    return f("trajectory_msgs/msg/JointTrajectoryPoint", **kw)


def joint_trajectory(factory: Any, traj: Any, joint_names: Sequence[str], current: Any = None,
                     frame_id: str = "", with_accelerations: bool = True, max_points: int = 0) -> Any:
    """trajectory_msgs/JointTrajectory from a :class:`~pls_planner.trajectory.Trajectory`-like
    object (``times_s`` (T,), ``positions`` (T, n), ``velocities`` (T, n), optional
    ``accelerations``).

    ``joint_names``: the controller's joint names, in the columns' order. The header stamp is
    zero (the controller starts it on receipt). The first point is the current state
    (``current`` (n,) when given, else ``traj.positions[0]``) at ``time_from_start`` 0; the last
    point has zero velocity (and acceleration). ``max_points`` > 0 keeps at most that many points
    (evenly in index, first and last kept). Raises ShapeError / NonFiniteError / MessageError on
    bad inputs (non-increasing times).
    """
    f = as_factory(factory)
    n = len(joint_names)
    t = np.asarray(traj.times_s, dtype=float).reshape(-1)
    pos = np.asarray(traj.positions, dtype=float)
    vel = np.asarray(traj.velocities, dtype=float)
    acc = getattr(traj, "accelerations", None)
    acc = np.asarray(acc, dtype=float) if (acc is not None and with_accelerations) else None
    if len(t) == 0 or pos.shape != (len(t), n) or vel.shape != (len(t), n) or (acc is not None and acc.shape != pos.shape):
        raise ShapeError(f"trajectory: expected (T,) times and (T, {n}) arrays, got {t.shape}, {pos.shape}, {vel.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
            and (acc is None or np.all(np.isfinite(acc)))):
        raise NonFiniteError("trajectory holds non-finite values")
    if abs(t[0]) > 1e-9 or np.any(np.diff(t) <= 0):
        raise MessageError("trajectory times must start at 0 and increase strictly")
    idx = np.arange(len(t))
    if max_points and len(t) > max_points >= 2:
        idx = np.unique(np.round(np.linspace(0, len(t) - 1, max_points)).astype(int))
    pts = []
    for k in idx:
        q = pos[k].copy()
        v = vel[k].copy()
        a = acc[k].copy() if acc is not None else None
        if k == 0 and current is not None:
            q = _vec(current, n, "current")
        if k == idx[-1]:
            v = np.zeros(n)
            a = np.zeros(n) if a is not None else None
        pts.append(_point(f, q, v, a, float(t[k])))
    return f("trajectory_msgs/msg/JointTrajectory", header=header(f, frame_id, 0.0),
             joint_names=list(joint_names), points=pts)


def hold_joint_trajectory(factory: Any, q: Any, joint_names: Sequence[str], time_from_start_s: float = 0.0,
                    frame_id: str = "") -> Any:
    """A one-point JointTrajectory: stay at ``q`` (the current state) with zero velocity, reached
    ``time_from_start_s`` after receipt. Header stamp zero."""
    f = as_factory(factory)
    n = len(joint_names)
    if not (math.isfinite(time_from_start_s) and time_from_start_s >= 0):
        raise MessageError(f"time_from_start_s must be >= 0, got {time_from_start_s}")
    pt = _point(f, _vec(q, n, "q"), np.zeros(n), np.zeros(n), float(time_from_start_s))
    return f("trajectory_msgs/msg/JointTrajectory", header=header(f, frame_id, 0.0),
             joint_names=list(joint_names), points=[pt])


def _pose(f: Any, xyz: Sequence[float] = (0.0, 0.0, 0.0), quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    x, y, z = (float(v) for v in xyz)
    qx, qy, qz, qw = (float(v) for v in quat_xyzw)
    return f("geometry_msgs/msg/Pose", position=f("geometry_msgs/msg/Point", x=x, y=y, z=z),
             orientation=f("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))


def pose_stamped(factory: Any, frame_id: str, xyz: Sequence[float], quat_xyzw: Sequence[float] = (0, 0, 0, 1),
                 stamp_s: float = 0.0) -> Any:
    f = as_factory(factory)
    return f("geometry_msgs/msg/PoseStamped", header=header(f, frame_id, stamp_s), pose=_pose(f, xyz, quat_xyzw))


def _points(f: Any, pts: Any, what: str) -> list:
    a = np.asarray(pts, dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{what}: points must be finite")
    return [f("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in a]


def _marker(f: Any, hdr: Any, ns: str, mid: int, mtype: int, scale: Sequence[float], color: Sequence[float],
            points: list | None = None, xyz: Sequence[float] = (0, 0, 0), action: int = 0, text: str = "") -> Any:
    r, g, b, a = (float(c) for c in color)
    kw = dict(header=hdr, ns=ns, id=int(mid), type=int(mtype), action=int(action), pose=_pose(f, xyz),
              scale=f("geometry_msgs/msg/Vector3", x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
              color=f("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a), text=text)
    if points is not None:
        kw["points"] = points
    return f("visualization_msgs/msg/Marker", **kw)


def marker_array(factory: Any, frame_id: str, stamp_s: float = 0.0, *, candidates: Any = None, subgoal_segments: Any = None,
            subgoal_tool: Any = None, tool_path: Any = None, goal_tool: Any = None, ns: str = "pls",
            clear: bool = True) -> Any:
    """visualization_msgs/MarkerArray of one planning cycle, in ``frame_id`` (the robot base).

    ``candidates``: (N, 3) tool positions of the CVAE candidates (sphere list); ``subgoal_segments``:
    (S, 2, 3) capsule axes of the robot at the chosen subgoal (line list, yellow) and
    ``subgoal_tool`` (3,) its tool position; ``tool_path``: (M, 3) planned tool path (line strip);
    ``goal_tool``: (3,) tool position at the goal. ``clear``: start with a DELETEALL marker so
    markers of earlier cycles vanish. Marker ids are fixed per role.
    """
    f = as_factory(factory)
    hdr = header(f, frame_id, stamp_s)
    out = []
    if clear:
        out.append(_marker(f, hdr, ns, 0, 0, (1, 1, 1), (0, 0, 0, 0), action=3))
    if candidates is not None and len(np.asarray(candidates).reshape(-1, 3)):
        out.append(_marker(f, hdr, ns, 1, 7, (0.03, 0.03, 0.03), COLORS["candidate"], _points(f, candidates, "candidates")))
    if subgoal_segments is not None and len(np.asarray(subgoal_segments).reshape(-1, 3)):
        out.append(_marker(f, hdr, ns, 2, 5, (0.04, 0.0, 0.0), COLORS["subgoal"],
                           _points(f, np.asarray(subgoal_segments).reshape(-1, 3), "subgoal_segments")))
    if subgoal_tool is not None:
        p = _vec(subgoal_tool, 3, "subgoal_tool")
        out.append(_marker(f, hdr, ns, 3, 2, (0.06, 0.06, 0.06), COLORS["subgoal"], xyz=p))
    if tool_path is not None and len(np.asarray(tool_path).reshape(-1, 3)) >= 2:
        out.append(_marker(f, hdr, ns, 4, 4, (0.01, 0.0, 0.0), COLORS["path"], _points(f, tool_path, "tool_path")))
    if goal_tool is not None:
        p = _vec(goal_tool, 3, "goal_tool")
        out.append(_marker(f, hdr, ns, 5, 2, (0.07, 0.07, 0.07), COLORS["goal"], xyz=p))
    return f("visualization_msgs/msg/MarkerArray", markers=out)


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in np.asarray(v).reshape(-1).tolist()) + "]"
    return str(v)


def diagnostic_status(factory: Any, level: int, name: str, message: str, values: Mapping[str, Any] | None = None,
                      hardware_id: str = "") -> Any:
    """diagnostic_msgs/DiagnosticStatus; ``level`` OK/WARN/ERROR/STALE (0..3); ``values`` become
    KeyValue pairs (floats with 6 significant digits, arrays as ``[a, b, ...]``)."""
    if int(level) not in (OK, WARN, ERROR, STALE):
        raise MessageError(f"diagnostic level must be 0..3, got {level}")
    f = as_factory(factory)
    kvs = [f("diagnostic_msgs/msg/KeyValue", key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
    return f("diagnostic_msgs/msg/DiagnosticStatus", level=int(level), name=name, message=message,
             hardware_id=hardware_id, values=kvs)


def diagnostic_array(factory: Any, statuses: Iterable[Any], stamp_s: float = 0.0) -> Any:
    f = as_factory(factory)
    return f("diagnostic_msgs/msg/DiagnosticArray", header=header(f, "", stamp_s), status=list(statuses))


def planner_diagnostics(factory: Any, level: int, message: str, *, cycle_ms: float, predicted_t95_s: float,
                        planning_time_s: float, stamp_s: float = 0.0, name: str = "pls_planner: planning",
                        hardware_id: str = "ur10e", extra: Mapping[str, Any] | None = None) -> Any:
    """The node's DiagnosticArray: one status with the cycle time [ms], the predicted t95 and the
    measured planning time [s] of the cycle's plan (nan when none), plus ``extra`` values."""
    values = {"cycle_ms": cycle_ms, "predicted_t95_s": predicted_t95_s, "planning_time_s": planning_time_s}
    values.update(extra or {})
    st = diagnostic_status(factory, level, name, message, values, hardware_id)
    return diagnostic_array(factory, [st], stamp_s)


def goal_status_array(factory: Any, goals: Iterable[tuple[bytes, float | int, int]], stamp_s: float = 0.0) -> Any:
    """action_msgs/GoalStatusArray from ``(uuid (16 bytes), stamp, status code)`` per goal (codes
    of action_msgs/GoalStatus); the stamp in seconds (float) or exactly in nanoseconds (int)."""
    f = as_factory(factory)
    out = []
    for uid, t_s, status in goals:
        b = bytes(uid)
        if len(b) != 16:
            raise ShapeError(f"goal uuid: expected 16 bytes, got {len(b)}")
        info = f("action_msgs/msg/GoalInfo", goal_id=f("unique_identifier_msgs/msg/UUID", uuid=np.frombuffer(b, np.uint8).copy()),
                 stamp=time_msg_ns(f, t_s) if isinstance(t_s, (int, np.integer)) else time_msg(f, t_s))
        out.append(f("action_msgs/msg/GoalStatus", goal_info=info, status=int(status)))
    return f("action_msgs/msg/GoalStatusArray", status_list=out)


def goal_statuses(msg: Any) -> list[tuple[str, int]]:
    """(uuid as hex, status code) per goal of an action_msgs/GoalStatusArray (either flavour)."""
    return [(bytes(bytearray(int(x) for x in st.goal_info.goal_id.uuid)).hex(), int(st.status)) for st in msg.status_list]


def diagnostic_values(status: Any) -> dict[str, str]:
    """KeyValue pairs of a DiagnosticStatus (either flavour) as a dict."""
    return {str(kv.key): str(kv.value) for kv in status.values}
