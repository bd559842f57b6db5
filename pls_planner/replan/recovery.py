"""Recovery when no segment towards the goal is safe: retreat to a state the arm rested at, or
escape out of the other arm's predicted path. Plain functions with explicit inputs; each
returns the segment to publish (or None) and writes what it did into the cycle's report.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..collision import CollisionWorld
from ..config import PlsConfig
from ..planning import PlanResult, PlanStatus, plan
from ..pls import Step
from ..robot import Robot
from ..trajectory import Trajectory, time_parameterize
from .motion_check import Cause, CheckParams, MotionCheck, arm_capsule_kinematics, capsule_distances, hold_trajectory
from .prediction import Prediction
from .report import CycleOutput
from .segments import MIN_PLAN_S, Segment, SegmentKind

__all__ = ["Recovery", "retreat", "escape", "escape_candidates"]

_ESCAPE_CUTOFF_M = 0.3  # escape targets: clearances to the other arm beyond this are only bounded from below


@dataclass(frozen=True)
class Recovery:
    """What recovery works with: the robot, the cycle's collision world and the static one,
    the configuration and the node's recovery settings, the check parameters, the clock [s],
    the random generator and a logger."""

    robot: Robot
    world: CollisionWorld
    static_world: CollisionWorld
    cfg: PlsConfig
    check: CheckParams
    threat_horizon_s: float
    fallback_time_limit_s: float
    escape_budget_s: float
    escape_candidates: int
    escape_tries: int
    clock: Callable[[], float]
    rng: np.random.Generator
    log: Any = logging.getLogger(__name__)

    def parameterize(self, path: np.ndarray) -> Trajectory:
        return time_parameterize(path, self.robot.velocity_limits, self.cfg.trajectory)

    def plan(self, q_from: np.ndarray, q_to: np.ndarray, time_limit_s: float) -> PlanResult:
        return plan(self.world, q_from, q_to, self.cfg.planning, shaping=self.cfg.range_shaping,
                    time_limit_s=time_limit_s)


def retreat(r: Recovery, out: CycleOutput, q_start: np.ndarray, pred: Prediction | None,
            latest: Callable[[], Prediction | None], rest_states: Sequence[np.ndarray],
            budget_s: float) -> Segment | None:
    """No segment towards the goal is safe. When staying at ``q_start`` is predicted to be hit
    within ``threat_horizon_s`` too (the other arm follows its own path regardless), go back to
    a state the arm rested at before (``rest_states``, most recent first) if that segment,
    resting at its end for ``threat_horizon_s``, is safe against ``latest()`` (the other arm's
    prediction from its latest state, asked after each plan); the plans back share ``budget_s`` of RRTConnect, a budget
    of their own (safety first). Else :func:`escape`. Also used at the goal (resting there is a
    hold too). None: not threatened, or no way out."""
    if pred is None or not pred.moving or r.threat_horizon_s <= 0:
        return None
    now = r.clock()
    stay = r.check.check(r.world, hold_trajectory(q_start), now, now, pred, tail_s=r.threat_horizon_s)
    out.values["threatened"] = not stay.ok
    if stay.ok:
        return None
    r.log.warning(f"staying put: {stay.describe(now)}; retreating")
    spent = 0.0
    for q_back in reversed(rest_states):
        if np.max(np.abs(q_back - q_start)) < 1e-3:
            continue
        if budget_s - spent < MIN_PLAN_S:
            break
        res = r.plan(q_start, q_back, min(0.1, r.fallback_time_limit_s, budget_s - spent))
        spent += res.time_s
        if not res.solved:
            continue
        traj = r.parameterize(res.path)
        t_pub = r.clock()
        # resting there must be safe over the threat horizon too (else it is no way out)
        chk = r.check.check(r.world, traj, t_pub, t_pub, latest(), tail_s=r.threat_horizon_s)
        if chk.ok:
            out.events.append(f"retreat: {stay.describe(now)}")
            return Segment(traj, q_back, SegmentKind.RETREAT, res, chk)
    return escape(r, out, q_start, pred, latest, stay, now)


def escape_candidates(robot: Robot, q: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(M, 6) escape targets near ``q``: the arm raised (shoulder lift up, elbow opened) and
    turned (shoulder pan both ways), then random offsets of 0.3-1.0 rad (L2 over the first
    three joints, the wrist up to 0.3 rad); within the joint limits, not yet collision-checked."""
    offs = [np.array([pan, lift, elbow, 0.0, 0.0, 0.0])
            for lift in (-0.4, -0.8) for elbow in (0.0, -0.5) for pan in (0.0, 0.5, -0.5, 1.0, -1.0)]
    k = max(0, n - len(offs))
    if k:
        d = rng.normal(size=(k, 3))
        d *= (rng.uniform(0.3, 1.0, k) / np.linalg.norm(d, axis=1))[:, None]
        offs.extend(np.concatenate([d, rng.uniform(-0.3, 0.3, (k, 3))], axis=1))
    c = q[None, :] + np.array(offs[:max(n, 1)])
    ok = np.all((c >= robot.lower) & (c <= robot.upper), axis=1)
    return c[ok]


