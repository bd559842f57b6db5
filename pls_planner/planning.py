"""Sampling-based planning with OMPL 2.0 (the only module that imports ``ompl``).

RRTConnect (paper III-A) and BIT* (the reference optimal planner; AIT* is not in the OMPL 2.0.1
bindings) over the 6 joints, with per-joint bounds for planning range shaping (paper III-E),
a batched motion validator (every edge is checked in one pooled collision call) and the
straight line tried first. Results are data: :class:`PlanResult` carries status, path, time
and collision checks.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Sequence

import numpy as np

from .collision import CollisionWorld
from .config import PlanningConfig, RangeShapingConfig
from .robot import NDOF

os.environ.setdefault("OMPL_LOG_LEVEL", "WARN")
from ompl import base as ob  # noqa: E402
from ompl import geometric as og  # noqa: E402
from ompl import util as ou  # noqa: E402

log = logging.getLogger(__name__)
ou.setLogLevel(ou.LOG_WARN)

PLANNERS = ("rrtconnect", "bitstar")


class PlanStatus(str, Enum):
    SOLVED = "solved"
    TIMEOUT = "timeout"
    INVALID = "invalid"  # start or goal invalid, or outside the bounds


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one planning call.

    ``path``: (N, 6) joint waypoints [rad] (empty unless solved); ``time_s``: wall time of the
    whole call [s]; ``checks``: collision-checked states; ``motions``: edges checked.
    """

    status: PlanStatus
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, NDOF)))
    time_s: float = 0.0
    checks: int = 0
    motions: int = 0
    planner: str = ""
    reason: str = ""

    @property
    def solved(self) -> bool:
        return self.status is PlanStatus.SOLVED

    @property
    def path_length_rad(self) -> float:
        return path_length(self.path)


