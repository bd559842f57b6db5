"""The node's parameters without ROS: names, defaults, ranges, descriptions and validation.

Two groups, both ROS parameters of the ``pls_planner`` node and both read from
``config/pls_planner.yaml`` (``/**: ros__parameters:``):

- the core configuration (``robot.*``, ``collision.*``, ``planning.*``, ``trajectory.*``, ``ik.*``,
  ``pls.*``, ``range_shaping.*``): flattened with dots, defaults from the shipped file, validated by
  building the core :class:`~pls_planner.config.PlsConfig`;
- the node's own ``node.*`` parameters (:data:`NODE_PARAMS`).

:func:`validate` answers a proposed change with None (accepted) or the reason it is rejected;
the node calls it from its ``add_on_set_parameters_callback``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from ..config import config_from_mapping, read_parameters, PlsConfig
from ..cpu_affinity import parse_cpu_list
from ..errors import ConfigError, PlsError, ProblemError
from ..scene import Obstacle, load_problems, parse_obstacle

__all__ = ["ParamSpec", "NODE_PARAMS", "NodeSettings", "core_specs", "all_specs", "flatten", "unflatten",
           "validate", "settings_from", "config_from", "obstacles_from", "DEFAULT_TABLE"]

DEFAULT_TABLE = json.dumps({"type": "box", "size": [2.2, 1.6, 0.06], "pose": [0.7, 0.0, -0.031, 0.0, 0.0, 0.0, 1.0]})
READ_ONLY_CORE = ("robot.",)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter. ``kind``: bool | integer | double | string | double_array | string_array.
    ``low``/``high``: inclusive numeric range (descriptor range for scalars, checked per element
    for arrays); ``choices``: allowed strings; ``check``: extra validation returning a reason or
    None; ``read_only``: fixed after start-up."""

    name: str
    default: Any
    description: str
    kind: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)


def _check_pose(v: Sequence[float]) -> str | None:
    if len(v) != 7:
        return f"expected [x, y, z, qx, qy, qz, qw] (7 values), got {len(v)}"
    if not all(math.isfinite(x) for x in v):
        return "values must be finite"
    if math.sqrt(sum(x * x for x in v[3:])) < 1e-6:
        return "the quaternion has zero norm"
    return None


def _check_obstacles(v: Sequence[str]) -> str | None:
    for i, s in enumerate(v):
        if not s.strip():
            continue
        try:
            parse_obstacle("node.obstacles", f"[{i}]", json.loads(s))
        except json.JSONDecodeError as exc:
            return f"entry {i} is not JSON: {exc.msg}"
        except ProblemError as exc:
            return exc.reason if exc.reason else str(exc)
    return None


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


NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("node.cycle_period_s", 0.1, "period of the replanning timer [s]", "double", 0.01, 5.0),
    ParamSpec("node.executor", "single", "how the node's callbacks are run: single (one thread, "
              "SingleThreadedExecutor) or multi (MultiThreadedExecutor, 3 threads; slow on virtual machines, "
              "where each handoff of the Python lock to an idle vCPU costs milliseconds)", "string",
              choices=("single", "multi"), read_only=True),
    ParamSpec("node.cpu_affinity", "", "CPUs the node's process runs on, in taskset -c syntax ('1', '0,2-3'); "
              "empty: leave the affinity as started", "string", read_only=True, check=_check_cpus),
    ParamSpec("node.joint_states_topic", "/joint_states", "joint states of the planned arm", "string",
              read_only=True, check=_check_topic),
    ParamSpec("node.trajectory_topic", "/scaled_joint_trajectory_controller/joint_trajectory",
              "JointTrajectory command topic of the controller (reliable QoS)", "string", read_only=True, check=_check_topic),
    ParamSpec("node.markers_topic", "~/markers", "MarkerArray of the cycle", "string", read_only=True, check=_check_topic),
    ParamSpec("node.diagnostics_topic", "/diagnostics", "DiagnosticArray: the latest status about every "
              "node.diagnostics_period_s, and at once when its level changes", "string", read_only=True,
              check=_check_topic),
    ParamSpec("node.controller_joint_names", [], "joint names the controller expects, in the robot's joint "
              "order (empty: the robot's, with robot.tf_prefix)", "string_array", read_only=True),
    ParamSpec("node.joint_state_timeout_s", 0.2, "joint states older than this are stale: hold, no new segment, "
              "diagnostic STALE [s]", "double", 0.01, 60.0),
    ParamSpec("node.input_fault_hold_s", 0.5, "after a bad joint state (NaN/inf, missing, duplicate or misnamed "
              "joints of the arm) the node holds, plans nothing and reports ERROR for this long [s]", "double", 0.0, 60.0),
    ParamSpec("node.on_rejected_goal", "keep", "a rejected goal: keep the previous goal (keep) or hold and drop it "
              "(hold)", "string", choices=("keep", "hold")),
    ParamSpec("node.model_fallback", True, "a PLS model that is missing, corrupt or for another robot: plan with "
              "range-shaped RRTConnect with a WARN (true), or refuse to start with a ModelFileError (false)", "bool",
              read_only=True),
    ParamSpec("node.start_tolerance_rad", 0.05, "a segment is published only if the measured state is within this "
              "of its first point (it starts at the current state) [rad]", "double", 1e-4, 0.5),
    ParamSpec("node.fallback_rrtconnect", False, "plan straight to the goal with range-shaped RRTConnect "
              "instead of PLS (also used when the model is missing)", "bool"),
    ParamSpec("node.fallback_time_limit_s", 0.5, "RRTConnect budget per cycle in fallback mode [s]", "double", 0.005, 10.0),
    ParamSpec("node.plan_budget_s", 0.02, "RRTConnect time per cycle, all plan attempts together (fallback mode: "
              "at most fallback_time_limit_s); a plan that does not fit is tried again next cycle [s]", "double",
              0.002, 10.0),
    ParamSpec("node.max_plan_attempts", 3, "plans tried per cycle when a plan fails or its segment is predicted "
              "to collide", "integer", 1, 20),
    ParamSpec("node.goal_tolerance_rad", 0.01, "goal reached when every joint is within this [rad]", "double", 1e-5, 0.5),
    ParamSpec("node.hold_time_s", 0.1, "time_from_start of the hold point [s]", "double", 0.0, 2.0),
    ParamSpec("node.hold_settle_timeout_s", 0.5, "after a hold the node plans once the arm is within "
              "start_tolerance_rad of it; an arm not there this long after the hold is held again at its "
              "measured state [s]", "double", 0.05, 10.0),
    ParamSpec("node.check_dt_s", 0.04, "largest time step when checking a segment over time [s]", "double", 0.001, 0.5),
    ParamSpec("node.check_tail_s", 0.3, "the end state of a segment is also checked for this long after the "
              "segment's end [s]", "double", 0.0, 10.0),
    ParamSpec("node.check_time_margin_s", 0.1, "the robot may run this much early or late against the other "
              "arm's extrapolated motion (latency) [s]", "double", 0.0, 2.0),
    ParamSpec("node.check_margin_growth", 0.3, "the time margin grows by this many seconds per second of "
              "look-ahead (the other arm may speed up or slow down along its path)", "double", 0.0, 2.0),
    ParamSpec("node.plan_sweep_s", 1.5, "plans first avoid the other arm's extrapolated states over this "
              "horizon (0: only its latest state) [s]", "double", 0.0, 10.0),
    ParamSpec("node.plan_sweep_samples", 4, "predicted states of the other arm in that sweep", "integer", 2, 16),
    ParamSpec("node.threat_horizon_s", 1.0, "when no segment towards the goal is safe and staying put is "
              "predicted to be hit within this, retreat to an earlier rest state (0: never) [s]", "double", 0.0, 10.0),
    ParamSpec("node.escape_budget_s", 0.03, "when staying put is predicted to be hit and no retreat works, search "
              "this much wall time for an escape segment away from the other arm's predicted path (0: never) [s]",
              "double", 0.0, 1.0),
    ParamSpec("node.escape_candidates", 32, "escape targets sampled near the current state", "integer", 1, 1000),
    ParamSpec("node.escape_tries", 6, "escape targets (the clearest) whose segments are checked over time", "integer",
              1, 100),
    ParamSpec("node.max_points", 0, "most points per JointTrajectory (0: every sample)", "integer", 0, 100000),
    ParamSpec("node.publish_markers", True, "publish the MarkerArray", "bool"),
    ParamSpec("node.seed", 0, "seed of the subgoal sampling", "integer", 0, 2**31 - 1),
    ParamSpec("node.scene_file", "", "problem file (JSON Lines) whose scene obstacles are the static "
              "obstacles (empty: node.obstacles)", "string", read_only=True),
    ParamSpec("node.scene_id", "", "id of the record in node.scene_file (empty: the first)", "string", read_only=True),
    ParamSpec("node.obstacles", [DEFAULT_TABLE], "static obstacles, one JSON object per entry in the problem file "
              "format (robot base frame)", "string_array", read_only=True, check=_check_obstacles),
    ParamSpec("node.other_arm.enabled", True, "a second UR10e is present", "bool", read_only=True),
    ParamSpec("node.other_arm.joint_states_topic", "/other_arm/joint_states", "joint states of the other arm",
              "string", read_only=True, check=_check_topic),
    ParamSpec("node.other_arm.tf_prefix", "other_", "joint name prefix of the other arm", "string", read_only=True),
    ParamSpec("node.other_arm.base_pose", [1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0], "other arm base pose in our base "
              "frame [x, y, z, qx, qy, qz, qw]", "double_array", read_only=True, check=_check_pose),
    ParamSpec("node.other_arm.timeout_s", 0.5, "other arm states older than this are stale (see on_stale) [s]",
              "double", 0.01, 60.0),
    ParamSpec("node.other_arm.on_stale", "hold", "the other arm's states stale, missing or bad: hold, no new segment "
              "(hold), or plan against its last known state with stale_padding_m more padding (inflate)", "string",
              choices=("hold", "inflate")),
    ParamSpec("node.other_arm.stale_padding_m", 0.1, "extra padding against a stale other arm (on_stale: inflate) [m]",
              "double", 0.0, 1.0),
    ParamSpec("node.other_arm.velocity_window_s", 0.1, "window of the other arm's velocity estimate [s]",
              "double", 0.0, 5.0),
    ParamSpec("node.other_arm.horizon_s", 0.0, "cap of the constant velocity extrapolation (0: over the whole "
              "segment) [s]", "double", 0.0, 60.0),
    ParamSpec("node.other_arm.max_acceleration_rad_s2", 2.0, "extrapolate the other arm at constant acceleration "
              "(a parabola fitted over velocity_window_s, clipped to this per joint; a braking joint stops, one "
              "speeding up reaches at most the velocity limit); 0: constant velocity [rad/s^2]", "double", 0.0, 50.0),
)


