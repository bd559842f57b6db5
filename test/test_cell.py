"""The node in a real cell, over DDS: its console script as its own process (shipped parameter
file, plus the overrides a test names), beside the simulated driver (here, so that a test can
switch its controller off and on) and a probe that plays the other arm (standing, out of the
way) and sends goals. A client finds its goal by its stamp and reads its result; a protective
stop aborts the goal and nothing moves when the controller returns; idle evasion does what its
parameter says; the driver's rates arrive."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.config import default_config_path
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc

TRAJ_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"
F = pm.as_factory(None)


class Cell:
    """The node process, the driver (in this process), and the probe's publishers and collectors."""

    def __init__(self, ros, logs: Path, params: dict[str, str] | None = None, other_rate_hz: float = 125.0,
                 driver_params: dict | None = None):
        from action_msgs.msg import GoalStatusArray
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from pls_planner.ros.node import CYCLE_TOPIC, GOAL_STATUS_TOPIC, LATCHED
        from pls_planner.ros.sim import SimDriver
        from pls_planner.lab.bench.ros.testing import Collector, NodeProcess, console_script

        env = {**os.environ, **ros.env, "RCUTILS_COLORIZED_OUTPUT": "0"}
        env.pop("ROS_LOCALHOST_ONLY", None)
        self.ros = ros
        self.driver = ros.add(SimDriver(parameter_overrides=[
            Parameter("initial_positions", value=[float(v) for v in sc.G_START])]
            + [Parameter(k, value=v) for k, v in (driver_params or {}).items()], context=ros.context))
        self.probe = ros.node("cell_probe")
        self.traj = Collector(self.probe, JointTrajectory, TRAJ_TOPIC, depth=500)
        self.cycle = Collector(self.probe, DiagnosticArray, CYCLE_TOPIC, depth=2000)
        self.diagnostics = Collector(self.probe, DiagnosticArray, "/diagnostics", depth=500)
        self.goal_status: list[tuple[float, object]] = []
        self.goal_results: list[tuple[float, object]] = []
        self.probe.create_subscription(GoalStatusArray, GOAL_STATUS_TOPIC,
                                       lambda m: self.goal_status.append((self.now(), m)), LATCHED)
        self.probe.create_subscription(DiagnosticArray, "/pls_planner/goal_results",
                                       lambda m: self.goal_results.append((self.now(), m)), LATCHED)
        self.goal_pub = self.probe.create_publisher(JointState, "/pls_planner/goal_joints", 10)
        self.other_pub = self.probe.create_publisher(JointState, sc.OTHER_TOPIC, 10)
        self.other_q = sc.P_RIGHT.copy()
        self.other_fn = None  # a function of time (the probe's clock) instead of other_q
        if other_rate_hz > 0:
            self.probe.create_timer(1.0 / other_rate_hz, self._publish_other)
        argv = console_script("pls_planner", ["pls_planner.ros.node"]) + [
            "--ros-args", "--params-file", str(default_config_path())]
        for k, v in (params or {}).items():
            argv += ["-p", f"{k}:={v}"]
        self.node = NodeProcess(argv, env, logs / "pls_planner.log")

    def now(self) -> float:
        return self.probe.get_clock().now().nanoseconds * 1e-9

    def _publish_other(self) -> None:
        t = self.now()
        q = self.other_fn(t) if self.other_fn is not None else self.other_q
        self.other_pub.publish(pm.joint_state(F, sc.OTHER_JOINTS, q, np.zeros(6), stamp_s=t))

    def q(self) -> np.ndarray:
        return self.driver.follower.state(self.now())[0]

    def at_rest_near(self, q: np.ndarray, tol: float = 0.011) -> bool:
        qq, v = self.driver.follower.state(self.now())
        return float(np.max(np.abs(qq - q))) <= tol and float(np.max(np.abs(v))) < 0.02

    def send_goal(self, q: np.ndarray, stamp_s: float = 0.0) -> float:
        t = self.now()
        self.goal_pub.publish(pm.joint_state(F, UR_JOINTS, q, stamp_s=stamp_s))
        return t

    def reports(self, t0: float):
        return [(t, m.status[0]) for t, m in self.cycle.since(t0) if len(m.status)]

    def segments_since(self, t0: float):
        return [(t, m) for t, m in self.traj.since(t0) if len(m.points) > 1]

    def goal_by_stamp(self, sec: int, nanosec: int) -> str | None:
        """The UUID (hex) the node gave the goal stamped ``sec.nanosec``, from ~/goal_status."""
        for _t, m in reversed(self.goal_status):
            for st in m.status_list:
                if st.goal_info.stamp.sec == sec and st.goal_info.stamp.nanosec == nanosec:
                    return bytes(bytearray(int(x) for x in st.goal_info.goal_id.uuid)).hex()
        return None

    def result(self, uuid_hex: str):
        """The latest result of goal ``uuid_hex`` on ~/goal_results: (level, message, values), or None."""
        for _t, m in reversed(self.goal_results):
            for st in m.status:
                if st.name == f"pls_planner: goal {uuid_hex}":
                    return pm.byte_value(st.level), st.message, pm.diagnostic_values(st)
        return None

    def wait_ready(self, timeout_s: float = 90.0) -> None:
        ok = self.ros.wait_for(lambda: any("idle" in s.message for _t, s in self.reports(0.0)), timeout_s)
        assert ok, f"not up in {timeout_s:.0f} s:\n{self.node.output()[-2000:]}"

    def stop(self) -> None:
        self.node.stop()


