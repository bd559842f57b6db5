"""pls_msgs_py: every converter and builder on both message flavours (the rosidl-generated
classes rclpy publishes, and rosbags typestore dataclasses), plus cross-flavour wire checks."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_msgs_py import FrameError, MessageError
from pls_planner.config import TrajectoryConfig
from pls_planner.errors import NonFiniteError, PlsError, ShapeError, UnknownJointError
from pls_planner.robot import UR_JOINTS
from pls_planner.trajectory import time_parameterize

ROOT = Path(__file__).resolve().parent.parent
OTHER = tuple("other_" + n for n in UR_JOINTS)


@pytest.fixture(scope="module")
def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(params=["rclpy", "rosbags"])
def flavour(request, typestore):
    """(name, factory): messages are built natively (not with the builders under test) for the
    converter tests: the generated classes' own constructors, or the rosbags factory."""
    return request.param, (pm.as_factory(None) if request.param == "rclpy" else pm.as_factory(typestore))


def native_joint_state(flavour, names, pos, vel=(), stamp=(0, 0)):
    name, f = flavour
    if name == "rclpy":
        from builtin_interfaces.msg import Time
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Header

        m = JointState(header=Header(stamp=Time(sec=stamp[0], nanosec=stamp[1])))
        m.name = list(names)
        m.position = [float(v) for v in pos]
        m.velocity = [float(v) for v in vel]
        return m
    return f("sensor_msgs/msg/JointState",
             header=f("std_msgs/msg/Header", stamp=f("builtin_interfaces/msg/Time", sec=stamp[0], nanosec=stamp[1])),
             name=list(names), position=list(pos), velocity=list(vel))


def native_pose(flavour, frame, xyz, quat):
    name, f = flavour
    if name == "rclpy":
        from geometry_msgs.msg import PoseStamped

        m = PoseStamped()
        m.header.frame_id = frame
        m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, xyz)
        (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w) = map(float, quat)
        return m
    return pm.pose_stamped(f, frame, xyz, quat)


def serialize(flavour_name, msg, typestore):
    if flavour_name == "rclpy":
        from rclpy.serialization import serialize_message

        return serialize_message(msg)
    return bytes(typestore.serialize_cdr(msg, msg.__msgtype__))


def to_other_flavour(flavour_name, msg, typestore):
    """Serialize with one flavour's library, deserialize with the other's."""
    data = serialize(flavour_name, msg, typestore)
    if flavour_name == "rclpy":
        from pls_planner.ros.bags import deserialize  # rosbags, tolerant of Fast CDR's end padding

        return deserialize(data, pm.msgtype_of(msg))
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, pm.GeneratedFactory().cls(msg.__msgtype__))


# -- joint states ---------------------------------------------------------------------------------
def test_joint_state_picks_joints_by_name_among_other_arms(flavour):
    q = np.array([0.1, -1.2, 1.3, -0.4, 0.5, 2.6])
    names = list(UR_JOINTS) + list(OTHER)
    pos = list(q) + [9.0] * 6
    order = np.random.default_rng(0).permutation(12)
    msg = native_joint_state(flavour, [names[i] for i in order], [pos[i] for i in order])
    assert np.allclose(pm.joint_state_to_q(msg, UR_JOINTS), q)
    assert np.allclose(pm.joint_state_to_q(msg, UR_JOINTS, tf_prefix="other_"), 9.0)


def test_joint_state_with_tf_prefix(flavour):
    q = np.arange(6) * 0.1
    msg = native_joint_state(flavour, ["left_" + n for n in UR_JOINTS], q, vel=q * 2, stamp=(12, 500_000_000))
    assert np.allclose(pm.joint_state_to_q(msg, UR_JOINTS, "left_"), q)
    assert np.allclose(pm.joint_state_to_q(msg, ["left_" + n for n in UR_JOINTS], "left_"), q)  # prefix not doubled
    s = pm.joint_state_sample(msg, UR_JOINTS, "left_")
    assert s.stamp_s == pytest.approx(12.5)
    assert np.allclose(s.v, q * 2)
    with pytest.raises(UnknownJointError, match="missing joint"):
        pm.joint_state_to_q(msg, UR_JOINTS)  # without the prefix: not ours


