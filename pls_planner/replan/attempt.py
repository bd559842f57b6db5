"""Planning one segment from rest: one attempt (a PLS step, or range-shaped RRTConnect straight
to the goal in fallback mode), and the attempts of one cycle, which share one RRTConnect budget.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..collision import CollisionWorld
from ..config import PlsConfig
from ..planning import PlanResult, PlanStatus, plan
from ..pls import PlsPlanner, Step
from ..robot import Robot
from ..trajectory import time_parameterize
from .motion_check import Cause, CheckParams
from .prediction import Prediction
from .recovery import MIN_PLAN_S, Planned
from .report import CycleOutput, markers
from .segments import SegmentKind

__all__ = ["Attempt", "plan_once", "Attempts", "plan_segment"]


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


@dataclass
class Attempts:
    """What the attempts of one cycle plan with: the robot, the configuration, the PLS planner
    (None: fallback mode), the cycle's world and the other arm's sweep (or None), the check
    parameters, the clock [s] and the random generator; ``allow_direct`` is updated after each
    PLS step (after a failed plan straight to the goal the next step plans to a subgoal)."""

    robot: Robot
    cfg: PlsConfig
    pls: PlsPlanner | None
    world: CollisionWorld
    sweep: CollisionWorld | None
    check: CheckParams
    clock: Callable[[], float]
    rng: np.random.Generator
    allow_direct: bool = True
    last_step: Step | None = None


def plan_segment(a: Attempts, out: CycleOutput, q_start: np.ndarray, goal: np.ndarray, pred: Prediction | None,
                 latest: Callable[[], Prediction | None], *, budget_s: float, max_attempts: int,
                 stats: dict[str, Any], reasons: list[str]) -> Planned | None:
    """Up to ``max_attempts`` plans from ``q_start`` towards ``goal`` that share ``budget_s`` of
    RRTConnect: first around the other arm's predicted sweep, then against its latest state, or,
    after a segment predicted to hit it, against its state at that moment. Each plan is
    time-parameterized and checked over time against ``latest()`` (states may have arrived while
    planning); the first clear one is returned. ``reasons`` collects why the others failed."""
    other_q = None
    spent = 0.0
    world_now = a.world
    for attempt in range(max_attempts):
        if budget_s - spent < MIN_PLAN_S:
            reasons.append(f"plan budget of {budget_s * 1e3:.0f} ms spent")
            break
        world = world_now
        if attempt == 0 and a.sweep is not None:
            world = a.sweep
        elif other_q is not None:
            world_now.set_other_arm_q(0, other_q)
        try:
            at = plan_once(a.pls, a.cfg, world, q_start, goal, a.rng, time_limit_s=budget_s - spent,
                           allow_direct=a.allow_direct)
        finally:
            if other_q is not None and pred is not None:
                world_now.set_other_arm_q(0, pred.q)
        if at.step is not None:
            a.allow_direct = not (at.kind == SegmentKind.GOAL and not at.step.solved)
        res, step, target, kind = at.plan, at.step, at.target, at.kind
        spent += res.time_s
        out.values["plan_time_s"] = spent
        out.values["plan_world"] = "sweep" if world is a.sweep else ("predicted" if other_q is not None else "latest")
        stats["plans"] += 1
        a.last_step = step
        out.planning_time_s = res.time_s
        if step is not None:
            out.predicted_t95_s = step.t95_start_s
            out.values.update({"inference_s": step.inference_s, "target_kind": step.kind,
                               "t95_goal_s": step.t95_goal_s, "fits": step.fits,
                               "candidates_valid": step.n_valid, "candidates_fitting": step.n_fitting})
            out.markers = markers(a.robot, a.cfg.robot.tool_frame, step, None, goal)
        out.values.update({"target": target, "plan_status": res.status.value, "plan_checks": res.checks,
                           "planner": res.planner, "attempt": attempt + 1})
        if not res.solved:
            reasons.append(f"{kind} plan {res.status.value}: {res.reason}")
            if res.status is PlanStatus.INVALID and "start" in res.reason:
                if other_q is None and world is world_now:
                    break  # the arm itself is in collision: replanning from here cannot help
                other_q = None  # in collision with a predicted state: back to the latest one
            continue
        traj = time_parameterize(res.path, a.robot.velocity_limits, a.cfg.trajectory)
        t_pub = a.clock()
        chk = a.check.check(world_now, traj, t_pub, t_pub, latest())  # the latest scene
        if not chk.ok:
            stats["rejected_segments"] += 1
            reasons.append(f"{kind} segment rejected: {chk.describe(t_pub)}")
            other_q = chk.other_q_hit if chk.cause == Cause.EXTRAPOLATED else None
            continue
        return Planned(traj, target, kind, res, chk, step)
    return None
