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
from .attempt import Attempts, plan_segment
from .gate import start_state, unsafe_reason
from .goals import GoalDecision, GoalInbox, GoalRequest, GoalState, decide_goal, validate_goal_q
from .inputs import Arm, InputFault, InputFaults, age_s, assess_other, assess_own
from .motion_check import CheckParams, hold_trajectory
from .prediction import ArmStateEstimator, Prediction
from .recovery import Planned, Recovery, retreat
from .report import CycleOutput, Level, MarkerData, cycle_values, markers, worse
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
        self.goals = GoalState()
        self.inbox = GoalInbox()
        self.faults = InputFaults()
        # jumps of the clock (sim time): forward ones only where the node says the clock can jump
        self.jumps = ClockJumps(self.own, self.other, self.faults)
        self._notes: list[tuple[Level, str]] = []  # (level, text) the cycle's diagnostic must carry
        self.segment: ActiveSegment | None = None
        self.last_step: Step | None = None
        self.rest_states: deque[np.ndarray] = deque(maxlen=4)  # where segments started from rest
        self._allow_direct = True  # False after a PLS step planned straight to the goal and failed
        self._send: Send | None = None
        self._out: CycleOutput | None = None
        self.stats = {"cycles": 0, "segments": 0, "holds": 0, "rejected_segments": 0, "plans": 0, "bad_inputs": 0,
                      "rejected_goals": 0, "unsafe_segments": 0, "escapes": 0, "time_jumps": 0,
                      "dropped_across_jump": 0}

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
        return self.goals.q

    @property
    def goal_reached(self) -> bool:
        return self.goals.reached

    @property
    def goal_status(self) -> tuple[Level, str]:
        return self.goals.status

    def reconfigure(self, cfg: PlsConfig, settings: NodeSettings, model: Any = None) -> None:
        """Apply changed parameters between cycles (the robot, obstacles and other arm's base stay);
        the goal, the state estimates and the running segment are kept."""
        self.worlds.reconfigure(cfg.collision, settings.other_arm_stale_padding_m)
        self.cfg = cfg
        self.settings = settings
        self.other.window_s = settings.other_arm_velocity_window_s
        if model is not None:
            self.model = model
        self.pls = PlsPlanner(self.robot, self.model, cfg) if self.model is not None and not settings.fallback_rrtconnect else None

    # -- inputs (any thread), converted from messages by the node ----------------------------------
    def input_joints(self, arm: Arm) -> tuple[tuple[str, ...], str, str]:
        """The joint names, tf_prefix and description of ``arm``'s joint states."""
        if Arm(arm) == Arm.OWN:
            return self.robot.joint_names, self.robot.tf_prefix, "joint_states"
        return _ur_names(self.robot), self.settings.other_arm_tf_prefix, "other arm joint_states"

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
        if self.goals.apply(d):
            self._allow_direct = True
        return d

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
    def _check_params(self) -> CheckParams:
        s = self.settings
        return CheckParams(s.check_tail_s, s.check_dt_s, self.cfg.planning.resolution_rad, s.check_time_margin_s,
                           s.check_margin_growth)

    def _latest_prediction(self, pred: Prediction | None) -> Prediction | None:
        """The other arm's prediction from its latest state (states may have arrived while
        planning); standing when the cycle planned against a stale arm."""
        if pred is None:
            return None
        latest = self.other_prediction(stationary=self.worlds.inflating)
        return latest if latest is not None else pred

    def _recovery(self) -> Recovery:
        s = self.settings
        return Recovery(self.robot, self.world, self.static_world, self.cfg, self._check_params(), s.threat_horizon_s,
                        s.fallback_time_limit_s, s.escape_budget_s, s.escape_candidates, s.escape_tries, self.clock,
                        self.rng, self.log)

    def _running(self, now: float) -> bool:
        """A segment (not a hold) of ours is being executed."""
        seg = self.segment
        return seg is not None and not seg.is_hold and now < seg.end_s

    # -- commands: they leave the cycle through ``send`` only ---------------------------------------
    def _emit(self, cmd: Command) -> bool:
        """Send ``cmd``; a segment planned before a jump of the clock is not (False)."""
        if cmd.kind == CommandKind.TRAJECTORY and self.jumps.stale:
            self.stats["dropped_across_jump"] += 1
            return False
        self._out.commands.append(cmd)
        if self._send is not None:
            self._send(cmd)  # published now, not at the end of the cycle
        return True

    def _hold(self, q: np.ndarray, reason: str) -> None:
        latest = self.own.latest()  # the freshest state, not the cycle's snapshot
        if latest is not None:
            q = latest[1]
        self._emit(Command(CommandKind.HOLD, q.copy(), None, reason))
        self.segment = ActiveSegment(hold_trajectory(q), self.clock(), q.copy(), SegmentKind.HOLD)
        self.stats["holds"] += 1
        self._out.events.append(f"hold: {reason}")

    def _accept(self, q_start: np.ndarray, p: Planned) -> None:
        """The publish gate, then the segment is sent and becomes the running one."""
        out, s, now = self._out, self.settings, self.clock()
        if self.jumps.stale:  # planned on a timeline the clock has left
            self.stats["dropped_across_jump"] += 1
            out.events.append(f"{p.kind} segment dropped: planned before the clock jumped")
            return
        why = unsafe_reason(p.traj, q_start, lower=self.robot.lower, upper=self.robot.upper,
                            velocity_limits=self.robot.velocity_limits, own=self.own, now_s=now,
                            state_timeout_s=s.joint_state_timeout_s, start_tolerance_rad=s.start_tolerance_rad,
                            bad_input_recent=self.recent_fault(Arm.OWN, now) is not None)
        if why:  # never published: hold where the arm is, plan again next cycle
            self.stats["unsafe_segments"] += 1
            self.log.warning(f"{p.kind} segment not published: {why}")
            out.warn(f"{p.kind} segment not published: {why}")
            st = self.own.latest()
            if st is not None:
                self._hold(st[1], why)
            return
        if not self._emit(Command(CommandKind.TRAJECTORY, q_start.copy(), p.traj)):
            return
        self.segment = ActiveSegment(p.traj, self.clock(), np.asarray(p.target, dtype=float).copy(), p.kind)
        self.stats["segments"] += 1
        if p.kind not in (SegmentKind.RETREAT, SegmentKind.ESCAPE) and (
                not self.rest_states or np.max(np.abs(self.rest_states[-1] - q_start)) > 1e-3):
            self.rest_states.append(q_start.copy())
        out.markers = markers(self.robot, self.cfg.robot.tool_frame, p.step, p.traj, self.goal)
        out.level = WARN if out.level == WARN else OK
        out.add_message(f"new {p.kind} segment: {p.traj.duration_s:.2f} s, planned in {p.plan.time_s * 1e3:.1f} ms")
        out.values.update({"segment_duration_s": p.traj.duration_s, "segment_check_states": p.check.states,
                           "target_kind": p.kind})

    def _recover(self, q_start: np.ndarray, pred: Prediction | None, budget_s: float) -> Planned | None:
        """A retreat or an escape segment (:func:`.recovery.retreat`), or None."""
        p = retreat(self._recovery(), self._out, q_start, pred, lambda: self._latest_prediction(pred),
                    self.rest_states, budget_s)
        if p is not None and p.kind == SegmentKind.ESCAPE:
            self.stats["escapes"] += 1
        return p

    # -- the cycle ------------------------------------------------------------------------------------
    def cycle(self, send: Send | None = None) -> CycleOutput:
        """One cycle (see the module docstring). ``send``: called with each command as it is
        issued (the node publishes it at once); the output lists them too, for the report."""
        t_cycle = time.perf_counter()
        out = self._out = CycleOutput()
        self._send = send
        self.stats["cycles"] += 1
        self._notes = []
        self.worlds.inflating = False
        try:
            self._cycle(out)
        except PlsError as exc:  # a broken contract inside planning: report, hold, keep running
            self.log.error(f"cycle failed: {exc}")
            out.level, out.message = ERROR, f"cycle failed: {exc}"
            st = self.own_state()
            if st is not None and self.segment is not None and not self.segment.is_hold:
                self._hold(st[0], f"cycle failed: {exc}")
        finally:
            self.worlds.inflating = False
            self._send = None
        for level, text in reversed(self._notes):  # what must not be hidden by the cycle's own message
            if text not in out.message:
                out.message = f"{text}; {out.message}" if out.message else text
            out.level = worse(out.level, level)
        out.cycle_s = time.perf_counter() - t_cycle
        faults = {a: f for a in Arm if (f := self.recent_fault(a)) is not None}
        out.values.update(cycle_values(self.stats, faults, self.goals, "pls" if self.pls is not None else "rrtconnect"))
        return out

    def _take_goals(self, out: CycleOutput, own: tuple[np.ndarray, np.ndarray] | None, now: float) -> bool:
        """Decide the pending goal requests; True when one was accepted (it preempts)."""
        s = self.settings
        preempt = False
        pending = self.inbox.take()
        if len(pending) > 1:  # goals in a burst: only the latest is validated (bounded work per cycle)
            out.events.append(self.goals.supersede(len(pending) - 1))
            self.stats["superseded_goals"] = self.stats.get("superseded_goals", 0) + len(pending) - 1
            pending = pending[-1:]
        for req, _t in pending:
            d = decide_goal(req, self.robot, self.static_world, self.world, own[0] if own else None, self.cfg.ik,
                            self.cfg.robot.tool_frame, seed=s.seed)
            if self.goals.same_again(d):  # the current goal re-sent: no preemption, the segment goes on
                out.events.append(self.goals.status[1])
                continue
            if self.goals.apply(d):
                self._allow_direct = True  # a new goal: the next PLS step may plan straight to it
            out.events.append(self.goal_status[1])
            if d.accepted:  # separate call sites: rclpy loggers keep one severity per site
                self.log.info(self.goal_status[1])
            else:
                self.log.warning(self.goal_status[1])
                self.stats["rejected_goals"] += 1
                self._notes.append((ERROR, self.goal_status[1]))
                if s.on_rejected_goal == "hold" and self.goal is not None:
                    self.goals.drop()  # hold: the previous goal is dropped too
                    if own is not None and self._running(now):
                        self._hold(own[0], "goal rejected (node.on_rejected_goal: hold)")
            preempt |= d.accepted
        return preempt

    def _other_arm(self, out: CycleOutput, now: float) -> tuple[Prediction | None, str, Level]:
        """The other arm's prediction, and why it cannot be planned against ('' when it can)."""
        s = self.settings
        pred, other_why, other_level = self.other_prediction(), "", OK
        if s.other_arm_enabled:
            has = pred is not None
            other_age = age_s(now, self.other.last_receipt_s, has)
            if has:
                out.values.update({"other_arm_age_s": other_age, "other_arm_q": pred.q,
                                   "other_arm_speed_rad_s": pred.speed})
            other_why, other_level = assess_other(has, other_age, self.recent_fault(Arm.OTHER, now),
                                                  s.other_arm_joint_states_topic, s.other_arm_timeout_s, now)
        if other_why and s.other_arm_on_stale == "inflate" and pred is not None:
            # plan on against where it was last seen, standing, with more padding
            pred = self.other_prediction(stationary=True)
            self.worlds.inflating = True
            self._notes.append((other_level, f"{other_why}: planning against its last known state with "
                                             f"{s.other_arm_stale_padding_m:.2f} m more padding"))
            other_why = ""
            out.values["other_arm_padding_m"] = self.world.other_padding_m
        return pred, other_why, other_level

    def _after_jump(self, out: CycleOutput, j: TimeJump) -> None:
        """The cycle after a jump of the clock: report it once, hold the arm where it was last
        measured, wait for fresh states (nothing is extrapolated across the jump)."""
        self.stats["time_jumps"] += 1
        text = (f"{j.describe()}: stale-input timers, the other arm's velocity window and the running "
                "segment reset; holding until fresh joint states arrive")
        self.log.warning(text)
        out.events.append(text)
        out.level, out.message = WARN, text
        q = self.jumps.q_before
        if self.segment is not None and q is not None:
            self._hold(q, j.describe())
        elif self.segment is not None:
            self.segment = None

    def _cycle(self, out: CycleOutput) -> None:
        s = self.settings
        now = self.clock()
        jump = self.jumps.begin_cycle(now)
        if jump is not None:
            self._after_jump(out, jump)
            return
        if self.jumps.awaiting_fresh:
            fresh, why = self.jumps.fresh(s.other_arm_enabled)
            if not fresh:
                out.level, out.message = WARN, why
                return
            out.events.append("fresh joint states after the clock jump: planning again")
        own = self.own_state()
        preempt = self._take_goals(out, own, now)
        # inputs good and fresh?
        own_age = age_s(now, self.own.last_receipt_s, own is not None)
        if own is not None:
            out.values.update({"joint_state_age_s": own_age, "q": own[0]})
        bad = assess_own(own is not None, own_age, self.recent_fault(Arm.OWN, now), s.joint_states_topic,
                         s.joint_state_timeout_s, now, self.goal is not None)
        if bad is not None:
            out.level, out.message = bad.level, bad.message
            if bad.hold and self._running(now):
                self._hold(own[0], bad.why)
            return
        q_now, v_now = own
        pred, other_why, other_level = self._other_arm(out, now)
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
                self._hold(q_now, other_why)
            return
        if not self._needs_plan(out, q_now, v_now, pred, preempt, now):
            return
        q_start = self._start_state(out, q_now)
        if q_start is None:
            return
        if np.max(np.abs(q_now - self.goal)) <= s.goal_tolerance_rad and float(np.max(np.abs(v_now))) < 0.05:
            if not self.goal_reached:
                out.events.append("goal reached")
                self.log.info("goal reached")
            self.goals.reached = True
            self.segment = None
            out.level, out.message = OK, "goal reached"
            # resting at the goal is a hold too: out of the way of the other arm when it is coming
            away = self._recover(q_now, pred, s.plan_budget_s)
            if away is not None:
                self._accept(q_now, away)
                self.goals.reached = False
            return
        self._plan(out, q_start, pred)

    def _needs_plan(self, out: CycleOutput, q_now: np.ndarray, v_now: np.ndarray, pred: Prediction | None,
                    preempt: bool, now: float) -> bool:
        """Check the running segment over time; True when a new segment is to be planned."""
        seg = self.segment
        need_plan = preempt or seg is None
        if seg is not None and not seg.is_hold and not preempt:
            # checked against the static scene when it was published: only the other arm changes
            chk = self._check_params().check(self.world, seg.trajectory, seg.start_s, now, pred, check_static=False)
            out.values["segment_check_states"] = chk.states
            if not chk.ok:
                why = chk.describe(now)
                self.log.warning(f"{why}: hold and replan")
                self._hold(q_now, why)
                out.level, out.message = WARN, why
                need_plan = True
            elif now < seg.end_s:
                out.level, out.message = OK, f"executing {seg.kind} segment ({seg.end_s - now:.2f} s left)"
                out.values["segment_left_s"] = seg.end_s - now
                expected = seg.trajectory.sample(now - seg.start_s)[0]
                out.values["tracking_error_rad"] = float(np.max(np.abs(expected - q_now)))
                return False
            else:
                need_plan = True
        elif preempt:
            if seg is not None and not seg.is_hold and now < seg.end_s:
                self._hold(q_now, "new goal: preempting the running segment")
            need_plan = True
        elif seg is not None and seg.is_hold:
            need_plan = True
        if not need_plan:
            return False
        if self.segment is None and float(np.max(np.abs(v_now))) > 0.05:
            # moving, but not on a segment of ours (the node restarted mid-motion): stop first,
            # plan from rest at the measured state next cycle
            why = "the arm moves without a segment of this node (restarted?): holding at the measured state"
            self._hold(q_now, why)
            out.level, out.message = WARN, why
            return False
        return True

    def _start_state(self, out: CycleOutput, q_now: np.ndarray) -> np.ndarray | None:
        """Where the next segment starts (:func:`.gate.start_state`); None while the arm still
        settles into a hold (or, when it does not, after a new hold at the measured state)."""
        seg, s = self.segment, self.settings
        if seg is None or not seg.is_hold:
            return q_now
        st = start_state(self.own, seg.target, seg.start_s, self.clock(), s.start_tolerance_rad, s.hold_settle_timeout_s)
        if st.hold_why:
            self._hold(q_now, st.hold_why)
            out.level, out.message = WARN, st.hold_why
        elif st.q is None:
            out.add_message(f"settling into the hold ({st.deviation_rad:.3f} rad off), planning when at rest")
            out.values["settling_rad"] = st.deviation_rad
        return st.q

    def _plan(self, out: CycleOutput, q_start: np.ndarray, pred: Prediction | None) -> None:
        s = self.settings
        # every RRTConnect run of this cycle shares one budget: the cycle stays short, a plan that
        # does not fit is given up (held at rest) and tried again next cycle
        budget = s.plan_budget_s if self.pls is not None else min(s.plan_budget_s, s.fallback_time_limit_s)
        out.values["plan_budget_s"] = budget
        sweep = self.worlds.swept(pred, q_start, self.goal, self.clock(), s.plan_sweep_samples, s.plan_sweep_s)
        a = Attempts(self.robot, self.cfg, self.pls, self.world, sweep, self._check_params(), self.clock, self.rng,
                     self._allow_direct, self.last_step)
        reasons: list[str] = []
        try:
            planned = plan_segment(a, out, q_start, self.goal, pred, lambda: self._latest_prediction(pred),
                                   budget_s=budget, max_attempts=s.max_plan_attempts, stats=self.stats,
                                   reasons=reasons)
        finally:
            self._allow_direct = a.allow_direct
            self.last_step = a.last_step
        if planned is None:
            why = "; ".join(reasons[-2:]) or "no plan"
            out.level = WARN
            out.add_message(f"no collision-free segment: {why}")
            planned = self._recover(q_start, pred, budget)  # a cycle's RRTConnect: at most 2 budgets
        if planned is not None:
            self._accept(q_start, planned)
            return
        if self.segment is None or not self.segment.is_hold:
            st = self.own_state()
            if st is not None and float(np.max(np.abs(st[1]))) > 1e-3:
                self._hold(st[0], "no collision-free segment")


def _ur_names(robot: Robot) -> tuple[str, ...]:
    """The robot's joint names without its tf_prefix (the other arm gets its own prefix)."""
    p = robot.tf_prefix
    return tuple(n[len(p):] if p and n.startswith(p) else n for n in robot.joint_names)
