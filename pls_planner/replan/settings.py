"""The node's parameters without ROS: names, defaults, ranges, descriptions and validation.

Two groups, both ROS parameters of the ``pls_planner`` node and both read from
``config/pls_planner.yaml`` (``pls_planner: ros__parameters:``):

- the core configuration (``robot.*``, ``collision.*``, ``planning.*``, ``trajectory.*``, ``ik.*``,
  ``pls.*``, ``range_shaping.*``): flattened with dots, validated by building the core
  :class:`~pls_planner.config.PlsConfig`;
- the node's own ``node.*`` parameters, :class:`NodeSettings` (:data:`NODE_PARAMS`).

Every parameter is declared once, as a :func:`~pls_planner.params.param` field of those frozen
dataclasses (default, sentence, unit, range); the specs here, the node's descriptors,
``docs/parameters.md`` and ``config/pls_planner.yaml`` (:mod:`.parameter_docs`) come from them.

:func:`validate` answers a proposed change with None (accepted) or the reason it is rejected;
the node calls it from its ``add_on_set_parameters_callback``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping, Sequence

from ..config import PlsConfig, config_from_mapping
from ..params import ParamSpec, build, check_value, flatten, param, spec_of, unflatten, walk_params
from ..cpu_affinity import parse_cpu_list
from ..errors import ConfigError, PlsError
from ..scene import Obstacle
from ..scene_files import check_obstacle_entries, static_obstacles

__all__ = ["ParamSpec", "NODE_PARAMS", "NodeSettings", "core_specs", "all_specs", "flatten", "unflatten",
           "validate", "settings_from", "config_from", "obstacles_from", "DEFAULT_TABLE"]

DEFAULT_TABLE = json.dumps({"type": "box", "size": [2.2, 1.6, 0.06], "pose": [0.7, 0.0, -0.031, 0.0, 0.0, 0.0, 1.0]})
READ_ONLY_CORE = ("robot.",)


def _check_pose(v: Sequence[float]) -> str | None:
    if len(v) != 7:
        return f"expected [x, y, z, qx, qy, qz, qw] (7 values), got {len(v)}"
    if not all(math.isfinite(x) for x in v):
        return "values must be finite"
    if math.sqrt(sum(x * x for x in v[3:])) < 1e-6:
        return "the quaternion has zero norm"
    return None


_check_obstacles = check_obstacle_entries


def _check_topic(v: str) -> str | None:
    if not v or " " in v:
        return f"not a valid topic name: {v!r}"
    return None


def _check_cpus(v: str) -> str | None:
    try:
        parse_cpu_list(v)
    except ConfigError as exc:
        return str(exc)
    return None


def core_specs() -> tuple[ParamSpec, ...]:
    """Specs of the core configuration parameters (:class:`~pls_planner.config.PlsConfig`, from
    its :func:`~pls_planner.config.param` fields), in declaration order."""
    return tuple(spec_of(name, f, default, read_only=name.startswith(READ_ONLY_CORE))
                 for name, f, default in walk_params(PlsConfig))


def all_specs() -> tuple[ParamSpec, ...]:
    """Every parameter of the node: the core configuration's, then its own ``node.*``."""
    return core_specs() + NODE_PARAMS


def validate(specs: Mapping[str, ParamSpec], current: Mapping[str, Any], changes: Mapping[str, Any],
             started: bool = True) -> str | None:
    """None when ``changes`` (name -> value) may be applied over ``current``; else the reason."""
    for name, value in changes.items():
        spec = specs.get(name)
        if spec is None:
            continue  # parameters we do not own (use_sim_time, ...)
        if started and spec.read_only:
            return f"{name} is read-only after start-up"
        reason = check_value(spec, value)
        if reason:
            return reason
    merged = {**current, **changes}
    try:
        config_from(merged)
        settings_from(merged)
    except (ConfigError, PlsError, ValueError, TypeError) as exc:
        return str(exc)
    return None


def config_from(flat: Mapping[str, Any]) -> PlsConfig:
    """The core configuration from flat parameter values (``node.*`` ignored)."""
    core = unflatten({k: v for k, v in flat.items() if not k.startswith("node.") and "." in k})
    return config_from_mapping(core, where="parameters")