def test_joint_state_sample_without_velocities(flavour):
    s = pm.joint_state_sample(native_joint_state(flavour, UR_JOINTS, np.zeros(6)), UR_JOINTS)
    assert s.v is None and s.stamp_s == 0.0


@pytest.mark.parametrize("bad, err", [(math.nan, NonFiniteError), (math.inf, NonFiniteError), (-math.inf, NonFiniteError)])
def test_joint_state_non_finite_rejected(flavour, bad, err):
    pos = [0.0] * 6
    pos[3] = bad
    with pytest.raises(err, match="wrist_1_joint"):
        pm.joint_state_to_q(native_joint_state(flavour, UR_JOINTS, pos), UR_JOINTS)


def test_joint_state_missing_and_malformed(flavour):
    with pytest.raises(UnknownJointError, match="wrist_3_joint"):
        pm.joint_state_to_q(native_joint_state(flavour, UR_JOINTS[:5], np.zeros(5)), UR_JOINTS)
    with pytest.raises(MessageError, match="6 names but 5"):
        pm.joint_state_to_q(native_joint_state(flavour, UR_JOINTS, np.zeros(5)), UR_JOINTS)
    with pytest.raises(MessageError, match="twice"):
        pm.joint_state_to_q(native_joint_state(flavour, list(UR_JOINTS) + [UR_JOINTS[0]], np.zeros(7)), UR_JOINTS)
    # every error is a typed PlsError
    assert issubclass(MessageError, PlsError) and issubclass(FrameError, PlsError)


def test_joint_goal(flavour):
    q = np.array([1.0, -1.0, 0.5, 0.0, 0.2, -0.3])
    msg = native_joint_state(flavour, list(reversed(UR_JOINTS)), q[::-1])
    assert np.allclose(pm.joint_goal_to_q(msg, UR_JOINTS), q)


# -- poses ----------------------------------------------------------------------------------------
def test_pose_stamped_in_base_frame_matches_fk(flavour, robot):
    import pinocchio as pin

    q = np.array([0.3, -1.1, 1.4, -1.9, -1.5, 0.4])
    T = robot.fk(q)
    quat = pin.Quaternion(T[:3, :3])
    msg = native_pose(flavour, "base_link", T[:3, 3], [quat.x, quat.y, quat.z, quat.w])
    assert np.allclose(pm.pose_stamped_to_matrix(msg, robot.base_frame), T, atol=1e-9)
    se3 = pm.pose_stamped_to_se3(msg, robot.base_frame)
    assert np.allclose(se3.homogeneous, T, atol=1e-9)
    # a leading slash is the same frame; an unnormalized quaternion is normalized
    msg2 = native_pose(flavour, "/base_link", T[:3, 3], [2 * quat.x, 2 * quat.y, 2 * quat.z, 2 * quat.w])
    assert np.allclose(pm.pose_stamped_to_matrix(msg2, "base_link"), T, atol=1e-9)


@pytest.mark.parametrize("frame", ["tool0", "world", "", "other_base_link"])
def test_pose_in_another_frame_rejected(flavour, frame):
    with pytest.raises(FrameError, match="frame"):
        pm.pose_stamped_to_matrix(native_pose(flavour, frame, [0.5, 0, 0.5], [0, 0, 0, 1]), "base_link")


def test_pose_bad_values(flavour):
    with pytest.raises(MessageError, match="zero norm"):
        pm.pose_stamped_to_matrix(native_pose(flavour, "base_link", [0.5, 0, 0.5], [0, 0, 0, 0]), "base_link")
    with pytest.raises(NonFiniteError):
        pm.pose_stamped_to_matrix(native_pose(flavour, "base_link", [math.nan, 0, 0.5], [0, 0, 0, 1]), "base_link")


