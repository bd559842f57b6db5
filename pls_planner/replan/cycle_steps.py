"""One cycle of the replanning core, step by step: plain functions of the cycle's state
(:class:`~.state.CycleState`) and its output (:class:`~.commands.CycleIO`).

:func:`run_cycle` is the order (see :mod:`.cycle`); each step reads and updates the state,
writes the report, and sends its commands through :mod:`.commands` only. A new step is a new
function here, called from :func:`run_cycle` (or from the step it refines), that returns what
it decided.
"""

from __future__ import annotations

import math

import numpy as np

from .commands import CycleIO, hold, publish, start_state
from .motion_check import hold_trajectory
from .following import MIN_SCALING
from .goal_status import ABORTED
from .goals import give_up_late_goal, goal_reached, take_goals
from .inputs import Arm, age_s, assess_other, assess_own
from .prediction import Prediction
from .recovery import Recovery, retreat
from .report import Level, worse
from .segment_plan import LeadIn, plan_segment
from .segments import ActiveSegment, Failure, Segment, SegmentKind
from .state import CycleState
from .timeline import TimeJump

__all__ = ["run_cycle", "apply_scene", "other_arm", "after_jump", "next_start", "start_from", "plan_step", "plan_ahead", "path_after",
           "recover",
           "arm_not_following", "wait_after_not_following"]

OK, WARN, ERROR = Level.OK, Level.WARN, Level.ERROR


def apply_scene(st: CycleState, io: CycleIO, now: float) -> bool:
    """The cycle step: apply the submitted edits; when the scene changed, rebuild the worlds and
    check the running segment against the new obstacles at once (blocked: hold, the cycle plans
    anew). True when the scene changed."""
    edits = st.live_scene.take()
    if not edits or not st.live_scene.apply(edits):
        return False
    st.worlds.set_obstacles(st.live_scene.obstacles())
    n = len(st.live_scene.live())
    io.out.events.append(f"scene updated: {n} live obstacle(s)")
    io.out.values["live_obstacles"] = n
    seg = st.segment
    latest = st.own.latest()
    if seg is not None and not seg.is_hold and st.running(now) and latest is not None:
        chk = st.check_params().check(st.static_world, seg.trajectory, seg.start_s, now, None, check_static=True)
        if not chk.ok:
            why = f"the running segment is blocked by the new scene ({chk.describe(now)})"
            st.log.warning(f"{why}: hold and replan")
            hold(st, io, latest[1], why)
    if st.goal is not None and not st.static_world.is_valid(st.goal):
        io.notes.append((WARN, "the goal collides with the new scene: it cannot be reached while that "
                                     "obstacle stays"))
    return True


def run_cycle(st: CycleState, io: CycleIO) -> None:
    """One cycle: the clock's jumps, the goals, the inputs, the running segment, then (when no
    segment runs) the goal reached or the next segment planned."""
    s, out = st.settings, io.out
    now = st.clock()
    jump = st.jumps.begin_cycle(now)
    if jump is not None:
        after_jump(st, io, jump)
        return
    if st.jumps.awaiting_fresh:
        fresh, why = st.jumps.fresh(s.other_arm_enabled)
        if not fresh:
            out.level, out.message = WARN, why
            return
        out.events.append("fresh joint states after the clock jump: planning again")
    apply_scene(st, io, now)  # obstacles added, moved or deleted since the last cycle
    own = st.own_state()
    preempt = take_goals(st, io, own, now)
    give_up_late_goal(st, io, own, now)
    # inputs good and fresh?
    own_age = age_s(now, st.own.last_receipt_s, own is not None)
    if own is not None:
        out.values.update({"joint_state_age_s": own_age, "q": own[0]})
    bad = assess_own(own is not None, own_age, st.recent_fault(Arm.OWN, now), s.joint_states_topic,
                     s.joint_state_timeout_s, now, st.goal is not None)
    if bad is not None:
        out.level, out.message = bad.level, bad.message
        if bad.hold and st.running(now):
            hold(st, io, own[0], bad.why)
        return
    q_now, v_now = own
    pred, other_why, other_level = other_arm(st, io, now)
    if pred is not None:
        st.world.set_other_arm_q(0, pred.q)
        out.values["clearance_m"] = st.world.clearance(q_now)
    if st.goal is None:
        out.level, out.message = (st.goal_state.status if st.goal_state.status[0] != OK
                                  else (OK, "idle: no goal"))
        if other_why:
            out.level, out.message = worse(out.level, other_level), other_why
        return
    if other_why:
        out.level, out.message = other_level, f"{other_why}: holding, no new segment"
        if st.running(now):
            hold(st, io, q_now, other_why)
        return
    q_start = next_start(st, io, q_now, v_now, pred, preempt, now)
    if q_start is None:
        return
    if np.max(np.abs(q_now - st.goal)) <= s.goal_tolerance_rad and float(np.max(np.abs(v_now))) < 0.05:
        goal_reached(st, io)
        evade_when_idle(st, io, q_now, pred)
        return
    plan_step(st, io, q_start, pred)


