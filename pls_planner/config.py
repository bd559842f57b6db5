"""Configuration: frozen dataclasses loaded from ``config/*.yaml``.

Each field is declared once with :func:`~pls_planner.params.param`: its default, a sentence, its
unit and its range; :func:`~pls_planner.params.build` makes the dataclasses from a mapping.

One file serves the node and the CLIs: ``config/pls_planner.yaml`` is a ROS 2 parameter file
(``/**: ros__parameters: {...}``); :func:`load_config` reads the same ``ros__parameters``
block, so ``ros2 run ... --params-file`` and ``pls plan --config`` see the same values. A plain
mapping without the ROS wrapper is accepted too. Units are in the names.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import yaml

from .errors import ConfigError
from .params import build, param, walk_params  # noqa: F401 - walk_params: for this module's importers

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


def resolve_model_dir(path: str | Path) -> Path:
    """A model directory: absolute or existing as given, else relative to :func:`share_dir`."""
    p = Path(path)
    return p if p.is_absolute() or p.exists() else share_dir() / p


def default_config_path() -> Path:
    return share_dir() / "config" / "pls_planner.yaml"


def _check_attached(entries) -> str | None:
    from .scene import parse_attached

    try:
        for i, text in enumerate(entries):
            if text.strip():
                parse_attached(f"robot.attached_objects[{i}]", text)
    except ConfigError as exc:
        return str(exc)
    return None


@dataclass(frozen=True)
class RobotConfig:
    """The planned arm."""

    urdf_path: str = param("", "URDF of the planned arm; empty: the shipped urdf/ur10e.urdf.", read_only=True)
    tf_prefix: str = param("", "Prefix of the planned arm's joint and link names (as in the UR driver's tf_prefix).",
                           read_only=True)
    tool_frame: str = param("tool0", "The frame that pose goals and the tool markers refer to.", read_only=True)
    description_source: str = param("file", "Where the URDF comes from: file (robot.urdf_path) or topic (the node "
                                            "waits for robot.description_topic at start, as robot_state_publisher "
                                            "publishes it).", choices=("file", "topic"), read_only=True)
    description_topic: str = param("/robot_description", "The URDF topic (std_msgs/String, transient-local) read "
                                                         "when robot.description_source is topic.", read_only=True)
    description_timeout_s: float = param(10.0, "How long the node waits for the URDF on robot.description_topic "
                                               "before it stops with an error.", unit="s", low=0.1, high=3600.0,
                                         read_only=True)
    attached_objects: tuple[str, ...] = param((), "Tools or payloads fixed on links of the arm, one JSON object "
                                                  "per entry: {\"name\", \"link\", \"type\" (box, sphere, cylinder, "
                                                  "capsule), \"size\" or \"radius\"/\"length\", \"pose\" in the "
                                                  "link frame}; more arrive at runtime on ~/attached_objects.",
                                              read_only=True, check=lambda v: _check_attached(v))


@dataclass(frozen=True)
class CollisionConfig:
    """Collision world (paper III-A)."""

    padding_m: float = param(0.01, "Safety margin between the robot and the obstacles or the other arm.", unit="m",
                             low=0.0, high=1.0)
    self_padding_m: float = param(0.0, "Safety margin between the robot's own links.", unit="m", low=0.0, high=1.0)
    use_capsules: bool = param(True, "Check the URDF's cylinders as capsules over the same segment (faster, "
                                     "slightly larger).")
    base_vs_obstacles: bool = param(False, "Check the mounted base and shoulder column against the static "
                                           "obstacles (they never move, so off by default).")
    backend: str = param("compiled", "The collision checker: 'compiled' (the capsule model in numba kernels, FK and "
                                 "tests batched over an edge's states) or 'coal' (pinocchio + coal, the reference).",
                         choices=("compiled", "coal"))
    always_in_contact_samples: int = param(2000, "Random configurations used at start-up to find link pairs that "
                                                 "always touch (those pairs are not checked).", low=1, high=1000000)


@dataclass(frozen=True)
class RangeShapingConfig:
    """Planning range shaping (paper III-E): the joint-space bounds around (current, target)
    padded per joint, more for the joints near the base."""

    enabled: bool = param(True, "Plan within the shaped bounds around the start and the target (paper III-E).")
    padding_rad: tuple[float, ...] = param((1.6, 1.6, 1.3, 1.0, 1.0, 1.0),
                                           "Padding of the shaped bounds, one value per joint.", unit="rad",
                                           low=0.0, high=6.3)


@dataclass(frozen=True)
class PlanningConfig:
    """Sampling-based planning with OMPL."""

    planner: str = param("rrtconnect", "The planner of plain plans (pls plan, pls bench plan).",
                         choices=("rrtconnect", "bitstar"))
    time_limit_s: float = param(1.0, "Budget of one plain plan.", unit="s", low=1e-6, high=3600.0)
    resolution_rad: float = param(0.05, "Largest joint-space step (L2) between two checked states on an edge.",
                                  unit="rad", low=1e-6, high=1.0)
    range_rad: float = param(0.0, "RRTConnect's extension step; 0 lets OMPL choose (20% of the space's extent).",
                             unit="rad", low=0.0, high=10.0)
    straight_line_first: bool = param(True, "Check the straight segment first and return it when it is free.")
    reference_planner: str = param("bitstar", "The planner of the reference paths (dataset, evaluation).",
                                   choices=("rrtconnect", "bitstar"))
    reference_time_limit_s: float = param(2.0, "Budget of one reference plan.", unit="s", low=1e-6, high=3600.0)
    shortcut: bool = param(False, "Simplify every path with OMPL's path simplifier after solving.")
    shortcut_time_s: float = param(0.1, "Most time the path simplifier may take, within the plan's budget and "
                                        "counted in its time.", unit="s", low=0.0, high=60.0)
    skip_vertices: bool = param(False, "Shorten every path by greedy vertex skipping over free straight edges "
                                       "(beyond the paper), counted in the plan's time.")
    shorten_time_s: float = param(0.01, "Most time shortening a segment's path may take (vertex skipping, then "
                                        "shortcuts; shortening.shorten).", unit="s", low=0.0, high=10.0)
    shorten_shortcuts: int = param(10, "Shortcut attempts when shortening a segment's path; 0: vertex skipping "
                                       "only.", low=0, high=100000)
    seed: int = param(0, "OMPL's random seed; 0: OMPL seeds itself.", low=0, high=2**31 - 1)


@dataclass(frozen=True)
class TrajectoryConfig:
    """Time parameterization (ruckig)."""

    acceleration_limit_rad_s2: float = param(5.0, "Joint acceleration limit of the segments.", unit="rad/s^2",
                                             low=1e-6, high=1000.0)
    jerk_limit_rad_s3: float = param(50.0, "Joint jerk limit of the segments.", unit="rad/s^3", low=1e-6,
                                     high=100000.0)
    velocity_scale: float = param(1.0, "Fraction of the URDF's joint velocity limits the segments may use.",
                                  low=1e-6, high=1.0)
    sample_period_s: float = param(0.02, "Time between two points of a published segment.", unit="s", low=1e-4,
                                   high=1.0)
    blend_tolerance_rad: float = param(0.1, "Largest joint-space (L2) deviation from the path where a segment "
                                            "blends a corner instead of stopping at it; blends are collision-checked "
                                            "and shrink, down to a stop, where they collide; 0: stop at every corner.",
                                       unit="rad", low=0.0, high=1.0)


@dataclass(frozen=True)
class IkConfig:
    """Numerical IK for a tool pose in the base frame."""

    restarts: int = param(32, "IK runs from random seeds (besides the current state) for one pose goal.", low=1,
                          high=10000)
    max_iterations: int = param(150, "Iterations of one IK run.", low=1, high=100000)
    position_tolerance_m: float = param(1e-4, "An IK solution's largest position error.", unit="m", low=1e-9,
                                        high=0.1)
    rotation_tolerance_rad: float = param(1e-3, "An IK solution's largest rotation error.", unit="rad", low=1e-9,
                                          high=0.5)
    damping: float = param(1e-6, "Damping of the least-squares IK step.", low=0.0, high=1.0)


@dataclass(frozen=True)
class SubgoalConfig:
    """The PLS loop (paper III-D, III-E, IV-A)."""

    model_dir: str = param("models/pls_geo3", "The PLS model directory (a geometry model or a CVAE with its "
                                              "estimators); a relative path resolves against the package's share "
                                              "directory. Loaded at start.", read_only=True)
    selection: str = param("total_time", "How a subgoal is chosen among the candidates whose t95 fits t_d "
                                            "(paper III-D; total_time: the least predicted time to the subgoal "
                                            "and on to the goal).",
                           choices=("goal_oriented", "best_effort", "random", "total_time"))
    distribution: str = param("lognormal", "The distribution family of the learned planning-time estimate.",
                              choices=("lognormal", "normal"))
    t_d_s: float = param(0.05, "The time budget t_d that a subgoal plan's predicted t95 must fit (paper III-D).",
                         unit="s", low=1e-6, high=60.0)
    confidence: float = param(0.95, "The quantile of the predicted planning time that must fit t_d (0.95: t95).",
                              low=0.5, high=0.999)
    conformal: bool = param(True, "Apply the model's split-conformal correction to the predicted quantile.")
    batch_size: int = param(64, "CVAE candidates generated per trial.", low=1, high=100000)
    max_trials: int = param(10, "Generation trials per problem (the paper's limit).", low=1, high=100000)
    direct_to_goal: bool = param(True, "Plan straight to the goal when its predicted t95 fits t_d.")
    direct_attempt_s: float = param(0.01, "Before the model is asked, each step plans range-shaped straight to the "
                                         "goal for up to this long; when that succeeds the step needs no inference "
                                         "(beyond the paper; 0: off; the -D variants use t_d when 0).", unit="s", low=0.0, high=60.0)
    subgoal_time_limit_s: float = param(0.1, "RRTConnect's budget for one subgoal or goal plan; a plan past it is "
                                             "in the heavy tail and another subgoal is tried.", unit="s", low=1e-6,
                                        high=60.0)
    shaping_fallback_s: float = param(0.2, "A range-shaped plan to the goal continues over the full range after "
                                           "this long (beyond the paper; 0: never).", unit="s", low=0.0, high=60.0)
    final_fallback_s: float = param(1.0, "When the trials are spent, plan to the goal with full-range RRTConnect "
                                         "for up to this long (beyond the paper; 0: off).", unit="s", low=0.0,
                                    high=60.0)
    fallback_after_failures: int = param(2, "Start the final fallback as soon as this many plans in a row failed "
                                            "(0: only when the trials are spent).", low=0, high=100000)
    final_fallback_shaped_s: float = param(0.2, "With range shaping and the trials spent, the final fallback plans "
                                                "range-shaped for this long first, then over the full range (0: full "
                                                "range only; after failures in a row always full range).", unit="s",
                                           low=0.0, high=60.0)
    subgoal_limit_t95_factor: float = param(0.0, "A subgoal plan's budget is this many times its predicted t95, "
                                                 "within [subgoal_limit_min_s, subgoal_time_limit_s] (0: "
                                                 "subgoal_time_limit_s).", low=0.0, high=1000.0)
    subgoal_limit_min_s: float = param(0.02, "The least budget of a subgoal plan under subgoal_limit_t95_factor.",
                                       unit="s", low=1e-6, high=60.0)
    avoid_failed_rad: float = param(0.0, "Candidates this near a subgoal that failed from the same state are not "
                                         "chosen again (0: off).", unit="rad", low=0.0, high=10.0)
    shortcut_path: bool = param(True, "A whole problem planned through subgoals (pls eval, PlsPlanner.solve) is "
                                      "shortened by greedy vertex skipping; the time counts in the path time.")
    line_check: bool = param(False, "Before RRTConnect, try the straight segments to the goal and to the best "
                                    "candidates (the -V variants).")
    line_check_candidates: int = param(16, "Candidates whose straight segment from the current state is checked, "
                                           "best first.", low=0, high=100000)
    inference_threads: int = param(1, "Intra-op threads of the model backend (onnxruntime or torch); 0: the "
                                      "backend's default.", low=0, high=256)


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
    return build(PlsConfig, core, where)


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
