"""The replanning cycle of the node, without ROS (paper IV-B, two-arm experiment).

:class:`PlannerCore` owns the collision world (static obstacles + the other arm at its latest
state), the state estimates of both arms, the goal and the segment being executed. The node
feeds it messages and calls :meth:`PlannerCore.cycle` on its timer; the cycle returns the
commands to publish (a hold, a new segment) and what to report (status, values, markers).

One cycle:

1. take a pending goal (a new goal preempts the old one; a rejected goal is reported and the
   old goal kept);
2. without fresh states of both arms: hold if a segment runs, plan nothing;
3. re-check the running segment from now to its end against the other arm's latest state and
   its constant velocity extrapolation; on a predicted collision publish a hold and replan;
4. when no segment runs (finished, held, new goal): stop if the goal is reached, else plan one
   step from the state the arm rests at -- one PLS step (a subgoal, or the goal when its t95
   fits) or, in fallback mode, range-shaped RRTConnect straight to the goal -- time-parameterize
   it, check it over time the same way, and publish it; up to ``max_plan_attempts`` tries,
   which share ``plan_budget_s`` of RRTConnect time (a plan that does not fit is given up, the
   arm stays at rest and the next cycle tries again).

Segments start and end at rest; the arm is held before a preempting plan, so every plan starts
from rest at the current state.
"""

from __future__ import annotations

import logging
import math
from collections import deque
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from pls_msgs_py import JointStateDecoder, MessageError

from ..collision import CollisionWorld
from ..config import PlsConfig
from ..errors import PlsError
from ..planning import PlanResult, PlanStatus, plan
from ..pls import PlsPlanner, Step
from ..robot import Robot, pose_to_se3
from ..scene import Obstacle, OtherArm, Scene
from ..trajectory import Trajectory, time_parameterize
from .following import MIN_SCALING, FollowingMonitor, SpeedScaling, scaled_trajectory
from .frames import GoalFrames
from .goal_status import ABORTED, CANCELED, EXECUTING, SUCCEEDED, GoalTracker
from .goals import GoalDecision, joint_goal, pose_goal
from .motion import (ArmStateEstimator, MotionCheck, Prediction, arm_capsule_kinematics, capsule_distances,
                     check_segment, hold_trajectory)
from .params import NodeSettings
from .timeline import Timeline, TimeJump

__all__ = ["PlannerCore", "CycleOutput", "Command", "ActiveSegment", "MarkerData", "InputFault", "OK", "WARN",
           "ERROR", "STALE", "worse"]

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels
_SEVERITY = {OK: 0, WARN: 1, STALE: 2, ERROR: 3}
_MIN_PLAN_S = 0.002  # a plan budget left below this is not started
_FRESH_OTHER_SAMPLES = 3  # the other arm's states after a clock jump before planning again (a velocity needs 2+)
_ESCAPE_CUTOFF_M = 0.3  # escape targets: clearances to the other arm beyond this are only bounded from below
log = logging.getLogger(__name__)


def worse(a: int, b: int) -> int:
    """The more severe of two diagnostic levels (OK < WARN < STALE < ERROR)."""
    return a if _SEVERITY[a] >= _SEVERITY[b] else b


@dataclass(frozen=True)
class InputFault:
    """The latest bad input message of one arm: ``arm`` 'own' | 'other', where it came from,
    why it was refused, when (node clock) and how many bad messages so far."""

    arm: str
    topic: str
    reason: str
    t_s: float
    count: int


@dataclass(frozen=True)
class Command:
    """What to publish: ``kind`` 'hold' (stay at ``q``) or 'trajectory' (``trajectory``)."""

    kind: str
    q: np.ndarray
    trajectory: Trajectory | None = None
    reason: str = ""


@dataclass
class ActiveSegment:
    """The segment the controller executes: started at ``start_s`` (node clock); a hold is a
    one-sample trajectory."""

    trajectory: Trajectory
    start_s: float
    target: np.ndarray
    kind: str  # 'subgoal' | 'goal' | 'retreat' | 'escape' | 'hold'

    @property
    def end_s(self) -> float:
        return self.start_s + self.trajectory.duration_s

    @property
    def is_hold(self) -> bool:
        return self.kind == "hold"


@dataclass(frozen=True)
class MarkerData:
    """Marker geometry of a cycle [m, base frame]."""

    candidates: np.ndarray | None = None  # (N, 3) tool positions
    subgoal_segments: np.ndarray | None = None  # (S, 2, 3)
    subgoal_tool: np.ndarray | None = None  # (3,)
    tool_path: np.ndarray | None = None  # (M, 3)
    goal_tool: np.ndarray | None = None  # (3,)


@dataclass
class CycleOutput:
    commands: list[Command] = field(default_factory=list)  # issued this cycle (already sent to command_sink)
    level: int = OK
    message: str = ""
    values: dict[str, Any] = field(default_factory=dict)
    markers: MarkerData | None = None
    predicted_t95_s: float = math.nan
    planning_time_s: float = math.nan
    cycle_s: float = 0.0
    events: list[str] = field(default_factory=list)