@dataclass(frozen=True)
class NodeSettings:
    """The node's own ``node.*`` parameters as typed values; ``other_arm_x`` is the parameter
    ``node.other_arm.x`` (also ``speed_scaling_``, ``following_`` and ``goal_frame_``)."""

    cycle_period_s: float = param(0.1, "Period of the replanning timer.", unit="s", low=0.01, high=5.0)
    executor: str = param("single", "How the node's callbacks are run: single (one thread, SingleThreadedExecutor) "
                                    "or multi (MultiThreadedExecutor, 3 threads; slow on virtual machines, where each "
                                    "handoff of the Python lock to an idle vCPU costs milliseconds).",
                          choices=("single", "multi"), read_only=True)
    cpu_affinity: str = param("", "CPUs the node's process runs on, in taskset -c syntax ('1', '0,2-3'); empty: "
                                  "leave the affinity as started.", read_only=True, check=_check_cpus)
    joint_states_topic: str = param("/joint_states", "Joint states of the planned arm.", read_only=True,
                                    check=_check_topic)
    joint_states_polled: bool = param(True, "Both arms' joint states are taken from their queues when a cycle needs "
                                            "them (true), or each message is handed to a callback by the executor "
                                            "(false: a few hundred microseconds of Python per message).",
                                      read_only=True)
    trajectory_topic: str = param("/scaled_joint_trajectory_controller/joint_trajectory",
                                  "JointTrajectory command topic of the controller (reliable QoS).", read_only=True,
                                  check=_check_topic)
    markers_topic: str = param("~/markers", "MarkerArray of the cycle.", read_only=True, check=_check_topic)
    diagnostics_topic: str = param("/diagnostics", "DiagnosticArray: the latest status about every "
                                                   "node.diagnostics_period_s, and at once when its level changes.",
                                   read_only=True, check=_check_topic)
    cycle_topic: str = param("~/cycle", "DiagnosticArray of every cycle: its status, cycle_ms, predicted and measured "
                                        "planning time.", read_only=True, check=_check_topic)
    diagnostics_period_s: float = param(1.0, "Period of /diagnostics; a change of level is published at once.",
                                        unit="s", low=0.05, high=60.0)
    controller_joint_names: tuple[str, ...] = param((), "Joint names the controller expects, in the robot's joint "
                                                        "order (empty: the robot's, with robot.tf_prefix).",
                                                    read_only=True)
    joint_state_timeout_s: float = param(0.2, "Joint states older than this are stale: hold, no new segment, "
                                              "diagnostic STALE.", unit="s", low=0.01, high=60.0)
    input_fault_hold_s: float = param(0.5, "After a bad joint state (NaN/inf, missing, duplicate or misnamed joints "
                                           "of the arm) the node holds, plans nothing and reports ERROR for this long.",
                                      unit="s", low=0.0, high=60.0)
    on_rejected_goal: str = param("keep", "A rejected goal: keep the previous goal (keep) or hold and drop it (hold).",
                                  choices=("keep", "hold"))
    goal_history: int = param(10, "Goals listed on ~/goal_status and ~/goal_results (the latest; terminal ones stay "
                                  "listed until newer goals push them out).", low=1, high=1000, read_only=True)
    goal_timeout_s: float = param(0.0, "A goal not reached this long after it was accepted is given up: hold, "
                                        "ABORTED (0: never).", unit="s", low=0.0, high=3600.0)
    model_fallback: bool = param(True, "A PLS model that is missing, corrupt or for another robot: plan with "
                                       "range-shaped RRTConnect with a WARN (true), or refuse to start with a "
                                       "ModelFileError (false).", read_only=True)
    start_tolerance_rad: float = param(0.05, "A segment is published only if the measured state is within this of "
                                             "its first point (it starts at the current state).", unit="rad",
                                       low=1e-4, high=0.5)
    fallback_rrtconnect: bool = param(False, "Plan straight to the goal with range-shaped RRTConnect instead of PLS "
                                             "(also used when the model is missing).")
    proposer: str = param("model", "What offers the PLS step's subgoals: model (the learned model of pls.model_dir) "
                                   "or line (candidates on and near the straight line to the goal, times from a "
                                   "distance-only model, no network: Line-S of pls eval). Ignored with "
                                   "fallback_rrtconnect.", choices=("model", "line"))
    fallback_time_limit_s: float = param(0.5, "RRTConnect budget per cycle in fallback mode.", unit="s", low=0.005,
                                         high=10.0)
    plan_budget_s: float = param(0.02, "RRTConnect time per cycle, all plan attempts together (fallback mode: at "
                                       "most fallback_time_limit_s); a plan that does not fit is tried again next "
                                       "cycle.", unit="s", low=0.002, high=10.0)
    shorten_segments: bool = param(True, "Shorten each planned path (shortening.shorten within "
                                          "planning.shorten_time_s and planning.shorten_shortcuts) before it is "
                                          "time-parameterized.")
    blend_corners: bool = param(True, "Pass the corners of a segment within trajectory.blend_tolerance_rad instead of "
                                      "stopping there (a blend that touches the scene shrinks, down to a stop).")
    plan_ahead_s: float = param(0.25, "While a segment to a subgoal runs, plan the next step from a state this far "
                                      "ahead on it and, when clear, replace the segment's tail, so that the arm "
                                      "does not wait at the subgoal (0: plan from rest only).", unit="s", low=0.0,
                                high=5.0)
    wait_budget_max_s: float = param(0.05, "While the arm waits at rest for a plan, each cycle whose plans all fail "
                                           "doubles its RRTConnect budget, up to this (back to plan_budget_s once "
                                           "a segment is published or a new goal arrives).", unit="s", low=0.002,
                                     high=10.0)
    max_plan_attempts: int = param(3, "Plans tried per cycle when a plan fails or its segment is predicted to "
                                      "collide.", low=1, high=20)
    goal_tolerance_rad: float = param(0.01, "The goal is reached when every joint is within this of it.", unit="rad",
                                      low=1e-5, high=0.5)
    hold_time_s: float = param(0.1, "The time_from_start of the hold point: how soon the controller is to stop there.", unit="s", low=0.0, high=2.0)
    hold_settle_timeout_s: float = param(0.5, "After a hold the node plans once the arm is within "
                                              "start_tolerance_rad of it; an arm not there this long after the hold is "
                                              "held again at its measured state.", unit="s", low=0.05, high=10.0)
    check_dt_s: float = param(0.04, "Largest time step when a segment is checked over time.", unit="s", low=0.001,
                              high=0.5)
    check_tail_s: float = param(0.3, "The end state of a segment is also checked for this long after the segment's "
                                     "end.", unit="s", low=0.0, high=10.0)
    check_time_margin_s: float = param(0.1, "The robot may run this much early or late against the other arm's "
                                            "extrapolated motion (latency).", unit="s", low=0.0, high=2.0)
    check_margin_growth: float = param(0.3, "The time margin grows by this many seconds per second of look-ahead "
                                            "(the other arm may speed up or slow down along its path).", unit="s/s",
                                       low=0.0, high=2.0)
    evade_when_idle: bool = param(True, "At its reached goal the arm moves out of the way of the other arm when that "
                                        "is predicted to hit it, and back to the goal once clear, with a WARN "
                                        "(true); or it stays and only warns (false).")
    threat_horizon_s: float = param(1.0, "When no segment towards the goal is safe and staying put is predicted to be "
                                         "hit within this, retreat to an earlier rest state, else escape (0: never).",
                                    unit="s", low=0.0, high=10.0)
    escape_budget_s: float = param(0.03, "When staying put is predicted to be hit and no retreat works, search this "
                                         "much wall time for an escape segment away from the other arm's predicted "
                                         "path (0: never).", unit="s", low=0.0, high=1.0)
    escape_candidates: int = param(32, "Escape targets sampled near the current state (arm raised, pan turned, "
                                       "random 0.3-1.0 rad offsets).", low=1, high=1000)
    escape_tries: int = param(6, "Escape targets (the clearest) whose segments are checked over time.", low=1,
                              high=100)
    plan_sweep_s: float = param(1.5, "Plans first avoid the other arm's extrapolated states over this horizon (0: "
                                     "only its latest state).", unit="s", low=0.0, high=10.0)
    plan_sweep_samples: int = param(4, "Predicted states of the other arm in that sweep.", low=2, high=16)
    max_points: int = param(0, "Most points per JointTrajectory (0: every sample).", low=0, high=100000)
    publish_markers: bool = param(True, "Publish the MarkerArray.")
    seed: int = param(0, "Seed of the subgoal sampling and the escape candidates (0: a fresh seed).", low=0,
                      high=2**31 - 1)
    scene_file: str = param("", "Problem file (JSON Lines) whose scene obstacles are the static obstacles (empty: "
                                "node.obstacles).", read_only=True)
    scene_id: str = param("", "Id of the record in node.scene_file (empty: the first).", read_only=True)
    obstacles: tuple[str, ...] = param((DEFAULT_TABLE,), "Static obstacles, one JSON object per entry in the problem "
                                                         "file format (robot base frame).", read_only=True,
                                       check=_check_obstacles)
    speed_scaling_topic: str = param("/speed_scaling_state_broadcaster/speed_scaling", "The controller's speed "
                                     "scaling (std_msgs/Float64): segments are checked on the timeline it implies.",
                                     read_only=True, check=_check_topic)
    speed_scaling_unit: str = param("percent", "Its unit: percent (0-100, ur_robot_driver's "
                                               "speed_scaling_state_broadcaster) or fraction (0-1).",
                                    choices=("percent", "fraction"))
    following_tolerance_rad: float = param(0.1, "The arm follows a segment while its measured state is within this of "
                                                "the segment's states over following.lag_s of the (scaled) timeline "
                                                "up to when that state was measured.", unit="rad", low=0.005,
                                           high=3.0)
    following_timeout_s: float = param(0.2, "Off by more than the tolerance this long: not following (ERROR, hold).",
                                       unit="s", low=0.0, high=10.0)
    following_lag_s: float = param(0.15, "How far the arm may lag the commanded timeline (command latency, "
                                         "controller tracking).", unit="s", low=0.0, high=2.0)
    following_retry_s: float = param(1.0, "After a not-following hold, plan again from the measured state once the "
                                          "arm moves, the speed scaling comes back from 0, or after this long.",
                                     unit="s", low=0.05, high=60.0)
    not_following_abort_s: float = param(2.0, "The arm has not followed the commanded segments for this long "
                                               "(a protective stop, the controller inactive): the goal is ABORTED "
                                               "and nothing more is sent until a new goal (0: never, it retries).",
                                         unit="s", low=0.0, high=600.0)
    program_running_topic: str = param("/io_and_status_controller/robot_program_running", "The std_msgs/Bool of the "
                                       "robot program (ur_robot_driver): false aborts the goal at once, as "
                                       "not_following_abort_s does (empty: not subscribed).", read_only=True)
    goal_frame_extra_name: str = param("", "One more frame goal poses may be given in (e.g. world; empty: only "
                                           "base_link and base).", read_only=True)
    goal_frame_extra_pose: tuple[float, ...] = param((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), "The pose of base_link in "
                                                     "that frame [x, y, z, qx, qy, qz, qw].", unit="m, quaternion",
                                                     read_only=True, check=_check_pose)
    other_arm_enabled: bool = param(True, "A second UR10e is present.", read_only=True)
    other_arm_joint_states_topic: str = param("/other_arm/joint_states", "Joint states of the other arm.",
                                              read_only=True, check=_check_topic)
    other_arm_tf_prefix: str = param("other_", "Joint name prefix of the other arm.", read_only=True)
    other_arm_base_pose: tuple[float, ...] = param((1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0),
                                                   "The other arm's base pose in our base frame [x, y, z, qx, qy, qz, "
                                                   "qw].", unit="m, quaternion", read_only=True, check=_check_pose)
    other_arm_timeout_s: float = param(0.5, "Other arm states older than this are stale (see on_stale).", unit="s",
                                       low=0.01, high=60.0)
    other_arm_on_stale: str = param("hold", "The other arm's states stale, missing or bad: hold, no new segment "
                                            "(hold), or plan against its last known state with stale_padding_m more "
                                            "padding (inflate).", choices=("hold", "inflate"))
    other_arm_stale_padding_m: float = param(0.1, "Extra padding against a stale other arm (on_stale: inflate).",
                                             unit="m", low=0.0, high=1.0)
    other_arm_velocity_window_s: float = param(0.1, "Window of the other arm's velocity estimate.", unit="s", low=0.0,
                                               high=5.0)
    other_arm_horizon_s: float = param(0.0, "Cap of the extrapolation (0: over the whole segment).", unit="s",
                                       low=0.0, high=60.0)
    other_arm_max_acceleration_rad_s2: float = param(2.0, "Extrapolate the other arm at constant acceleration (a "
                                                          "parabola fitted over velocity_window_s, clipped to this per "
                                                          "joint; a braking joint stops, one speeding up reaches at "
                                                          "most the velocity limit); 0: constant velocity.",
                                                     unit="rad/s^2", low=0.0, high=50.0)


