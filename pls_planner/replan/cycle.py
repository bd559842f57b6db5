"""The replanning cycle of the node, without ROS (paper IV-B, two-arm experiment).

:class:`PlannerCore` owns the collision worlds (:mod:`.worlds`), the state estimates of both
arms (:mod:`.prediction`), the goal (:mod:`.goals`) and the segment being executed. The node
converts messages into core types (:mod:`pls_msgs_py.to_core`) and calls
:meth:`PlannerCore.cycle` on its timer; the cycle sends its commands (a hold, a new segment)
through the ``send`` argument as it issues them and returns what to report (:mod:`.report`).

One cycle:

1. take the pending goals (a new goal preempts the old one; a rejected goal is reported and the
   old goal kept);
2. without fresh states of both arms: hold if a segment runs, plan nothing (:mod:`.inputs`);
3. re-check the running segment from now to its end against the other arm's latest state and
   its extrapolation (:mod:`.motion_check`); on a predicted collision hold and replan;
4. when no segment runs (finished, held, new goal): stop if the goal is reached, else plan one
   step from the state the arm rests at -- one PLS step (a subgoal, or the goal when its t95
   fits) or, in fallback mode, range-shaped RRTConnect straight to the goal -- time-parameterize
   it, check it over time the same way, and publish it through the gate (:mod:`.gate`); up to
   ``max_plan_attempts`` tries, which share ``plan_budget_s`` of RRTConnect time
   (:mod:`.attempt`); when none is clear, retreat or escape (:mod:`.recovery`).

Segments start and end at rest; the arm is held before a preempting plan, so every plan starts
from rest at the current state.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from typing import Any, Callable

import numpy as np

from ..config import PlsConfig
from ..errors import PlsError
from ..pls import PlsPlanner, Step
from ..robot import Robot
from ..scene import Obstacle
from .following import MIN_SCALING, FollowingMonitor, SpeedScaling
from .frames import GoalFrames
from .goal_status import CANCELED, GoalTracker
from .goals import GoalDecision, GoalInbox, GoalRequest, GoalState, validate_goal_q
from .inputs import Arm, InputFault, InputFaults
from .prediction import ArmStateEstimator, Prediction
from .report import CycleOutput, Level, MarkerData, cycle_values, worse
from .run import CycleRun
from .segments import ActiveSegment, Command, CommandKind, SegmentKind
from .settings import NodeSettings
from .timeline import ClockJumps, Receipt, TimeJump, Timeline
from .worlds import Worlds

__all__ = ["PlannerCore", "CycleOutput", "Command", "CommandKind", "ActiveSegment", "SegmentKind", "MarkerData",
           "InputFault", "Arm", "Level", "OK", "WARN", "ERROR", "STALE", "worse"]

OK, WARN, ERROR, STALE = Level.OK, Level.WARN, Level.ERROR, Level.STALE
log = logging.getLogger(__name__)
Send = Callable[[Command], None]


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
        self.worlds = Worlds(robot, self.obstacles, cfg.collision,
                             settings.other_arm_base_pose if settings.other_arm_enabled else None,
                             settings.other_arm_stale_padding_m, settings.plan_sweep_samples)
        self.model = model
        self.pls = PlsPlanner(robot, model, cfg) if model is not None and not settings.fallback_rrtconnect else None
        self.rng = np.random.default_rng(settings.seed or None)
        self.own = ArmStateEstimator(window_s=0.05, use_reported_velocity=True)
        self.other = ArmStateEstimator(window_s=settings.other_arm_velocity_window_s)
        self.goal_state = GoalState()  # the goal pursued
        self.goals = GoalTracker()  # every goal's outcome (its sink: the node publishes them)
        self.frames = GoalFrames(robot.tf_prefix, settings.goal_frame_extra_name, settings.goal_frame_extra_pose)
        self.scaling = SpeedScaling()  # the controller's speed scaling: the segments' timeline
        self.following = FollowingMonitor(settings.following_tolerance_rad, settings.following_timeout_s,
                                          settings.following_lag_s)
        self.not_following: tuple[float, np.ndarray, float] | None = None  # (held at, where, scaling then)
        self.inbox = GoalInbox()
        self.faults = InputFaults()
        # the node's hook that takes the queued joint states in (before a hold or the publish gate
        # read the freshest state); a core fed by on_state alone has nothing to take
        self.pull_states: Callable[[], Any] = lambda: 0
        # jumps of the clock (sim time): forward ones only where the node says the clock can jump
        self.jumps = ClockJumps(self.own, self.other, self.faults)
        self.segment: ActiveSegment | None = None
        self.last_step: Step | None = None
        self.rest_states: deque[np.ndarray] = deque(maxlen=4)  # where segments started from rest
        self.allow_direct = True  # False after a PLS step planned straight to the goal and failed
        self.stats = {"cycles": 0, "segments": 0, "holds": 0, "rejected_segments": 0, "plans": 0, "bad_inputs": 0,
                      "rejected_goals": 0, "unsafe_segments": 0, "escapes": 0, "time_jumps": 0,
                      "dropped_across_jump": 0, "not_following": 0, "superseded_goals": 0}

    # -- state ------------------------------------------------------------------------------------
    @property
    def world(self):
        """The collision world of this cycle (see :class:`~.worlds.Worlds`)."""
        return self.worlds.world

    @property
    def static_world(self):
        return self.worlds.static

    @property
    def goal(self) -> np.ndarray | None:
        return self.goal_state.q

    @property
    def goal_reached(self) -> bool:
        return self.goal_state.reached

    @property
    def goal_seq(self) -> int:
        """How many goals arrived (accepted or not)."""
        return self.goal_state.seq

    @property
    def goal_status(self) -> tuple[Level, str]:
        return self.goal_state.status

    def reconfigure(self, cfg: PlsConfig, settings: NodeSettings, model: Any = None) -> None:
        """Apply changed parameters between cycles (the robot, obstacles and other arm's base stay);
        the goal, the state estimates and the running segment are kept."""
        self.worlds.reconfigure(cfg.collision, settings.other_arm_stale_padding_m)
        self.cfg = cfg
        self.settings = settings
        self.other.window_s = settings.other_arm_velocity_window_s
        self.following = FollowingMonitor(settings.following_tolerance_rad, settings.following_timeout_s,
                                          settings.following_lag_s)
        if model is not None:
            self.model = model
        self.pls = PlsPlanner(self.robot, self.model, cfg) if self.model is not None and not settings.fallback_rrtconnect else None

    # -- inputs (any thread), converted from messages by the node ----------------------------------
    def input_joints(self, arm: Arm) -> tuple[tuple[str, ...], str, str]:
        """The joint names, tf_prefix and description of ``arm``'s joint states."""
        if Arm(arm) == Arm.OWN:
            return self.robot.joint_names, self.robot.tf_prefix, "joint_states"
        return _ur_names(self.robot), self.settings.other_arm_tf_prefix, "other arm joint_states"

    def input_prefix(self, arm: Arm) -> str:
        """The tf_prefix of ``arm``'s joint names (cheap: checked per message)."""
        return self.robot.tf_prefix if arm == Arm.OWN else self.settings.other_arm_tf_prefix

    def state_window_s(self, arm: Arm) -> float:
        """How far back [s] from its latest state the arm's estimate uses states (its velocity
        window): older ones, taken in a batch, need not be decoded."""
        return (self.own if arm == Arm.OWN else self.other).window_s

    @property
    def timeline(self) -> Timeline:
        """The node clock's timeline (its jumps and epochs)."""
        return self.jumps.timeline

    def receipt(self, recv_s: float | None = None) -> Receipt:
        """A message arrives: the clock's epoch, then the receipt time ``recv_s`` (None: now)."""
        epoch = self.jumps.timeline.epoch
        return Receipt(epoch, self.clock() if recv_s is None else recv_s)

    def on_state(self, arm: Arm, q: np.ndarray, *, receipt: Receipt | None = None, recv_s: float | None = None,
                 stamp_s: float = 0.0, v: np.ndarray | None = None) -> None:
        """A joint state of ``arm``: ``q`` (6,) [rad], ``v`` (6,) [rad/s] or None, stamped
        ``stamp_s``, received at ``receipt`` (or at ``recv_s``, node clock; None: now). A state
        received across a jump of the clock is dropped; fresh ones come next."""
        r = receipt or self.receipt(recv_s)
        self.jumps.update(self.own if Arm(arm) == Arm.OWN else self.other, r, q, stamp_s, v)

    def on_time_jump(self, after_s: float, delta_s: float) -> TimeJump | None:
        """The clock jumped by ``delta_s`` to ``after_s`` (its jump callback, any thread): the
        time-based state is reset at once; the next cycle holds and reports it. None when the
        jump was seen already."""
        return self.jumps.report(after_s, delta_s)

    def on_bad_input(self, arm: Arm, reason: str, recv_s: float | None = None) -> InputFault:
        """A refused joint state of ``arm``: recorded as its input fault, reported by the cycle."""
        t = self.clock() if recv_s is None else recv_s
        s = self.settings
        topic = s.joint_states_topic if Arm(arm) == Arm.OWN else s.other_arm_joint_states_topic
        self.stats["bad_inputs"] += 1
        return self.faults.record(arm, topic, reason, t)

    def recent_fault(self, arm: Arm, now: float | None = None) -> InputFault | None:
        """The arm's latest bad input when it is at most ``input_fault_hold_s`` old, else None."""
        return self.faults.recent(arm, self.clock() if now is None else now, self.settings.input_fault_hold_s)

    def submit_goal(self, req: GoalRequest) -> None:
        """A goal request, handled at the next cycle, where it preempts the current goal."""
        self.inbox.put(req, self.clock())

    def set_goal_q(self, q: np.ndarray) -> GoalDecision:
        """Set a goal configuration directly (validated like a message goal)."""
        d = validate_goal_q(self.robot, self.static_world, q, "joints", self.world)
        self.apply_goal(d)
        return d

    def apply_goal(self, d: GoalDecision) -> bool:
        """Take a goal decision: an accepted goal preempts the current one (CANCELED), a
        rejected one is recorded. True when the goal changed."""
        seq = self.goal_state.seq + 1
        if d.accepted:
            prev = self.goals.set_active(CANCELED, f"preempted by goal {seq}")
            if prev is not None:
                self.log.info(f"goal {prev.seq} ({prev.hex}) canceled: preempted by goal {seq}")
            self.goals.add(seq, self.clock(), True)
            self.not_following = None
            self.allow_direct = True  # a new goal: the next PLS step may plan straight to it
        else:
            self.goals.add(seq, self.clock(), False, f"rejected: {d.reason}")
        return self.goal_state.apply(d)

    def cancel(self, send: Send | None = None) -> tuple[bool, str]:
        """Cancel the goal (``~/cancel``): hold the arm at its measured state (the hold goes out
        through ``send``), drop the goal, its status CANCELED. Returns (whether a goal was
        active, what was done)."""
        latest = self.own.latest()
        held = ""
        if latest is not None:
            CycleRun(self, CycleOutput(), send).hold(latest[1], "goal canceled")
            held = ", arm held"
        rec = self.goals.set_active(CANCELED, "canceled on request")
        self.goal_state.drop()
        self.not_following = None
        if rec is None:
            return False, "no active goal" + held
        self.goal_state.status = (OK, f"goal {rec.seq} canceled")
        self.log.info(f"goal {rec.seq} ({rec.hex}) canceled on request{held}")
        return True, f"goal {rec.seq} ({rec.hex}) canceled{held}"

    def on_speed_scaling(self, value: float, recv_s: float | None = None) -> None:
        """The controller's speed scaling (``node.speed_scaling.unit``: percent or fraction);
        raises ValueError on a value that is not finite or negative."""
        f = float(value)
        if self.settings.speed_scaling_unit == "percent":
            f /= 100.0
        self.scaling.update(self.clock() if recv_s is None else recv_s, f)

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

    # -- what the cycle works with -----------------------------------------------------------------
    # -- commands: they leave the cycle through ``send`` only ---------------------------------------
    # -- the cycle ------------------------------------------------------------------------------------
    def cycle(self, send: Send | None = None) -> CycleOutput:
        """One cycle (see the module docstring, :class:`~.run.CycleRun`). ``send``: called with
        each command as it is issued (the node publishes it at once); the output lists them too,
        for the report."""
        t_cycle = time.perf_counter()
        out = CycleOutput()
        run = CycleRun(self, out, send)
        self.stats["cycles"] += 1
        self.worlds.inflating = False
        try:
            run.run(out)
        except PlsError as exc:  # a broken contract inside planning: report, hold, keep running
            self.log.error(f"cycle failed: {exc}")
            out.level, out.message = ERROR, f"cycle failed: {exc}"
            st = self.own_state()
            if st is not None and self.segment is not None and not self.segment.is_hold:
                run.hold(st[0], f"cycle failed: {exc}")
        finally:
            self.worlds.inflating = False
        for level, text in reversed(run.notes):  # what must not be hidden by the cycle's own message
            if text not in out.message:
                out.message = f"{text}; {out.message}" if out.message else text
            out.level = worse(out.level, level)
        out.cycle_s = time.perf_counter() - t_cycle
        faults = {a: f for a in Arm if (f := self.recent_fault(a)) is not None}
        out.values.update(cycle_values(self.stats, faults, self.goal_state, "pls" if self.pls is not None else "rrtconnect"))
        return out


def _ur_names(robot: Robot) -> tuple[str, ...]:
    """The robot's joint names without its tf_prefix (the other arm gets its own prefix)."""
    p = robot.tf_prefix
    return tuple(n[len(p):] if p and n.startswith(p) else n for n in robot.joint_names)