@pytest.fixture(scope="module")
def ros():
    from pls_planner.lab.bench.ros.testing import RosHarness

    with RosHarness(threads=3) as h:
        yield h


@pytest.fixture
def cell(ros, tmp_path):
    made = []

    def make(params: dict[str, str] | None = None, ready: bool = True, **kw) -> Cell:
        c = Cell(ros, tmp_path, params, **kw)
        made.append(c)
        if ready:
            c.wait_ready()
        return c

    yield make
    for c in made:
        c.stop()
        ros.remove(c.probe)
        ros.remove(c.driver)
        text = (tmp_path / "pls_planner.log").read_text()
        assert "planning cycle crashed" not in text, text[-3000:]


def test_a_client_finds_its_goal_by_its_stamp_and_reads_its_result(cell):
    from pls_planner.replan.goal_status import ABORTED, SUCCEEDED

    c = cell()
    goal = sc.G_START.copy()
    goal[5] += 0.3
    stamp = c.now() + 0.123456789  # the client's own stamp, to the nanosecond
    sec, nsec = int(stamp), int(round((stamp - int(stamp)) * 1e9))
    c.goal_pub.publish(_stamped(goal, sec, nsec))
    uid = c.ros.wait_for(lambda: c.goal_by_stamp(sec, nsec), 10.0)
    assert uid, [pm.goal_statuses(m) for _t, m in c.goal_status[-2:]]
    res = c.ros.wait_for(lambda: (r := c.result(uid)) and r[2]["state"] == "SUCCEEDED" and r, 30.0)
    assert res, c.result(uid)
    level, message, values = res
    assert level == 0 and message.startswith("succeeded")
    assert float(values["time_to_goal_s"]) > 0.1 and values["stamp"] == f"{sec}.{nsec:09d}"
    assert c.at_rest_near(goal)
    # a goal outside the joint limits: refused, its result says why; found by its stamp too
    bad = goal.copy()
    bad[1] = 7.0
    c.goal_pub.publish(_stamped(bad, sec + 1, 5))
    uid_bad = c.ros.wait_for(lambda: c.goal_by_stamp(sec + 1, 5), 10.0)
    assert uid_bad and uid_bad != uid
    res = c.ros.wait_for(lambda: c.result(uid_bad), 5.0)
    assert res[0] == 2 and res[2]["state"] == "ABORTED" and "rejected" in res[2]["reason"], res
    assert c.result(uid)[2]["state"] == "SUCCEEDED"  # the earlier result is still listed
    # the status beside "goal reached" is the reached goal's, the refused one named apart
    t0 = c.now()
    st = c.ros.wait_for(lambda: [s for _t, s in c.reports(t0) if "latest_goal_id" in pm.diagnostic_values(s)], 5.0)
    assert st, [pm.diagnostic_values(s) for _t, s in c.reports(t0)][-1:]
    v = pm.diagnostic_values(st[-1])
    assert v["goal_id"] == uid and v["goal_state"] == "SUCCEEDED" and st[-1].message.startswith("goal")
    assert v["latest_goal_id"] == uid_bad and v["latest_goal_state"] == "ABORTED"
    for _t, m in c.diagnostics.since(t0):  # the 1 Hz status never reads "goal reached" beside another state
        for s in m.status:
            vals = pm.diagnostic_values(s)
            if "goal reached" in s.message:
                assert vals.get("goal_state") == "SUCCEEDED", (s.message, vals)
    # a zero stamp: the goal is known by its receive time
    t_send = c.send_goal(sc.G_START)
    got = c.ros.wait_for(lambda: [st for _t, m in c.goal_status for st in m.status_list
                                  if abs(st.goal_info.stamp.sec + 1e-9 * st.goal_info.stamp.nanosec - t_send) < 1.0
                                  and st.status in (SUCCEEDED, 1, 2)], 10.0)
    assert got
    assert c.ros.wait_for(lambda: c.at_rest_near(sc.G_START), 30.0)
    assert ABORTED not in [st.status for st in got]