def other_arm(st: CycleState, io: CycleIO, now: float) -> tuple[Prediction | None, str, Level]:
    """The other arm's prediction, and why it cannot be planned against ('' when it can)."""
    s, out = st.settings, io.out
    pred, other_why, other_level = st.other_prediction(), "", OK
    if s.other_arm_enabled:
        has = pred is not None
        other_age = age_s(now, st.other.last_receipt_s, has)
        if has:
            out.values.update({"other_arm_age_s": other_age, "other_arm_q": pred.q,
                               "other_arm_speed_rad_s": pred.speed})
        other_why, other_level = assess_other(has, other_age, st.recent_fault(Arm.OTHER, now),
                                              s.other_arm_joint_states_topic, s.other_arm_timeout_s, now)
    if other_why and s.other_arm_on_stale == "inflate" and pred is not None:
        # plan on against where it was last seen, standing, with more padding
        pred = st.other_prediction(stationary=True)
        st.worlds.inflating = True
        io.notes.append((other_level, f"{other_why}: planning against its last known state with "
                                      f"{s.other_arm_stale_padding_m:.2f} m more padding"))
        other_why = ""
        out.values["other_arm_padding_m"] = st.world.other_padding_m
    return pred, other_why, other_level


def after_jump(st: CycleState, io: CycleIO, j: TimeJump) -> None:
    """The cycle after a jump of the clock: report it once, hold the arm where it was last
    measured, wait for fresh states (nothing is extrapolated across the jump)."""
    st.stats["time_jumps"] += 1
    text = (f"{j.describe()}: stale-input timers, the other arm's velocity window and the running "
            "segment reset; holding until fresh joint states arrive")
    st.log.warning(text)
    io.out.events.append(text)
    io.out.level, io.out.message = WARN, text
    q = st.jumps.q_before
    if st.segment is not None and q is not None:
        hold(st, io, q, j.describe())
    elif st.segment is not None:
        st.segment = None


