"""The segment unit: start, target, the other arm's prediction and a budget -> a planned,
shaped and checked :class:`~.segments.Segment`, or a :class:`~.segments.Failure`.

:func:`plan_segment` makes up to ``node.max_plan_attempts`` plans that share one RRTConnect
budget; each is one PLS step (or range-shaped RRTConnect to the goal in fallback mode), shaped into a trajectory (:func:`shape`) and checked over time against the
other arm's latest state and its extrapolation (:mod:`.motion_check`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..collision import CollisionWorld
from ..planning import PlanStatus, plan
from ..learning.line_proposer import LineProposer
from ..pls import Variant
from ..shortening import shorten
from ..trajectory import Trajectory, time_parameterize
from .motion_check import Cause
from .prediction import Prediction
from .report import CycleOutput, markers
from .segments import MIN_PLAN_S, ActiveSegment, Failure, Segment, SegmentKind
from .state import CycleState

__all__ = ["LeadIn", "shape", "splice", "plan_segment"]


@dataclass(frozen=True)
class LeadIn:
    """A segment planned while the arm moves on ``running`` (an :class:`~.segments.ActiveSegment`):
    the new trajectory takes over at segment time ``tau_s`` of it, from its state there, and first
    follows ``path`` (``path[0]`` that state, then what is left of the running path up to where the
    new plan starts)."""

    running: ActiveSegment
    tau_s: float
    path: np.ndarray


def shape(st: CycleState, world: CollisionWorld, path: np.ndarray, lead: LeadIn | None = None,
          ) -> tuple[Trajectory, np.ndarray]:
    """The trajectory of a planned ``path`` (N, 6) [rad] and the polyline it follows: shortened
    against ``world`` (``node.shorten_segments``), time-parameterized within the robot's limits
    with its corners blended where the static scene allows (``node.blend_corners``), from rest or,
    with ``lead``, from the running segment's state at the takeover, to rest at its end."""
    s, cfg = st.settings, st.cfg
    res = cfg.planning.resolution_rad
    v0 = a0 = None
    if lead is not None:
        _q, v0, a0 = lead.running.trajectory.state(lead.tau_s)
        path = np.concatenate([lead.path, path[1:]])
    if s.shorten_segments and len(path) > 2:
        head = 1 if lead is not None and np.any(v0) else 0  # keep the takeover's first edge (the arm moves on it)
        short = shorten(world, path[head:], res, cfg.planning.shorten_time_s, st.rng,
                        max_shortcuts=cfg.planning.shorten_shortcuts)
        path = np.concatenate([path[:head], short]) if head else short
    valid = st.static_world.valid_batch if s.blend_corners else None
    traj = time_parameterize(path, st.robot.velocity_limits, cfg.trajectory, start_velocity=v0,
                             start_acceleration=a0, valid=valid, resolution_rad=res)
    return traj, path


def splice(lead: LeadIn, tau_from_s: float, tail: Trajectory) -> Trajectory:
    """The running segment from its segment time ``tau_from_s`` to the takeover, then ``tail``
    (which starts at the running segment's state at the takeover): one trajectory from 0."""
    shift = lead.tau_s - tau_from_s
    if shift <= 1e-9:
        return tail
    t = lead.running.trajectory.times_s
    ts = np.concatenate([[tau_from_s], t[(t > tau_from_s + 1e-9) & (t < lead.tau_s - 1e-9)]])
    head = [lead.running.trajectory.state(float(x)) for x in ts]
    pos, vel, acc = (np.array([h[k] for h in head]) for k in range(3))
    return replace(tail, times_s=np.concatenate([ts - tau_from_s, tail.times_s + shift]),
                   positions=np.concatenate([pos, tail.positions]),
                   velocities=np.concatenate([vel, tail.velocities]),
                   accelerations=np.concatenate([acc, tail.accelerations]),
                   off_path_s=tuple((a + shift, b + shift) for a, b in tail.off_path_s))