# -- builders -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trajectory(robot):
    path = np.array([[0.0, -1.57, 1.57, -1.57, -1.57, 0.0], [0.8, -1.2, 1.2, -1.57, -1.57, 0.3],
                     [1.0, -1.0, 1.0, -1.2, -1.57, 0.3]])
    return time_parameterize(path, robot.velocity_limits, TrajectoryConfig())


def test_joint_trajectory_segment(flavour, trajectory, typestore, robot):
    name, f = flavour
    names = tuple("ctrl_" + n for n in UR_JOINTS)
    current = trajectory.positions[0] + 1e-4
    msg = pm.joint_trajectory(f, trajectory, names, current=current)
    assert list(msg.joint_names) == list(names)
    assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0
    times, pos, vel = pm.trajectory_points(msg, names)
    assert len(times) == len(trajectory)
    assert np.allclose(times, trajectory.times_s, atol=1e-9)
    assert np.all(np.diff(times) > 0) and times[0] == 0.0
    assert np.allclose(pos[0], current) and np.allclose(pos[1:], trajectory.positions[1:])
    assert np.allclose(vel[-1], 0.0) and np.allclose(pos[-1], [1.0, -1.0, 1.0, -1.2, -1.57, 0.3])
    assert np.all(np.abs(vel) <= robot.velocity_limits * (1 + 1e-9))
    assert np.allclose(np.asarray(msg.points[-1].accelerations, dtype=float), 0.0)
    # the same message over the wire into the other flavour
    back = to_other_flavour(name, msg, typestore)
    t2, p2, v2 = pm.trajectory_points(back, names)
    assert np.array_equal(t2, times) and np.array_equal(p2, pos) and np.array_equal(v2, vel)


def test_joint_trajectory_decimation_and_errors(flavour, trajectory):
    _, f = flavour
    msg = pm.joint_trajectory(f, trajectory, UR_JOINTS, max_points=10)
    times, pos, vel = pm.trajectory_points(msg)
    assert len(times) == 10 and times[-1] == pytest.approx(trajectory.duration_s)
    assert np.allclose(pos[-1], trajectory.positions[-1]) and np.allclose(vel[-1], 0)

    class Bad:
        times_s = np.array([0.0, 0.1])
        positions = np.array([[0.0] * 6, [math.nan] * 6])
        velocities = np.zeros((2, 6))

    with pytest.raises(NonFiniteError):
        pm.joint_trajectory(f, Bad, UR_JOINTS)
    Bad.positions = np.zeros((2, 5))
    with pytest.raises(ShapeError):
        pm.joint_trajectory(f, Bad, UR_JOINTS)
    Bad.positions = np.zeros((2, 6))
    Bad.times_s = np.array([0.0, 0.0])
    with pytest.raises(MessageError, match="increase"):
        pm.joint_trajectory(f, Bad, UR_JOINTS)


def test_hold_joint_trajectory(flavour, typestore):
    name, f = flavour
    q = np.array([0.1, -1.0, 1.1, -1.5, -1.5, 0.2])
    msg = pm.hold_joint_trajectory(f, q, UR_JOINTS, time_from_start_s=0.1)
    assert len(msg.points) == 1
    p = msg.points[0]
    assert np.allclose(np.asarray(p.positions, dtype=float), q)
    assert np.allclose(np.asarray(p.velocities, dtype=float), 0.0)
    assert pm.stamp_to_s(p.time_from_start) == pytest.approx(0.1)
    assert pm.stamp_to_s(msg.header.stamp) == 0.0
    back = to_other_flavour(name, msg, typestore)
    assert np.allclose(np.asarray(back.points[0].positions, dtype=float), q)
    with pytest.raises(NonFiniteError):
        pm.hold_joint_trajectory(f, [math.nan] * 6, UR_JOINTS)