def next_start(st: CycleState, io: CycleIO, q_now: np.ndarray, v_now: np.ndarray, pred: Prediction | None,
               preempt: bool, now: float) -> np.ndarray | None:
    """Check the running segment over time; where the next segment starts when one is to be
    planned now (:func:`start_from`), else None."""
    out = io.out
    seg = st.segment
    need_plan = preempt or seg is None
    if seg is not None and not seg.is_hold and not preempt:
        # checked against the static scene when it was published: only the other arm changes
        # (unless the robot's geometry changed since); on the controller's (speed-scaled) timeline
        full, st.recheck_segment = st.recheck_segment, False
        chk = st.check_params().check(st.world, seg.trajectory, seg.start_s, now, pred, check_static=full)
        out.values["segment_check_states"] = chk.states
        tau = st.progress(seg, now)
        out.values["speed_scaling"] = st.scaling.factor()
        if not chk.ok:
            why = chk.describe(now)
            st.log.warning(f"{why}: hold and replan")
            hold(st, io, q_now, why)
            out.level, out.message = WARN, why
            need_plan = True
        elif tau < seg.trajectory.duration_s:
            # the measured state against where the timeline was when it was measured
            latest = st.own.latest()  # None when a jump of the clock reset the estimate during this cycle
            t_state = latest[0] if latest is not None else now
            verdict = st.following.check(seg.trajectory, st.progress(seg, min(t_state, now)), q_now, now)
            out.values["tracking_error_rad"] = verdict.error_rad
            if not verdict.following:
                arm_not_following(st, io, q_now, verdict.error_rad, verdict.off_for_s, now)
                return None
            if float(np.max(np.abs(q_now - seg.trajectory.positions[0]))) > st.settings.start_tolerance_rad:
                st.not_following_since = None  # it moves along the segment: following again
            left = st.remaining_s(seg, now)
            out.level, out.message = OK, (f"executing {seg.kind} segment ({left:.2f} s left)" if math.isfinite(left)
                                          else f"executing {seg.kind} segment, paused (speed scaling 0)")
            out.values["segment_left_s"] = left
            if seg.kind == SegmentKind.SUBGOAL:
                plan_ahead(st, io, seg, pred, now)  # the next step while the arm moves
            return None
        else:
            need_plan = True
    elif preempt:
        if seg is not None and not seg.is_hold and st.running(now):
            # (planned ahead from the running segment instead, a new goal in another direction was
            # reached later than after this hold: the arm has to brake either way)
            hold(st, io, q_now, "new goal: preempting the running segment")
        need_plan = True
    elif seg is not None and seg.is_hold:
        need_plan = True
    if not need_plan:
        return None
    if st.not_following is not None and wait_after_not_following(st, io, q_now, now):
        return None
    if st.segment is None and float(np.max(np.abs(v_now))) > 0.05:
        # moving, but not on a segment of ours (the node restarted mid-motion): stop first,
        # plan from rest at the measured state next cycle
        why = "the arm moves without a segment of this node (restarted?): holding at the measured state"
        hold(st, io, q_now, why)
        out.level, out.message = WARN, why
        return None
    seg = st.segment
    return q_now if seg is None or not seg.is_hold else start_from(st, io, q_now)


def start_from(st: CycleState, io: CycleIO, q_now: np.ndarray) -> np.ndarray | None:
    """Where the next segment starts (:func:`.commands.start_state`); None while the arm still
    settles into a hold (or, when it does not, after a new hold at the measured state)."""
    seg, s, out = st.segment, st.settings, io.out
    if seg is None or not seg.is_hold:
        return q_now
    ss = start_state(st.own, seg.target, seg.start_s, st.clock(), s.start_tolerance_rad, s.hold_settle_timeout_s)
    if ss.hold_why:
        hold(st, io, q_now, ss.hold_why)
        out.level, out.message = WARN, ss.hold_why
    elif ss.q is None:
        out.add_message(f"settling into the hold ({ss.deviation_rad:.3f} rad off), planning when at rest")
        out.values["settling_rad"] = ss.deviation_rad
    return ss.q


def plan_step(st: CycleState, io: CycleIO, q_start: np.ndarray, pred: Prediction | None) -> None:
    """Plan the next segment from rest at ``q_start`` and publish it; no clear one: recover,
    else hold."""
    s, out = st.settings, io.out
    # every RRTConnect run of this cycle shares one budget: the cycle stays short, a plan that
    # does not fit is given up (held at rest) and tried again next cycle
    base = s.plan_budget_s if st.pls is not None else min(s.plan_budget_s, s.fallback_time_limit_s)
    # waiting at rest: each cycle whose plans all failed doubles the next one's budget (bounded)
    budget = max(base, min(st.wait_budget_s, s.wait_budget_max_s))
    out.values["plan_budget_s"] = budget
    planned: Segment | Failure | None = plan_segment(st, out, q_start, st.goal, pred, budget)
    if isinstance(planned, Failure):
        st.wait_budget_s = min(2.0 * budget, max(base, s.wait_budget_max_s))
        out.level = WARN
        out.add_message(f"no collision-free segment: {planned.describe()}")
        planned = recover(st, io, q_start, pred, budget)  # a cycle's RRTConnect: at most 2 budgets
    if planned is not None:
        publish(st, io, q_start, planned)
        return
    if st.segment is None or not st.segment.is_hold:
        own = st.own_state()
        if own is not None and float(np.max(np.abs(own[1]))) > 1e-3:
            hold(st, io, own[0], "no collision-free segment")