def _stamped(q: np.ndarray, sec: int, nsec: int):
    msg = pm.joint_state(F, UR_JOINTS, q)
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), int(nsec)
    return msg


def _result_when(c: Cell, t0: float, pred, timeout_s: float):
    """The first (receipt time, uuid hex, values) on ~/goal_results since ``t0`` whose values pass ``pred``."""
    def find():
        for t, m in c.goal_results:
            if t < t0:
                continue
            for st in m.status:
                v = pm.diagnostic_values(st)
                if pred(v):
                    return t, st.name.rsplit(" ", 1)[-1], v
        return None
    return c.ros.wait_for(find, timeout_s)


def test_a_protective_stop_aborts_the_goal_and_nothing_moves_when_the_controller_returns(cell):
    from std_msgs.msg import Bool

    c = cell()
    t0 = c.send_goal(sc.G_GOAL)
    assert c.ros.wait_for(lambda: c.segments_since(t0), 10.0)
    time.sleep(0.4)  # mid-motion
    c.driver.set_controller_active(False)  # a protective stop: the arm stops, trajectories refused
    t_stop = c.now()
    q_stop = c.q()
    got = _result_when(c, t0, lambda v: v["state"] == "ABORTED", 6.0)
    assert got, [s.message for _t, s in c.reports(t_stop)][-3:]
    t_abort, uid, values = got
    assert "not followed" in values["reason"] and "not_following_abort_s" in values["reason"], values
    assert 1.5 <= t_abort - t_stop <= 4.0, t_abort - t_stop  # node.not_following_abort_s: 2 s (shipped)
    c.driver.set_controller_active(True)  # the controller comes back: nothing is sent, nothing moves
    time.sleep(2.5)
    late = [(t - t_abort, len(m.points)) for t, m in c.traj.since(t_abort + 0.1)]
    assert not late, late
    assert np.allclose(c.q(), q_stop, atol=1e-6)
    assert pm.byte_value(c.result(uid)[0]) == 2
    # a new goal starts over
    t1 = c.send_goal(sc.G_START)
    assert c.ros.wait_for(lambda: c.segments_since(t1), 10.0)
    assert c.ros.wait_for(lambda: c.at_rest_near(sc.G_START), 30.0)
    # the robot program stops mid-motion: aborted at once
    pub = c.probe.create_publisher(Bool, "/io_and_status_controller/robot_program_running", 10)
    assert c.ros.wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
    t2 = c.send_goal(sc.G_GOAL)
    assert c.ros.wait_for(lambda: c.segments_since(t2), 10.0)
    time.sleep(0.4)
    c.driver.set_controller_active(False)
    t_prog = c.now()
    pub.publish(Bool(data=False))
    got = _result_when(c, t2, lambda v: v["state"] == "ABORTED" and v["seq"] != values["seq"], 2.0)
    assert got and "robot program stopped" in got[2]["reason"], got
    assert got[0] - t_prog <= 0.5
    c.driver.set_controller_active(True)
    time.sleep(1.5)
    late = [(t - got[0], len(m.points)) for t, m in c.traj.since(got[0] + 0.1)]
    assert not late, late


# our arm's rest there is crossed by the other arm's sweep (6 s, right to left) 2.6-3.2 s into it
Q_IN_THE_SWEEP = np.array([-0.44, -1.208, 1.951, -2.314, -1.571, -1.011])


