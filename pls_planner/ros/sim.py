"""Simulated arms, each runnable as its own process.

- ``driver``: a UR10e driver that follows ``trajectory_msgs/JointTrajectory`` on
  ``/scaled_joint_trajectory_controller/joint_trajectory`` like joint_trajectory_controller
  (zero stamp: start now; a new trajectory replaces the old one; cubic interpolation between
  points) and publishes ``/joint_states`` (positions and velocities) at ``rate_hz`` (default 150,
  at least 125). Like UR's scaled_joint_trajectory_controller it runs trajectories at the speed
  scaling factor (parameter ``speed_scaling`` in [0, 1]; ``paused`` true: 0, as a paused program),
  published in percent on ``/speed_scaling_state_broadcaster/speed_scaling``; with
  ``controller_active`` false it refuses every trajectory (an inactive controller). All three
  can be changed at run time.
- ``other_arm``: the second UR10e following a fixed trajectory from right to left across the
  table (:class:`pls_planner.sim.scenario.OtherArmScript`), published on
  ``/other_arm/joint_states`` with joint names prefixed ``other_``. It starts ``start_delay_s``
  after start-up, or, with ``autostart`` false, when a message arrives on ``~/start``
  (std_msgs/Empty).

Run: ``pls_sim`` / ``pls_other_arm`` (console scripts), or ``python -m pls_planner.ros.sim driver``
and ``python -m pls_planner.ros.sim other_arm`` (``--ros-args -p name:=value`` as usual).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import rclpy
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from rcl_interfaces.msg import SetParametersResult
from std_msgs.msg import Empty, Float64
from trajectory_msgs.msg import JointTrajectory

import pls_msgs_py as pm

from ..robot import UR_JOINTS
from ..sim.follower import TrajectoryFollower
from .spin import spin_node
from ..sim.scenario import G_START, OTHER_PREFIX, OTHER_TOPIC, P_LEFT, P_RIGHT, OtherArmScript

RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=10)
STATES_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST, depth=20)


def _now_s(node: Node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


class SimDriver(Node):
    """Simulated UR10e behind joint_trajectory_controller."""

    def __init__(self, **kwargs: Any):
        super().__init__("ur_sim", **kwargs)
        self.declare_parameter("tf_prefix", "")
        self.declare_parameter("initial_positions", [float(v) for v in G_START])
        self.declare_parameter("rate_hz", 150.0)
        self.declare_parameter("trajectory_topic", "/scaled_joint_trajectory_controller/joint_trajectory")
        self.declare_parameter("joint_states_topic", "/joint_states")
        self.declare_parameter("speed_scaling", 1.0)
        self.declare_parameter("paused", False)
        self.declare_parameter("controller_active", True)
        self.declare_parameter("speed_scaling_topic", "/speed_scaling_state_broadcaster/speed_scaling")
        self.speed_scaling = float(self.get_parameter("speed_scaling").value)
        self.paused = bool(self.get_parameter("paused").value)
        self.controller_active = bool(self.get_parameter("controller_active").value)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        prefix = self.get_parameter("tf_prefix").value
        self.joint_names = tuple(prefix + n for n in UR_JOINTS)
        q0 = np.asarray(self.get_parameter("initial_positions").value, dtype=float)
        self.follower = TrajectoryFollower(self.joint_names, q0)
        rate = float(self.get_parameter("rate_hz").value)
        if rate < 125.0:
            self.get_logger().warning(f"rate_hz {rate} is below the UR driver's 125 Hz")
        self._factory = pm.as_factory(None)
        self.pub = self.create_publisher(JointState, self.get_parameter("joint_states_topic").value, STATES_QOS)
        self.create_subscription(JointTrajectory, self.get_parameter("trajectory_topic").value, self._on_trajectory,
                                 RELIABLE)
        self.scaling_pub = self.create_publisher(Float64, self.get_parameter("speed_scaling_topic").value, RELIABLE)
        self.create_timer(1.0 / rate, self._tick)
        self.create_timer(0.04, lambda: self.scaling_pub.publish(Float64(data=100.0 * self.factor())))  # 25 Hz
        self.received = 0
        self.refused = 0
        self._t_wall = _now_s(self)
        self._t_traj = self._t_wall  # the controller's trajectory clock: advances at the speed scaling
        # with use_sim_time a jump of /clock (back, or forward by more than 0.5 s) does not move the
        # arm: the trajectory clock goes on from where it was, as a controller on its own steady clock
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(seconds=0.5), min_backward=Duration(nanoseconds=-1_000_000),
                          on_clock_change=False),
            post_callback=lambda j: self._on_clock_jump(j.delta.nanoseconds * 1e-9))
        self.get_logger().info(f"simulated UR10e at {q0.round(3).tolist()}, joint states at {rate:.0f} Hz")

    def factor(self) -> float:
        return 0.0 if self.paused else min(1.0, max(0.0, self.speed_scaling))

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        for p in params:
            if p.name == "speed_scaling":
                if not 0.0 <= float(p.value) <= 1.0:
                    return SetParametersResult(successful=False, reason="speed_scaling must be in [0, 1]")
                self.speed_scaling = float(p.value)
            elif p.name == "paused":
                self.paused = bool(p.value)
            elif p.name == "controller_active":
                self.set_controller_active(bool(p.value))
        return SetParametersResult(successful=True)

    def set_controller_active(self, active: bool) -> None:
        """Deactivate (as a protective stop does): the arm stops where it is and every trajectory is
        refused; activate: it holds there, as joint_trajectory_controller does on activation (the
        trajectory it was running is not resumed)."""
        if self.controller_active and not active:
            now = self._advance()
            q, _v = self.follower.state(now)
            self.follower.set_trajectory(now, list(self.joint_names), [0.0], q[None], np.zeros((1, len(q))))
        self.controller_active = active

    def _on_clock_jump(self, dt_s: float) -> None:
        """The clock jumped by ``dt_s``: the trajectory clock does not (no time passed for the arm)."""
        self._t_wall += dt_s

    def _advance(self) -> float:
        """Advance the trajectory clock to now at the present factor; returns it."""
        now = _now_s(self)
        self._t_traj += self.factor() * max(0.0, now - self._t_wall)
        self._t_wall = now
        return self._t_traj

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        self.received += 1
        if not self.controller_active:
            self.refused += 1
            self.get_logger().error("trajectory refused: the controller is not active", throttle_duration_sec=1.0)
            return
        now = self._advance()
        try:
            times, pos, vel = pm.trajectory_points(msg)
        except Exception as exc:  # noqa: BLE001 - reject like the controller, keep running
            self.get_logger().error(f"trajectory rejected: {exc}")
            return
        stamp = pm.stamp_to_s(msg.header.stamp)
        if stamp > 0:  # a start time on the wall clock, onto the trajectory clock
            stamp = now + (stamp - self._t_wall) * self.factor()
        reason = self.follower.set_trajectory(now, list(msg.joint_names), times, pos, vel, stamp)
        if reason:
            self.get_logger().error(f"trajectory rejected: {reason}")

    def _tick(self) -> None:
        t = self._advance()
        q, v = self.follower.state(t)
        f = self.factor()
        self.pub.publish(pm.joint_state(self._factory, self.joint_names, q, v * f, stamp_s=self._t_wall))


class OtherArmSim(Node):
    """The second arm on its fixed right-to-left trajectory."""

    def __init__(self, **kwargs: Any):
        super().__init__("other_arm_sim", **kwargs)
        self.declare_parameter("tf_prefix", OTHER_PREFIX)
        self.declare_parameter("joint_states_topic", OTHER_TOPIC)
        self.declare_parameter("rate_hz", 125.0)
        self.declare_parameter("autostart", True)
        self.declare_parameter("start_delay_s", 1.0)
        self.declare_parameter("duration_s", 8.0)
        self.declare_parameter("q_from", [float(v) for v in P_RIGHT])
        self.declare_parameter("q_to", [float(v) for v in P_LEFT])
        self.declare_parameter("back_and_forth", False)
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.joint_names = tuple(g("tf_prefix") + n for n in UR_JOINTS)
        self._factory = pm.as_factory(None)
        self._script_args = dict(duration_s=float(g("duration_s")), q_from=tuple(g("q_from")), q_to=tuple(g("q_to")),
                                 back_and_forth=bool(g("back_and_forth")))
        self.script = OtherArmScript(t0_s=float("inf"), **self._script_args)
        if g("autostart"):
            self.start(float(g("start_delay_s")))
        self.create_subscription(Empty, "~/start", lambda _m: self.start(float(g("start_delay_s"))), RELIABLE)
        self.pub = self.create_publisher(JointState, g("joint_states_topic"), STATES_QOS)
        self.create_timer(1.0 / float(g("rate_hz")), self._tick)

    def start(self, delay_s: float = 0.0) -> float:
        t0 = _now_s(self) + delay_s
        self.script = OtherArmScript(t0_s=t0, **self._script_args)
        self.get_logger().info(f"other arm starts its {self.script.duration_s:.1f} s move in {delay_s:.1f} s")
        return t0

    def _tick(self) -> None:
        now = _now_s(self)
        q, v = self.script.at(now)
        self.pub.publish(pm.joint_state(self._factory, self.joint_names, q, v, stamp_s=now))


def _run(factory) -> int:
    return spin_node(factory)


def main_driver() -> int:
    return _run(SimDriver)


def main_other_arm() -> int:
    return _run(OtherArmSim)


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    args = remove_ros_args(sys.argv if argv is None else argv)[1:]
    which = args[0] if args else ""
    if which == "driver":
        return main_driver()
    if which in ("other_arm", "other-arm"):
        return main_other_arm()
    sys.stderr.write("usage: python -m pls_planner.ros.sim driver|other_arm [--ros-args ...]\n")
    return 2


if __name__ == "__main__":
    sys.exit(main())