_GROUPS = ("other_arm", "speed_scaling", "following", "goal_frame")  # nested node.GROUP.* parameters


def node_param_name(field_name: str) -> str:
    """The ROS parameter name of a :class:`NodeSettings` field (``other_arm_x`` -> ``node.other_arm.x``)."""
    for g in _GROUPS:
        if field_name.startswith(g + "_"):
            return f"node.{g}." + field_name[len(g) + 1:]
    return "node." + field_name


def _node_params() -> tuple[ParamSpec, ...]:
    return tuple(spec_of(node_param_name(f.name), f, f.default) for f in fields(NodeSettings))


NODE_PARAMS: tuple[ParamSpec, ...] = _node_params()


def settings_from(flat: Mapping[str, Any]) -> NodeSettings:
    """:class:`NodeSettings` from flat parameter values (names other than ``node.*`` and
    unknown ``node.*`` names ignored), made by :func:`pls_planner.params.build`."""
    names = {f.name for f in fields(NodeSettings)}
    kw = {}
    for name, v in flat.items():
        key = name[len("node."):].replace(".", "_") if name.startswith("node.") else None
        if key in names:
            kw[key] = v
    return build(NodeSettings, kw, "node")


def obstacles_from(settings: NodeSettings) -> tuple[Obstacle, ...]:
    """The node's static obstacles (:func:`pls_planner.scene_files.static_obstacles` of
    ``node.scene_file``, ``node.scene_id`` and ``node.obstacles``). Raises ConfigError."""
    return static_obstacles(settings.scene_file, settings.scene_id, settings.obstacles, where="node")