@pytest.mark.parametrize("evade", [True, False])
def test_idle_evasion_does_what_its_parameter_says(cell, evade):
    c = cell({"node.evade_when_idle": "true" if evade else "false"})
    t0 = c.send_goal(Q_IN_THE_SWEEP)
    done = _result_when(c, t0, lambda v: v["state"] == "SUCCEEDED", 30.0)
    assert done, [s.message for _t, s in c.reports(t0)][-3:]
    _t, uid, _v = done
    assert c.ros.wait_for(lambda: c.at_rest_near(Q_IN_THE_SWEEP), 10.0)
    time.sleep(0.5)
    t_sweep = c.now()
    script = sc.OtherArmScript(t0_s=t_sweep + 0.5, duration_s=6.0)
    c.other_fn = lambda t: script.at(t)[0]
    time.sleep(7.0)
    c.other_fn = None
    c.other_q = sc.P_LEFT.copy()
    moved = c.segments_since(t_sweep)
    warns = [s for _t, m in c.diagnostics.since(t_sweep) for s in m.status if pm.byte_value(s.level) == 1]
    if evade:
        assert moved, [s.message for _t, s in c.reports(t_sweep)][-5:]
        assert any("evading the other arm while idle" in s.message for s in warns), [s.message for s in warns]
        level, message, values = c.result(uid)
        assert level == 1 and values["state"] == "SUCCEEDED" and "evading" in values["note"], (level, values)
        assert c.ros.wait_for(lambda: c.at_rest_near(Q_IN_THE_SWEEP), 20.0), c.q()  # and back at the goal
    else:
        assert not moved and not [m for _t, m in c.traj.since(t_sweep)]
        assert any("staying at the goal" in s.message for s in warns), [s.message for s in warns]
        assert c.result(uid)[0] == 0 and c.at_rest_near(Q_IN_THE_SWEEP)


BOX_ON_THE_WAY = dict(ns="cell", id=1, xyz=(0.78, -0.01, 0.25), size=(0.2, 0.2, 0.5))  # on G_START -> G_GOAL


def _marker(ns="cell", id=1, mtype=1, action=0, xyz=(0.0, 0.0, 0.0), size=(0.1, 0.1, 0.1), frame="base_link"):
    from visualization_msgs.msg import Marker

    m = Marker()
    m.header.frame_id = frame
    m.ns, m.id, m.type, m.action = ns, int(id), int(mtype), int(action)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, xyz)
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = map(float, size)
    return m


def _array(*markers):
    from visualization_msgs.msg import MarkerArray

    return MarkerArray(markers=list(markers))


def _touches(robot, cfg, states, obstacle) -> list:
    """The recorded states that collide with ``obstacle`` (the scene's table beside it)."""
    from pls_planner.collision import CollisionWorld
    from pls_planner.replan.settings import NodeSettings, obstacles_from
    from pls_planner.scene import Scene

    world = CollisionWorld(robot, Scene(obstacles_from(NodeSettings()) + (obstacle,)), cfg.collision)
    return [q for q in states if world.collides(q)]