def _kind_of(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, str) for v in value) and value:
            return "string_array"
        return "double_array"
    raise ConfigError(f"unsupported parameter value {value!r}")


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = list(v) if isinstance(v, tuple) else v
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, v in flat.items():
        parts = name.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = list(v) if isinstance(v, tuple) else v
    return out


def core_specs(path: str | None = None) -> tuple[ParamSpec, ...]:
    """Specs of the core configuration parameters, defaults from ``path`` (None: the shipped
    config/pls_planner.yaml)."""
    flat = flatten({k: v for k, v in read_parameters(path).items() if k != "node"})
    out = []
    for name, v in sorted(flat.items()):
        kind = _kind_of(v)
        if kind == "double_array":
            v = [float(x) for x in v]
        out.append(ParamSpec(name, v, f"core configuration {name} (see pls_planner/config.py)", kind,
                             read_only=name.startswith(READ_ONLY_CORE)))
    return tuple(out)


def all_specs(path: str | None = None) -> tuple[ParamSpec, ...]:
    return core_specs(path) + NODE_PARAMS


def _check_value(spec: ParamSpec, value: Any) -> str | None:
    k = spec.kind
    if k == "bool" and not isinstance(value, bool):
        return f"{spec.name}: expected true/false, got {value!r}"
    if k == "integer" and (isinstance(value, bool) or not isinstance(value, int)):
        return f"{spec.name}: expected an integer, got {value!r}"
    if k == "double" and (isinstance(value, bool) or not isinstance(value, (int, float))):
        return f"{spec.name}: expected a number, got {value!r}"
    if k == "string" and not isinstance(value, str):
        return f"{spec.name}: expected a string, got {value!r}"
    if k in ("double_array", "string_array") and not isinstance(value, (list, tuple)):
        return f"{spec.name}: expected a list, got {value!r}"
    nums = []
    if k in ("integer", "double"):
        nums = [value]
    elif k == "double_array":
        nums = list(value)
    for x in nums:
        if isinstance(x, float) and not math.isfinite(x):
            return f"{spec.name}: must be finite, got {x!r}"
        if spec.low is not None and x < spec.low:
            return f"{spec.name}: {x!r} is below the minimum {spec.low}"
        if spec.high is not None and x > spec.high:
            return f"{spec.name}: {x!r} is above the maximum {spec.high}"
    if spec.choices and value not in spec.choices:
        return f"{spec.name}: {value!r} is not one of {list(spec.choices)}"
    if spec.check is not None:
        reason = spec.check(value)
        if reason:
            return f"{spec.name}: {reason}"
    return None


