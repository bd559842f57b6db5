"""The segment unit: start, target, the other arm's prediction and a budget -> a planned,
shaped and checked :class:`~.segments.Segment`, or a :class:`~.segments.Failure`.

:func:`plan_segment` makes up to ``node.max_plan_attempts`` plans that share one RRTConnect
budget; each is one :func:`plan_once` (a PLS step, or range-shaped RRTConnect to the goal in
fallback mode), shaped into a trajectory (:func:`shape`) and checked over time against the
other arm's latest state and its extrapolation (:mod:`.motion_check`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..collision import CollisionWorld
from ..config import PlsConfig
from ..planning import PlanResult, PlanStatus, plan
from ..pls import PlsPlanner, Step
from ..robot import Robot
from ..trajectory import Trajectory, time_parameterize
from .motion_check import Cause
from .prediction import Prediction
from .report import CycleOutput, markers
from .segments import MIN_PLAN_S, Failure, Segment, SegmentKind
from .state import CycleState

__all__ = ["Attempt", "plan_once", "shape", "plan_segment"]


@dataclass(frozen=True)
class Attempt:
    """One plan: the planner's result, the PLS step (None in fallback mode), the target (6,)
    [rad] and its kind."""

    plan: PlanResult
    step: Step | None
    target: np.ndarray
    kind: SegmentKind


def plan_once(pls: PlsPlanner | None, cfg: PlsConfig, world: CollisionWorld, q_start: np.ndarray, goal: np.ndarray,
              rng: np.random.Generator, *, time_limit_s: float, allow_direct: bool = True) -> Attempt:
    """One plan from ``q_start`` in ``world`` within ``time_limit_s`` of RRTConnect: a PLS step
    (``allow_direct`` False: not straight to the goal), or, without ``pls``, RRTConnect to the goal."""
    if pls is not None:
        ctx = pls.context(world.scene, world)
        st = pls.step(ctx, q_start, goal, rng, time_limit_s=time_limit_s, allow_direct=allow_direct)
        return Attempt(st.plan, st, st.target, SegmentKind(st.kind))
    res = plan(world, q_start, goal, cfg.planning, shaping=cfg.range_shaping, time_limit_s=time_limit_s)
    return Attempt(res, None, goal, SegmentKind.GOAL)


def shape(robot: Robot, cfg: PlsConfig, path: np.ndarray, start_velocity: np.ndarray | None = None) -> Trajectory:
    """The trajectory of a planned ``path`` (N, 6) [rad]: time-parameterized within the robot's
    limits, from ``start_velocity`` (6,) [rad/s] (None: rest) to rest at its end."""
    return time_parameterize(path, robot.velocity_limits, cfg.trajectory, start_velocity=start_velocity)


def plan_segment(st: CycleState, out: CycleOutput, q_start: np.ndarray, target: np.ndarray, pred: Prediction | None,
                 budget_s: float) -> Segment | Failure:
    """Up to ``node.max_plan_attempts`` plans from ``q_start`` towards ``target`` (the goal)
    that share ``budget_s`` of RRTConnect: first around the other arm's predicted sweep, then
    against its latest state, or, after a segment predicted to hit it, against its state at
    that moment. Each plan is shaped and checked over time against the other arm's latest
    prediction (states may have arrived while planning); the first clear one is returned, else
    why each failed. Updates ``st.allow_direct``, ``st.last_step`` and the counters."""
    s = st.settings
    world_now = st.world
    sweep = st.worlds.swept(pred, q_start, target, st.clock(), s.plan_sweep_samples, s.plan_sweep_s)
    check = st.check_params()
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
        try:
            at = plan_once(st.pls, st.cfg, world, q_start, target, st.rng, time_limit_s=budget_s - spent,
                           allow_direct=st.allow_direct)
        finally:
            if other_q is not None and pred is not None:
                world_now.set_other_arm_q(0, pred.q)
        if at.step is not None:
            st.allow_direct = not (at.kind == SegmentKind.GOAL and not at.step.solved)
        res, step = at.plan, at.step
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
        out.values.update({"target": at.target, "plan_status": res.status.value, "plan_checks": res.checks,
                           "planner": res.planner, "attempt": attempt + 1})
        if not res.solved:
            reasons.append(f"{at.kind} plan {res.status.value}: {res.reason}")
            if res.status is PlanStatus.INVALID and "start" in res.reason:
                if other_q is None and world is world_now:
                    break  # the arm itself is in collision: replanning from here cannot help
                other_q = None  # in collision with a predicted state: back to the latest one
            continue
        traj = shape(st.robot, st.cfg, res.path)
        t_pub = st.clock()
        chk = check.check(world_now, traj, t_pub, t_pub, st.latest_prediction(pred))  # the latest scene
        if not chk.ok:
            st.stats["rejected_segments"] += 1
            reasons.append(f"{at.kind} segment rejected: {chk.describe(t_pub)}")
            other_q = chk.other_q_hit if chk.cause == Cause.EXTRAPOLATED else None
            continue
        return Segment(traj, at.target, at.kind, res, chk, step)
    return Failure(tuple(reasons))
