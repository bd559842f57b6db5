"""One cycle of the replanning core, step by step (see :mod:`.cycle` for the order).

A :class:`CycleRun` is made for each cycle by :meth:`PlannerCore.cycle`: it reads and updates the
core's state (the goal, the estimates, the running segment, the counters) and writes the cycle's
report; its commands leave through ``send`` only (:meth:`CycleRun.emit`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from .attempt import Attempts, plan_segment
from .gate import start_state, unsafe_reason
from .following import MIN_SCALING
from .goal_status import ABORTED, CANCELED, EXECUTING, SUCCEEDED
from .goals import decide_goal
from .inputs import Arm, age_s, assess_other, assess_own
from .motion_check import CheckParams, hold_trajectory
from .prediction import Prediction
from .recovery import Planned, Recovery, retreat
from .report import CycleOutput, Level, markers, worse
from .segments import ActiveSegment, Command, CommandKind, SegmentKind
from .timeline import TimeJump

if TYPE_CHECKING:
    from .cycle import PlannerCore

__all__ = ["CycleRun"]

OK, WARN, ERROR, STALE = Level.OK, Level.WARN, Level.ERROR, Level.STALE


class CycleRun:
    """One cycle of ``core``: ``out`` is its report, ``send`` gets each command as it is issued,
    ``notes`` are (level, text) the cycle's diagnostic must carry whatever its own message."""

    def __init__(self, core: "PlannerCore", out: CycleOutput, send: Callable[[Command], None] | None):
        self.core = core
        self.out = out
        self.send = send
        self.notes: list[tuple[Level, str]] = []

    def check_params(self) -> CheckParams:
        s = self.core.settings
        return CheckParams(s.check_tail_s, s.check_dt_s, self.core.cfg.planning.resolution_rad, s.check_time_margin_s,
                           s.check_margin_growth, self.core.scaling)

    def latest_prediction(self, pred: Prediction | None) -> Prediction | None:
        """The other arm's prediction from its latest state (states may have arrived while
        planning); standing when the cycle planned against a stale arm."""
        if pred is None:
            return None
        latest = self.core.other_prediction(stationary=self.core.worlds.inflating)
        return latest if latest is not None else pred

    def recovery(self) -> Recovery:
        c, s = self.core, self.core.settings
        return Recovery(c.robot, c.world, c.static_world, c.cfg, self.check_params(), s.threat_horizon_s,
                        s.fallback_time_limit_s, s.escape_budget_s, s.escape_candidates, s.escape_tries, c.clock, c.rng,
                        c.log)

    def running(self, now: float) -> bool:
        """A segment (not a hold) of ours is being executed."""
        seg = self.core.segment
        return seg is not None and not seg.is_hold and self.core.progress(seg, now) < seg.trajectory.duration_s

    def emit(self, cmd: Command) -> bool:
        """Send ``cmd``; a segment planned before a jump of the clock is not (False)."""
        if cmd.kind == CommandKind.TRAJECTORY and self.core.jumps.stale:
            self.core.stats["dropped_across_jump"] += 1
            return False
        self.out.commands.append(cmd)
        if self.send is not None:
            self.send(cmd)  # published now, not at the end of the cycle
        return True

    def hold(self, q: np.ndarray, reason: str) -> None:
        self.core.pull_states()
        latest = self.core.own.latest()  # the freshest state, not the cycle's snapshot
        if latest is not None:
            q = latest[1]
        self.emit(Command(CommandKind.HOLD, q.copy(), None, reason))
        self.core.segment = ActiveSegment(hold_trajectory(q), self.core.clock(), q.copy(), SegmentKind.HOLD)
        self.core.stats["holds"] += 1
        self.out.events.append(f"hold: {reason}")

    def accept(self, q_start: np.ndarray, p: Planned) -> None:
        """The publish gate, then the segment is sent and becomes the running one."""
        self.core.pull_states()
        out, s, now = self.out, self.core.settings, self.core.clock()
        if self.core.jumps.stale:  # planned on a timeline the clock has left
            self.core.stats["dropped_across_jump"] += 1
            out.events.append(f"{p.kind} segment dropped: planned before the clock jumped")
            return
        why = unsafe_reason(p.traj, q_start, lower=self.core.robot.lower, upper=self.core.robot.upper,
                            velocity_limits=self.core.robot.velocity_limits, own=self.core.own, now_s=now,
                            state_timeout_s=s.joint_state_timeout_s, start_tolerance_rad=s.start_tolerance_rad,
                            bad_input_recent=self.core.recent_fault(Arm.OWN, now) is not None)
        if why:  # never published: hold where the arm is, plan again next cycle
            self.core.stats["unsafe_segments"] += 1
            self.core.log.warning(f"{p.kind} segment not published: {why}")
            out.warn(f"{p.kind} segment not published: {why}")
            st = self.core.own.latest()
            if st is not None:
                self.hold(st[1], why)
            return
        if not self.emit(Command(CommandKind.TRAJECTORY, q_start.copy(), p.traj)):
            return
        self.core.segment = ActiveSegment(p.traj, self.core.clock(), np.asarray(p.target, dtype=float).copy(), p.kind)
        self.core.following.start()
        self.core.goals.set_active(EXECUTING)
        self.core.stats["segments"] += 1
        if p.kind not in (SegmentKind.RETREAT, SegmentKind.ESCAPE) and (
                not self.core.rest_states or np.max(np.abs(self.core.rest_states[-1] - q_start)) > 1e-3):
            self.core.rest_states.append(q_start.copy())
        out.markers = markers(self.core.robot, self.core.cfg.robot.tool_frame, p.step, p.traj, self.core.goal)
        out.level = WARN if out.level == WARN else OK
        out.add_message(f"new {p.kind} segment: {p.traj.duration_s:.2f} s, planned in {p.plan.time_s * 1e3:.1f} ms")
        out.values.update({"segment_duration_s": p.traj.duration_s, "segment_check_states": p.check.states,
                           "target_kind": p.kind})

    def recover(self, q_start: np.ndarray, pred: Prediction | None, budget_s: float) -> Planned | None:
        """A retreat or an escape segment (:func:`.recovery.retreat`), or None."""
        p = retreat(self.recovery(), self.out, q_start, pred, lambda: self.latest_prediction(pred),
                    self.core.rest_states, budget_s)
        if p is not None and p.kind == SegmentKind.ESCAPE:
            self.core.stats["escapes"] += 1
        return p

    def take_goals(self, out: CycleOutput, own: tuple[np.ndarray, np.ndarray] | None, now: float) -> bool:
        """Decide the pending goal requests; True when one was accepted (it preempts)."""
        s = self.core.settings
        preempt = False
        pending = self.core.inbox.take()
        if len(pending) > 1:  # goals in a burst: only the latest is validated (bounded work per cycle)
            out.events.append(self.core.goal_state.supersede(len(pending) - 1))
            self.core.stats["superseded_goals"] += len(pending) - 1
            pending = pending[-1:]
        for req, _t in pending:
            d = decide_goal(req, self.core.robot, self.core.static_world, self.core.world, own[0] if own else None,
                            self.core.cfg.ik, self.core.cfg.robot.tool_frame, seed=s.seed, frames=self.core.frames)
            if self.core.goal_state.same_again(d):  # the current goal re-sent: no preemption, the segment goes on
                out.events.append(self.core.goal_state.status[1])
                continue
            self.core.apply_goal(d)
            out.events.append(self.core.goal_status[1])
            if d.accepted:  # separate call sites: rclpy loggers keep one severity per site
                self.core.log.info(self.core.goal_status[1])
            else:
                self.core.log.warning(self.core.goal_status[1])
                self.core.stats["rejected_goals"] += 1
                self.notes.append((ERROR, self.core.goal_status[1]))
                if s.on_rejected_goal == "hold" and self.core.goal is not None:
                    self.core.goal_state.drop()  # hold: the previous goal is dropped too
                    self.core.goals.set_active(CANCELED, f"dropped: goal {self.core.goal_state.seq} was rejected "
                                                         "(node.on_rejected_goal: hold)")
                    if own is not None and self.running(now):
                        self.hold(own[0], "goal rejected (node.on_rejected_goal: hold)")
            preempt |= d.accepted
        return preempt

    def other_arm(self, out: CycleOutput, now: float) -> tuple[Prediction | None, str, Level]:
        """The other arm's prediction, and why it cannot be planned against ('' when it can)."""
        s = self.core.settings
        pred, other_why, other_level = self.core.other_prediction(), "", OK
        if s.other_arm_enabled:
            has = pred is not None
            other_age = age_s(now, self.core.other.last_receipt_s, has)
            if has:
                out.values.update({"other_arm_age_s": other_age, "other_arm_q": pred.q,
                                   "other_arm_speed_rad_s": pred.speed})
            other_why, other_level = assess_other(has, other_age, self.core.recent_fault(Arm.OTHER, now),
                                                  s.other_arm_joint_states_topic, s.other_arm_timeout_s, now)
        if other_why and s.other_arm_on_stale == "inflate" and pred is not None:
            # plan on against where it was last seen, standing, with more padding
            pred = self.core.other_prediction(stationary=True)
            self.core.worlds.inflating = True
            self.notes.append((other_level, f"{other_why}: planning against its last known state with "
                                             f"{s.other_arm_stale_padding_m:.2f} m more padding"))
            other_why = ""
            out.values["other_arm_padding_m"] = self.core.world.other_padding_m
        return pred, other_why, other_level

    def after_jump(self, out: CycleOutput, j: TimeJump) -> None:
        """The cycle after a jump of the clock: report it once, hold the arm where it was last
        measured, wait for fresh states (nothing is extrapolated across the jump)."""
        self.core.stats["time_jumps"] += 1
        text = (f"{j.describe()}: stale-input timers, the other arm's velocity window and the running "
                "segment reset; holding until fresh joint states arrive")
        self.core.log.warning(text)
        out.events.append(text)
        out.level, out.message = WARN, text
        q = self.core.jumps.q_before
        if self.core.segment is not None and q is not None:
            self.hold(q, j.describe())
        elif self.core.segment is not None:
            self.core.segment = None

    def run(self, out: CycleOutput) -> None:
        s = self.core.settings
        now = self.core.clock()
        jump = self.core.jumps.begin_cycle(now)
        if jump is not None:
            self.after_jump(out, jump)
            return
        if self.core.jumps.awaiting_fresh:
            fresh, why = self.core.jumps.fresh(s.other_arm_enabled)
            if not fresh:
                out.level, out.message = WARN, why
                return
            out.events.append("fresh joint states after the clock jump: planning again")
        own = self.core.own_state()
        preempt = self.take_goals(out, own, now)
        self.give_up_late_goal(out, own, now)
        # inputs good and fresh?
        own_age = age_s(now, self.core.own.last_receipt_s, own is not None)
        if own is not None:
            out.values.update({"joint_state_age_s": own_age, "q": own[0]})
        bad = assess_own(own is not None, own_age, self.core.recent_fault(Arm.OWN, now), s.joint_states_topic,
                         s.joint_state_timeout_s, now, self.core.goal is not None)
        if bad is not None:
            out.level, out.message = bad.level, bad.message
            if bad.hold and self.running(now):
                self.hold(own[0], bad.why)
            return
        q_now, v_now = own
        pred, other_why, other_level = self.other_arm(out, now)
        if pred is not None:
            self.core.world.set_other_arm_q(0, pred.q)
            out.values["clearance_m"] = self.core.world.clearance(q_now)
        if self.core.goal is None:
            out.level, out.message = self.core.goal_status if self.core.goal_status[0] != OK else (OK, "idle: no goal")
            if other_why:
                out.level, out.message = worse(out.level, other_level), other_why
            return
        if other_why:
            out.level, out.message = other_level, f"{other_why}: holding, no new segment"
            if self.running(now):
                self.hold(q_now, other_why)
            return
        if not self.needs_plan(out, q_now, v_now, pred, preempt, now):
            return
        q_start = self.start_state(out, q_now)
        if q_start is None:
            return
        if np.max(np.abs(q_now - self.core.goal)) <= s.goal_tolerance_rad and float(np.max(np.abs(v_now))) < 0.05:
            if not self.core.goal_reached:
                out.events.append("goal reached")
                self.core.log.info("goal reached")
                self.core.goals.set_active(EXECUTING)  # (a goal reached without moving passes through it)
                self.core.goals.set_active(SUCCEEDED, "goal reached")
            self.core.goal_state.reached = True
            self.core.segment = None
            out.level, out.message = OK, "goal reached"
            # resting at the goal is a hold too: out of the way of the other arm when it is coming
            away = self.recover(q_now, pred, s.plan_budget_s)
            if away is not None:
                self.accept(q_now, away)
                self.core.goal_state.reached = False
            return
        self.plan(out, q_start, pred)

    def needs_plan(self, out: CycleOutput, q_now: np.ndarray, v_now: np.ndarray, pred: Prediction | None,
                    preempt: bool, now: float) -> bool:
        """Check the running segment over time; True when a new segment is to be planned."""
        seg = self.core.segment
        need_plan = preempt or seg is None
        if seg is not None and not seg.is_hold and not preempt:
            # checked against the static scene when it was published: only the other arm changes;
            # on the controller's (speed-scaled) timeline
            chk = self.check_params().check(self.core.world, seg.trajectory, seg.start_s, now, pred, check_static=False)
            out.values["segment_check_states"] = chk.states
            tau = self.core.progress(seg, now)
            out.values["speed_scaling"] = self.core.scaling.factor()
            if not chk.ok:
                why = chk.describe(now)
                self.core.log.warning(f"{why}: hold and replan")
                self.hold(q_now, why)
                out.level, out.message = WARN, why
                need_plan = True
            elif tau < seg.trajectory.duration_s:
                # the measured state against where the timeline was when it was measured
                t_state = self.core.own.latest()[0]
                verdict = self.core.following.check(seg.trajectory, self.core.progress(seg, min(t_state, now)), q_now,
                                                    now)
                out.values["tracking_error_rad"] = verdict.error_rad
                if not verdict.following:
                    self.arm_not_following(out, q_now, verdict.error_rad, verdict.off_for_s, now)
                    return False
                left = self.core.remaining_s(seg, now)
                out.level, out.message = OK, (f"executing {seg.kind} segment ({left:.2f} s left)" if math.isfinite(left)
                                              else f"executing {seg.kind} segment, paused (speed scaling 0)")
                out.values["segment_left_s"] = left
                return False
            else:
                need_plan = True
        elif preempt:
            if seg is not None and not seg.is_hold and self.running(now):
                self.hold(q_now, "new goal: preempting the running segment")
            need_plan = True
        elif seg is not None and seg.is_hold:
            need_plan = True
        if not need_plan:
            return False
        if self.core.not_following is not None and self.wait_after_not_following(out, q_now, now):
            return False
        if self.core.segment is None and float(np.max(np.abs(v_now))) > 0.05:
            # moving, but not on a segment of ours (the node restarted mid-motion): stop first,
            # plan from rest at the measured state next cycle
            why = "the arm moves without a segment of this node (restarted?): holding at the measured state"
            self.hold(q_now, why)
            out.level, out.message = WARN, why
            return False
        return True

    def start_state(self, out: CycleOutput, q_now: np.ndarray) -> np.ndarray | None:
        """Where the next segment starts (:func:`.gate.start_state`); None while the arm still
        settles into a hold (or, when it does not, after a new hold at the measured state)."""
        seg, s = self.core.segment, self.core.settings
        if seg is None or not seg.is_hold:
            return q_now
        st = start_state(self.core.own, seg.target, seg.start_s, self.core.clock(), s.start_tolerance_rad,
                         s.hold_settle_timeout_s)
        if st.hold_why:
            self.hold(q_now, st.hold_why)
            out.level, out.message = WARN, st.hold_why
        elif st.q is None:
            out.add_message(f"settling into the hold ({st.deviation_rad:.3f} rad off), planning when at rest")
            out.values["settling_rad"] = st.deviation_rad
        return st.q

    def plan(self, out: CycleOutput, q_start: np.ndarray, pred: Prediction | None) -> None:
        c, s = self.core, self.core.settings
        # every RRTConnect run of this cycle shares one budget: the cycle stays short, a plan that
        # does not fit is given up (held at rest) and tried again next cycle
        budget = s.plan_budget_s if c.pls is not None else min(s.plan_budget_s, s.fallback_time_limit_s)
        out.values["plan_budget_s"] = budget
        sweep = c.worlds.swept(pred, q_start, c.goal, c.clock(), s.plan_sweep_samples, s.plan_sweep_s)
        a = Attempts(c.robot, c.cfg, c.pls, c.world, sweep, self.check_params(), c.clock, c.rng, c.allow_direct,
                     c.last_step)
        reasons: list[str] = []
        try:
            planned = plan_segment(a, out, q_start, self.core.goal, pred, lambda: self.latest_prediction(pred),
                                   budget_s=budget, max_attempts=s.max_plan_attempts, stats=self.core.stats,
                                   reasons=reasons)
        finally:
            self.core.allow_direct = a.allow_direct
            self.core.last_step = a.last_step
        if planned is None:
            why = "; ".join(reasons[-2:]) or "no plan"
            out.level = WARN
            out.add_message(f"no collision-free segment: {why}")
            planned = self.recover(q_start, pred, budget)  # a cycle's RRTConnect: at most 2 budgets
        if planned is not None:
            self.accept(q_start, planned)
            return
        if self.core.segment is None or not self.core.segment.is_hold:
            st = self.core.own_state()
            if st is not None and float(np.max(np.abs(st[1]))) > 1e-3:
                self.hold(st[0], "no collision-free segment")

    # -- goals that run late, an arm that does not follow ----------------------------------------------
    def give_up_late_goal(self, out: CycleOutput, own: tuple[np.ndarray, np.ndarray] | None, now: float) -> None:
        """A goal not reached ``goal_timeout_s`` after it was accepted is given up: ABORTED, the
        arm held, the goal dropped."""
        c, s = self.core, self.core.settings
        rec = c.goals.active()
        if s.goal_timeout_s <= 0 or rec is None or c.goal is None or now - rec.accepted_s <= s.goal_timeout_s:
            return
        why = f"goal {rec.seq} given up: not reached in {s.goal_timeout_s:.1f} s (node.goal_timeout_s)"
        c.goals.set_active(ABORTED, why)
        c.log.error(why)
        c.goal_state.drop()
        c.not_following = None
        c.goal_state.status = (ERROR, why)
        self.notes.append((ERROR, why))
        if own is not None:
            self.hold(own[0], why)

    def arm_not_following(self, out: CycleOutput, q_now: np.ndarray, err: float, off_s: float, now: float) -> None:
        """The measured state left the commanded segment's timeline: hold where the arm is,
        report ERROR, plan again once it moves (:meth:`wait_after_not_following`)."""
        c = self.core
        why = (f"the arm does not follow the commanded segment: {err:.3f} rad off its timeline for {off_s:.2f} s "
               "(controller not active, protective stop, or program not running?): holding")
        c.log.error(why)
        c.stats["not_following"] += 1
        self.hold(q_now, "the arm does not follow the commanded segment")
        c.not_following = (now, q_now.copy(), c.scaling.factor())
        out.level, out.message = ERROR, why
        out.values["following"] = False

    def wait_after_not_following(self, out: CycleOutput, q_now: np.ndarray, now: float) -> bool:
        """After a not-following hold: True (keep waiting, ERROR) until the arm moves away from
        where it was held, the speed scaling comes back from 0, or ``following.retry_s`` passes;
        then False (plan from the measured state)."""
        c, s = self.core, self.core.settings
        t_hold, q_hold, f_then = c.not_following
        moved = float(np.max(np.abs(q_now - q_hold))) > s.start_tolerance_rad
        resumed = f_then < MIN_SCALING <= c.scaling.factor()
        if moved or resumed or now - t_hold >= s.following_retry_s:
            c.not_following = None
            why = "moved" if moved else ("speed scaling back" if resumed else f"{s.following_retry_s:.1f} s passed")
            out.events.append(f"planning again from the measured state after not following ({why})")
            if moved:  # it moved on its own: stop it where it is now, then plan from there
                self.hold(q_now, "the arm moved after not following")
                return True
            return False
        out.level = ERROR
        out.message = ("the arm did not follow the last segment: held, planning again from the measured state "
                       f"when it moves or in {s.following_retry_s - (now - t_hold):.1f} s")
        out.values["following"] = False
        return True