def validate(specs: Mapping[str, ParamSpec], current: Mapping[str, Any], changes: Mapping[str, Any],
             started: bool = True) -> str | None:
    """None when ``changes`` (name -> value) may be applied over ``current``; else the reason."""
    for name, value in changes.items():
        spec = specs.get(name)
        if spec is None:
            continue  # parameters we do not own (use_sim_time, ...)
        if started and spec.read_only:
            return f"{name} is read-only after start-up"
        reason = _check_value(spec, value)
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
    """The ``node.*`` parameters as typed values (see :data:`NODE_PARAMS`)."""

    cycle_period_s: float = 0.1
    executor: str = "single"
    cpu_affinity: str = ""
    joint_states_topic: str = "/joint_states"
    trajectory_topic: str = "/scaled_joint_trajectory_controller/joint_trajectory"
    markers_topic: str = "~/markers"
    diagnostics_topic: str = "/diagnostics"
    controller_joint_names: tuple[str, ...] = ()
    joint_state_timeout_s: float = 0.2
    input_fault_hold_s: float = 0.5
    on_rejected_goal: str = "keep"
    model_fallback: bool = True
    start_tolerance_rad: float = 0.05
    fallback_rrtconnect: bool = False
    fallback_time_limit_s: float = 0.5
    plan_budget_s: float = 0.02
    max_plan_attempts: int = 3
    goal_tolerance_rad: float = 0.01
    hold_time_s: float = 0.1
    hold_settle_timeout_s: float = 0.5
    check_dt_s: float = 0.04
    check_tail_s: float = 0.3
    check_time_margin_s: float = 0.1
    check_margin_growth: float = 0.3
    threat_horizon_s: float = 1.0
    escape_budget_s: float = 0.03
    escape_candidates: int = 32
    escape_tries: int = 6
    plan_sweep_s: float = 1.5
    plan_sweep_samples: int = 4
    max_points: int = 0
    publish_markers: bool = True
    seed: int = 0
    scene_file: str = ""
    scene_id: str = ""
    obstacles: tuple[str, ...] = (DEFAULT_TABLE,)
    other_arm_enabled: bool = True
    other_arm_joint_states_topic: str = "/other_arm/joint_states"
    other_arm_tf_prefix: str = "other_"
    other_arm_base_pose: tuple[float, ...] = (1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    other_arm_timeout_s: float = 0.5
    other_arm_on_stale: str = "hold"
    other_arm_stale_padding_m: float = 0.1
    other_arm_velocity_window_s: float = 0.1
    other_arm_horizon_s: float = 0.0
    other_arm_max_acceleration_rad_s2: float = 2.0
    cycle_topic: str = "~/cycle"
    diagnostics_period_s: float = 1.0
    speed_scaling_topic: str = "/speed_scaling_state_broadcaster/speed_scaling"
    speed_scaling_unit: str = "percent"
    following_tolerance_rad: float = 0.1
    following_timeout_s: float = 0.2
    following_lag_s: float = 0.15
    following_retry_s: float = 1.0
    goal_timeout_s: float = 0.0
    goal_frame_extra_name: str = ""
    goal_frame_extra_pose: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


_D = NodeSettings()  # the defaults of the parameters below are written once, in NodeSettings
NODE_PARAMS = NODE_PARAMS + (
    ParamSpec("node.cycle_topic", _D.cycle_topic, "DiagnosticArray of every cycle: its status, cycle_ms, "
              "predicted and measured planning time", "string", read_only=True, check=_check_topic),
    ParamSpec("node.diagnostics_period_s", _D.diagnostics_period_s, "period of /diagnostics; a change of level "
              "is published at once [s]", "double", 0.05, 60.0),
    ParamSpec("node.speed_scaling.topic", _D.speed_scaling_topic, "the controller's speed scaling (std_msgs/Float64): "
              "segments are checked on the timeline it implies", "string", read_only=True, check=_check_topic),
    ParamSpec("node.speed_scaling.unit", _D.speed_scaling_unit, "its unit: percent (0-100, ur_robot_driver's "
              "speed_scaling_state_broadcaster) or fraction (0-1)", "string", choices=("percent", "fraction")),
    ParamSpec("node.following.tolerance_rad", _D.following_tolerance_rad, "the arm follows a segment while its "
              "measured state is within this of the segment's states over following.lag_s of the (scaled) "
              "timeline up to when that state was measured [rad]", "double", 0.005, 3.0),
    ParamSpec("node.following.timeout_s", _D.following_timeout_s, "off by more than the tolerance this long: not "
              "following (ERROR, hold) [s]", "double", 0.0, 10.0),
    ParamSpec("node.following.lag_s", _D.following_lag_s, "how far the arm may lag the commanded timeline "
              "(command latency, controller tracking) [s]", "double", 0.0, 2.0),
    ParamSpec("node.following.retry_s", _D.following_retry_s, "after a not-following hold, plan again from the "
              "measured state once the arm moves, the speed scaling comes back from 0, or after this long [s]",
              "double", 0.05, 60.0),
    ParamSpec("node.goal_timeout_s", _D.goal_timeout_s, "a goal not reached this long after it was accepted is "
              "given up: hold, ABORTED (0: never) [s]", "double", 0.0, 3600.0),
    ParamSpec("node.goal_frame.extra_name", _D.goal_frame_extra_name, "one more frame goal poses may be given in "
              "(e.g. world; empty: only base_link and base)", "string", read_only=True),
    ParamSpec("node.goal_frame.extra_pose", list(_D.goal_frame_extra_pose), "pose of base_link in that frame "
              "[x, y, z, qx, qy, qz, qw]", "double_array", read_only=True, check=_check_pose),
)


def settings_from(flat: Mapping[str, Any]) -> NodeSettings:
    kw = {}
    names = {f for f in NodeSettings.__dataclass_fields__}
    for name, v in flat.items():
        if not name.startswith("node."):
            continue
        key = name[len("node."):].replace(".", "_")
        if key not in names:
            continue
        if isinstance(v, list):
            v = tuple(v)
        kw[key] = v
    return NodeSettings(**kw)


def obstacles_from(settings: NodeSettings) -> tuple[Obstacle, ...]:
    """Static obstacles: the scene of ``scene_file`` (record ``scene_id`` or the first), else the
    JSON entries of ``obstacles``. Raises ConfigError."""
    if settings.scene_file:
        problems, errors = load_problems(settings.scene_file) if _exists(settings.scene_file) else ([], [])
        if not problems and not errors:
            raise ConfigError(f"node.scene_file: no problems in {settings.scene_file!r}")
        for p in problems:
            if not settings.scene_id or p.id == settings.scene_id:
                return p.scene.obstacles
        raise ConfigError(f"node.scene_file: no readable record {settings.scene_id!r} in {settings.scene_file!r}"
                          + (f" ({errors[0]})" if errors else ""))
    out = []
    for i, s in enumerate(settings.obstacles):
        if not s.strip():
            continue
        try:
            out.append(parse_obstacle("node.obstacles", f"[{i}]", json.loads(s)))
        except (json.JSONDecodeError, ProblemError) as exc:
            raise ConfigError(f"node.obstacles[{i}]: {exc}") from exc
    return tuple(out)


def _exists(path: str) -> bool:
    from pathlib import Path

    return Path(path).is_file()