def test_live_obstacles_are_avoided_deleted_and_bad_ones_refused(cell, robot):
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray

    from pls_planner.config import load_config
    from pls_planner.ros.node import LATCHED, OBSTACLES_QOS
    from pls_planner.lab.bench.ros.testing import Collector
    from pls_planner.scene import Obstacle

    cfg = load_config()
    box = Obstacle("box", (*BOX_ON_THE_WAY["xyz"], 0.0, 0.0, 0.0, 1.0), size=BOX_ON_THE_WAY["size"])
    c = cell()
    states = Collector(c.probe, JointState, "/joint_states", reliable=False, depth=20000)
    scenes: list = []
    c.probe.create_subscription(MarkerArray, "/pls_planner/scene", scenes.append, LATCHED)
    pub = c.probe.create_publisher(MarkerArray, "/pls_planner/obstacles", OBSTACLES_QOS)
    assert c.ros.wait_for(lambda: pub.get_subscription_count() > 0 and scenes, 10.0)
    assert [m.ns for m in scenes[-1].markers[1:]] == ["static"]  # the table
    # added while the arm runs its straight segment across: held at once, then around it
    t0 = c.send_goal(sc.G_GOAL)
    assert c.ros.wait_for(lambda: c.segments_since(t0), 10.0)
    time.sleep(0.15)
    t_add = c.now()
    pub.publish(_array(_marker(**BOX_ON_THE_WAY)))
    hold = c.ros.wait_for(lambda: [t for t, m in c.traj.since(t_add) if len(m.points) == 1], 2.0)
    assert hold and hold[0] - t_add <= 0.35, [s.message for _t, s in c.reports(t_add)][-3:]
    assert c.ros.wait_for(lambda: scenes[-1].markers[-1].ns == "live/cell", 2.0)
    assert c.ros.wait_for(lambda: c.at_rest_near(sc.G_GOAL), 40.0), [s.message for _t, s in c.reports(t_add)][-3:]
    recorded = [pm.joint_state_to_q(m, UR_JOINTS) for t, m in states.since(t_add)]
    assert len(recorded) > 100 and not _touches(robot, cfg, recorded, box)  # checked offline, every state
    # deleted: the next goal goes straight through where it stood
    pub.publish(_array(_marker(ns="cell", id=1, action=2)))
    assert c.ros.wait_for(lambda: all(m.ns != "live/cell" for m in scenes[-1].markers), 2.0)
    t1 = c.send_goal(sc.G_START)
    assert c.ros.wait_for(lambda: c.at_rest_near(sc.G_START), 30.0)
    recorded = [pm.joint_state_to_q(m, UR_JOINTS) for t, m in states.since(t1)]
    assert _touches(robot, cfg, recorded, box), "the arm still went around the deleted obstacle"
    # bad markers: refused with their reasons, the good one beside them applies
    t2 = c.now()
    pub.publish(_array(_marker(ns="bad", id=1, mtype=7), _marker(ns="bad", id=2, size=(math.nan, 0.1, 0.1)),
                       _marker(ns="bad", id=3, size=(0.1, -0.1, 0.1)), _marker(ns="bad", id=4, frame="world"),
                       _marker(ns="good", id=1, xyz=(0.5, 0.8, 0.1))))
    refused = c.ros.wait_for(lambda: [s for _t, m in c.diagnostics.since(t2) for s in m.status
                                      if s.name == "pls_planner: scene" and pm.byte_value(s.level) == 1], 3.0)
    assert refused, [s.name for _t, m in c.diagnostics.since(t2) for s in m.status]
    text = refused[0].message
    assert "4 of 5" in text and "type 7" in text and "not finite" in text and "positive" in text \
        and "'world'" in text, text
    assert c.ros.wait_for(lambda: [m.ns for m in scenes[-1].markers[1:]] == ["static", "live/good"], 2.0)


def test_both_arms_at_the_drivers_500_hz_arrive_and_goals_are_reached(cell):
    """Both arms' joint states at 500 Hz (ur_robot_driver's rate), published from plain threads:
    the node takes every one of them (its own count on ~/cycle) and reaches its goals."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from pls_planner.lab.bench.ros.load import _LoadThread, _Template

    c = cell(other_rate_hz=0.0, driver_params={"joint_states_topic": "/cell_test/unused_joint_states"}, ready=False)
    own_pub = c.probe.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
    own_t, other_t = _Template(list(UR_JOINTS)), _Template(list(sc.OTHER_JOINTS))

    def send_own():
        t = c.now()
        q, v = c.driver.follower.state(t)
        own_pub.publish(own_t.bytes(t, q, v))

    threads = [_LoadThread(send_own, 500.0),
               _LoadThread(lambda: c.other_pub.publish(other_t.bytes(c.now(), sc.P_RIGHT, np.zeros(6))), 500.0)]
    for th in threads:
        th.start()
    try:
        c.wait_ready()

        def counts():
            r = c.reports(0.0)
            if not r:
                return None
            v = pm.diagnostic_values(r[-1][1])
            return int(v["own_states_received"]), int(v["other_states_received"])

        assert c.ros.wait_for(lambda: (n := counts()) and min(n) > 0, 10.0)
        time.sleep(0.5)
        sent0, got0 = [th.sent for th in threads], counts()
        goal = sc.G_START.copy()
        goal[5] += 0.3
        t0 = c.send_goal(goal)
        assert c.ros.wait_for(lambda: c.segments_since(t0), 5.0)
        assert c.ros.wait_for(lambda: c.at_rest_near(goal), 20.0)
        time.sleep(max(0.3, 2.0 - (c.now() - t0)))  # at least 2 s of states counted
        sent = [th.sent - a for th, a in zip(threads, sent0)]
        got = [b - a for a, b in zip(got0, counts())]
    finally:
        for th in threads:
            th.stop()
    assert min(sent) > 500
    for s_, g_ in zip(sent, got):
        assert g_ >= 0.9 * s_ - 60, (sent, got)  # all of them (less the last cycle's), not one executor callback each
