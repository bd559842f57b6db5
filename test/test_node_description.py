"""A real cell's robot description over DDS: the node, started as its console script with
``robot.description_source: topic``, waits for the URDF on /robot_description (published here as
robot_state_publisher publishes it: std_msgs/String, reliable, transient-local), here a mesh
UR10e with a two-finger gripper (test/data/ur10e_gripper, meshes found through ROS_PACKAGE_PATH)
and a payload from ``robot.attached_objects``; goals are reached beside the simulated driver, and
the recorded motion is free under the meshes themselves (checked offline). A tool attached at
runtime on ~/attached_objects takes part in the checks (a goal it would
push into the table is refused) until it is detached; without a description the node stops with one
FATAL line."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.collision import CollisionWorld
from pls_planner.config import default_config_path
from pls_planner.replan.goal_status import SUCCEEDED
from pls_planner.replan.settings import DEFAULT_TABLE
from pls_planner.robot import UR_JOINTS, Robot, parse_attached
from pls_planner.scene import Scene, parse_obstacle
from pls_planner.sim import scenario as sc

DATA = Path(__file__).parent / "data"
URDF = DATA / "ur10e_gripper" / "ur10e_gripper.urdf"
PAYLOAD = {"name": "part", "link": "gripper_tcp", "type": "box", "size": [0.06, 0.04, 0.05],
           "pose": [0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 1.0]}
F = pm.as_factory(None)


def _node_argv(*params: str) -> list[str]:
    from pls_planner.ros.testing import console_script

    argv = console_script("pls_planner", ["pls_planner.ros.node"]) + ["--ros-args", "--params-file",
                                                                      str(default_config_path())]
    for p in params:
        argv += ["-p", p]
    return argv


class Cell:
    def __init__(self, ros, logs: Path):
        from action_msgs.msg import GoalStatusArray
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        from pls_planner.ros.node import GOAL_STATUS_TOPIC
        from pls_planner.ros.testing import Collector, NodeProcess, console_script

        env = {**os.environ, **ros.env, "RCUTILS_COLORIZED_OUTPUT": "0", "ROS_PACKAGE_PATH": str(DATA)}
        env.pop("ROS_LOCALHOST_ONLY", None)
        self.ros = ros
        self.probe = ros.node("cell_probe")
        latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST, depth=1)
        self.description_pub = self.probe.create_publisher(String, "/robot_description", latched)
        self.attached_pub = self.probe.create_publisher(MarkerArray, "/pls_planner/attached_objects", latched)
        self.states = Collector(self.probe, JointState, "/joint_states", reliable=False, depth=100000)
        self.goal_status = Collector(self.probe, GoalStatusArray, GOAL_STATUS_TOPIC, depth=200)
        self.goal_pub = self.probe.create_publisher(JointState, "/pls_planner/goal_joints", 10)
        start = "[" + ", ".join(f"{v:.6f}" for v in sc.G_START) + "]"
        # the node first: it waits for the description, published a moment later
        self.node = NodeProcess(_node_argv("robot.description_source:=topic", "robot.description_timeout_s:=60.0",
                                           "node.other_arm.enabled:=false",
                                           f"robot.attached_objects:=['{json.dumps(PAYLOAD)}']"),
                                env, logs / "pls_planner.log")
        self.driver = NodeProcess(console_script("pls_sim", ["pls_planner.ros.sim", "driver"])
                                  + ["--ros-args", "-p", f"initial_positions:={start}"], env, logs / "ur_sim.log")
        try:
            assert ros.wait_for(lambda: "waiting up to 60.0 s for the robot description" in self.node.output(), 60.0), \
                self.node.output()[-3000:]
        except BaseException:
            self.stop()
            raise
        self.description_pub.publish(String(data=URDF.read_text()))

    def stop(self) -> None:
        self.node.stop()
        self.driver.stop()

    def q(self):
        m = self.states.last()
        return None if m is None else pm.joint_state_to_q(m, UR_JOINTS)

    def at_rest_near(self, q: np.ndarray, tol: float = 0.011) -> bool:
        m = self.states.last()
        return m is not None and float(np.max(np.abs(pm.joint_state_to_q(m, UR_JOINTS) - q))) <= tol and \
            float(np.max(np.abs(np.asarray(m.velocity, dtype=float)))) < 0.02

    def now(self) -> float:
        return self.probe.get_clock().now().nanoseconds * 1e-9

    def reach(self, goal: np.ndarray, timeout_s: float = 30.0) -> None:
        t0 = self.now()
        self.goal_pub.publish(pm.joint_state(F, UR_JOINTS, goal))
        assert self.ros.wait_for(lambda: self.at_rest_near(goal), timeout_s), (self.q(), self.node.output()[-2000:])
        assert self.ros.wait_for(lambda: any(st == SUCCEEDED for _t, m in self.goal_status.since(t0)
                                             for _u, st in pm.goal_statuses(m)), 5.0)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    from pls_planner.ros.testing import RosHarness

    logs = tmp_path_factory.mktemp("cell")
    with RosHarness(threads=2) as ros:
        c = Cell(ros, logs)
        try:
            assert ros.wait_for(lambda: "pls_planner ready" in c.node.output() and c.q() is not None, 120.0), \
                c.node.output()[-3000:]
            yield c
        finally:
            c.stop()
    text = (logs / "pls_planner.log").read_text()
    assert "planning cycle crashed" not in text and "Traceback" not in text, text[-3000:]


def test_mesh_urdf_with_a_gripper_from_robot_description_reaches_goals(cell):
    out = cell.node.output()
    assert "robot description from /robot_description: 13 collision element(s) (box, mesh)" in out, out[-3000:]
    assert "1 attached object(s)" in out
    t0 = cell.now()
    goal_a = sc.G_START.copy()
    goal_a[0] += 0.8
    goal_a[1] -= 0.3
    cell.reach(goal_a)
    cell.reach(sc.G_START)
    # the recorded motion never touched the table or itself, under the meshes and the payload
    robot = Robot(URDF, attached=[parse_attached("payload", PAYLOAD)])
    exact = CollisionWorld(robot, Scene((parse_obstacle("t", "table", json.loads(DEFAULT_TABLE)),)), exact=True)
    qs = np.array([pm.joint_state_to_q(m, UR_JOINTS) for t, m in cell.states.since(t0)])
    assert len(qs) > 100 and np.ptp(qs[:, 0]) > 0.7
    assert not exact.collisions_batch(qs[:: max(1, len(qs) // 3000)]).any()


def test_a_tool_attached_at_runtime_is_taken_in(cell):
    from visualization_msgs.msg import Marker, MarkerArray

    tool = Marker(ns="tool", id=1, type=Marker.CYLINDER, action=Marker.ADD)
    tool.header.frame_id = "gripper_tcp"
    tool.pose.position.z = 0.1
    tool.pose.orientation.w = 1.0
    tool.scale.x, tool.scale.y, tool.scale.z = 0.03, 0.03, 0.2
    bad = Marker(ns="tool", id=2, type=Marker.CUBE, action=Marker.ADD)
    bad.header.frame_id = "no_such_link"
    bad.pose.orientation.w = 1.0
    bad.scale.x = bad.scale.y = bad.scale.z = 0.1
    cell.attached_pub.publish(MarkerArray(markers=[tool, bad]))
    assert cell.ros.wait_for(lambda: "attached objects: ['part', 'tool_1']" in cell.node.output(), 10.0), \
        cell.node.output()[-2000:]
    assert "unknown link 'no_such_link'" in cell.node.output()
    # the 0.2 m tool below the gripper would reach into the table at this goal: refused
    goal = sc.G_START.copy()
    goal[5] += 0.4
    cell.goal_pub.publish(pm.joint_state(F, UR_JOINTS, goal))
    assert cell.ros.wait_for(lambda: "goal is in collision (attached_tool_1-obstacle_0_box)" in cell.node.output(),
                             10.0), cell.node.output()[-2000:]
    # detached, the same goal is reached
    tool.action = Marker.DELETE
    cell.attached_pub.publish(MarkerArray(markers=[tool]))
    assert cell.ros.wait_for(lambda: "attached objects: ['part']" in cell.node.output(), 10.0), \
        cell.node.output()[-2000:]
    cell.reach(goal)
    cell.reach(sc.G_START)


def test_without_a_description_the_node_stops_with_one_fatal_line(tmp_path):
    import subprocess

    from pls_planner.ros.testing import isolated_ros_env

    env = {**os.environ, **isolated_ros_env(), "RCUTILS_COLORIZED_OUTPUT": "0"}
    proc = subprocess.run(_node_argv("robot.description_source:=topic", "robot.description_timeout_s:=1.0"),
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "no robot description on /robot_description within 1.0 s" in proc.stderr
    assert "Traceback" not in proc.stderr
