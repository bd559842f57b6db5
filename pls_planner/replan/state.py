"""The replanning cycle's state, one object: what the cycle knows between two cycles.

:class:`CycleState` holds the collision worlds (:class:`Worlds`: the static scene, the scene with
the other arm at its latest state, padded more while that state is stale, and the other arm's
predicted sweep), the state estimates of both
arms (:mod:`.prediction`), the goal, every goal's outcome (:mod:`.goal_status`),
the segment the controller executes (:mod:`.segments`), the planner and the counters. The
cycle's steps (:mod:`.cycle_steps`, :mod:`.goals`, :mod:`.segment_plan`,
:mod:`.commands`) are plain functions of it; its queries (the arm's state, the other arm's
prediction, how far a segment has got) are its methods. It imports no step.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Callable

import numpy as np

from ..collision import CollisionWorld
from ..config import CollisionConfig, PlsConfig
from ..learning.line_proposer import LineProposer, load_line_proposer
from ..pls import PlsPlanner, Step
from ..robot import Robot, pose_to_se3
from ..scene import Obstacle, OtherArm, Scene
from .following import MIN_SCALING, FollowingMonitor, SpeedScaling
from .goal_status import GoalTracker
from .report import Level
from .inputs import Arm, InputFault, InputFaults
from .live_scene import LiveScene
from .motion_check import CheckParams
from .prediction import ArmStateEstimator, Prediction
from .segments import ActiveSegment
from .settings import NodeSettings
from .timeline import ClockJumps

__all__ = ["CycleState", "Worlds", "GoalState", "GoalInbox", "Mode", "mode_of", "make_planner", "new_stats"]

log = logging.getLogger(__name__)
_OTHER_Q0 = (0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0)


class Mode(StrEnum):
    """How the cycle plans a step: a PLS step with the learned model's or the line proposer's
    subgoals, or RRTConnect straight to the goal."""

    PLS = "pls"
    LINE = "line"
    RRTCONNECT = "rrtconnect"


def mode_of(planner: PlsPlanner | None) -> Mode:
    if planner is None:
        return Mode.RRTCONNECT
    return Mode.LINE if isinstance(planner.model, LineProposer) else Mode.PLS


def make_planner(robot: Robot, cfg: PlsConfig, settings: NodeSettings, model: Any) -> PlsPlanner | None:
    """The PLS planner of the cycle (``node.proposer``: the learned ``model``, or the line
    proposer), or None for the RRTConnect fallback (``node.fallback_rrtconnect``, or no model)."""
    if settings.fallback_rrtconnect:
        return None
    if settings.proposer == Mode.LINE:
        return PlsPlanner(robot, load_line_proposer(robot), cfg)
    if model is None:
        return None
    return PlsPlanner(robot, model, cfg)


def new_stats() -> dict[str, int]:
    return {"cycles": 0, "segments": 0, "holds": 0, "rejected_segments": 0, "plans": 0, "bad_inputs": 0,
            "rejected_goals": 0, "unsafe_segments": 0, "escapes": 0, "time_jumps": 0,
            "dropped_across_jump": 0, "not_following": 0, "superseded_goals": 0}


class Worlds:
    """``static``: the obstacles alone (goal checks); :attr:`world`: the obstacles and the other
    arm (when enabled) at its latest state, or, while :attr:`inflating`, the same scene with the
    other arm padded by ``stale_padding_m`` more; :meth:`swept`: the other arm at several
    predicted states at once."""

    def __init__(self, robot: Robot, obstacles: tuple[Obstacle, ...], cfg: CollisionConfig,
                 other_base_pose: tuple[float, ...] | None, stale_padding_m: float = 0.0, sweep_samples: int = 0):
        self.robot = robot
        self.obstacles = tuple(obstacles)
        self.cfg = cfg
        self.stale_padding_m = stale_padding_m
        self.static = CollisionWorld(robot, Scene(self.obstacles), cfg)
        if other_base_pose is not None:
            pose = tuple(float(v) for v in other_base_pose)
            pose_to_se3(pose)  # validates
            scene = Scene(self.obstacles, (OtherArm(pose, _OTHER_Q0),))
        else:
            scene = Scene(self.obstacles)
        self.latest = CollisionWorld(robot, scene, cfg)
        self.inflating = False
        self._inflated: CollisionWorld | None = None
        self._swept: CollisionWorld | None = None
        if other_base_pose is not None and sweep_samples >= 2:
            self._swept = self._make_swept(int(sweep_samples))  # built here, not in the first plan's cycle

    @property
    def world(self) -> CollisionWorld:
        """The collision world of this cycle (see the class docstring)."""
        return self._inflated_world() if self.inflating else self.latest

    def _inflated_world(self) -> CollisionWorld:
        pad = self.cfg.padding_m + self.stale_padding_m
        w = self._inflated
        if w is None or w.cfg != self.cfg or w.other_padding_m != pad:
            w = self._inflated = CollisionWorld(self.robot, self.latest.scene, self.cfg, other_padding_m=pad)
        return w

    def reconfigure(self, cfg: CollisionConfig, stale_padding_m: float) -> None:
        if cfg != self.cfg:
            self.static = CollisionWorld(self.robot, self.static.scene, cfg)
            self.latest = CollisionWorld(self.robot, self.world.scene, cfg)
            self._inflated = None
        self.cfg = cfg
        self.stale_padding_m = stale_padding_m

    def robot_changed(self) -> None:
        """The robot's capsules changed (attached objects): every world is rebuilt with them, the
        obstacles kept."""
        self.set_obstacles(self.obstacles)

    def set_obstacles(self, obstacles: tuple[Obstacle, ...]) -> None:
        """Replace the obstacles (the live scene changed): every world is rebuilt with them, the
        other arm kept at its base (its state is set again by the next check)."""
        self.obstacles = tuple(obstacles)
        arms = self.latest.scene.other_arms
        self.static = CollisionWorld(self.robot, Scene(self.obstacles), self.cfg)
        self.latest = CollisionWorld(self.robot, Scene(self.obstacles, arms), self.cfg)
        self._inflated = None
        if self._swept is not None:
            self._swept = self._make_swept(len(self._swept.scene.other_arms))

    def swept(self, pred: Prediction | None, q_start: np.ndarray, goal: np.ndarray | None, now_s: float,
              samples: int, sweep_s: float) -> CollisionWorld | None:
        """The scene with the other arm at ``samples`` predicted states over the next ``sweep_s``
        (now included), for planning around where it is going, not only where it is. Predicted
        states that collide with the start or the goal are left out (they are placed at the
        latest state): such conflicts are resolved by timing, which the segment check verifies.
        None when the other arm stands still or sweeping is off."""
        k = int(samples)
        if pred is None or not pred.moving or k < 2 or sweep_s <= 0 or goal is None:
            return None
        if self._swept is None or len(self._swept.scene.other_arms) != k or self._swept.cfg != self.cfg:
            self._swept = self._make_swept(k)
        qs = [pred.at(now_s + sweep_s * i / (k - 1)) for i in range(k)]
        w = self.world
        try:
            for i in range(1, k):
                w.set_other_arm_q(0, qs[i])
                if not (w.is_valid(q_start) and w.is_valid(goal)):
                    qs[i] = qs[0]
        finally:
            w.set_other_arm_q(0, pred.q)
        for i, q in enumerate(qs):
            self._swept.set_other_arm_q(i, q)
        return self._swept

    def _make_swept(self, k: int) -> CollisionWorld:
        base = self.latest.scene.other_arms[0]
        return CollisionWorld(self.robot, Scene(self.obstacles, tuple(OtherArm(base.base_pose, base.q) for _ in range(k))),
                              self.cfg)


class GoalInbox:
    """Goal requests waiting for the next cycle (thread-safe: the subscriptions put, the cycle takes)."""

    def __init__(self) -> None:
        self._pending: list[tuple[Any, float]] = []
        self._lock = threading.Lock()

    def put(self, req: Any, t_s: float) -> None:
        with self._lock:
            self._pending.append((req, t_s))

    def take(self) -> list[tuple[Any, float]]:
        with self._lock:
            pending, self._pending = self._pending, []
        return pending


class GoalState:
    """The goal the cycle pursues: ``q`` (None: no goal), where it came from, whether it is
    reached, how many goals arrived, and the status line of the latest one."""

    def __init__(self) -> None:
        self.q: np.ndarray | None = None
        self.source = ""
        self.reached = False
        self.seq = 0
        self.status: tuple[Level, str] = (Level.OK, "no goal")

    def supersede(self, n: int) -> str:
        """``n`` goals of a burst are left out unvalidated (only the latest is decided)."""
        self.seq += n
        return f"{n} goal(s) superseded by goal {self.seq + 1} before validation"

    def same_again(self, d: Any) -> bool:
        """``d`` accepts the goal already pursued: counted and reported, nothing else changes."""
        if not (d.accepted and self.q is not None and np.array_equal(d.q, self.q)):
            return False
        self.seq += 1
        self.status = (Level.OK, f"goal {self.seq} accepted ({d.source}): the current goal, kept")
        return True

    def drop(self) -> None:
        self.q = None
        self.source = ""


@dataclass(eq=False)
class CycleState:
    """See the module docstring. ``clock``: seconds on the clock of the state messages' receipt
    times (the node's clock); ``log``: a logger (the node's, or this module's)."""

    robot: Robot
    cfg: PlsConfig
    settings: NodeSettings
    worlds: Worlds
    clock: Callable[[], float]
    log: Any
    model: Any = None
    pls: PlsPlanner | None = None
    rng: np.random.Generator = field(default_factory=np.random.default_rng)
    own: ArmStateEstimator = field(default_factory=lambda: ArmStateEstimator(window_s=0.05, use_reported_velocity=True))
    other: ArmStateEstimator = field(default_factory=ArmStateEstimator)
    goal_state: GoalState = field(default_factory=GoalState)  # the goal pursued
    goals: GoalTracker = field(default_factory=GoalTracker)  # every goal's outcome (the node publishes them)
    frames: Any = None  # the frames a goal pose may be given in (:class:`~.goals.GoalFrames`)
    scaling: SpeedScaling = field(default_factory=SpeedScaling)  # the controller's speed scaling
    following: FollowingMonitor | None = None
    not_following: tuple[float, np.ndarray, float] | None = None  # (held at, where, scaling then)
    not_following_since: float | None = None  # when the arm last stopped following (reset once it follows)
    inbox: GoalInbox = field(default_factory=GoalInbox)
    faults: InputFaults = field(default_factory=InputFaults)
    jumps: ClockJumps | None = None  # jumps of the clock (sim time)
    segment: ActiveSegment | None = None  # what the controller executes
    recheck_segment: bool = False  # the robot's geometry changed: re-check the running segment in full
    last_step: Step | None = None
    rest_states: deque = field(default_factory=lambda: deque(maxlen=4))  # where segments started from rest
    allow_direct: bool = True  # False after a PLS step planned straight to the goal and failed
    wait_budget_s: float = 0.0  # the RRTConnect budget of a cycle waiting at rest (0: node.plan_budget_s)
    stats: dict[str, int] = field(default_factory=new_stats)
    live_scene: LiveScene = field(default_factory=LiveScene)  # the static and live obstacles
    # the node's hook that takes the queued joint states in, before a hold reads the freshest state
    # (a state fed by on_state alone has nothing to take)
    pull_states: Callable[[], Any] = lambda: 0

    @classmethod
    def build(cls, robot: Robot, cfg: PlsConfig, settings: NodeSettings, obstacles: tuple[Obstacle, ...] = (),
              model: Any = None, clock: Callable[[], float] | None = None, logger: Any = None,
              frames: Any = None) -> "CycleState":
        s = settings
        worlds = Worlds(robot, tuple(obstacles), cfg.collision, s.other_arm_base_pose if s.other_arm_enabled else None,
                        s.other_arm_stale_padding_m, s.plan_sweep_samples)
        st = cls(robot, cfg, s, worlds, clock or time.monotonic, logger or log, model=model,
                 pls=make_planner(robot, cfg, s, model), rng=np.random.default_rng(s.seed or None),
                 other=ArmStateEstimator(window_s=s.other_arm_velocity_window_s),
                 frames=frames,
                 following=FollowingMonitor(s.following_tolerance_rad, s.following_timeout_s, s.following_lag_s))
        st.jumps = ClockJumps(st.own, st.other, st.faults)
        st.goals.clock, st.goals.keep = st.clock, s.goal_history
        st.live_scene = LiveScene(tuple(obstacles))
        return st

    # -- the worlds and the goal -------------------------------------------------------------------
    @property
    def world(self):
        """The collision world of this cycle (see :class:`Worlds`)."""
        return self.worlds.world

    @property
    def static_world(self):
        return self.worlds.static

    @property
    def goal(self) -> np.ndarray | None:
        return self.goal_state.q

    @property
    def mode(self) -> str:
        return mode_of(self.pls)

    # -- queries -----------------------------------------------------------------------------------
    def own_state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The arm's latest measured (q, v), or None."""
        latest = self.own.latest()
        if latest is None:
            return None
        return latest[1], self.own.velocity()

    def other_prediction(self, stationary: bool = False) -> Prediction | None:
        if not self.settings.other_arm_enabled:
            return None
        s = self.settings
        return self.other.prediction(self.robot.lower, self.robot.upper, s.other_arm_horizon_s, stationary,
                                     s.other_arm_max_acceleration_rad_s2, self.robot.velocity_limits)

    def latest_prediction(self, pred: Prediction | None) -> Prediction | None:
        """The other arm's prediction from its latest state (states may have arrived while
        planning); standing when the cycle planned against a stale arm."""
        if pred is None:
            return None
        latest = self.other_prediction(stationary=self.worlds.inflating)
        return latest if latest is not None else pred

    def recent_fault(self, arm: Arm, now: float | None = None) -> InputFault | None:
        """The arm's latest bad input when it is at most ``input_fault_hold_s`` old, else None."""
        return self.faults.recent(arm, self.clock() if now is None else now, self.settings.input_fault_hold_s)

    def progress(self, seg: ActiveSegment, now: float) -> float:
        """How far [s of segment time] the controller has got along ``seg`` at ``now`` (the
        speed scaling integrated since it started)."""
        return self.scaling.progress(seg.start_s, now)

    def remaining_s(self, seg: ActiveSegment, now: float) -> float:
        """Wall time [s] until ``seg`` ends at the present speed scaling (inf while paused)."""
        left = seg.trajectory.duration_s - self.progress(seg, now)
        f = self.scaling.factor()
        return max(0.0, left) / f if f >= MIN_SCALING else (math.inf if left > 0 else 0.0)

    def running(self, now: float) -> bool:
        """A segment (not a hold) of ours is being executed."""
        seg = self.segment
        return seg is not None and not seg.is_hold and self.progress(seg, now) < seg.trajectory.duration_s

    def check_params(self) -> CheckParams:
        s = self.settings
        return CheckParams(s.check_tail_s, s.check_dt_s, self.cfg.planning.resolution_rad, s.check_time_margin_s,
                           s.check_margin_growth, self.scaling)
