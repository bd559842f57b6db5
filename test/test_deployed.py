"""The node as an integrator starts it: its console script as its own, unpinned process, with the
shipped parameter file, beside the simulated driver (its own process too), over DDS. This test
process plays the other arm and watches; it pins itself to one CPU (the harness), the processes
it starts do not inherit that. A goal is reached, the other arm cutting into the running segment
gets a hold, a frozen driver gets STALE and the node plans again once it is back, and the
recorder, also as its own process, writes what the node published into a bag that reads back."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.collision import CollisionWorld
from pls_planner.config import default_config_path, load_config
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc

TRAJ_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"
F = pm.as_factory(None)
STALE = 3


class Deployed:
    """The node and the driver as processes; a probe node here publishing the other arm (``q``,
    at rest) and goals, and collecting what the node and the driver publish."""

    def __init__(self, ros, logs: Path):
        from action_msgs.msg import GoalStatusArray
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import qos_profile_sensor_data

        from pls_planner.ros.node import CYCLE_TOPIC, GOAL_STATUS_TOPIC
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from pls_planner.lab.bench.ros.testing import Collector, NodeProcess, console_script

        env = {**os.environ, **ros.env, "RCUTILS_COLORIZED_OUTPUT": "0"}
        env.pop("ROS_LOCALHOST_ONLY", None)
        start = "[" + ", ".join(f"{v:.6f}" for v in sc.G_START) + "]"
        self.ros = ros
        self.logs = logs
        self.probe = ros.node("deployed_probe")
        self.traj = Collector(self.probe, JointTrajectory, TRAJ_TOPIC, depth=500)
        self.diag = Collector(self.probe, DiagnosticArray, CYCLE_TOPIC, depth=2000)  # every cycle's report
        self.goal_status = Collector(self.probe, GoalStatusArray, GOAL_STATUS_TOPIC, depth=200)
        self.states = Collector(self.probe, JointState, "/joint_states", reliable=False, depth=50)
        self.goal_pub = self.probe.create_publisher(JointState, "/pls_planner/goal_joints", 10)
        self.other_pub = self.probe.create_publisher(JointState, sc.OTHER_TOPIC, 10)
        self.other_q = sc.P_RIGHT.copy()
        self.probe.create_timer(0.008, self._publish_other)
        self.node = NodeProcess(console_script("pls_planner", ["pls_planner.ros.node"])
                                + ["--ros-args", "--params-file", str(default_config_path())], env,
                                logs / "pls_planner.log")
        self.driver = NodeProcess(console_script("pls_sim", ["pls_planner.ros.sim", "driver"])
                                  + ["--ros-args", "-p", f"initial_positions:={start}"], env, logs / "ur_sim.log")
        self._qos = qos_profile_sensor_data

    def now(self) -> float:
        return self.probe.get_clock().now().nanoseconds * 1e-9

    def _publish_other(self) -> None:
        self.other_pub.publish(pm.joint_state(F, sc.OTHER_JOINTS, self.other_q, np.zeros(6), stamp_s=self.now()))

    def q(self) -> np.ndarray | None:
        m = self.states.last()
        return None if m is None else pm.joint_state_to_q(m, UR_JOINTS)

    def at_rest_near(self, q: np.ndarray, tol: float = 0.011) -> bool:
        m = self.states.last()
        if m is None:
            return False
        return float(np.max(np.abs(pm.joint_state_to_q(m, UR_JOINTS) - q))) <= tol and \
            float(np.max(np.abs(np.asarray(m.velocity, dtype=float)))) < 0.02

    def diags_since(self, t0: float):
        return [(t, m.status[0]) for t, m in self.diag.since(t0) if len(m.status)]

    def send_goal(self, q: np.ndarray) -> float:
        t = self.now()
        self.goal_pub.publish(pm.joint_state(F, UR_JOINTS, q))
        return t

    def wait_ready(self, timeout_s: float = 90.0) -> None:
        ok = self.ros.wait_for(lambda: any("idle" in s.message for _t, s in self.diags_since(0.0)) and self.q() is not None,
                               timeout_s)
        assert ok, f"not up in {timeout_s:.0f} s:\n{self.node.output()[-2000:]}"

    def stop(self) -> None:
        self.node.stop()
        self.driver.stop()


@pytest.fixture(scope="module")
def deployed(tmp_path_factory):
    from pls_planner.lab.bench.ros.testing import RosHarness

    logs = tmp_path_factory.mktemp("deployed")
    with RosHarness(threads=2) as ros:
        d = Deployed(ros, logs)
        try:
            d.wait_ready()
            yield d
        finally:
            d.stop()
    text = (logs / "pls_planner.log").read_text()
    assert "planning cycle crashed" not in text, text[-3000:]


def test_node_process_is_not_pinned_by_the_harness(deployed):
    if len(os.sched_getaffinity(0)) > 1 or not hasattr(os, "sched_getaffinity"):
        pytest.skip("the harness did not pin this process")
    from pls_planner.lab.bench.ros import testing

    if not testing._UNPINNED or len(testing._UNPINNED) <= 1:
        pytest.skip("one CPU only")
    assert os.sched_getaffinity(deployed.node.pid) == testing._UNPINNED


def test_goal_reached_by_the_node_process(deployed):
    goal = sc.G_START.copy()
    goal[5] += 0.3
    t0 = deployed.send_goal(goal)
    assert deployed.ros.wait_for(lambda: [m for _t, m in deployed.traj.since(t0) if len(m.points) > 1], 10.0), \
        [s.message for _t, s in deployed.diags_since(t0)][-5:]
    assert deployed.ros.wait_for(lambda: deployed.at_rest_near(goal), 20.0), deployed.q()
    from pls_planner.replan.goal_status import SUCCEEDED

    assert deployed.ros.wait_for(lambda: any(st == SUCCEEDED for _t, m in deployed.goal_status.since(t0)
                                             for _u, st in pm.goal_statuses(m)), 5.0)
    # and back to the start, for the next test
    deployed.send_goal(sc.G_START)
    assert deployed.ros.wait_for(lambda: deployed.at_rest_near(sc.G_START), 20.0), deployed.q()


def _blocking_pose(world: CollisionWorld, traj, q_now: np.ndarray) -> np.ndarray | None:
    """A pan angle of the other arm's sweep that blocks the rest of ``traj`` but not ``q_now``."""
    pts = np.array([p.positions for p in traj.points], dtype=float)
    dense = np.concatenate([np.linspace(a, b, 8, endpoint=False) for a, b in zip(pts[:-1], pts[1:])] + [pts[-1:]])
    ahead = dense[np.argmin(np.max(np.abs(dense - q_now), axis=1)):]
    for pan in np.linspace(1.0, -1.2, 45):
        q_other = sc.P_RIGHT.copy()
        q_other[0] = pan
        world.set_other_arm_q(0, q_other)
        if not world.collides(q_now) and any(world.collides(q) for q in ahead[2:]):
            return q_other
    return None