def escape(r: Recovery, out: CycleOutput, q_start: np.ndarray, pred: Prediction,
           latest: Callable[[], Prediction | None], stay: MotionCheck, now: float) -> Segment | None:
    """Staying at ``q_start`` is predicted to be hit (``stay``) and no retreat works: move out
    of the other arm's way. Candidates near ``q_start`` (:func:`escape_candidates`) free of
    the static scene are ordered by their clearance to the other arm's predicted capsules over
    ``threat_horizon_s`` (the smallest over that window, largest first); for the best ones a
    straight segment (or, when that touches the scene, a short RRTConnect plan) is
    time-parameterized and the first whose check over time, resting at its end for
    ``threat_horizon_s``, is clear is returned as an 'escape' segment. Bounded by
    ``escape_budget_s`` of wall time, checked before each candidate after the first (the
    clearest is always checked, so the escape may overrun it by one check; 0: never escape)."""
    if r.escape_budget_s <= 0 or r.escape_candidates < 1:
        return None
    t0 = time.perf_counter()
    deadline = t0 + r.escape_budget_s
    cands = escape_candidates(r.robot, q_start, int(r.escape_candidates), r.rng)
    if len(cands):
        cands = cands[~r.static_world.collisions_batch(cands)]
    if not len(cands):
        _escape_failed(r, out, stay, now, "no candidate free of the scene")
        return None
    # clearance to the other arm over the threat horizon (and the check's time margin)
    c = r.check
    horizon = r.threat_horizon_s + c.time_margin_s + c.margin_growth * r.threat_horizon_s
    grid = now + np.linspace(0.0, horizon, max(2, int(math.ceil(horizon / 0.1)) + 1))
    own_kin, other_kin = arm_capsule_kinematics(r.world, 0)
    pa = own_kin.points(cands)  # (M, S, 2, 3)
    pb = other_kin.points(pred.at_many(grid))  # (G, T, 2, 3)
    m, g = len(cands), len(grid)
    # exact below _ESCAPE_CUTOFF_M, a lower bound above it (enough to order by)
    d = capsule_distances(np.repeat(pa, g, axis=0), own_kin.radii, pb, other_kin.radii, cutoff=_ESCAPE_CUTOFF_M,
                          b_index=np.tile(np.arange(g), m)).reshape(m, g).min(axis=1)
    order = np.argsort(-d)
    pad = getattr(r.world, "other_padding_m", r.cfg.collision.padding_m)
    tried = 0
    latest_pred = latest()
    for i in order[:max(1, int(r.escape_tries))]:
        if d[i] < pad or (tried and time.perf_counter() >= deadline):  # the clearest is always checked
            break
        tried += 1
        q_to = cands[i]
        path = np.stack([q_start, q_to])
        traj = r.parameterize(path)
        t_pub = r.clock()
        chk = c.check(r.world, traj, t_pub, t_pub, latest_pred, tail_s=r.threat_horizon_s)
        res = PlanResult(PlanStatus.SOLVED, path, time_s=0.0, planner="straight")
        if not chk.ok and chk.cause == Cause.STATIC and deadline - time.perf_counter() > MIN_PLAN_S:
            res = r.plan(q_start, q_to, deadline - time.perf_counter())
            if not res.solved:
                continue
            traj = r.parameterize(res.path)
            t_pub = r.clock()
            chk = c.check(r.world, traj, t_pub, t_pub, latest_pred, tail_s=r.threat_horizon_s)
        if chk.ok:
            spent = time.perf_counter() - t0
            why = (f"escape: {stay.describe(now)} and no retreat: moving {np.linalg.norm(q_to - q_start):.2f} rad "
                   f"to a state {d[i]:.2f} m from the other arm's predicted path ({tried} tried, "
                   f"{spent * 1e3:.1f} ms)")
            r.log.warning(why)
            out.events.append(why)
            out.values.update({"escape": why, "escape_clearance_m": float(d[i]), "escape_time_s": spent})
            return Segment(traj, q_to, SegmentKind.ESCAPE, res, chk)
    _escape_failed(r, out, stay, now, f"{tried} of {len(cands)} candidates tried in "
                                      f"{(time.perf_counter() - t0) * 1e3:.1f} ms, none clear")
    return None


def _escape_failed(r: Recovery, out: CycleOutput, stay: MotionCheck, now: float, why: str) -> None:
    text = f"escape failed: {stay.describe(now)} and no retreat; {why}"
    r.log.warning(text)
    out.events.append(text)
    out.values["escape"] = text
    out.warn(text)