def path_length(path: np.ndarray) -> float:
    """Sum of joint-space L2 segment lengths [rad] (the paper's path length)."""
    p = np.asarray(path, dtype=float)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def densify(path: np.ndarray, max_step_rad: float) -> np.ndarray:
    """Insert states so no two consecutive ones are more than ``max_step_rad`` (L2) apart."""
    p = np.asarray(path, dtype=float)
    if len(p) < 2:
        return p.copy()
    out = [p[0]]
    for a, b in zip(p[:-1], p[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / max_step_rad)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(out)


def shaped_bounds(current: Sequence[float], target: Sequence[float], padding_rad: Sequence[float],
                  lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planning range shaping (paper III-E): the box spanned by (current, target), grown by a
    per-joint padding [rad] (larger for the joints near the base), clipped to the limits."""
    c = np.asarray(current, dtype=float)
    t = np.asarray(target, dtype=float)
    pad = np.asarray(padding_rad, dtype=float)
    lo = np.maximum(np.minimum(c, t) - pad, lower)
    hi = np.minimum(np.maximum(c, t) + pad, upper)
    return lo, hi


def planning_bounds(world: CollisionWorld, start: np.ndarray, goal: np.ndarray,
                    shaping: RangeShapingConfig | None) -> tuple[np.ndarray, np.ndarray]:
    if shaping is not None and shaping.enabled:
        return shaped_bounds(start, goal, shaping.padding_rad, world.robot.lower, world.robot.upper)
    return world.robot.lower.copy(), world.robot.upper.copy()


class _BatchMotionValidator(ob.MotionValidator):
    """Checks an edge by interpolating it at the world's resolution and testing all its
    states in one pooled call (start state excluded, as OMPL's discrete validator does)."""

    def __init__(self, si, world: CollisionWorld, resolution_rad: float):
        super().__init__(si)
        self.world = world
        self.resolution_rad = resolution_rad

    def checkMotion(self, s1, s2, *args):  # noqa: N802 - OMPL's name
        try:
            a = np.fromiter((s1[i] for i in range(NDOF)), dtype=float, count=NDOF)
            b = np.fromiter((s2[i] for i in range(NDOF)), dtype=float, count=NDOF)
            return self.world.motion_valid(a, b, self.resolution_rad)
        except Exception:  # noqa: BLE001 - an exception must not cross into OMPL's C++
            log.exception("motion check failed; treating the edge as invalid")
            return False


_SEEDED = False


def _seed_once(seed: int) -> None:
    """OMPL has one process-wide seed, settable before its first random number."""
    global _SEEDED
    if seed and not _SEEDED:
        ou.RNG.setSeed(int(seed))
    _SEEDED = True


def plan(world: CollisionWorld, start: Sequence[float], goal: Sequence[float],
         cfg: PlanningConfig = PlanningConfig(), *, shaping: RangeShapingConfig | None = None,
         bounds: tuple[np.ndarray, np.ndarray] | None = None, planner: str | None = None,
         time_limit_s: float | None = None) -> PlanResult:
    """Plan a joint-space path from ``start`` to ``goal`` (6,) [rad] in ``world``.

    ``bounds``: explicit (lower, upper) per-joint planning range; else range shaping per
    ``shaping`` (None or disabled: the joint limits). ``planner``: 'rrtconnect' or 'bitstar'
    (default ``cfg.planner``); BIT* uses the whole budget to improve its path.
    """
    t0 = time.perf_counter()
    name = planner or cfg.planner
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; known: {list(PLANNERS)}")
    budget = float(time_limit_s if time_limit_s is not None else cfg.time_limit_s)
    s = np.asarray(start, dtype=float)
    g = np.asarray(goal, dtype=float)
    checks0, motions0 = world.counter.states, world.counter.motions

    def result(status: PlanStatus, path=None, used: str = name, reason: str = "") -> PlanResult:
        return PlanResult(status, np.zeros((0, NDOF)) if path is None else np.asarray(path, dtype=float),
                          time.perf_counter() - t0, world.counter.states - checks0,
                          world.counter.motions - motions0, used, reason)

    if not world.is_valid(s):
        return result(PlanStatus.INVALID, reason="start state is invalid (collision or limits)")
    if not world.is_valid(g):
        return result(PlanStatus.INVALID, reason="goal state is invalid (collision or limits)")
    lo, hi = bounds if bounds is not None else planning_bounds(world, s, g, shaping)
    if np.any(s < lo - 1e-9) or np.any(s > hi + 1e-9) or np.any(g < lo - 1e-9) or np.any(g > hi + 1e-9):
        return result(PlanStatus.INVALID, reason="start or goal outside the planning bounds")
    if cfg.straight_line_first and name == "rrtconnect" and world.motion_valid(s, g, cfg.resolution_rad):
        return result(PlanStatus.SOLVED, np.stack([s, g]), "straight")

    _seed_once(cfg.seed)
    space = ob.RealVectorStateSpace(NDOF)
    rb = ob.RealVectorBounds(NDOF)
    for j in range(NDOF):
        low, high = float(lo[j]), float(hi[j])
        if high - low < 1e-6:  # OMPL needs a non-empty interval
            low, high = low - 1e-6, high + 1e-6
        rb.setLow(j, low)
        rb.setHigh(j, high)
    space.setBounds(rb)
    si = ob.SpaceInformation(space)
    # sampled states lie inside the bounds (within the limits): collision only
    si.setStateValidityChecker(lambda st: not world.collides(
        np.fromiter((st[i] for i in range(NDOF)), dtype=float, count=NDOF)))
    validator = _BatchMotionValidator(si, world, cfg.resolution_rad)
    si.setMotionValidator(validator)
    si.setup()
    ss = og.SimpleSetup(si)
    st_s, st_g = space.allocState(), space.allocState()
    for j in range(NDOF):
        st_s[j] = float(s[j])
        st_g[j] = float(g[j])
    ss.setStartAndGoalStates(st_s, st_g)
    if name == "rrtconnect":
        p = og.RRTConnect(si)
        if cfg.range_rad > 0:
            p.setRange(cfg.range_rad)
    else:
        p = og.BITstar(si)
    ss.setPlanner(p)
    remaining = budget - (time.perf_counter() - t0)
    if remaining <= 0:
        return result(PlanStatus.TIMEOUT, reason="budget spent before planning started")
    ss.solve(remaining)
    if not ss.haveExactSolutionPath():
        return result(PlanStatus.TIMEOUT, reason=f"no path within {budget:.3f} s")
    if cfg.shortcut:
        ss.simplifySolution(max(0.0, min(cfg.shortcut_time_s, budget - (time.perf_counter() - t0))))
    path = ss.getSolutionPath()
    arr = np.array([[path.getState(k)[j] for j in range(NDOF)] for k in range(path.getStateCount())])
    if cfg.skip_vertices:
        arr = skip_vertices(world, arr, cfg.resolution_rad)
    return result(PlanStatus.SOLVED, arr)


def skip_vertices(world: CollisionWorld, path: np.ndarray, resolution_rad: float) -> np.ndarray:
    """Greedy vertex skipping: from each kept vertex, jump to the farthest later vertex whose
    straight edge is free (batched edge checks, a few per vertex). Keeps the endpoints; the
    result's edges are all checked."""
    path = np.asarray(path, dtype=float)
    if len(path) <= 2:
        return path
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not world.motion_valid(path[i], path[j], resolution_rad):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def reference_path(world: CollisionWorld, start: Sequence[float], goal: Sequence[float],
                   cfg: PlanningConfig = PlanningConfig()) -> PlanResult:
    """The reference optimal planner (``cfg.reference_planner``, BIT* by default) with its own
    budget over the full joint range: for dataset waypoints and reference path lengths."""
    return plan(world, start, goal, cfg, planner=cfg.reference_planner,
                time_limit_s=cfg.reference_time_limit_s)


def simplify_path(world: CollisionWorld, path: np.ndarray, resolution_rad: float, budget_s: float) -> np.ndarray:
    """``path`` (N, 6) simplified by OMPL's ``PathSimplifier.simplify`` within ``budget_s``
    (vertex reduction, partial shortcuts, B-spline smoothing, each change checked with the
    batched motion validator over the joint limits): what MoveIt runs after planning. For
    comparison with :func:`shortening.shorten`."""
    p = np.asarray(path, dtype=float)
    if len(p) <= 2:
        return p.copy()
    space = ob.RealVectorStateSpace(NDOF)
    rb = ob.RealVectorBounds(NDOF)
    for j in range(NDOF):
        rb.setLow(j, float(world.robot.lower[j]))
        rb.setHigh(j, float(world.robot.upper[j]))
    space.setBounds(rb)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda st: not world.collides(
        np.fromiter((st[i] for i in range(NDOF)), dtype=float, count=NDOF)))
    si.setMotionValidator(_BatchMotionValidator(si, world, resolution_rad))
    si.setup()
    pg = og.PathGeometric(si)
    for q in p:
        st = space.allocState()
        for j in range(NDOF):
            st[j] = float(q[j])
        pg.append(st)
    og.PathSimplifier(si).simplify(pg, float(budget_s))
    return np.array([[pg.getState(k)[j] for j in range(NDOF)] for k in range(pg.getStateCount())])