def test_markers(flavour, typestore):
    name, f = flavour
    rng = np.random.default_rng(1)
    msg = pm.marker_array(f, "base_link", 5.25, candidates=rng.normal(size=(7, 3)), subgoal_segments=rng.normal(size=(10, 2, 3)),
                     subgoal_tool=[0.1, 0.2, 0.3], tool_path=rng.normal(size=(12, 3)), goal_tool=[0.5, 0.5, 0.2])
    ms = list(msg.markers)
    assert [m.action for m in ms] == [3, 0, 0, 0, 0, 0]  # DELETEALL first
    assert [m.type for m in ms[1:]] == [7, 5, 2, 4, 2]  # sphere list, line list, sphere, line strip, sphere
    assert [len(m.points) for m in ms[1:]] == [7, 20, 0, 12, 0]
    assert len({m.id for m in ms[1:]}) == 5
    assert all(m.header.frame_id == "base_link" and pm.stamp_to_s(m.header.stamp) == pytest.approx(5.25) for m in ms)
    assert ms[3].pose.position.x == pytest.approx(0.1) and ms[3].pose.orientation.w == 1.0
    back = to_other_flavour(name, msg, typestore)
    assert [len(m.points) for m in back.markers] == [0, 7, 20, 0, 12, 0]
    empty = pm.marker_array(f, "base_link", 0.0)
    assert len(empty.markers) == 1


def test_diagnostics(flavour, typestore):
    name, f = flavour
    msg = pm.planner_diagnostics(f, pm.WARN, "predicted collision", cycle_ms=12.5, predicted_t95_s=0.031,
                                 planning_time_s=math.nan, stamp_s=100.5, extra={"target": np.array([0.1, 0.2]),
                                                                                 "goal_reached": False})
    st = msg.status[0]
    assert pm.byte_value(st.level) == 1 and st.message == "predicted collision"
    vals = pm.diagnostic_values(st)
    assert vals == {"cycle_ms": "12.5", "predicted_t95_s": "0.031", "planning_time_s": "nan",
                    "target": "[0.1, 0.2]", "goal_reached": "false"}
    assert pm.stamp_to_s(msg.header.stamp) == pytest.approx(100.5)
    back = to_other_flavour(name, msg, typestore)
    assert pm.byte_value(back.status[0].level) == 1 and pm.diagnostic_values(back.status[0]) == vals
    with pytest.raises(MessageError):
        pm.diagnostic_status(f, 7, "x", "y")


def test_joint_state_builder_roundtrip(flavour, typestore):
    name, f = flavour
    msg = pm.joint_state(f, OTHER, np.arange(6.0), np.ones(6), stamp_s=3.25)
    back = to_other_flavour(name, msg, typestore)
    s = pm.joint_state_sample(back, UR_JOINTS, "other_")
    assert np.allclose(s.q, np.arange(6.0)) and np.allclose(s.v, 1.0) and s.stamp_s == pytest.approx(3.25)


def test_factories(typestore):
    f = pm.as_factory(typestore)
    assert pm.msgtype_of(f("std_msgs/msg/Header")) == "std_msgs/msg/Header"
    from std_msgs.msg import Header

    assert pm.msgtype_of(Header()) == "std_msgs/msg/Header"
    with pytest.raises(ValueError, match="unknown field"):
        f("std_msgs/msg/Header", frame="x")
    with pytest.raises(ValueError, match="pkg/msg/Name"):
        f("Header")
    # a mapping of classes works as a factory too
    g = pm.as_factory({"std_msgs/msg/Header": Header})
    assert isinstance(pm.build.header(g, "base", 1.0), Header)
    # and a message class stands for its flavour
    from trajectory_msgs.msg import JointTrajectory

    assert isinstance(pm.hold_joint_trajectory(JointTrajectory, np.zeros(6), UR_JOINTS), JointTrajectory)
    rb = pm.hold_joint_trajectory(typestore.types["trajectory_msgs/msg/JointTrajectory"], np.zeros(6), UR_JOINTS)
    assert rb.__msgtype__ == "trajectory_msgs/msg/JointTrajectory" and len(rb.points) == 1
    with pytest.raises(TypeError):
        pm.as_factory(int)