def plan_segment(st: CycleState, out: CycleOutput, q_start: np.ndarray, target: np.ndarray, pred: Prediction | None,
                 budget_s: float, lead: LeadIn | None = None) -> Segment | Failure:
    """Up to ``node.max_plan_attempts`` plans from ``q_start`` towards ``target`` (the goal)
    that share ``budget_s`` of RRTConnect: first around the other arm's predicted sweep, then
    against its latest state, or, after a segment predicted to hit it, against its state at
    that moment. Each plan is shaped and checked over time against the other arm's latest
    prediction (states may have arrived while planning); the first clear one is returned, else
    why each failed. With ``lead`` the arm moves on a running segment: the plan starts at
    ``q_start`` (where ``lead.path`` ends) and the segment returned takes over from the running one
    (:func:`splice`) at the moment it is checked. Updates ``st.allow_direct``, ``st.last_step``
    and the counters."""
    s = st.settings
    world_now = st.world
    sweep = st.worlds.swept(pred, q_start, target, st.clock(), s.plan_sweep_samples, s.plan_sweep_s)
    check = st.check_params()
    variant = None  # the configured one; the no-network proposer: as Line-S
    if st.pls is not None and isinstance(st.pls.model, LineProposer):
        variant = replace(Variant.parse("Line-S"), direct_attempt=st.cfg.pls.direct_attempt_s > 0)
    reasons: list[str] = []
    other_q = None
    spent = 0.0
    for attempt in range(s.max_plan_attempts):
        if budget_s - spent < MIN_PLAN_S:
            reasons.append(f"plan budget of {budget_s * 1e3:.0f} ms spent")
            break
        world = world_now
        if attempt == 0 and sweep is not None:
            world = sweep
        elif other_q is not None:
            world_now.set_other_arm_q(0, other_q)
        try:  # one PLS step (``allow_direct`` False: not straight to the goal), or RRTConnect to it
            if st.pls is not None:
                step = st.pls.step(st.pls.context(world.scene, world), q_start, target, st.rng, variant,
                                   time_limit_s=budget_s - spent, allow_direct=st.allow_direct)
                res, to, kind = step.plan, step.target, SegmentKind(step.kind)
                st.allow_direct = not (kind == SegmentKind.GOAL and not step.solved)
            else:
                step, to, kind = None, target, SegmentKind.GOAL
                res = plan(world, q_start, target, st.cfg.planning, shaping=st.cfg.range_shaping,
                           time_limit_s=budget_s - spent)
        finally:
            if other_q is not None and pred is not None:
                world_now.set_other_arm_q(0, pred.q)
        spent += res.time_s
        out.values["plan_time_s"] = spent
        out.values["plan_world"] = "sweep" if world is sweep else ("predicted" if other_q is not None else "latest")
        st.stats["plans"] += 1
        st.last_step = step
        out.planning_time_s = res.time_s
        if step is not None:
            out.predicted_t95_s = step.t95_start_s
            out.values.update({"inference_s": step.inference_s, "target_kind": step.kind,
                               "t95_goal_s": step.t95_goal_s, "fits": step.fits,
                               "candidates_valid": step.n_valid, "candidates_fitting": step.n_fitting})
            out.markers = markers(st.robot, st.cfg.robot.tool_frame, step, None, target)
        out.values.update({"target": to, "plan_status": res.status.value, "plan_checks": res.checks,
                           "planner": res.planner, "attempt": attempt + 1})
        if not res.solved:
            reasons.append(f"{kind} plan {res.status.value}: {res.reason}")
            if res.status is PlanStatus.INVALID and "start" in res.reason:
                if other_q is None and world is world_now:
                    break  # the arm itself is in collision: replanning from here cannot help
                other_q = None  # in collision with a predicted state: back to the latest one
            continue
        traj, path = shape(st, world, res.path, lead)
        if traj.samples_valid is False:
            reasons.append(f"{kind} segment rejected: its shortened path touches the scene")
            continue
        t_pub = st.clock()
        if lead is not None:
            tau = st.progress(lead.running, t_pub)
            if tau >= lead.tau_s:
                reasons.append(f"{kind} segment too late: the arm passed the takeover point while planning")
                break
            traj = splice(lead, tau, traj)
        chk = check.check(world_now, traj, t_pub, t_pub, st.latest_prediction(pred))  # the latest scene
        if not chk.ok:
            st.stats["rejected_segments"] += 1
            reasons.append(f"{kind} segment rejected: {chk.describe(t_pub)}")
            other_q = chk.other_q_hit if chk.cause == Cause.EXTRAPOLATED else None
            continue
        return Segment(traj, to, kind, res, chk, step, path)
    return Failure(tuple(reasons))