def plan_ahead(st: CycleState, io: CycleIO, seg: ActiveSegment, pred: Prediction | None, now: float) -> bool:
    """The next step while the arm moves on ``seg``: from ``seg``'s subgoal, planned and checked
    as from rest, taking over ``node.plan_ahead_s`` ahead on ``seg`` (on a straight piece of it,
    not inside a blend) and following what is left of ``seg``'s path to the subgoal first; when
    clear it replaces ``seg``'s tail and True. The arm passes the subgoal without waiting for a
    plan (and, where the blend there is clear, without stopping)."""
    s = st.settings
    f = st.scaling.factor()
    if s.plan_ahead_s <= 0 or seg.path is None or st.goal is None or f < MIN_SCALING:
        return False
    traj = seg.trajectory
    dur = traj.duration_s
    tau = min(dur, st.progress(seg, now) + s.plan_ahead_s * f)
    while tau < dur and not traj.on_path(tau):
        tau = min(dur, tau + 0.02)
    q_h = traj.state(tau)[0]
    lead = np.concatenate([q_h[None], path_after(seg.path, q_h)])
    planned = plan_segment(st, io.out, seg.target, st.goal, pred, s.plan_budget_s, LeadIn(seg, tau, lead))
    if isinstance(planned, Failure):
        io.out.values["plan_ahead"] = planned.describe(1)
        return False
    io.out.events.append(f"planned ahead: {planned.kind} segment takes over {tau - st.progress(seg, now):.2f} s ahead")
    return publish(st, io, planned.traj.positions[0].copy(), planned, hold_if_refused=False)