def test_other_arm_cutting_in_gets_a_hold(deployed, robot):
    world = CollisionWorld(robot, sc.scene(sc.P_RIGHT), load_config().collision)
    assert deployed.ros.wait_for(lambda: deployed.at_rest_near(sc.G_START), 20.0)
    t0 = deployed.send_goal(sc.G_GOAL)
    seg = deployed.ros.wait_for(lambda: [m for _t, m in deployed.traj.since(t0) if len(m.points) > 1], 10.0)
    assert seg
    time.sleep(0.15)
    q_cut = _blocking_pose(world, [m for _t, m in deployed.traj.since(t0) if len(m.points) > 1][-1], deployed.q())
    assert q_cut is not None, "no pose of the other arm's sweep blocks the running segment"
    t_cut = deployed.now()
    deployed.other_q = q_cut
    hold = deployed.ros.wait_for(lambda: [t for t, m in deployed.traj.since(t_cut) if len(m.points) == 1], 5.0)
    assert hold, [s.message for _t, s in deployed.diags_since(t_cut)][-5:]
    deployed.other_q = sc.P_RIGHT.copy()
    assert deployed.ros.wait_for(lambda: deployed.at_rest_near(sc.G_GOAL), 30.0), deployed.q()


def test_frozen_driver_is_reported_stale_and_planning_resumes(deployed):
    deployed.driver.signal(signal.SIGSTOP)
    try:
        t0 = deployed.now()
        stale = deployed.ros.wait_for(lambda: [s for _t, s in deployed.diags_since(t0) if pm.byte_value(s.level) == STALE],
                                      5.0)
        assert stale, [s.message for _t, s in deployed.diags_since(t0)][-5:]
        assert "stale" in stale[0].message
    finally:
        deployed.driver.signal(signal.SIGCONT)
    t1 = deployed.now()
    assert deployed.ros.wait_for(lambda: [s for _t, s in deployed.diags_since(t1 + 0.1)
                                          if pm.byte_value(s.level) != STALE], 5.0)
    t2 = deployed.send_goal(sc.G_START)
    assert deployed.ros.wait_for(lambda: [m for _t, m in deployed.traj.since(t2) if len(m.points) > 1], 10.0)
    assert deployed.ros.wait_for(lambda: deployed.at_rest_near(sc.G_START), 30.0), deployed.q()


def test_recorder_process_records_the_node(deployed, tmp_path):
    import sys

    from pls_planner.ros.bags import read_bag
    from pls_planner.lab.bench.ros.testing import NodeProcess

    env = {**os.environ, **deployed.ros.env}
    env.pop("ROS_LOCALHOST_ONLY", None)
    bag = tmp_path / "bag"
    rec = NodeProcess([sys.executable, "-m", "pls_planner.ros.bags", "record", "--out", str(bag)], env,
                      tmp_path / "recorder.log")
    try:
        assert deployed.ros.wait_for(lambda: deployed.probe.count_subscribers(TRAJ_TOPIC) >= 3, 30.0)  # driver, probe, recorder, rec.output()
        time.sleep(1.0)
        goal = sc.G_START.copy()
        goal[4] += 0.2
        t0 = deployed.send_goal(goal)
        assert deployed.ros.wait_for(lambda: [m for _t, m in deployed.traj.since(t0) if len(m.points) > 1], 10.0)
        assert deployed.ros.wait_for(lambda: deployed.at_rest_near(goal), 20.0)
    finally:
        assert rec.stop() == 0, rec.output()[-2000:]
    data = read_bag(bag)
    segments = [m for _t, m in data.get(TRAJ_TOPIC, []) if len(m.points) > 1]
    assert segments and np.allclose(segments[-1].points[-1].positions, goal, atol=1e-6)
    assert len(data.get("/joint_states", [])) > 50 and data.get("/diagnostics")