class PlannerCore:
    """See the module docstring. ``model``: a loaded SubgoalModel (or anything with its
    encode/sample/t95), None for RRTConnect fallback; ``clock``: seconds on the clock of the
    state messages' receipt times (the node's clock)."""

    def __init__(self, robot: Robot, cfg: PlsConfig, settings: NodeSettings, obstacles: tuple[Obstacle, ...] = (),
                 model: Any = None, clock: Callable[[], float] = time.monotonic, logger: Any = None):
        self.robot = robot
        self.cfg = cfg
        self.settings = settings
        self.clock = clock
        self.log = logger or log
        self.obstacles = tuple(obstacles)
        self.static_world = CollisionWorld(robot, Scene(self.obstacles), cfg.collision)
        if settings.other_arm_enabled:
            pose = tuple(float(v) for v in settings.other_arm_base_pose)
            pose_to_se3(pose)  # validates
            scene = Scene(self.obstacles, (OtherArm(pose, (0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0)),))
        else:
            scene = Scene(self.obstacles)
        self._world = CollisionWorld(robot, scene, cfg.collision)
        self.other_kin = robot.copy()
        self.model = model
        self.pls = PlsPlanner(robot, model, cfg) if model is not None and not settings.fallback_rrtconnect else None
        self.rng = np.random.default_rng(settings.seed or None)
        self.own = ArmStateEstimator(window_s=0.05, use_reported_velocity=True)
        self.other = ArmStateEstimator(window_s=settings.other_arm_velocity_window_s)
        self.goal: np.ndarray | None = None
        self.goal_source = ""
        self.goal_reached = False
        self.goal_seq = 0
        self.goal_status: tuple[int, str] = (OK, "no goal")
        self.faults: dict[str, InputFault] = {}  # arm -> its latest bad input message
        self._fault_lock = threading.Lock()
        self._inflated: CollisionWorld | None = None
        self._inflating = False
        self._notes: list[tuple[int, str]] = []  # (level, text) the cycle's diagnostic must carry
        self.segment: ActiveSegment | None = None
        self.last_step: Step | None = None
        self.rest_states: deque[np.ndarray] = deque(maxlen=4)  # where segments started from rest
        self._swept: CollisionWorld | None = None
        if settings.other_arm_enabled and settings.plan_sweep_samples >= 2:
            self._swept = self._make_swept(int(settings.plan_sweep_samples))  # built here, not in the first plan's cycle
        self._skip_direct = False  # the last PLS step planned straight to the goal and failed
        self._pending: list[tuple[str, Any, float]] = []
        self._lock = threading.Lock()
        self.command_sink: Callable[[Command], None] | None = None  # called as each command is issued
        self.goals = GoalTracker()  # goal outcomes (its sink: the node publishes them)
        self.frames = GoalFrames(robot.tf_prefix, settings.goal_frame_extra_name, settings.goal_frame_extra_pose)
        self.scaling = SpeedScaling()  # the controller's speed scaling: the segments' timeline
        self.following = FollowingMonitor(settings.following_tolerance_rad, settings.following_timeout_s,
                                          settings.following_lag_s)
        self._not_following: tuple[float, np.ndarray, float] | None = None  # (held at, where, scaling then)
        self.deserialize_joint_state: Callable[[bytes], Any] | None = None  # for serialized states not in plain CDR
        self._decoders: dict[str, JointStateDecoder] = {}
        # jumps of the clock (sim time): forward ones only where the node says the clock can jump
        self.timeline = Timeline()
        self._time_lock = threading.Lock()
        self._jumps_pending: list[TimeJump] = []
        self._jump_q: np.ndarray | None = None  # the own arm's latest state before the last jump
        self._awaiting_fresh = False  # after a jump: no planning until fresh states of both arms
        self._cycle_epoch = 0
        self.stats = {"cycles": 0, "segments": 0, "holds": 0, "rejected_segments": 0, "plans": 0, "bad_inputs": 0,
                      "rejected_goals": 0, "unsafe_segments": 0, "escapes": 0, "not_following": 0, "time_jumps": 0,
                      "dropped_across_jump": 0, "superseded_goals": 0}

    @property
    def world(self) -> CollisionWorld:
        """The collision world of this cycle: the scene with the other arm at its latest state,
        or, while it is stale and ``other_arm.on_stale`` is 'inflate', the same scene with the
        other arm padded by ``other_arm.stale_padding_m`` more."""
        if self._inflating:
            return self._inflated_world()
        return self._world

    @world.setter
    def world(self, w: CollisionWorld) -> None:
        self._world = w
        self._inflated = None

    def _inflated_world(self) -> CollisionWorld:
        pad = self.cfg.collision.padding_m + self.settings.other_arm_stale_padding_m
        w = self._inflated
        if w is None or w.cfg != self.cfg.collision or w.other_padding_m != pad:
            w = self._inflated = CollisionWorld(self.robot, self._world.scene, self.cfg.collision, other_padding_m=pad)
        return w

    def reconfigure(self, cfg: PlsConfig, settings: NodeSettings, model: Any = None) -> None:
        """Apply changed parameters between cycles (the robot, obstacles and other arm's base stay);
        the goal, the state estimates and the running segment are kept."""
        if cfg.collision != self.cfg.collision:
            self.static_world = CollisionWorld(self.robot, self.static_world.scene, cfg.collision)
            self.world = CollisionWorld(self.robot, self.world.scene, cfg.collision)
        self.cfg = cfg
        self.settings = settings
        self.other.window_s = settings.other_arm_velocity_window_s
        self.following = FollowingMonitor(settings.following_tolerance_rad, settings.following_timeout_s,
                                          settings.following_lag_s)
        if model is not None:
            self.model = model
        self.pls = PlsPlanner(self.robot, self.model, cfg) if self.model is not None and not settings.fallback_rrtconnect else None

    # -- inputs (any thread) -------------------------------------------------------------------
    def on_joint_state(self, msg: Any, recv_s: float | None = None) -> None:
        """The planned arm's joint states (other arms' and devices' joints in the message are
        ignored): a message object, or its serialized bytes (a raw subscription). A bad message
        (NaN/inf, a missing, repeated or misnamed joint of this arm) is recorded as this arm's
        input fault (:attr:`faults`, reported by the cycle) and raises the typed error of
        :func:`pls_msgs_py.joint_state_sample`. Bounded work per message: the name lookup is
        cached (:class:`pls_msgs_py.JointStateDecoder`), only the latest states are kept."""
        self._on_state("own", msg, recv_s)

    def on_other_joint_state(self, msg: Any, recv_s: float | None = None) -> None:
        """The other arm's joint states (names with ``other_arm.tf_prefix``); as :meth:`on_joint_state`."""
        self._on_state("other", msg, recv_s)

    def _decoder(self, arm: str) -> JointStateDecoder:
        if arm == "own":
            names, prefix, what = self.robot.joint_names, self.robot.tf_prefix, "joint_states"
        else:
            names, prefix, what = _ur_names(self.robot), self.settings.other_arm_tf_prefix, "other arm joint_states"
        dec = self._decoders.get(arm)
        if dec is None or dec.tf_prefix != prefix:
            dec = self._decoders[arm] = JointStateDecoder(names, prefix, what)
        return dec

    def _on_state(self, arm: str, msg: Any, recv_s: float | None) -> None:
        topic = self.settings.joint_states_topic if arm == "own" else self.settings.other_arm_joint_states_topic
        dec = self._decoder(arm)
        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):
                s = dec.decode_cdr(msg)
                if s is None:  # not plain CDR: deserialized the slow way
                    if self.deserialize_joint_state is None:
                        raise MessageError(f"{dec.what}: serialized message in an unsupported encoding")
                    s = dec.decode(self.deserialize_joint_state(msg))
            else:
                s = dec.decode(msg)
        except PlsError as exc:
            self._fault(arm, topic, exc, self.clock() if recv_s is None else recv_s)
            raise
        est = self.own if arm == "own" else self.other
        # the receipt time read, checked for a jump and stored at once: a state timed before a
        # jump is never stored after the reset (times read on other threads cannot interleave)
        with self._time_lock:
            t = self.clock() if recv_s is None else recv_s
            jump = self.timeline.observe(t)
            if jump is None:
                est.update(t, s.q, s.stamp_s, s.v)
        if jump is not None:
            self._time_jumped(jump)  # this state was received across the jump: fresh ones come next

    def _fault(self, arm: str, topic: str, exc: Exception, t: float) -> None:
        with self._fault_lock:
            n = self.faults[arm].count + 1 if arm in self.faults else 1
            self.faults[arm] = InputFault(arm, topic, str(exc), t, n)
            self.stats["bad_inputs"] += 1

    def recent_fault(self, arm: str, now: float | None = None) -> InputFault | None:
        """The arm's latest bad input when it is at most ``input_fault_hold_s`` old, else None."""
        with self._fault_lock:
            f = self.faults.get(arm)
        now = self.clock() if now is None else now
        if f is None or now - f.t_s > self.settings.input_fault_hold_s:
            return None
        return f

    def on_speed_scaling(self, value: float, recv_s: float | None = None) -> None:
        """The controller's speed scaling (``node.speed_scaling.unit``: percent or fraction);
        raises ValueError on a value that is not finite or negative."""
        f = float(value)
        if self.settings.speed_scaling_unit == "percent":
            f /= 100.0
        self.scaling.update(self.clock() if recv_s is None else recv_s, f)

    def submit_goal(self, kind: str, msg: Any) -> None:
        """A goal message, ``kind`` 'joints' (JointState) or 'pose' (PoseStamped); handled at
        the next cycle, where it preempts the current goal."""
        if kind not in ("joints", "pose"):
            raise ValueError(f"goal kind must be 'joints' or 'pose', got {kind!r}")
        with self._lock:
            self._pending.append((kind, msg, self.clock()))

    def on_time_jump(self, after_s: float, delta_s: float) -> TimeJump | None:
        """The clock jumped by ``delta_s`` to ``after_s`` (the clock's jump callback, any thread):
        the time-based state is reset at once (see :meth:`_time_jumped`); the next cycle holds and
        reports it. None when the jump was seen already."""
        j = self.timeline.report(after_s, delta_s)
        if j is not None:
            self._time_jumped(j)
        return j

    def _time_jumped(self, j: TimeJump) -> None:
        """Forget what was timed on the old timeline: both arms' state estimates (the stale-input
        timers, the other arm's velocity window and extrapolation) and the input faults; the
        running segment is held by the next cycle (:meth:`_after_jump`)."""
        with self._time_lock:
            latest = self.own.latest()
            if latest is not None:
                self._jump_q = latest[1]
            self.own.reset()
            self.other.reset()
            with self._fault_lock:
                self.faults.clear()
            self._jumps_pending.append(j)

    def set_goal_q(self, q: np.ndarray) -> GoalDecision:
        """Set a goal configuration directly (validated like a message goal)."""
        from .goals import validate_goal_q

        d = validate_goal_q(self.robot, self.static_world, q, "joints", self.world)
        self._apply_goal(d)
        return d

    # -- helpers -------------------------------------------------------------------------------
    def _apply_goal(self, d: GoalDecision) -> None:
        self.goal_seq += 1
        if d.accepted:
            prev = self.goals.set_active(CANCELED, f"preempted by goal {self.goal_seq}")
            if prev is not None:
                self.log.info(f"goal {prev.seq} ({prev.hex}) canceled: preempted by goal {self.goal_seq}")
            self.goals.add(self.goal_seq, self.clock(), True)
            self._not_following = None
            self.goal = d.q.copy()
            self.goal_source = d.source
            self.goal_reached = False
            self._skip_direct = False
            self.goal_status = (OK, f"goal {self.goal_seq} accepted ({d.source})" + (f": {d.note}" if d.note else ""))
        else:
            self.goal_status = (ERROR, f"goal {self.goal_seq} rejected: {d.reason}")
            self.goals.add(self.goal_seq, self.clock(), False, f"rejected: {d.reason}")

    def cancel(self) -> tuple[bool, str]:
        """Cancel the goal (``~/cancel``): hold the arm at its measured state, drop the goal,
        its status CANCELED. Returns (whether a goal was active, what was done)."""
        latest = self.own.latest()
        held = ""
        if latest is not None:
            out = CycleOutput()
            self._hold(out, latest[1], "goal canceled")
            held = ", arm held"
        rec = self.goals.set_active(CANCELED, "canceled on request")
        self.goal, self.goal_source, self._not_following = None, "", None
        if rec is None:
            return False, "no active goal" + held
        self.goal_status = (OK, f"goal {rec.seq} canceled")
        self.log.info(f"goal {rec.seq} ({rec.hex}) canceled on request{held}")
        return True, f"goal {rec.seq} ({rec.hex}) canceled{held}"

    def progress(self, seg: ActiveSegment, now: float) -> float:
        """How far [s of segment time] the controller has got along ``seg`` at ``now`` (the
        speed scaling integrated since it started)."""
        return self.scaling.progress(seg.start_s, now)

    def remaining_s(self, seg: ActiveSegment, now: float) -> float:
        """Wall time [s] until ``seg`` ends at the present speed scaling (inf while paused)."""
        left = seg.trajectory.duration_s - self.progress(seg, now)
        f = self.scaling.factor()
        return max(0.0, left) / f if f >= MIN_SCALING else (math.inf if left > 0 else 0.0)

    def own_state(self) -> tuple[np.ndarray, np.ndarray] | None:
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

    def _check(self, traj: Trajectory, start_s: float, from_s: float, pred: Prediction | None,
               tail_s: float | None = None, check_static: bool = True) -> MotionCheck:
        """Check ``traj`` (started, or starting, at ``start_s``) from ``from_s`` on, on the timeline
        the controller's speed scaling implies: slowed down by the present factor from where it
        has got to; paused, the arm standing there (for the rest of the segment's nominal time
        plus the tail)."""
        tail = self.settings.check_tail_s if tail_s is None else tail_s
        if self.scaling.scaled:
            tau = self.scaling.progress(start_s, from_s)
            f = self.scaling.factor()
            if f < MIN_SCALING:
                tail += max(0.0, traj.duration_s - tau)
                traj, start_s = hold_trajectory(traj.sample(tau)[0]), from_s
            else:
                traj, start_s = scaled_trajectory(traj, tau, f, from_s)
        return check_segment(self.world, traj, start_s, from_s, pred, tail_s=tail,
                             max_dt_s=self.settings.check_dt_s, resolution_rad=self.cfg.planning.resolution_rad,
                             time_margin_s=self.settings.check_time_margin_s,
                             margin_growth=self.settings.check_margin_growth, check_static=check_static)

    def tool(self, q: np.ndarray) -> np.ndarray:
        return self.robot.fk(q, self.cfg.robot.tool_frame)[:3, 3].copy()

    # -- the cycle ----------------------------------------------------------------------------
    def cycle(self) -> CycleOutput:
        t_cycle = time.perf_counter()
        out = CycleOutput()
        self.stats["cycles"] += 1
        self._notes: list[tuple[int, str]] = []
        self._inflating = False
        try:
            self._cycle(out)
        except PlsError as exc:  # a broken contract inside planning: report, hold, keep running
            self.log.error(f"cycle failed: {exc}")
            out.level, out.message = ERROR, f"cycle failed: {exc}"
            st = self.own_state()
            if st is not None and self.segment is not None and not self.segment.is_hold:
                self._hold(out, st[0], f"cycle failed: {exc}")
        finally:
            self._inflating = False
        for level, text in reversed(self._notes):  # what must not be hidden by the cycle's own message
            if text not in out.message:
                out.message = f"{text}; {out.message}" if out.message else text
            out.level = worse(out.level, level)
        out.cycle_s = time.perf_counter() - t_cycle
        faults = {a: f for a in ("own", "other") if (f := self.recent_fault(a)) is not None}
        for a, f in faults.items():
            out.values[f"{a}_input_fault"] = f"{f.topic}: {f.reason}"
        out.values.update({
            "bad_inputs": self.stats["bad_inputs"],
            "goal_status": self.goal_status[1],
            "goal": self.goal if self.goal is not None else "none",
            "goal_reached": self.goal_reached,
            "segments": self.stats["segments"], "holds": self.stats["holds"],
            "rejected_segments": self.stats["rejected_segments"],
            "time_jumps": self.stats["time_jumps"],
            "cycle": self.stats["cycles"],  # its number: a gap in it is a diagnostic lost, not a cycle
            "mode": "pls" if self.pls is not None else "rrtconnect",
        })
        return out

    def _running(self, now: float) -> bool:
        """A segment (not a hold) of ours is being executed."""
        seg = self.segment
        return seg is not None and not seg.is_hold and self.progress(seg, now) < seg.trajectory.duration_s

    def _latest_prediction(self, pred: Prediction | None) -> Prediction | None:
        """The other arm's prediction from its latest state (states may have arrived while
        planning); standing when the cycle planned against a stale arm."""
        if pred is None:
            return None
        latest = self.other_prediction(stationary=self._inflating)
        return latest if latest is not None else pred

    def unsafe_reason(self, traj: Trajectory, q_start: np.ndarray) -> str:
        """Why ``traj`` must not be published now ('' when it may): non-finite values, outside
        the joint or velocity limits, or not starting at the present measured state (within
        ``start_tolerance_rad``), or that state stale or bad."""
        s = self.settings
        pos, vel = np.asarray(traj.positions, dtype=float), np.asarray(traj.velocities, dtype=float)
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(traj.times_s))):
            return "segment holds non-finite values"
        if np.any(pos < self.robot.lower - 1e-9) or np.any(pos > self.robot.upper + 1e-9):
            return "segment leaves the joint limits"
        if np.any(np.abs(vel) > self.robot.velocity_limits * (1 + 1e-6)):
            return "segment exceeds the velocity limits"
        latest = self.own.latest()
        now = self.clock()
        if latest is None or now - self.own.last_receipt_s > s.joint_state_timeout_s:
            return "joint states went stale while planning"
        if self.recent_fault("own", now) is not None:
            return "bad joint states arrived while planning"
        dev = self.start_deviation(pos[0], now)
        if dev > s.start_tolerance_rad or float(np.max(np.abs(pos[0] - q_start))) > 1e-9:
            return f"segment does not start at the measured state ({dev:.3f} rad off)"
        return ""

    def start_deviation(self, q: np.ndarray, now: float) -> float:
        """How far [rad] the arm is from ``q``: the latest measured state, and that state moved on
        at its measured velocity since (a state up to joint_state_timeout_s old may lag an arm
        still moving, e.g. into a hold); the larger of the two."""
        latest = self.own.latest()
        if latest is None:
            return math.inf
        q_est = latest[1] + self.own.velocity() * max(0.0, now - self.own.last_receipt_s)
        return max(float(np.max(np.abs(latest[1] - q))), float(np.max(np.abs(q_est - q))))

    def _emit(self, out: CycleOutput, cmd: Command) -> bool:
        """Issue ``cmd``; a segment planned before a jump of the clock is not (False)."""
        if cmd.kind == "trajectory" and self.timeline.epoch != self._cycle_epoch:
            self.stats["dropped_across_jump"] += 1
            return False
        out.commands.append(cmd)
        if self.command_sink is not None:
            self.command_sink(cmd)  # published now, not at the end of the cycle
        return True

    def _hold(self, out: CycleOutput, q: np.ndarray, reason: str) -> None:
        latest = self.own.latest()  # the freshest state, not the cycle's snapshot
        if latest is not None:
            q = latest[1]
        self._emit(out, Command("hold", q.copy(), None, reason))
        self.segment = ActiveSegment(hold_trajectory(q), self.clock(), q.copy(), "hold")
        self.stats["holds"] += 1
        out.events.append(f"hold: {reason}")

    def _after_jump(self, out: CycleOutput, j: TimeJump, now: float) -> None:
        """The cycle after a jump of the clock: report it once, hold the arm where it was last
        measured, wait for fresh states (nothing is extrapolated across the jump)."""
        self.stats["time_jumps"] += 1
        text = (f"{j.describe()}: stale-input timers, the other arm's velocity window and the running "
                "segment reset; holding until fresh joint states arrive")
        self.log.warning(text)
        out.events.append(text)
        out.level, out.message = WARN, text
        self._awaiting_fresh = True
        q = self._jump_q
        if self.segment is not None and q is not None:
            self._hold(out, q, j.describe())
        elif self.segment is not None:
            self.segment = None

    def _fresh_after_jump(self, out: CycleOutput) -> bool:
        """After a jump: True once the own arm has a state and the other arm (when enabled)
        enough states for its velocity again."""
        other_n = self.other.samples if self.settings.other_arm_enabled else _FRESH_OTHER_SAMPLES
        if self.own.has_state and other_n >= _FRESH_OTHER_SAMPLES:
            self._awaiting_fresh = False
            out.events.append("fresh joint states after the clock jump: planning again")
            return True
        out.level = WARN
        out.message = (f"after the clock jump: waiting for fresh joint states ({int(self.own.has_state)} own, "
                       f"{other_n} of {_FRESH_OTHER_SAMPLES} of the other arm's)")
        return False

    def _cycle(self, out: CycleOutput) -> None:
        s = self.settings
        with self._time_lock:
            now = self.clock()
            jump = self.timeline.observe(now)
        if jump is not None:
            self._time_jumped(jump)
        with self._time_lock:
            jumps, self._jumps_pending = self._jumps_pending, []
            self._cycle_epoch = self.timeline.epoch
        if jumps:
            self._after_jump(out, jumps[-1], now)
            return
        if self._awaiting_fresh and not self._fresh_after_jump(out):
            return
        with self._lock:
            pending, self._pending = self._pending, []
        own = self.own_state()
        preempt = False
        if len(pending) > 1:  # goals in a burst: only the latest is validated (bounded work per cycle)
            self.goal_seq += len(pending) - 1
            self.stats["superseded_goals"] += len(pending) - 1
            out.events.append(f"{len(pending) - 1} goal(s) superseded by goal {self.goal_seq + 1} before validation")
            pending = pending[-1:]
        for kind, msg, _t in pending:
            if kind == "joints":
                d = joint_goal(msg, self.robot, self.static_world, self.world)
            else:
                d = pose_goal(msg, self.robot, self.static_world, own[0] if own else None, self.cfg.ik,
                              self.cfg.robot.tool_frame, self.world, seed=s.seed, frames=self.frames)
            if d.accepted and self.goal is not None and np.array_equal(d.q, self.goal):
                # the current goal again (re-sent): no preemption, the running segment goes on
                self.goal_seq += 1
                self.goal_status = (OK, f"goal {self.goal_seq} accepted ({d.source}): the current goal, kept")
                out.events.append(self.goal_status[1])
                continue
            self._apply_goal(d)
            out.events.append(self.goal_status[1])
            if d.accepted:  # separate call sites: rclpy loggers keep one severity per site
                self.log.info(self.goal_status[1])
            else:
                self.log.warning(self.goal_status[1])
                self.stats["rejected_goals"] += 1
                self._notes.append((ERROR, self.goal_status[1]))
                if s.on_rejected_goal == "hold" and self.goal is not None:
                    self.goal = None  # hold: the previous goal is dropped too
                    self.goals.set_active(CANCELED, f"dropped: goal {self.goal_seq} was rejected "
                                                    "(node.on_rejected_goal: hold)")
                    self.goal_source = ""
                    if own is not None and self._running(now):
                        self._hold(out, own[0], "goal rejected (node.on_rejected_goal: hold)")
            preempt |= d.accepted
        self._give_up_late_goal(out, own, now)
        # inputs good and fresh?
        own_fault = self.recent_fault("own", now)
        if own is None:
            out.level, out.message = STALE, "waiting for joint states on " + s.joint_states_topic
            if own_fault is not None:
                out.level, out.message = ERROR, f"bad joint states on {own_fault.topic}: {own_fault.reason}"
            return
        q_now, v_now = own
        own_age = now - self.own.last_receipt_s
        out.values.update({"joint_state_age_s": own_age, "q": q_now})
        bad_own = ""
        if own_fault is not None:
            bad_own = (f"bad joint states on {own_fault.topic} ({now - own_fault.t_s:.2f} s ago, "
                       f"{own_fault.count} so far): {own_fault.reason}")
            out.level = ERROR
        elif own_age > s.joint_state_timeout_s:
            bad_own = f"joint states on {s.joint_states_topic} are stale ({own_age:.2f} s old)"
            out.level = STALE
        if bad_own:
            out.message = bad_own + (": holding, no new segment" if self.goal is not None else "")
            if self._running(now):
                self._hold(out, q_now, bad_own)
            return
        pred, other_why, other_level = self.other_prediction(), "", OK
        if s.other_arm_enabled:
            other_fault = self.recent_fault("other", now)
            other_age = now - self.other.last_receipt_s if pred is not None else math.inf
            if pred is not None:
                out.values.update({"other_arm_age_s": other_age, "other_arm_q": pred.q,
                                   "other_arm_speed_rad_s": pred.speed})
            if other_fault is not None:
                other_why, other_level = (f"bad other arm joint states on {other_fault.topic} "
                                          f"({now - other_fault.t_s:.2f} s ago): {other_fault.reason}"), ERROR
            elif pred is None:
                other_why, other_level = "waiting for the other arm's joint states on " + s.other_arm_joint_states_topic, WARN
            elif other_age > s.other_arm_timeout_s:
                other_why, other_level = f"the other arm's joint states are stale ({other_age:.2f} s old)", WARN
        if other_why and s.other_arm_on_stale == "inflate" and pred is not None:
            # plan on against where it was last seen, standing, with more padding
            pred = self.other_prediction(stationary=True)
            self._inflating = True
            self._notes.append((other_level, f"{other_why}: planning against its last known state with "
                                             f"{s.other_arm_stale_padding_m:.2f} m more padding"))
            other_why = ""
            out.values["other_arm_padding_m"] = self.world.other_padding_m
        if pred is not None:
            self.world.set_other_arm_q(0, pred.q)
            out.values["clearance_m"] = self.world.clearance(q_now)
        if self.goal is None:
            out.level, out.message = self.goal_status if self.goal_status[0] != OK else (OK, "idle: no goal")
            if other_why:
                out.level, out.message = worse(out.level, other_level), other_why
            return
        if other_why:
            out.level, out.message = other_level, f"{other_why}: holding, no new segment"
            if self._running(now):
                self._hold(out, q_now, other_why)
            return
        # running segment still safe?
        seg = self.segment
        need_plan = preempt or seg is None
        if seg is not None and not seg.is_hold and not preempt:
            # checked against the static scene when it was published: only the other arm changes;
            # on the controller's (speed-scaled) timeline
            chk = self._check(seg.trajectory, seg.start_s, now, pred, check_static=False)
            out.values["segment_check_states"] = chk.states
            tau = self.progress(seg, now)
            out.values["speed_scaling"] = self.scaling.factor()
            if not chk.ok:
                why = chk.describe(now)
                self.log.warning(f"{why}: hold and replan")
                self._hold(out, q_now, why)
                out.level, out.message = WARN, why
                need_plan = True
            elif tau < seg.trajectory.duration_s:
                # the measured state against where the timeline was when it was measured
                t_state = self.own.latest()[0]
                verdict = self.following.check(seg.trajectory, self.progress(seg, min(t_state, now)), q_now, now)
                out.values["tracking_error_rad"] = verdict.error_rad
                if not verdict.following:
                    self._arm_not_following(out, q_now, verdict.error_rad, verdict.off_for_s, now)
                    return
                left = self.remaining_s(seg, now)
                out.level, out.message = OK, (f"executing {seg.kind} segment ({left:.2f} s left)" if math.isfinite(left)
                                              else f"executing {seg.kind} segment, paused (speed scaling 0)")
                out.values["segment_left_s"] = left
                return
            else:
                need_plan = True
        elif preempt:
            if seg is not None and not seg.is_hold and self._running(now):
                self._hold(out, q_now, "new goal: preempting the running segment")
            need_plan = True
        elif seg is not None and seg.is_hold:
            need_plan = True
        if not need_plan:
            return
        if self._not_following is not None and self._wait_after_not_following(out, q_now, now):
            return
        if self.segment is None and float(np.max(np.abs(v_now))) > 0.05:
            # moving, but not on a segment of ours (the node restarted mid-motion): stop first,
            # plan from rest at the measured state next cycle
            why = "the arm moves without a segment of this node (restarted?): holding at the measured state"
            self._hold(out, q_now, why)
            out.level, out.message = WARN, why
            return
        # from where: at rest at the current state (just held) or at the end of the last segment
        q_start = q_now
        if self.segment is not None and self.segment.is_hold:
            q_start = self.segment.target
            t = self.clock()
            dev = self.start_deviation(q_start, t)
            if dev > s.start_tolerance_rad:
                # still braking into the hold: a segment from the hold would be refused (it must
                # start at the measured state), and a new hold would only move the target; an arm
                # that has not got there in hold_settle_timeout_s is held where it is instead
                held_s = t - self.segment.start_s
                if held_s > s.hold_settle_timeout_s:
                    why = (f"the arm did not settle into the hold in {held_s:.2f} s ({dev:.3f} rad off): "
                           "holding at the measured state")
                    self._hold(out, q_now, why)
                    out.level, out.message = WARN, why
                    return
                out.message = (f"{out.message}; " if out.message else "") + (
                    f"settling into the hold ({dev:.3f} rad off), planning when at rest")
                out.values["settling_rad"] = dev
                return
        if np.max(np.abs(q_now - self.goal)) <= s.goal_tolerance_rad and float(np.max(np.abs(v_now))) < 0.05:
            if not self.goal_reached:
                out.events.append("goal reached")
                self.log.info("goal reached")
                self.goals.set_active(EXECUTING)  # (a goal reached without moving passes through it)
                self.goals.set_active(SUCCEEDED, "goal reached")
            self.goal_reached = True
            self.segment = None
            out.level, out.message = OK, "goal reached"
            # resting at the goal is a hold too: out of the way of the other arm when it is coming
            if self._retreat(out, q_now, pred, s.plan_budget_s):
                self.goal_reached = False
            return
        self._plan(out, q_start, pred)

    def _give_up_late_goal(self, out: CycleOutput, own: tuple[np.ndarray, np.ndarray] | None, now: float) -> None:
        """A goal not reached ``goal_timeout_s`` after it was accepted is given up: ABORTED, the
        arm held, the goal dropped."""
        s = self.settings
        rec = self.goals.active()
        if s.goal_timeout_s <= 0 or rec is None or self.goal is None or now - rec.accepted_s <= s.goal_timeout_s:
            return
        why = f"goal {rec.seq} given up: not reached in {s.goal_timeout_s:.1f} s (node.goal_timeout_s)"
        self.goals.set_active(ABORTED, why)
        self.log.error(why)
        self.goal, self.goal_source, self._not_following = None, "", None
        self.goal_status = (ERROR, why)
        self._notes.append((ERROR, why))
        if own is not None:
            self._hold(out, own[0], why)

    def _arm_not_following(self, out: CycleOutput, q_now: np.ndarray, err: float, off_s: float, now: float) -> None:
        """The measured state left the commanded segment's timeline: hold where the arm is,
        report ERROR, plan again once it moves (:meth:`_wait_after_not_following`)."""
        why = (f"the arm does not follow the commanded segment: {err:.3f} rad off its timeline for {off_s:.2f} s "
               "(controller not active, protective stop, or program not running?): holding")
        self.log.error(why)
        self.stats["not_following"] += 1
        self._hold(out, q_now, "the arm does not follow the commanded segment")
        self._not_following = (now, q_now.copy(), self.scaling.factor())
        out.level, out.message = ERROR, why
        out.values["following"] = False

    def _wait_after_not_following(self, out: CycleOutput, q_now: np.ndarray, now: float) -> bool:
        """After a not-following hold: True (keep waiting, ERROR) until the arm moves away from
        where it was held, the speed scaling comes back from 0, or ``following.retry_s`` passes;
        then False (plan from the measured state)."""
        t_hold, q_hold, f_then = self._not_following
        s = self.settings
        moved = float(np.max(np.abs(q_now - q_hold))) > s.start_tolerance_rad
        resumed = f_then < MIN_SCALING <= self.scaling.factor()
        if moved or resumed or now - t_hold >= s.following_retry_s:
            self._not_following = None
            why = "moved" if moved else ("speed scaling back" if resumed else f"{s.following_retry_s:.1f} s passed")
            out.events.append(f"planning again from the measured state after not following ({why})")
            if moved:  # it moved on its own: stop it where it is now, then plan from there
                self._hold(out, q_now, "the arm moved after not following")
                return True
            return False
        out.level = ERROR
        out.message = ("the arm did not follow the last segment: held, planning again from the measured state "
                       f"when it moves or in {s.following_retry_s - (now - t_hold):.1f} s")
        out.values["following"] = False
        return True

    def swept_world(self, pred: Prediction | None, q_start: np.ndarray) -> CollisionWorld | None:
        """The scene with the other arm at ``plan_sweep_samples`` predicted states over the next
        ``plan_sweep_s`` (now included), for planning around where it is going, not only where it
        is. Predicted states that collide with the start or the goal are left out (they are placed
        at the latest state): such conflicts are resolved by timing, which the segment check
        verifies. None when the other arm stands still or sweeping is off."""
        s = self.settings
        k = int(s.plan_sweep_samples)
        if pred is None or not pred.moving or k < 2 or s.plan_sweep_s <= 0 or self.goal is None:
            return None
        if self._swept is None or len(self._swept.scene.other_arms) != k or self._swept.cfg != self.cfg.collision:
            self._swept = self._make_swept(k)
        now = self.clock()
        qs = [pred.at(now + s.plan_sweep_s * i / (k - 1)) for i in range(k)]
        try:
            for i in range(1, k):
                self.world.set_other_arm_q(0, qs[i])
                if not (self.world.is_valid(q_start) and self.world.is_valid(self.goal)):
                    qs[i] = qs[0]
        finally:
            self.world.set_other_arm_q(0, pred.q)
        for i, q in enumerate(qs):
            self._swept.set_other_arm_q(i, q)
        return self._swept

    def _make_swept(self, k: int) -> CollisionWorld:
        base = self.world.scene.other_arms[0]
        return CollisionWorld(self.robot, Scene(self.obstacles, tuple(OtherArm(base.base_pose, base.q) for _ in range(k))),
                              self.cfg.collision)

    def _plan_once(self, q_start: np.ndarray, budget_s: float, world: CollisionWorld) -> tuple[PlanResult, Step | None, np.ndarray, str]:
        """One plan from ``q_start`` in ``world`` within ``budget_s`` of RRTConnect: a PLS step
        (after a failed plan straight to the goal, the next step plans to a subgoal), or
        RRTConnect to the goal."""
        if self.pls is not None:
            ctx = self.pls.context(world.scene, world)
            pcfg = replace(self.cfg.pls, subgoal_time_limit_s=budget_s)
            st = self.pls.step(ctx, q_start, self.goal, self.rng, pcfg=pcfg, allow_direct=not self._skip_direct)
            self._skip_direct = st.kind == "goal" and not st.solved
            return st.plan, st, st.target, st.kind
        res = plan(world, q_start, self.goal, self.cfg.planning, shaping=self.cfg.range_shaping, time_limit_s=budget_s)
        return res, None, self.goal, "goal"

    def _plan(self, out: CycleOutput, q_start: np.ndarray, pred: Prediction | None) -> None:
        s = self.settings
        reasons = []
        # first around the other arm's predicted sweep, then against its latest state, or, after a
        # segment predicted to hit it, against its state at that moment
        sweep = self.swept_world(pred, q_start)
        other_q = None
        # every RRTConnect run of this cycle shares one budget: the cycle stays short, a plan that
        # does not fit is given up (held at rest) and tried again next cycle
        budget = s.plan_budget_s if self.pls is not None else min(s.plan_budget_s, s.fallback_time_limit_s)
        spent = 0.0
        out.values["plan_budget_s"] = budget
        for attempt in range(s.max_plan_attempts):
            if budget - spent < _MIN_PLAN_S:
                reasons.append(f"plan budget of {budget * 1e3:.0f} ms spent")
                break
            world = self.world
            if attempt == 0 and sweep is not None:
                world = sweep
            elif other_q is not None:
                self.world.set_other_arm_q(0, other_q)
            try:
                res, step, target, kind = self._plan_once(q_start, budget - spent, world)
            finally:
                if other_q is not None and pred is not None:
                    self.world.set_other_arm_q(0, pred.q)
            spent += res.time_s
            out.values["plan_time_s"] = spent
            out.values["plan_world"] = "sweep" if world is sweep else ("predicted" if other_q is not None else "latest")
            self.stats["plans"] += 1
            self.last_step = step
            out.planning_time_s = res.time_s
            if step is not None:
                out.predicted_t95_s = step.t95_start_s
                out.values.update({"inference_s": step.inference_s, "target_kind": step.kind,
                                   "t95_goal_s": step.t95_goal_s, "fits": step.fits,
                                   "candidates_valid": step.n_valid, "candidates_fitting": step.n_fitting})
                out.markers = self._markers(step, None)
            out.values.update({"target": target, "plan_status": res.status.value, "plan_checks": res.checks,
                               "planner": res.planner, "attempt": attempt + 1})
            if not res.solved:
                reasons.append(f"{kind} plan {res.status.value}: {res.reason}")
                if res.status is PlanStatus.INVALID and "start" in res.reason:
                    if other_q is None and world is self.world:
                        break  # the arm itself is in collision: replanning from here cannot help
                    other_q = None  # in collision with a predicted state: back to the latest one
                continue
            traj = time_parameterize(res.path, self.robot.velocity_limits, self.cfg.trajectory)
            t_pub = self.clock()
            chk = self._check(traj, t_pub, t_pub, self._latest_prediction(pred))  # the latest scene
            if not chk.ok:
                self.stats["rejected_segments"] += 1
                reasons.append(f"{kind} segment rejected: {chk.describe(t_pub)}")
                other_q = chk.other_q_hit if chk.cause == "extrapolated" else None
                continue
            self._accept(out, q_start, traj, target, kind, step, res, chk)
            return
        why = "; ".join(reasons[-2:]) or "no plan"
        out.level = WARN
        out.message = (f"{out.message}; " if out.message else "") + f"no collision-free segment: {why}"
        if self._retreat(out, q_start, pred, budget):  # a cycle's RRTConnect: at most 2 budgets
            return
        if self.segment is None or not self.segment.is_hold:
            st = self.own_state()
            if st is not None and float(np.max(np.abs(st[1]))) > 1e-3:
                self._hold(out, st[0], "no collision-free segment")

    def _accept(self, out: CycleOutput, q_start: np.ndarray, traj: Trajectory, target: np.ndarray, kind: str,
                step: Step | None, res: PlanResult, chk: MotionCheck) -> None:
        if self.timeline.epoch != self._cycle_epoch:  # planned on a timeline the clock has left
            self.stats["dropped_across_jump"] += 1
            out.events.append(f"{kind} segment dropped: planned before the clock jumped")
            return
        why = self.unsafe_reason(traj, q_start)
        if why:  # never published: hold where the arm is, plan again next cycle
            self.stats["unsafe_segments"] += 1
            self.log.warning(f"{kind} segment not published: {why}")
            out.level = worse(out.level, WARN)
            out.message = (f"{out.message}; " if out.message else "") + f"{kind} segment not published: {why}"
            st = self.own.latest()
            if st is not None:
                self._hold(out, st[1], why)
            return
        if not self._emit(out, Command("trajectory", q_start.copy(), traj)):
            return
        self.segment = ActiveSegment(traj, self.clock(), np.asarray(target, dtype=float).copy(), kind)
        self.following.start()
        self.goals.set_active(EXECUTING)
        self.stats["segments"] += 1
        if kind not in ("retreat", "escape") and (not self.rest_states or np.max(np.abs(self.rest_states[-1] - q_start)) > 1e-3):
            self.rest_states.append(q_start.copy())
        out.markers = self._markers(step, traj)
        out.level = WARN if out.level == WARN else OK
        out.message = (f"{out.message}; " if out.message else "") + (
            f"new {kind} segment: {traj.duration_s:.2f} s, planned in {res.time_s * 1e3:.1f} ms")
        out.values.update({"segment_duration_s": traj.duration_s, "segment_check_states": chk.states,
                           "target_kind": kind})

    def _retreat(self, out: CycleOutput, q_start: np.ndarray, pred: Prediction | None, budget_s: float) -> bool:
        """No segment towards the goal is safe. When staying at ``q_start`` is predicted to be hit
        within ``threat_horizon_s`` too (the other arm follows its own path regardless), go back to
        a state the arm rested at before (most recent first) if that segment, resting at its end
        for ``threat_horizon_s``, is safe; the plans back share ``budget_s`` of RRTConnect, a
        budget of their own (safety first). Else :meth:`_escape`. Also called at the goal (resting
        there is a hold too)."""
        s = self.settings
        if pred is None or not pred.moving or s.threat_horizon_s <= 0:
            return False
        now = self.clock()
        stay = self._check(hold_trajectory(q_start), now, now, pred, tail_s=s.threat_horizon_s)
        out.values["threatened"] = not stay.ok
        if stay.ok:
            return False
        self.log.warning(f"staying put: {stay.describe(now)}; retreating")
        spent = 0.0
        for q_back in reversed(self.rest_states):
            if np.max(np.abs(q_back - q_start)) < 1e-3:
                continue
            if budget_s - spent < _MIN_PLAN_S:
                break
            res = plan(self.world, q_start, q_back, self.cfg.planning, shaping=self.cfg.range_shaping,
                       time_limit_s=min(0.1, s.fallback_time_limit_s, budget_s - spent))
            spent += res.time_s
            if not res.solved:
                continue
            traj = time_parameterize(res.path, self.robot.velocity_limits, self.cfg.trajectory)
            t_pub = self.clock()
            # resting there must be safe over the threat horizon too (else it is no way out)
            chk = self._check(traj, t_pub, t_pub, self._latest_prediction(pred), tail_s=s.threat_horizon_s)
            if chk.ok:
                out.events.append(f"retreat: {stay.describe(now)}")
                self._accept(out, q_start, traj, q_back, "retreat", None, res, chk)
                return True
        return self._escape(out, q_start, pred, stay, now)

    def _escape_candidates(self, q: np.ndarray, n: int) -> np.ndarray:
        """(M, 6) escape targets near ``q``: the arm raised (shoulder lift up, elbow opened) and
        turned (shoulder pan both ways), then random offsets of 0.3-1.0 rad (L2 over the first
        three joints, the wrist up to 0.3 rad); within the joint limits, not yet collision-checked."""
        offs = [np.array([pan, lift, elbow, 0.0, 0.0, 0.0])
                for lift in (-0.4, -0.8) for elbow in (0.0, -0.5) for pan in (0.0, 0.5, -0.5, 1.0, -1.0)]
        k = max(0, n - len(offs))
        if k:
            d = self.rng.normal(size=(k, 3))
            d *= (self.rng.uniform(0.3, 1.0, k) / np.linalg.norm(d, axis=1))[:, None]
            offs.extend(np.concatenate([d, self.rng.uniform(-0.3, 0.3, (k, 3))], axis=1))
        c = q[None, :] + np.array(offs[:max(n, 1)])
        ok = np.all((c >= self.robot.lower) & (c <= self.robot.upper), axis=1)
        return c[ok]

    def _escape(self, out: CycleOutput, q_start: np.ndarray, pred: Prediction, stay: MotionCheck, now: float) -> bool:
        """Staying at ``q_start`` is predicted to be hit (``stay``) and no retreat works: move out
        of the other arm's way. Candidates near ``q_start`` (:meth:`_escape_candidates`) free of
        the static scene are ordered by their clearance to the other arm's predicted capsules over
        ``threat_horizon_s`` (the smallest over that window, largest first); for the best ones a
        straight segment (or, when that touches the scene, a short RRTConnect plan) is
        time-parameterized and the first whose check over time, resting at its end for
        ``threat_horizon_s``, is clear is published as an 'escape' segment. Bounded by
        ``escape_budget_s`` of wall time, checked before each candidate after the first (the
        clearest is always checked, so the escape may overrun it by one check; 0: never escape)."""
        s = self.settings
        if s.escape_budget_s <= 0 or s.escape_candidates < 1:
            return False
        t0 = time.perf_counter()
        deadline = t0 + s.escape_budget_s
        cands = self._escape_candidates(q_start, int(s.escape_candidates))
        if len(cands):
            cands = cands[~self.static_world.collisions_batch(cands)]
        if not len(cands):
            self._escape_failed(out, stay, now, "no candidate free of the scene")
            return False
        # clearance to the other arm over the threat horizon (and the check's time margin)
        horizon = s.threat_horizon_s + s.check_time_margin_s + s.check_margin_growth * s.threat_horizon_s
        grid = now + np.linspace(0.0, horizon, max(2, int(math.ceil(horizon / 0.1)) + 1))
        own_kin, other_kin = arm_capsule_kinematics(self.world, 0)
        pa = own_kin.points(cands)  # (M, S, 2, 3)
        pb = other_kin.points(pred.at_many(grid))  # (G, T, 2, 3)
        m, g = len(cands), len(grid)
        # exact below _ESCAPE_CUTOFF_M, a lower bound above it (enough to order by)
        d = capsule_distances(np.repeat(pa, g, axis=0), own_kin.radii, pb, other_kin.radii, cutoff=_ESCAPE_CUTOFF_M,
                              b_index=np.tile(np.arange(g), m)).reshape(m, g).min(axis=1)
        order = np.argsort(-d)
        pad = getattr(self.world, "other_padding_m", self.cfg.collision.padding_m)
        tried = 0
        latest = self._latest_prediction(pred)
        for i in order[:max(1, int(s.escape_tries))]:
            if d[i] < pad or (tried and time.perf_counter() >= deadline):  # the clearest is always checked
                break
            tried += 1
            q_to = cands[i]
            path = np.stack([q_start, q_to])
            traj = time_parameterize(path, self.robot.velocity_limits, self.cfg.trajectory)
            t_pub = self.clock()
            chk = self._check(traj, t_pub, t_pub, latest, tail_s=s.threat_horizon_s)
            res = PlanResult(PlanStatus.SOLVED, path, time_s=0.0, planner="straight")
            if not chk.ok and chk.cause == "static" and deadline - time.perf_counter() > _MIN_PLAN_S:
                res = plan(self.world, q_start, q_to, self.cfg.planning, shaping=self.cfg.range_shaping,
                           time_limit_s=deadline - time.perf_counter())
                if not res.solved:
                    continue
                traj = time_parameterize(res.path, self.robot.velocity_limits, self.cfg.trajectory)
                t_pub = self.clock()
                chk = self._check(traj, t_pub, t_pub, latest, tail_s=s.threat_horizon_s)
            if chk.ok:
                spent = time.perf_counter() - t0
                why = (f"escape: {stay.describe(now)} and no retreat: moving {np.linalg.norm(q_to - q_start):.2f} rad "
                       f"to a state {d[i]:.2f} m from the other arm's predicted path ({tried} tried, "
                       f"{spent * 1e3:.1f} ms)")
                self.log.warning(why)
                out.events.append(why)
                out.values.update({"escape": why, "escape_clearance_m": float(d[i]), "escape_time_s": spent})
                self.stats["escapes"] += 1
                self._accept(out, q_start, traj, q_to, "escape", None, res, chk)
                return True
        self._escape_failed(out, stay, now, f"{tried} of {len(cands)} candidates tried in "
                                            f"{(time.perf_counter() - t0) * 1e3:.1f} ms, none clear")
        return False

    def _escape_failed(self, out: CycleOutput, stay: MotionCheck, now: float, why: str) -> None:
        text = f"escape failed: {stay.describe(now)} and no retreat; {why}"
        self.log.warning(text)
        out.events.append(text)
        out.values["escape"] = text
        out.level = worse(out.level, WARN)
        out.message = (f"{out.message}; " if out.message else "") + text

    def _markers(self, step: Step | None, traj: Trajectory | None) -> MarkerData:
        cands = sub_seg = sub_tool = path = None
        if step is not None:
            if len(step.candidates):
                cands = np.array([self.tool(q) for q in step.candidates])
            sub_seg = self.robot.segment_points(step.target)
            sub_tool = self.tool(step.target)
        if traj is not None:
            idx = np.unique(np.linspace(0, len(traj) - 1, min(len(traj), 40)).astype(int))
            path = np.array([self.tool(traj.positions[k]) for k in idx])
            if step is None:
                sub_seg = self.robot.segment_points(traj.positions[-1])
                sub_tool = self.tool(traj.positions[-1])
        goal_tool = self.tool(self.goal) if self.goal is not None else None
        return MarkerData(cands, sub_seg, sub_tool, path, goal_tool)


def _ur_names(robot: Robot) -> tuple[str, ...]:
    """The robot's joint names without its tf_prefix (the other arm gets its own prefix)."""
    p = robot.tf_prefix
    return tuple(n[len(p):] if p and n.startswith(p) else n for n in robot.joint_names)
