"""The ``pls_planner`` ROS 2 node: PLS replanning for a UR10e beside a moving second arm.

Run: ``pls_planner --ros-args --params-file config/pls_planner.yaml`` (console script) or
``python -m pls_planner.ros.node``.

Topics (names are parameters, see docs/parameters.md):

- in: ``/joint_states`` (sensor_msgs/JointState; other joints in it are ignored), the other arm's
  ``/other_arm/joint_states`` (names with ``node.other_arm.tf_prefix``), ``~/goal_pose``
  (geometry_msgs/PoseStamped of the tool in the robot base frame, solved by IK) and
  ``~/goal_joints`` (sensor_msgs/JointState); a new goal preempts the old one; the controller's
  speed scaling ``/speed_scaling_state_broadcaster/speed_scaling`` (std_msgs/Float64, percent);
- out: ``/scaled_joint_trajectory_controller/joint_trajectory`` (trajectory_msgs/JointTrajectory,
  reliable), ``~/markers`` (visualization_msgs/MarkerArray), ``~/goal_status``
  (action_msgs/GoalStatusArray, reliable, transient-local: each goal's UUID and outcome),
  ``~/cycle`` (diagnostic_msgs/DiagnosticArray of every cycle: status, cycle time, predicted and
  measured planning time), ``/diagnostics`` (the latest status at ~1 Hz and on a level change);
- service: ``~/cancel`` (std_srvs/Trigger): hold the arm, cancel the goal.

The model runs in onnxruntime from its ONNX export, without torch (docs/install.md). A bad
parameter or parameter file stops the node at start with one FATAL line and exit status 2.

Bad or stale input (NaN, missing or misnamed joints, no states, a stale other arm, rejected
goals, a missing model) never crashes the node: it holds, publishes nothing unchecked and says
why on ``/diagnostics`` (ERROR, or STALE for stale states); see docs/architecture.md, *What the node does with bad input*.

The cycle itself is :class:`pls_planner.replan.cycle.PlannerCore` (no ROS in it); this module only
wires it: parameters with descriptors and a validating ``add_on_set_parameters_callback``,
subscriptions in one callback group, the timer in another. It spins on one thread by default
(``node.executor``), so that it answers within a cycle on virtual machines too, and a goal starts
a cycle at once instead of waiting for the timer. ``node.cpu_affinity`` pins the process.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import traceback
from collections import deque
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from action_msgs.msg import GoalStatusArray
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Bool, Float64, String
from std_srvs.srv import Trigger
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from rclpy.wait_for_message import wait_for_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

import pls_msgs_py as pm
from pls_msgs_py.attached import AttachedMarkers
import pls_msgs_py.scene as pm_scene

from ..cpu_affinity import parse_cpu_list, pin_process
from ..config import resolve_model_dir
from ..errors import ConfigError, ModelFileError, PlsError
from ..robot import Robot
from ..robots import load_robot
from ..replan.cycle import PlannerCore
from ..replan.goal_status import GoalRecord, goal_values
from ..replan.inputs import Arm
from ..replan.timeline import Receipt
from ..replan.report import CycleOutput, DiagnosticsRate, Level
from ..replan.segments import Command, CommandKind
from ..replan.settings import ParamSpec, all_specs, config_from, obstacles_from, settings_from, validate
from .polled import PolledGroup, PolledSubscription
from .spin import spin_node

NODE_NAME = "pls_planner"
CYCLE_TOPIC = f"/{NODE_NAME}/cycle"  # node.cycle_topic's default, resolved
GOAL_STATUS_TOPIC = f"/{NODE_NAME}/goal_status"
KEEP_NEWEST = 4  # joint states decoded at least per take (the newest)

_TYPES = {"bool": ParameterType.PARAMETER_BOOL, "integer": ParameterType.PARAMETER_INTEGER,
          "double": ParameterType.PARAMETER_DOUBLE, "string": ParameterType.PARAMETER_STRING,
          "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY, "string_array": ParameterType.PARAMETER_STRING_ARRAY}

RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=10)
LATCHED = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     history=HistoryPolicy.KEEP_LAST, depth=1)
OBSTACLES_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                           history=HistoryPolicy.KEEP_LAST, depth=50)


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    unit = f" [{spec.unit}]" if spec.unit else ""
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.kind], description=spec.description + unit,
                            read_only=spec.read_only)
    if spec.kind == "double" and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    if spec.kind == "integer" and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    if spec.choices:
        d.additional_constraints = f"one of {list(spec.choices)}"
    elif spec.kind == "double_array" and spec.low is not None:
        d.additional_constraints = f"each value in [{spec.low}, {spec.high}]"
    return d


_MODE_NAMES = {"pls": "PLS", "line": "PLS (line proposer)", "rrtconnect": "RRTConnect fallback"}


def load_model(cfg: Any, logger: Any, fallback: bool = True) -> Any:
    """The model of ``cfg.pls.model_dir`` (either kind: :func:`learning.geometry_runtime.load_any`).
    When it is missing, corrupt or for another
    robot: None with a WARN (``fallback``: plain range-shaped RRTConnect), else
    :class:`ModelFileError` naming the directory and the reason."""
    path = resolve_model_dir(cfg.pls.model_dir)
    try:
        if not path.exists():
            raise ModelFileError(f"PLS model {path}: no such directory")
        from ..learning.geometry_runtime import load_any

        try:
            return load_any(path)
        except ModelFileError:
            raise
        except (PlsError, OSError, RuntimeError, ValueError) as exc:
            raise ModelFileError(f"PLS model {path}: {type(exc).__name__}: {exc}") from exc
    except ModelFileError as exc:
        if not fallback:
            raise ModelFileError(f"{exc} (node.model_fallback is false: not starting)") from exc
        logger.warning(f"{exc}: planning straight to the goal with range-shaped RRTConnect (node.model_fallback)")
        return None


class PlsPlannerNode(Node):
    """See the module docstring. ``model``: inject a model object (tests); None: load
    ``pls.model_dir`` unless ``node.fallback_rrtconnect``."""

    def __init__(self, *, model: Any = None, parameter_overrides: list | None = None, **kwargs: Any):
        super().__init__(NODE_NAME, parameter_overrides=parameter_overrides, **kwargs)
        self._factory = pm.as_factory(None)
        self._specs = {s.name: s for s in all_specs()}
        for spec in self._specs.values():
            if spec.name == "node.controller_joint_names":
                continue  # declared below, its default depends on the robot
            if spec.kind == "string_array" and not spec.default:  # [] would declare a byte array
                self.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY, _descriptor(spec))
                continue
            self.declare_parameter(spec.name, spec.default, _descriptor(spec))
        flat = self._values()
        try:
            cfg = config_from(flat)
        except ConfigError as exc:
            raise ConfigError(f"invalid parameters: {exc}") from exc
        robot = self._load_robot(cfg)
        spec = self._specs["node.controller_joint_names"]
        self.declare_parameter(spec.name, list(robot.joint_names), _descriptor(spec))
        flat = self._values()
        reason = validate(self._specs, {}, flat, started=False)
        if reason:
            raise ConfigError(f"invalid parameters: {reason}")
        settings = settings_from(flat)
        self.controller_joint_names = tuple(settings.controller_joint_names) or robot.joint_names
        if len(self.controller_joint_names) != len(robot.joint_names):
            raise ConfigError(f"node.controller_joint_names needs {len(robot.joint_names)} names, "
                              f"got {list(self.controller_joint_names)}")
        obstacles = obstacles_from(settings)
        self._injected_model = model
        if model is None and not settings.fallback_rrtconnect and settings.proposer == "model":
            model = load_model(cfg, self.get_logger(), settings.model_fallback)
        elif settings.fallback_rrtconnect:
            self.get_logger().warning("node.fallback_rrtconnect: planning straight to the goal with range-shaped "
                                      "RRTConnect, no PLS")
        if settings.cpu_affinity:
            cpus = pin_process(parse_cpu_list(settings.cpu_affinity))
            self.get_logger().info(f"pinned to CPU(s) {sorted(cpus)} (node.cpu_affinity)")
        self.core = PlannerCore(robot, cfg, settings, obstacles, model, clock=self.now_s, logger=self.get_logger())
        self.core.state.pull_states = self.pull_states  # a hold is at the freshest state
        self.feed = pm.StateFeed(self.core, deserialize=lambda raw: deserialize_message(raw, JointState))
        self.robot = robot
        self._flat = flat
        self._dirty = False
        self._param_lock = threading.Lock()
        self._cycle_lock = threading.Lock()  # one cycle at a time (timer, or a goal's immediate cycle)
        self._cycle_ms: deque[float] = deque(maxlen=1000)  # the latest cycle times [ms]
        self.cycle_errors = 0

        self._sub_group = MutuallyExclusiveCallbackGroup()
        self._timer_group = MutuallyExclusiveCallbackGroup()
        s = settings
        own_topic, other_topic = s.joint_states_topic, s.other_arm_joint_states_topic
        # joint states raw (serialized), read in place (pls_msgs_py.JointStateDecoder): taken from
        # their queues when a cycle needs them (.polled), or one executor callback per message
        self._state_lock = threading.Lock()
        self._polls: list[tuple[tuple[Arm, ...], PolledSubscription]] = []
        topics = [((Arm.OWN, Arm.OTHER), own_topic)] if s.other_arm_enabled and other_topic == own_topic else \
            [((Arm.OWN,), own_topic)] + ([((Arm.OTHER,), other_topic)] if s.other_arm_enabled else [])
        polled = PolledGroup()
        for arms, topic in topics:
            if s.joint_states_polled:
                self._polls.append((arms, PolledSubscription(self, JointState, topic, polled)))
            else:
                self.create_subscription(JointState, topic, lambda raw, a=arms: self._deliver(a, raw, None),
                                         qos_profile_sensor_data, callback_group=self._sub_group, raw=True)
        self.create_subscription(PoseStamped, "~/goal_pose", self._on_goal_pose, RELIABLE, callback_group=self._sub_group)
        self.create_subscription(JointState, "~/goal_joints", self._on_goal_joints, RELIABLE,
                                 callback_group=self._sub_group)
        self.trajectory_pub = self.create_publisher(JointTrajectory, s.trajectory_topic, RELIABLE)
        self.markers_pub = self.create_publisher(MarkerArray, s.markers_topic, RELIABLE)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, s.diagnostics_topic, RELIABLE)
        self.cycle_pub = self.create_publisher(DiagnosticArray, s.cycle_topic, RELIABLE)
        self._diagnostics_rate = DiagnosticsRate(s.diagnostics_period_s)
        self.goal_status_pub = self.create_publisher(GoalStatusArray, "~/goal_status", LATCHED)
        self.goal_results_pub = self.create_publisher(DiagnosticArray, "~/goal_results", LATCHED)
        # the live collision scene: obstacles in, the whole scene out (for RViz)
        self.scene_pub = self.create_publisher(MarkerArray, "~/scene", LATCHED)
        self.create_subscription(MarkerArray, "~/obstacles", self._on_obstacles, OBSTACLES_QOS,
                                 callback_group=self._sub_group)
        self._scene_version = -1
        self._publish_scene()
        self.core.goals.sink = self._publish_goal_status
        self._publish_goal_status([])
        self._attached_markers = AttachedMarkers()
        self._attached_params = robot.attached
        self.create_subscription(MarkerArray, "~/attached_objects", self._on_attached_objects, LATCHED,
                                 callback_group=self._sub_group)
        self.create_subscription(Float64, s.speed_scaling_topic, self._on_speed_scaling, qos_profile_sensor_data,
                                 callback_group=self._sub_group)
        self.create_service(Trigger, "~/cancel", self._on_cancel, callback_group=self._timer_group)
        if s.program_running_topic:  # reliable, volatile: matches the driver's transient-local publisher
            self.create_subscription(Bool, s.program_running_topic, self._on_program_running, RELIABLE,
                                     callback_group=self._timer_group)
        self.timer = self.create_timer(s.cycle_period_s, self._on_timer, callback_group=self._timer_group)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._bad_input_logged: dict[str, float] = {}  # kind -> when last logged
        self._goal_cycle_s = -math.inf  # when a goal last started a cycle (time.monotonic)
        # jumps of the clock (use_sim_time: a looped bag restarting, a replay resumed or seeked)
        sim_time = bool(self.get_parameter("use_sim_time").value)
        forward_s = max(0.5, 5.0 * s.cycle_period_s)
        self.core.timeline.forward_jump_s = forward_s if sim_time else 0.0
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=int(forward_s * 1e9)),
                          min_backward=Duration(nanoseconds=-int(self.core.timeline.backward_tolerance_s * 1e9)),
                          on_clock_change=False), post_callback=self._on_time_jump)
        self.get_logger().info(
            f"pls_planner ready: mode {_MODE_NAMES[self.core.state.mode]}, "
            f"cycle {s.cycle_period_s:.3f} s, {len(obstacles)} static obstacle(s), other arm "
            f"{'on ' + other_topic if s.other_arm_enabled else 'off'}, commands on {s.trajectory_topic}")

    # -- helpers ----------------------------------------------------------------------------------
    def _load_robot(self, cfg: Any) -> Robot:
        """The robot of ``robot.*``: from ``robot.urdf_path``, or (``robot.description_source``:
        topic) from the URDF text on ``robot.description_topic``, waited for at start."""
        rc = cfg.robot
        if rc.description_source != "topic":
            return load_robot(rc)
        topic, wait_s = rc.description_topic, rc.description_timeout_s
        self.get_logger().info(f"waiting up to {wait_s:.1f} s for the robot description on {topic} "
                               "(robot.description_source: topic)")
        ok, msg = wait_for_message(String, self, topic, qos_profile=LATCHED, time_to_wait=wait_s)
        if not ok or msg is None:
            raise ModelFileError(f"no robot description on {topic} within {wait_s:.1f} s "
                                 "(robot.description_timeout_s); is robot_state_publisher running?")
        robot = load_robot(rc, urdf_xml=msg.data)
        kinds = sorted({sg.kind for sg in robot.arm_segments})
        self.get_logger().info(f"robot description from {topic}: {len(robot.arm_segments)} collision element(s) "
                               f"({', '.join(kinds)}) checked as fitted capsules, {len(robot.attached)} attached "
                               "object(s)")
        return robot

    @property
    def parameters_pending(self) -> bool:
        """A parameter change was accepted and waits for the next cycle to be applied."""
        return self._dirty

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _values(self) -> dict[str, Any]:
        out = {}
        for name in self._specs:
            if self.has_parameter(name):
                v = self.get_parameter_or(name, Parameter(name, Parameter.Type.STRING_ARRAY, [])).value
                out[name] = list(v) if isinstance(v, (tuple, list)) or hasattr(v, "tolist") else v
        return out

    def _bad_input(self, what: str, exc: Exception) -> None:
        """Log a refused input message: at most once per kind and second, not at 125 Hz (the
        cycle's diagnostic reports every fault while it is recent)."""
        key = f"{what}:{type(exc).__name__}"
        now = self.now_s()
        if now - self._bad_input_logged.get(key, -math.inf) >= 1.0:
            self._bad_input_logged[key] = now
            self.get_logger().error(f"ignoring {what}: {exc}")

    # -- callbacks ------------------------------------------------------------------------------
    # messages are converted here (pls_msgs_py.to_core): joint states raw (serialized), taken when a
    # cycle needs them and read in place; the core notes the clock's epoch, they carry their receipt time
    def pull_states(self) -> int:
        """Take the queued joint states of both arms into the core: before a cycle, and when a
        hold reads the freshest state; returns how many."""
        n = 0
        with self._state_lock:
            epoch = self.core.timeline.epoch  # first the epoch, then the time (a jump between: dropped)
            now = self.now_s()
            for arms, poll in self._polls:
                batch = poll.take(now)
                n += len(batch)
                if not batch:
                    continue
                # decoded: the states the estimates use (the velocity window back from the newest),
                # at least the newest KEEP_NEWEST; older ones are only counted
                keep_s = max(self.core.state_window_s(a) for a in arms) + 0.02
                t_new = batch[-1][1]
                first = next((i for i, (_r, t) in enumerate(batch) if t >= t_new - keep_s), len(batch))
                first = max(0, min(first, len(batch) - KEEP_NEWEST))
                for arm in arms:
                    self.feed.skip(arm, first)
                for raw, recv_s in batch[first:]:
                    self._deliver(arms, raw, Receipt(epoch, recv_s))
        return n

    def _deliver(self, arms: tuple[Arm, ...], raw: bytes, receipt: Receipt | None) -> None:
        for arm in arms:
            try:
                self.feed.deliver(arm, raw, receipt=receipt)
            except PlsError as exc:
                s = self.core.settings
                topic = s.joint_states_topic if arm == Arm.OWN else s.other_arm_joint_states_topic
                self._bad_input(f"{topic} ({arm} arm)" if len(arms) > 1 else topic, exc)

    def _on_time_jump(self, jump: TimeJump) -> None:
        if self.core.on_time_jump(self.now_s(), jump.delta.nanoseconds * 1e-9) is not None:
            self._bad_input_logged.clear()  # their times are on the old timeline

    def _on_attached_objects(self, msg: MarkerArray) -> None:
        """Objects attached at runtime (~/attached_objects), with those of robot.attached_objects;
        a marker on an unknown link is refused with its reason, the rest applies."""
        markers = self._attached_markers
        refused = markers.apply(msg)
        for key, obj in list(markers.objects.items()):
            try:
                self.robot.attached_segment(obj)
            except PlsError as exc:
                refused.append(f"marker {key[0]}/{key[1]}: {exc}")
                del markers.objects[key]
        with self._cycle_lock:  # between cycles
            try:
                self.core.set_attached_objects(list(self._attached_params) + list(markers.objects.values()))
            except PlsError as exc:
                refused.append(str(exc))
        for reason in refused:
            self._bad_input("~/attached_objects", ValueError(reason))
        self.get_logger().info(f"attached objects: {[o.name for o in self.robot.attached]}")

    def _on_speed_scaling(self, msg: Float64) -> None:
        try:
            self.core.on_speed_scaling(msg.data, self.now_s())
        except ValueError as exc:
            self._bad_input(self.core.settings.speed_scaling_topic, exc)

    def _on_obstacles(self, msg: MarkerArray) -> None:
        """An ~/obstacles MarkerArray: its edits go to the next cycle; the markers refused, with
        their reasons, on /diagnostics at once (status ``pls_planner: scene``)."""
        edits, errors = pm_scene.scene_edits(msg, self.core.state.frames)
        self.core.state.live_scene.submit(edits)
        n = len(msg.markers)
        if errors:
            text = f"{len(errors)} of {n} obstacle marker(s) refused: " + "; ".join(errors[:5]) + (
                f"; and {len(errors) - 5} more" if len(errors) > 5 else "")
            self.get_logger().warning(text)
            level = Level.WARN
        else:
            text, level = f"{n} obstacle marker(s) taken", Level.OK
        st = pm.diagnostic_status(self._factory, level, f"{NODE_NAME}: scene", text,
                                  {"refused": len(errors), "markers": n, **{f"refused_{k}": e for k, e in enumerate(errors[:20])}},
                                  hardware_id="ur10e")
        self.diagnostics_pub.publish(pm.diagnostic_array(self._factory, [st], self.now_s()))

    def _publish_scene(self) -> None:
        ls = self.core.state.live_scene
        if ls.version == self._scene_version:
            return
        self._scene_version = ls.version
        self.scene_pub.publish(pm_scene.scene_markers(self._factory, self.robot.base_frame, ls.static, ls.live(),
                                                      self.now_s()))

    def _on_program_running(self, msg: Bool) -> None:
        if msg.data:
            return
        with self._cycle_lock:  # between cycles
            self.core.program_stopped(f"the robot program stopped ({self.core.settings.program_running_topic} false): "
                                      "goal aborted, nothing more is sent until a new goal")

    def _on_cancel(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._cycle_lock:  # never in the middle of a cycle (goals start cycles from their callbacks)
            self.pull_states()
            response.success, response.message = self.core.cancel(self._send_command)
        return response

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        self.core.submit_goal(pm.goal_request("pose", msg, self.robot))
        self._cycle_now()

    def _on_goal_joints(self, msg: JointState) -> None:
        self.core.submit_goal(pm.goal_request("joints", msg, self.robot))
        self._cycle_now()

    def _cycle_now(self) -> None:
        """Run a cycle now (a new goal), and restart the timer's period from here. Goals in a
        burst start at most one cycle per period; the timer's next cycle takes the latest of the
        others (the cycle validates only the latest pending goal)."""
        t = time.monotonic()
        if t - self._goal_cycle_s < self.core.settings.cycle_period_s:
            return
        self._goal_cycle_s = t
        self.timer.reset()
        self._on_timer()

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        changes = {}
        for p in params:
            v = p.value
            changes[p.name] = list(v) if hasattr(v, "tolist") or isinstance(v, tuple) else v
        with self._param_lock:
            reason = validate(self._specs, self._flat, changes, started=True)
            if reason:
                self.get_logger().warning(f"parameter change rejected: {reason}")
                return SetParametersResult(successful=False, reason=reason)
            self._flat = {**self._flat, **{k: v for k, v in changes.items() if k in self._specs}}
            self._dirty = True
        return SetParametersResult(successful=True, reason="")

    def _apply_parameters(self) -> None:
        with self._param_lock:
            flat, self._dirty = dict(self._flat), False
        cfg = config_from(flat)
        settings = settings_from(flat)
        old = self.core.settings
        model = None
        if self.core.model is None and not settings.fallback_rrtconnect and old.fallback_rrtconnect:
            model = self._injected_model or load_model(cfg, self.get_logger(), fallback=True)
        self.core.reconfigure(cfg, settings, model)
        self._diagnostics_rate.period_s = settings.diagnostics_period_s
        if settings.cycle_period_s != old.cycle_period_s:
            self.timer.timer_period_ns = int(settings.cycle_period_s * 1e9)
        self.get_logger().info("parameters applied")

    def _on_timer(self) -> None:
        if not self._cycle_lock.acquire(blocking=False):
            return  # a cycle is running on another executor thread (node.executor: multi)
        try:
            self._run_cycle()
        finally:
            self._cycle_lock.release()

    def _run_cycle(self) -> None:
        try:
            if self._dirty:
                self._apply_parameters()
            self.pull_states()
            out = self.core.cycle(self._send_command)
        except Exception as exc:  # noqa: BLE001 - a bug must not leave the arm moving unsupervised
            self.cycle_errors += 1
            self.get_logger().error(f"planning cycle crashed: {exc}\n{traceback.format_exc()}")
            out = CycleOutput(level=Level.ERROR, message=f"planning cycle crashed: {exc}")
            st = self.core.own_state()
            if st is not None:
                hold = Command(CommandKind.HOLD, st[0], None, "cycle crashed")
                self._send_command(hold)
                out.commands.append(hold)
        self._publish(out)

    # -- output ---------------------------------------------------------------------------------
    def _publish(self, out: CycleOutput) -> None:
        s = self.core.settings
        f = self._factory
        now = self.now_s()
        if s.publish_markers and out.markers is not None:
            m = out.markers
            self.markers_pub.publish(pm.marker_array(f, self.robot.base_frame, now, candidates=m.candidates,
                                                subgoal_segments=m.subgoal_segments, subgoal_tool=m.subgoal_tool,
                                                tool_path=m.tool_path, goal_tool=m.goal_tool))
        cycle_ms = out.cycle_s * 1e3
        self._cycle_ms.append(cycle_ms)
        extra = dict(out.values)
        if out.events:
            extra["events"] = " | ".join(out.events)
        extra["commands"] = ",".join(c.kind for c in out.commands) or "none"
        extra["own_states_received"] = self.feed.received.get(Arm.OWN, 0)
        extra["other_states_received"] = self.feed.received.get(Arm.OTHER, 0)
        extra.update(goal_values(self.core.goals, self.core.goal is not None))
        msg = pm.planner_diagnostics(f, out.level, out.message, cycle_ms=cycle_ms, predicted_t95_s=out.predicted_t95_s,
                                     planning_time_s=out.planning_time_s, stamp_s=now, extra=extra)
        self.cycle_pub.publish(msg)
        self._publish_scene()
        if self._diagnostics_rate.due(now, out.level):
            self.diagnostics_pub.publish(msg)

    def _publish_goal_status(self, goals: list[GoalRecord]) -> None:
        """~/goal_status (each goal's UUID, its message's stamp, its state) and ~/goal_results
        (each goal's result: state, reason, time to goal), on every change of a goal."""
        f = self._factory
        self.goal_status_pub.publish(pm.goal_status_array(f, [(g.uuid, g.stamp_ns, g.status) for g in goals]))
        self.goal_results_pub.publish(pm.goal_results(f, [(g.hex, *g.result()) for g in goals], self.now_s(),
                                                      NODE_NAME))

    def _send_command(self, cmd: Command) -> None:
        self.trajectory_pub.publish(self._command_msg(cmd))

    def _command_msg(self, cmd: Command) -> JointTrajectory:
        f = self._factory
        if cmd.kind == CommandKind.HOLD:
            return pm.hold_joint_trajectory(f, cmd.q, self.controller_joint_names, self.core.settings.hold_time_s,
                                      frame_id=self.robot.base_frame)
        return pm.joint_trajectory(f, cmd.trajectory, self.controller_joint_names, current=cmd.q,
                                   frame_id=self.robot.base_frame, max_points=self.core.settings.max_points)


def main(args: list[str] | None = None) -> int:
    return spin_node(PlsPlannerNode, executor=lambda node: node.core.settings.executor, num_threads=3, args=args,
                     name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