def path_after(path: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The vertices of ``path`` (N, 6) after the edge that ``q`` (6,) lies on (nearest to)."""
    a, b = path[:-1], path[1:]
    d = b - a
    w = np.clip(np.einsum("ij,ij->i", q - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-18), 0.0, 1.0)
    dist = np.linalg.norm(a + w[:, None] * d - q, axis=1)
    return path[int(np.argmin(dist)) + 1:]


def recover(st: CycleState, io: CycleIO, q_start: np.ndarray, pred: Prediction | None,
            budget_s: float) -> Segment | None:
    """A retreat or an escape segment (:func:`.recovery.retreat`), or None."""
    s = st.settings
    r = Recovery(st.robot, st.world, st.static_world, st.cfg, st.check_params(), s.threat_horizon_s,
                 s.fallback_time_limit_s, s.escape_budget_s, s.escape_candidates, s.escape_tries, st.clock, st.rng,
                 st.log)
    p = retreat(r, io.out, q_start, pred, lambda: st.latest_prediction(pred), st.rest_states, budget_s)
    if p is not None and p.kind == SegmentKind.ESCAPE:
        st.stats["escapes"] += 1
    return p


def evade_when_idle(st: CycleState, io: CycleIO, q_now: np.ndarray, pred: Prediction | None) -> bool:
    """The arm rests at its reached goal and the other arm is predicted to hit it: with
    ``node.evade_when_idle`` it moves out of the way (a retreat or an escape) and back to the goal
    once clear, and says so at WARN (the cycle's status and a note on the goal's result); without,
    it stays and says that at WARN. True when it moved."""
    s = st.settings
    if s.evade_when_idle:
        away = recover(st, io, q_now, pred, s.plan_budget_s)  # resting at the goal is a hold too
        if away is None or not publish(st, io, q_now, away):
            return False
        st.goal_state.reached = False
        rec = st.goals.pursued()
        text = (f"evading the other arm while idle: goal {rec.seq if rec else '?'} was reached, the arm moves "
                f"away ({away.kind} segment) and back to the goal once clear (node.evade_when_idle)")
        st.goals.note(text)
        st.log.warning(text)
        io.notes.append((WARN, text))
        return True
    if pred is None or not pred.moving or s.threat_horizon_s <= 0:
        return False
    now = st.clock()
    stay = st.check_params().check(st.world, hold_trajectory(q_now), now, now, pred, tail_s=s.threat_horizon_s)
    io.out.values["threatened"] = not stay.ok
    if not stay.ok:
        io.notes.append((WARN, f"the other arm is predicted to reach the arm at rest ({stay.describe(now)}): "
                               "staying at the goal (node.evade_when_idle false)"))
    return False


def arm_not_following(st: CycleState, io: CycleIO, q_now: np.ndarray, err: float, off_s: float, now: float) -> None:
    """The measured state left the commanded segment's timeline: hold where the arm is,
    report ERROR, plan again once it moves (:func:`wait_after_not_following`)."""
    why = (f"the arm does not follow the commanded segment: {err:.3f} rad off its timeline for {off_s:.2f} s "
           "(controller not active, protective stop, or program not running?): holding")
    st.log.error(why)
    st.stats["not_following"] += 1
    hold(st, io, q_now, "the arm does not follow the commanded segment")
    st.not_following = (now, q_now.copy(), st.scaling.factor())
    if st.not_following_since is None:
        st.not_following_since = now
    io.out.level, io.out.message = ERROR, why
    io.out.values["following"] = False
    abort_when_not_following(st, io, now)


def abort_when_not_following(st: CycleState, io: CycleIO, now: float) -> bool:
    """The arm has not followed for ``not_following_abort_s``: the goal is ABORTED and dropped,
    nothing more is sent (True). The hold that went out when it stopped following stays the last
    command; a new goal starts over."""
    limit = st.settings.not_following_abort_s
    if limit <= 0 or st.not_following_since is None or now - st.not_following_since < limit:
        return False
    abort_goal(st, io, f"the arm has not followed the commanded segments for {now - st.not_following_since:.1f} s "
                       "(protective stop, controller inactive, or program not running): goal aborted, nothing more "
                       "is sent until a new goal (node.not_following_abort_s)")
    return True


def abort_goal(st: CycleState, io: CycleIO, why: str) -> None:
    """ABORT the pursued goal with ``why``: dropped, the running segment forgotten, nothing sent."""
    rec = st.goals.set_active(ABORTED, why)
    st.goal_state.drop()
    st.goal_state.status = (ERROR, f"goal {rec.seq} aborted: {why}" if rec is not None else why)
    st.not_following = st.not_following_since = None
    st.segment = None
    st.stats["aborted_goals"] = st.stats.get("aborted_goals", 0) + 1
    st.log.error(st.goal_state.status[1])
    io.out.level, io.out.message = ERROR, st.goal_state.status[1]
    io.notes.append((ERROR, st.goal_state.status[1]))


def wait_after_not_following(st: CycleState, io: CycleIO, q_now: np.ndarray, now: float) -> bool:
    """After a not-following hold: True (keep waiting, ERROR) until the arm moves away from
    where it was held, the speed scaling comes back from 0, or ``following.retry_s`` passes;
    then False (plan from the measured state)."""
    s, out = st.settings, io.out
    if abort_when_not_following(st, io, now):
        return True
    t_hold, q_hold, f_then = st.not_following
    moved = float(np.max(np.abs(q_now - q_hold))) > s.start_tolerance_rad
    resumed = f_then < MIN_SCALING <= st.scaling.factor()
    if moved or resumed or now - t_hold >= s.following_retry_s:
        st.not_following = None
        why = "moved" if moved else ("speed scaling back" if resumed else f"{s.following_retry_s:.1f} s passed")
        out.events.append(f"planning again from the measured state after not following ({why})")
        if moved:  # it moved on its own: stop it where it is now, then plan from there
            hold(st, io, q_now, "the arm moved after not following")
            return True
        return False
    out.level = ERROR
    out.message = ("the arm did not follow the last segment: held, planning again from the measured state "
                   f"when it moves or in {s.following_retry_s - (now - t_hold):.1f} s")
    out.values["following"] = False
    return True