def test_pls_msgs_py_never_imports_rclpy():
    code = ("import sys, pls_msgs_py, pls_msgs_py.build, pls_msgs_py.convert, pls_msgs_py.factory\n"
            "import pls_msgs_py as pm\n"
            "pm.joint_trajectory(None, type('T', (), {'times_s': [0.0], 'positions': [[0.0]*6], 'velocities': [[0.0]*6]}),"
            " ['a','b','c','d','e','f'])\n"
            "print('RCLPY', sorted(k for k in sys.modules if k == 'rclpy' or k.startswith('rclpy.')))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "RCLPY []" in out.stdout


# -- property-based: thousands of random and malformed messages -------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
_NAME_POOL = list(UR_JOINTS) + list(OTHER) + ["finger_joint", "elbow_jiont", "wrist_4_joint", "shoulder_pan",
                                               "left_" + UR_JOINTS[0], "", "élan"]
_PROP = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def _joint_states(draw):
    names = draw(st.lists(st.one_of(st.sampled_from(_NAME_POOL), st.text(max_size=12)), max_size=14))
    if draw(st.booleans()):  # most messages carry our joints (among others), maybe broken
        names = draw(st.permutations(list(UR_JOINTS) + names[:6]))
    n = len(names) + draw(st.sampled_from([0, 0, 0, -1, 1]))
    pos = draw(st.lists(st.one_of(st.floats(-7, 7), _ANY_FLOAT), min_size=max(0, n), max_size=max(0, n)))
    vel = draw(st.one_of(st.just([]), st.lists(_ANY_FLOAT, min_size=len(names), max_size=len(names))))
    return native_joint_state(("rclpy", None), names, pos, vel, stamp=(draw(st.integers(0, 2**31 - 1)), 0))


@_PROP
@given(msg=_joint_states(), strict=st.booleans())
def test_property_joint_state_sample_returns_our_joints_or_a_typed_error(msg, strict):
    """Any JointState: either our six positions, finite and by name, or a typed PlsError."""
    try:
        s = pm.joint_state_sample(msg, UR_JOINTS, strict=strict)
    except PlsError as exc:
        assert str(exc)
        return
    names, pos = list(msg.name), list(msg.position)
    assert s.q.shape == (6,) and np.all(np.isfinite(s.q))
    assert all(names.count(n) == 1 for n in UR_JOINTS) and len(names) == len(pos)
    assert np.array_equal(s.q, [pos[names.index(n)] for n in UR_JOINTS])
    if strict:
        assert not pm.misnamed_arm_joints(names, UR_JOINTS)
    if s.v is not None:
        assert s.v.shape == (6,) and np.all(np.isfinite(s.v))


def _outcome(fn):
    try:
        s = fn()
    except PlsError as exc:
        return type(exc), str(exc)
    return s.stamp_s, s.q.tolist(), None if s.v is None else s.v.tolist()


@_PROP
@given(msg=_joint_states(), frame=st.text(max_size=9), extra=st.integers(0, 3))
def test_property_cached_decoder_matches_joint_state_sample(msg, frame, extra):
    """JointStateDecoder, on the message object and on its serialized bytes (as a raw
    subscription gets them), gives what joint_state_sample(strict=True) gives: the same values
    or the same typed error -- for the first message with these names and from its cache."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    msg.header.frame_id = frame
    msg.header.stamp.nanosec = 123456789
    msg.effort = [0.5] * extra
    want = _outcome(lambda: pm.joint_state_sample(msg, UR_JOINTS, strict=True))
    raw = serialize_message(msg)
    # what a subscriber gets (a name is a C string on the wire: it ends at a NUL)
    want_wire = _outcome(lambda: pm.joint_state_sample(deserialize_message(raw, JointState), UR_JOINTS, strict=True))
    dec, dec_cdr = pm.JointStateDecoder(UR_JOINTS), pm.JointStateDecoder(UR_JOINTS)
    for _ in range(2):  # the second time from the cache
        assert _outcome(lambda: dec.decode(msg)) == want
        assert _outcome(lambda: dec_cdr.decode_cdr(raw)) == want_wire
    assert dec.layouts_built == 1 and dec_cdr.layouts_built == 1


def test_decoder_looks_names_up_once_per_list_of_names():
    """5,000 other joints: the names are looked up once; later messages with the same names
    (new objects, new bytes) reuse that; a message with other names gets its own lookup."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    names = [f"device_{i}_joint" for i in range(5000)] + list(reversed(UR_JOINTS))
    dec = pm.JointStateDecoder(UR_JOINTS)
    for k in range(3):
        m = JointState(name=list(names), position=[0.0] * 5000 + [k + 0.1 * j for j in range(6)][::-1])
        for s in (dec.decode(m), dec.decode_cdr(serialize_message(m))):
            assert np.allclose(s.q, [k + 0.1 * j for j in range(6)]) and s.v is None
    assert dec.layouts_built == 2  # one for the objects, one for the bytes
    m = JointState(name=list(UR_JOINTS), position=[0.0] * 6)
    dec.decode(m)
    assert dec.layouts_built == 3


@_PROP
@given(frame=st.sampled_from(["base_link", "/base_link", "world", "", "tool0"]),
       xyz=st.lists(st.one_of(st.floats(-5, 5), _ANY_FLOAT), min_size=3, max_size=3),
       quat=st.lists(st.one_of(st.floats(-1, 1), _ANY_FLOAT), min_size=4, max_size=4))
def test_property_pose_is_a_rigid_transform_in_the_base_frame_or_a_typed_error(frame, xyz, quat):
    msg = native_pose(("rclpy", None), frame, xyz, quat)
    try:
        m = pm.pose_stamped_to_matrix(msg, "base_link")
    except PlsError as exc:
        assert str(exc)
        return
    assert frame.lstrip("/") == "base_link"
    assert np.all(np.isfinite(m)) and np.allclose(m[:3, 3], xyz) and np.allclose(m[3], [0, 0, 0, 1])
    r = m[:3, :3]
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-6) and np.linalg.det(r) == pytest.approx(1.0, abs=1e-6)


