"""Configuration: frozen dataclasses loaded from ``config/*.yaml``.

One file serves the node and the CLIs: ``config/pls_planner.yaml`` is a ROS 2 parameter file
(``/**: ros__parameters: {...}``); :func:`load_config` reads the same ``ros__parameters``
block, so ``ros2 run ... --params-file`` and ``pls plan --config`` see the same values. A plain
mapping without the ROS wrapper is accepted too. Units are in the names.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import yaml

from .errors import ConfigError

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
NODE_NAME = "pls_planner"


def share_dir() -> Path:
    """Directory holding ``config/``, ``urdf/`` and ``models/``: the source tree, the
    ``share/pls_planner`` of a pip install (a venv's prefix), or the installed
    ``share/pls_planner`` of a colcon workspace."""
    if (PACKAGE_ROOT / "urdf").is_dir():
        return PACKAGE_ROOT
    prefix_share = Path(sys.prefix) / "share" / "pls_planner"
    if (prefix_share / "urdf").is_dir():
        return prefix_share
    try:  # installed by colcon: data files live in the ament share directory
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("pls_planner"))
    except Exception:  # noqa: BLE001 - no ament index: fall back to the source layout
        return PACKAGE_ROOT


def default_config_path() -> Path:
    return share_dir() / "config" / "pls_planner.yaml"


@dataclass(frozen=True)
class RobotConfig:
    """The planned arm. ``urdf_path`` empty: the shipped ``urdf/ur10e.urdf``."""

    urdf_path: str = ""
    tf_prefix: str = ""
    tool_frame: str = "tool0"


@dataclass(frozen=True)
class CollisionConfig:
    """Collision world (paper III-A). Distances [m]."""

    padding_m: float = 0.01  # safety margin robot vs obstacles and other arms
    self_padding_m: float = 0.0  # margin between the robot's own links
    use_capsules: bool = True  # check URDF cylinders as capsules over the same segment
    base_vs_obstacles: bool = False  # the mounted base never moves: skip base-vs-static pairs
    always_in_contact_samples: int = 2000  # random configs used to find always-touching pairs


@dataclass(frozen=True)
class RangeShapingConfig:
    """Planning range shaping (paper III-E): per-joint paddings [rad] around (current, target);
    larger for the joints near the base."""

    enabled: bool = True
    padding_rad: tuple[float, ...] = (1.6, 1.6, 1.3, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class PlanningConfig:
    """Sampling-based planning with OMPL."""

    planner: str = "rrtconnect"  # rrtconnect | bitstar
    time_limit_s: float = 1.0
    resolution_rad: float = 0.05  # max joint-space L2 step between checked states on an edge
    range_rad: float = 0.0  # RRTConnect extension step; 0 lets OMPL choose
    straight_line_first: bool = True
    reference_planner: str = "bitstar"
    reference_time_limit_s: float = 2.0
    shortcut: bool = False  # OMPL path simplification after solving
    shortcut_time_s: float = 0.1  # at most this long (within the plan's budget), counted in the plan's time
    skip_vertices: bool = False  # ours: greedy vertex skipping over free straight edges (cheap), counted in the plan's time
    seed: int = 0  # 0: OMPL's own seed


@dataclass(frozen=True)
class TrajectoryConfig:
    """Time parameterization (ruckig)."""

    acceleration_limit_rad_s2: float = 5.0
    jerk_limit_rad_s3: float = 50.0
    velocity_scale: float = 1.0  # fraction of the URDF velocity limits
    sample_period_s: float = 0.02


@dataclass(frozen=True)
class IkConfig:
    """Numerical IK for a tool0 pose in the base frame."""

    restarts: int = 32
    max_iterations: int = 150
    position_tolerance_m: float = 1e-4
    rotation_tolerance_rad: float = 1e-3
    damping: float = 1e-6


@dataclass(frozen=True)
class SubgoalConfig:
    """The PLS loop (paper III-D, III-E, IV-A)."""

    model_dir: str = "models/pls_v0"  # relative paths resolve against the package share dir
    selection: str = "goal_oriented"  # goal_oriented | best_effort | random | total_time
    distribution: str = "lognormal"  # lognormal | normal
    t_d_s: float = 0.05  # time budget t_d for one subgoal plan [s]
    confidence: float = 0.95  # t95's level
    conformal: bool = True  # apply the split-conformal correction to t95
    batch_size: int = 64  # CVAE candidates per generation
    max_trials: int = 10  # generation trials per problem (the paper's limit)
    direct_to_goal: bool = True  # plan straight to the goal when its predicted t95 fits t_d
    subgoal_time_limit_s: float = 1.0  # RRTConnect budget per subgoal plan
    shaping_fallback_s: float = 0.2  # a range-shaped plan to the goal continues over the full range after this; 0: never
    final_fallback_s: float = 0.0  # ours: when the trials are spent, full-range RRTConnect to the goal for this long (0: off, the paper)
    fallback_after_failures: int = 0  # ours: ... or as soon as this many plans in a row failed (0: only when the trials are spent)
    final_fallback_shaped_s: float = 0.0  # ours: with range shaping and the trials spent, the final fallback plans range-shaped for this long [s] first, then over the full range (0: full range only; after failures in a row: full range)
    subgoal_limit_t95_factor: float = 0.0  # ours: a subgoal plan's budget is this x its predicted t95, within [subgoal_limit_min_s, subgoal_time_limit_s] (0: subgoal_time_limit_s)
    subgoal_limit_min_s: float = 0.02  # ours: the least budget of a subgoal plan under subgoal_limit_t95_factor [s]
    avoid_failed_rad: float = 0.0  # ours: candidates within this joint distance [rad] of a subgoal that failed from the same state are not chosen again (0: off)
    shortcut_path: bool = False  # ours: solve() shortens the whole path by greedy vertex skipping; its time counts in the path time
    line_check: bool = False  # beyond the paper: before RRTConnect, try straight segments to the goal and the best candidates
    line_check_candidates: int = 16  # candidates whose straight segment from the current state is checked, best first
    inference_threads: int = 1  # intra-op threads of the model backend (onnxruntime or torch); 0: the backend's default


@dataclass(frozen=True)
class PlsConfig:
    robot: RobotConfig = field(default_factory=RobotConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    range_shaping: RangeShapingConfig = field(default_factory=RangeShapingConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    ik: IkConfig = field(default_factory=IkConfig)
    pls: SubgoalConfig = field(default_factory=SubgoalConfig)

    def __post_init__(self) -> None:
        _validate(self)


def _build(cls, data: Mapping[str, Any], where: str):
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        f = known[name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, f"{where}.{name}")
        elif isinstance(default, tuple):
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"{where}.{name}: expected a list, got {value!r}")
            kwargs[name] = tuple(float(v) for v in value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{name}: expected true/false, got {value!r}")
            kwargs[name] = value
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{where}.{name}: expected a number, got {value!r}")
            kwargs[name] = type(default)(value)
        else:
            kwargs[name] = str(value)
    return cls(**kwargs)


def _validate(cfg: PlsConfig) -> None:
    def positive(where: str, value: float) -> None:
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{where} must be a positive number, got {value!r}")

    def non_negative(where: str, value: float) -> None:
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{where} must be >= 0, got {value!r}")

    non_negative("collision.padding_m", cfg.collision.padding_m)
    non_negative("collision.self_padding_m", cfg.collision.self_padding_m)
    positive("planning.time_limit_s", cfg.planning.time_limit_s)
    positive("planning.resolution_rad", cfg.planning.resolution_rad)
    positive("planning.reference_time_limit_s", cfg.planning.reference_time_limit_s)
    non_negative("planning.range_rad", cfg.planning.range_rad)
    non_negative("planning.shortcut_time_s", cfg.planning.shortcut_time_s)
    for name in ("planner", "reference_planner"):
        value = getattr(cfg.planning, name)
        if value not in ("rrtconnect", "bitstar"):
            raise ConfigError(f"planning.{name} must be 'rrtconnect' or 'bitstar', got {value!r}")
    if len(cfg.range_shaping.padding_rad) != 6:
        raise ConfigError("range_shaping.padding_rad needs 6 values, one per joint "
                          f"(got {len(cfg.range_shaping.padding_rad)})")
    for v in cfg.range_shaping.padding_rad:
        non_negative("range_shaping.padding_rad", v)
    positive("trajectory.acceleration_limit_rad_s2", cfg.trajectory.acceleration_limit_rad_s2)
    positive("trajectory.jerk_limit_rad_s3", cfg.trajectory.jerk_limit_rad_s3)
    positive("trajectory.sample_period_s", cfg.trajectory.sample_period_s)
    if not (0 < cfg.trajectory.velocity_scale <= 1.0):
        raise ConfigError(f"trajectory.velocity_scale must be in (0, 1], got {cfg.trajectory.velocity_scale}")
    if cfg.pls.selection not in ("goal_oriented", "best_effort", "random", "total_time"):
        raise ConfigError(f"pls.selection must be goal_oriented, best_effort, random or total_time, "
                          f"got {cfg.pls.selection!r}")
    if cfg.pls.distribution not in ("lognormal", "normal"):
        raise ConfigError(f"pls.distribution must be lognormal or normal, got {cfg.pls.distribution!r}")
    positive("pls.t_d_s", cfg.pls.t_d_s)
    positive("pls.subgoal_time_limit_s", cfg.pls.subgoal_time_limit_s)
    non_negative("pls.shaping_fallback_s", cfg.pls.shaping_fallback_s)
    non_negative("pls.final_fallback_s", cfg.pls.final_fallback_s)
    non_negative("pls.final_fallback_shaped_s", cfg.pls.final_fallback_shaped_s)
    non_negative("pls.subgoal_limit_t95_factor", cfg.pls.subgoal_limit_t95_factor)
    positive("pls.subgoal_limit_min_s", cfg.pls.subgoal_limit_min_s)
    non_negative("pls.avoid_failed_rad", cfg.pls.avoid_failed_rad)
    if not (0.5 <= cfg.pls.confidence < 1.0):
        raise ConfigError(f"pls.confidence must be in [0.5, 1), got {cfg.pls.confidence}")
    if cfg.pls.fallback_after_failures < 0:
        raise ConfigError("pls.fallback_after_failures must be >= 0")
    if cfg.pls.line_check_candidates < 0:
        raise ConfigError("pls.line_check_candidates must be >= 0")
    if isinstance(cfg.pls.inference_threads, bool) or not isinstance(cfg.pls.inference_threads, int) \
            or cfg.pls.inference_threads < 0:
        raise ConfigError(f"pls.inference_threads must be an integer >= 0, got {cfg.pls.inference_threads!r}")
    if cfg.pls.batch_size < 1 or cfg.pls.max_trials < 1:
        raise ConfigError("pls.batch_size and pls.max_trials must be >= 1")
    if cfg.ik.restarts < 1 or cfg.ik.max_iterations < 1:
        raise ConfigError("ik.restarts and ik.max_iterations must be >= 1")


def config_from_mapping(data: Mapping[str, Any], where: str = "config") -> PlsConfig:
    """Build a :class:`PlsConfig` from a mapping; unknown sections beyond the core's (the node's
    own ``node`` section, for example) are left to their readers."""
    core = {k: v for k, v in data.items() if k in {f.name for f in fields(PlsConfig)}}
    return _build(PlsConfig, core, where)


def read_yaml_mapping(path: Path, what: str = "config file") -> dict[str, Any]:
    """The top-level mapping of a YAML file; :class:`ConfigError` naming the file when it is
    missing, not YAML, or not a mapping."""
    if not path.is_file():
        raise ConfigError(f"{what} not found: {path}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def read_parameters(path: str | Path | None = None) -> dict[str, Any]:
    """The ``ros__parameters`` mapping of a ROS 2 parameter file (or a plain mapping)."""
    p = Path(path) if path else default_config_path()
    data = read_yaml_mapping(p)
    if NODE_NAME in data and isinstance(data[NODE_NAME], dict):
        data = data[NODE_NAME].get("ros__parameters", {})
    elif "/**" in data and isinstance(data["/**"], dict):
        data = data["/**"].get("ros__parameters", {})
    return data


def load_config(path: str | Path | None = None) -> PlsConfig:
    """Load the core configuration; ``path`` None: the shipped ``config/pls_planner.yaml``."""
    return config_from_mapping(read_parameters(path), where=str(path or default_config_path()))
