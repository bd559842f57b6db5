"""The front door: one planner for a script, built from the same configuration as the node.

::

    import pls_planner
    planner = pls_planner.Planner.from_config("config/pls_planner.yaml")   # or a mapping, or None
    result = planner.plan(start, goal, scene)      # goal: (6,) joints [rad] or a tool pose
    if result.succeeded:
        result.trajectory                          # time-parameterized, at rest at both ends
    else:
        print(result.status.sentence)

:meth:`Planner.from_config` builds the Robot and loads the PLS model once; :meth:`Planner.plan`
reuses the collision world while the scene stays the same. A step of the PLS loop is the node's
(:class:`~pls_planner.pls.PlsPlanner`, paper III-D, III-E); without a model (``model=False``) the
planner is range-shaped RRTConnect (paper III-E).

Broken contracts (a start of the wrong shape, NaN, an unknown pose format, a missing URDF or model)
raise :class:`~pls_planner.errors.PlsError` subclasses; a goal that cannot be reached is a
:class:`PlannerResult` whose :class:`PlannerStatus` says why.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .collision import CollisionWorld
from .config import NODE_NAME, PlsConfig, config_from_mapping, load_config, resolve_model_dir
from .errors import ShapeError
from .robot import NDOF, Robot, pose_to_se3
from .robots import load_robot
from .scene import Problem, Scene
from .trajectory import Trajectory, time_parameterize

__all__ = ["Planner", "PlannerResult", "PlannerStatus"]


class PlannerStatus(Enum):
    """How a plan ended; ``.sentence`` says it in words."""

    SUCCEEDED = "a collision-free path from the start to the goal"
    INVALID_START = "the start is outside the joint limits or in collision"
    INVALID_GOAL = "the goal configuration is outside the joint limits or in collision"
    UNREACHABLE_POSE = "no collision-free joint configuration puts the tool at the goal pose"
    FAILED = "no path to the goal within the planning budget"

    @property
    def sentence(self) -> str:
        return self.value


@dataclass(frozen=True)
class PlannerResult:
    """One plan. ``path``: (N, 6) joint waypoints [rad] from the start to ``goal`` (only the
    start unless it succeeded); ``goal``: (6,) the goal configuration [rad] (for a pose goal, the
    IK solution planned to; None when there was none); ``trajectory``: the path
    time-parameterized (``trajectory.*`` limits), None unless it succeeded; ``planning_time_s``:
    the planners' time [s]; ``inference_s``: the model's time [s]; ``reason``: details of a
    failure."""

    status: PlannerStatus
    path: np.ndarray
    goal: np.ndarray | None
    trajectory: Trajectory | None = None
    planning_time_s: float = 0.0
    inference_s: float = 0.0
    reason: str = ""

    @property
    def succeeded(self) -> bool:
        return self.status is PlannerStatus.SUCCEEDED


def _config(config: str | Path | Mapping[str, Any] | PlsConfig | None) -> PlsConfig:
    if isinstance(config, PlsConfig):
        return config
    if config is None or isinstance(config, (str, Path)):
        return load_config(config)
    if isinstance(config, Mapping):
        for key in (NODE_NAME, "/**"):  # a parameter file's mapping: its ros__parameters block
            if isinstance(config.get(key), Mapping):
                config = config[key].get("ros__parameters", {})
                break
        return config_from_mapping(config)
    raise TypeError(f"config: expected a path, a mapping or a PlsConfig, got {type(config).__name__}")


class Planner:
    """Plans for one arm with one configuration. Not thread-safe (as the Robot and the collision
    world it holds): one Planner per thread."""

    def __init__(self, cfg: PlsConfig, robot: Robot, model: Any = None):
        self.cfg = cfg
        self.robot = robot
        self.model = model
        self._scene: Scene | None = None
        self._world: CollisionWorld | None = None
        self._pls = None
        self._context = None  # the PLS context (the scene's encoding) of the cached world

    @classmethod
    def from_config(cls, config: str | Path | Mapping[str, Any] | PlsConfig | None = None, *,
                    model: Any = True) -> "Planner":
        """``config``: a parameter file (the node's, ``/**: ros__parameters:`` or plain), a nested
        mapping of the same sections, a :class:`PlsConfig`, or None (the shipped
        ``config/pls_planner.yaml``). ``model``: True loads ``pls.model_dir``, a path loads that
        model directory (either raises ModelFileError when it is missing or broken); False plans
        with range-shaped RRTConnect; else a loaded model (``learning.geometry_runtime.load_any``)."""
        cfg = _config(config)
        robot = load_robot(cfg.robot)
        if model is True or isinstance(model, (str, Path)):
            from .learning.geometry_runtime import load_any

            model = load_any(resolve_model_dir(cfg.pls.model_dir if model is True else model), robot)
        return cls(cfg, robot, model or None)

    def world(self, scene: Scene | None = None) -> CollisionWorld:
        """The collision world of ``scene`` (None: no obstacles), built once per scene."""
        scene = scene if scene is not None else Scene()
        if self._world is None or self._scene != scene:
            self._scene, self._world, self._context = scene, CollisionWorld(self.robot, scene, self.cfg.collision), None
        return self._world

    def goal_configuration(self, start: np.ndarray, goal: Any, world: CollisionWorld,
                           seed: int = 0) -> tuple[np.ndarray | None, str]:
        """``goal`` as (6,) joints [rad]: as given, or the IK solution nearest ``start`` for a
        pose ([x, y, z, qx, qy, qz, qw] [m], a (4, 4) matrix or a pin.SE3, base frame, of
        ``robot.tool_frame``). (None, reason) when no collision-free solution exists."""
        import pinocchio as pin

        if not isinstance(goal, pin.SE3):
            arr = np.asarray(goal, dtype=float)
            if arr.shape == (NDOF,):
                return arr, ""
            if arr.shape == (7,):
                goal = pose_to_se3(arr)
            elif arr.shape != (4, 4):
                raise ShapeError(f"goal: expected {NDOF} joint positions, a pose [x, y, z, qx, qy, qz, qw] or a "
                                 f"(4, 4) matrix, got shape {arr.shape}")
        from .ik import solve_ik

        ik = solve_ik(self.robot, goal, start, self.cfg.ik, world, seed=seed, frame=self.cfg.robot.tool_frame)
        return (ik.best, "") if ik.solved else (None, ik.reason or ik.status.value)

    def plan(self, start: Sequence[float], goal: Any, scene: Scene | None = None, *,
             seed: int = 0) -> PlannerResult:
        """Plan from ``start`` (6,) [rad] to ``goal`` (joints or a tool pose, see
        :meth:`goal_configuration`) among ``scene``'s obstacles and other arms (None: none).
        ``seed``: the IK restarts and the subgoal sampling are reproducible."""
        q0 = np.asarray(start, dtype=float)
        if q0.shape != (NDOF,) or not np.all(np.isfinite(q0)):
            self.robot.check_q(q0, "start")  # raises ShapeError / NonFiniteError
        world = self.world(scene)
        if not (self.robot.within_limits(q0) and world.is_valid(q0)):
            return PlannerResult(PlannerStatus.INVALID_START, q0[None], None)
        qg, reason = self.goal_configuration(q0, goal, world, seed)
        if qg is None:
            return PlannerResult(PlannerStatus.UNREACHABLE_POSE, q0[None], None, reason=reason)
        if not (self.robot.within_limits(qg) and world.is_valid(qg)):
            return PlannerResult(PlannerStatus.INVALID_GOAL, q0[None], qg)
        if self.model is None:
            from .planning import plan

            res = plan(world, q0, qg, self.cfg.planning, shaping=self.cfg.range_shaping)
            solved, path, plan_s, infer_s, reason = res.solved, res.path, res.time_s, 0.0, res.reason
        else:
            if self._pls is None:
                from .pls import PlsPlanner

                self._pls = PlsPlanner(self.robot, self.model, self.cfg)
            if self._context is None:
                self._context = self._pls.context(self._scene, world)
            problem = Problem("plan", self._scene, tuple(q0), tuple(qg))
            r = self._pls.solve(problem, np.random.default_rng(seed), ctx=self._context)
            solved, path, plan_s, infer_s, reason = r.reached_goal, r.path, r.planning_time_s, r.inference_s, ""
        if not solved:
            return PlannerResult(PlannerStatus.FAILED, q0[None], qg, None, plan_s, infer_s, reason)
        traj = time_parameterize(np.asarray(path), self.robot.velocity_limits, self.cfg.trajectory)
        return PlannerResult(PlannerStatus.SUCCEEDED, np.asarray(path), qg, traj, plan_s, infer_s)