@_PROP
@given(steps=st.lists(st.floats(1e-3, 0.5), min_size=1, max_size=30), data=st.data())
def test_property_trajectory_round_trip(robot, steps, data):
    """Any valid segment built into a JointTrajectory reads back the same, both flavours alike."""
    from pls_planner.trajectory import Trajectory

    t = np.concatenate([[0.0], np.cumsum(steps)])
    k = len(t)
    pos = np.array(data.draw(st.lists(st.lists(st.floats(-6.2, 6.2), min_size=6, max_size=6), min_size=k, max_size=k)))
    vel = np.array(data.draw(st.lists(st.lists(st.floats(-3, 3), min_size=6, max_size=6), min_size=k, max_size=k)))
    vel[-1] = 0.0
    traj = Trajectory(t, pos, vel, np.zeros_like(pos))
    msg = pm.joint_trajectory(pm.as_factory(None), traj, UR_JOINTS)
    times, p, v = pm.trajectory_points(msg, list(reversed(UR_JOINTS)))
    assert np.allclose(times, t, atol=1e-9) and np.array_equal(p, pos[:, ::-1]) and np.array_equal(v, vel[:, ::-1])


@_PROP
@given(n_names=st.integers(0, 8), points=st.lists(st.tuples(st.floats(-1, 5), st.lists(_ANY_FLOAT, max_size=8),
                                                           st.lists(_ANY_FLOAT, max_size=8)), max_size=6))
def test_property_malformed_trajectory_messages_give_a_typed_error(n_names, points):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from builtin_interfaces.msg import Duration

    msg = JointTrajectory(joint_names=list(UR_JOINTS[:n_names]) + ["extra_%d" % i for i in range(max(0, n_names - 6))])
    for t, p, v in points:
        sec = math.floor(t)
        msg.points.append(JointTrajectoryPoint(positions=p, velocities=v, time_from_start=Duration(
            sec=int(sec), nanosec=int((t - sec) * 1e9) % 1_000_000_000)))
    try:
        times, pos, vel = pm.trajectory_points(msg)
    except PlsError as exc:
        assert str(exc)
        return
    assert np.all(np.isfinite(times)) and np.all(np.isfinite(pos)) and pos.shape == (len(points), len(msg.joint_names))
    assert vel is None or np.all(np.isfinite(vel))
