"""The PLS rollout (paper III-D, III-E, IV-A): generate -> select -> range-shape -> plan, from
the current state to a subgoal, repeated from the subgoal until the goal is reached or
``max_trials`` generations are spent. Plans straight to the goal when the goal's predicted
t95 fits t_d; every variant does so, the random one included: the variants differ in how they
choose subgoals, not in how they finish.

:class:`PlsPlanner` serves one cycle at a time (:meth:`PlsPlanner.step`, what the node calls on
its timer) and whole problems (:meth:`PlsPlanner.solve`, what the evaluation calls).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from .collision import CollisionWorld
from .config import PlsConfig, SubgoalConfig
from .planning import PlanResult, PlanStatus, path_length, plan, skip_vertices
from .robot import NDOF, Robot
from .scene import Problem, Scene
from .selection import Choice, Selection, select

log = logging.getLogger(__name__)

FALLBACK_PREFIX = "fallback:"  # the planner name of the final fallback's step starts with this


class SubgoalModelLike(Protocol):
    """What the rollout needs of the learned models (``learning.inference.SubgoalModel``)."""

    def encode(self, scene: Scene) -> Any: ...

    def sample(self, embedding: Any, start: np.ndarray, goal: np.ndarray, n: int,
               rng: np.random.Generator) -> np.ndarray: ...

    def t95(self, embedding: Any, from_q: np.ndarray, to_q: np.ndarray, dist: str = "lognormal",
            confidence: float = 0.95, conformal: bool = True) -> np.ndarray: ...


@dataclass(frozen=True)
class Variant:
    """An evaluation variant in the paper's naming: B best-effort, G goal-oriented, Random;
    L log-normal, N normal; S range shaping. ``RRTConnect`` plans start -> goal directly.
    Beyond the paper: T (total) selects, among the candidates with t95 <= t_d, the one with the
    smallest predicted median current->candidate plus candidate->goal time; ``Line-S`` is the
    no-network baseline (straight-line proposals, distance-only times, goal-oriented selection;
    :mod:`pls_planner.learning.line_baseline`). ``proposer``: which proposal/estimate source the variant
    uses ("model": the learned model; "line": the baseline). The suffix D (``direct_attempt``):
    each step first plans straight to the goal for ``pls.direct_attempt_s`` (t_d when that is 0)."""

    name: str
    selection: Selection | None  # None: plain RRTConnect to the goal
    distribution: str = "lognormal"
    shaping: bool = True
    line_check: bool = False  # V (ours): straight segments to the goal and the best candidates before RRTConnect
    proposer: str = "model"  # "model" | "line"
    direct_attempt: bool = False  # D (ours): each step plans straight to the goal before the model is asked

    @staticmethod
    def parse(name: str) -> "Variant":
        n = name.strip()
        for suffix, flag in (("-V", "line_check"), ("-D", "direct_attempt")):
            if n.endswith(suffix) and n[:-2].lower() not in ("rrtconnect", "rrtconnect-s"):
                return replace(Variant.parse(n[:-2]), name=n, **{flag: True})
        if n.lower() == "rrtconnect":
            return Variant("RRTConnect", None, shaping=False)
        if n.lower() == "rrtconnect-s":  # range-shaped RRTConnect straight to the goal (ablation)
            return Variant("RRTConnect-S", None, shaping=True)
        if n.lower() == "line-s":
            return Variant("Line-S", Selection.GOAL_ORIENTED, "lognormal", True, proposer="line")
        if n.lower() == "random":
            return Variant("Random", Selection.RANDOM, "lognormal", True)
        parts = n.split("-")
        if len(parts) not in (2, 3) or parts[0] not in ("B", "G", "T") or parts[1] not in ("L", "N") or (
                len(parts) == 3 and parts[2] != "S"):
            raise ValueError(f"unknown variant {name!r}; use RRTConnect, RRTConnect-S, Line-S, Random or "
                             "B|G|T-L|N[-S][-V][-D], e.g. G-L-S")
        sel = {"B": Selection.BEST_EFFORT, "G": Selection.GOAL_ORIENTED, "T": Selection.TOTAL_TIME}[parts[0]]
        return Variant(n, sel, "lognormal" if parts[1] == "L" else "normal", len(parts) == 3)


@dataclass(frozen=True)
class Step:
    """One cycle: the target planned to (a subgoal, or the goal itself), its prediction and its
    measured planning. ``t95_start_s``/``t95_goal_s``: predicted t95 from the current state and
    from the goal [s] (nan when not predicted); ``inference_s``: generation + prediction +
    candidate checks [s]; ``plan``: the RRTConnect result to the target."""

    kind: str  # "subgoal" | "goal"
    target: np.ndarray
    t95_start_s: float
    t95_goal_s: float
    fits: bool
    n_valid: int
    n_fitting: int
    inference_s: float
    plan: PlanResult
    candidates: np.ndarray = field(default_factory=lambda: np.zeros((0, NDOF)), repr=False)

    @property
    def solved(self) -> bool:
        return self.plan.solved

    @property
    def is_fallback(self) -> bool:
        """The rollout's final full-range fallback (see :meth:`PlsPlanner.solve`)."""
        return self.plan.planner.startswith(FALLBACK_PREFIX)


@dataclass(frozen=True)
class PlsResult:
    """A whole problem. ``path``: (N, 6) joint path through every reached subgoal, shortened
    when ``pls.shortcut_path`` (``raw_path``: before; ``shortcut_time_s``: what shortening
    took, 0 when off); ``planning_time_s``: sum of the subgoal planning times (the paper's path
    time) plus the shortening; ``inference_s``: the scene encoding plus every step's generation
    and prediction; ``path_time_s``: the two together (what the evaluation reports);
    ``total_time_s``: the wall time of the whole call."""

    reached_goal: bool
    steps: tuple[Step, ...]
    path: np.ndarray
    trials: int
    total_time_s: float
    raw_path: np.ndarray | None = field(default=None, repr=False)
    shortcut_time_s: float = 0.0
    encode_s: float = 0.0

    @property
    def planning_time_s(self) -> float:
        return float(sum(s.plan.time_s for s in self.steps)) + self.shortcut_time_s

    @property
    def inference_s(self) -> float:
        return self.encode_s + float(sum(s.inference_s for s in self.steps))

    @property
    def path_time_s(self) -> float:
        return self.planning_time_s + self.inference_s

    @property
    def raw_path_length_rad(self) -> float:
        return path_length(self.path if self.raw_path is None else self.raw_path)

    @property
    def checks(self) -> int:
        return int(sum(s.plan.checks for s in self.steps))

    @property
    def path_length_rad(self) -> float:
        return path_length(self.path)


class Context:
    """Per-scene state: the collision world and the environment embedding, computed by
    ``encode(scene)`` when first asked for; ``encode_s``: what computing it took [s] (0 until
    then; counted once in every rollout that uses the model)."""

    def __init__(self, world: CollisionWorld, scene: Scene, encode: Callable[[Scene], Any]):
        self.world = world
        self.scene = scene
        self._encode = encode
        self._embedding: Any = None
        self.encoded = False
        self.encode_s = 0.0

    @property
    def embedding(self) -> Any:
        if not self.encoded:
            t0 = time.perf_counter()
            self._embedding = self._encode(self.scene)
            self.encode_s = time.perf_counter() - t0
            self.encoded = True
        return self._embedding


class PlsPlanner:
    """PLS over a learned model. ``model``: see :class:`SubgoalModelLike`; ``cfg``: the whole
    config (``cfg.pls`` for the loop, ``cfg.planning`` and ``cfg.range_shaping`` for RRTConnect)."""

    def __init__(self, robot: Robot, model: SubgoalModelLike, cfg: PlsConfig):
        self.robot = robot
        self.model = model
        self.cfg = cfg
        if cfg.pls.inference_threads > 0 and hasattr(model, "set_threads"):
            model.set_threads(cfg.pls.inference_threads)

    def context(self, scene: Scene, world: CollisionWorld | None = None) -> Context:
        w = world if world is not None else CollisionWorld(self.robot, scene, self.cfg.collision)
        return Context(w, scene, self.model.encode)

    def plan_to(self, ctx: Context, current: np.ndarray, target: np.ndarray, shaping: bool,
                time_limit_s: float, fallback_full_range: bool = False, shaped_for_s: float | None = None) -> PlanResult:
        """RRTConnect from ``current`` to ``target`` within ``time_limit_s``, range-shaped
        (paper III-E) when ``shaping``. With ``fallback_full_range`` (used for plans to the
        goal, beyond the paper), a shaped plan that has not succeeded after
        ``pls.shaping_fallback_s`` continues over the full range, since the shaped box can
        exclude every solution; time and checks add up. Subgoal plans do not fall back: a
        subgoal that is slow to reach is given up for another. ``shaped_for_s``: that many
        seconds instead of ``pls.shaping_fallback_s``."""
        fallback = (self.cfg.pls.shaping_fallback_s if shaped_for_s is None else shaped_for_s) if fallback_full_range else 0.0
        if not shaping:
            return plan(ctx.world, current, target, self.cfg.planning, time_limit_s=time_limit_s)
        first_budget = min(time_limit_s, fallback) if fallback > 0 else time_limit_s
        first = plan(ctx.world, current, target, self.cfg.planning, shaping=self.cfg.range_shaping,
                     time_limit_s=first_budget)
        if first.status is not PlanStatus.TIMEOUT or first_budget >= time_limit_s:
            return first
        rest = plan(ctx.world, current, target, self.cfg.planning, time_limit_s=time_limit_s - first.time_s)
        return replace(rest, time_s=first.time_s + rest.time_s, checks=first.checks + rest.checks,
                       motions=first.motions + rest.motions, planner=f"{first.planner}+{rest.planner}")

    def step(self, ctx: Context, current: Sequence[float], goal: Sequence[float], rng: np.random.Generator,
             variant: Variant | None = None, pcfg: SubgoalConfig | None = None, allow_direct: bool = True,
             avoid: Sequence[np.ndarray] = (), time_limit_s: float | None = None) -> Step:
        """One cycle from ``current`` towards ``goal`` (6,) [rad]: plan to the goal when its
        predicted t95 fits t_d, else generate a batch, select a subgoal and plan to it.
        ``avoid``: subgoals that failed from ``current``; with ``pls.avoid_failed_rad`` > 0,
        candidates that near them are not chosen (beyond the paper). With
        ``pls.subgoal_limit_t95_factor`` > 0 a subgoal plan gets that many times its
        predicted t95 (see :func:`subgoal_time_limit`). ``time_limit_s``: RRTConnect's budget
        for this step [s] instead of ``pls.subgoal_time_limit_s`` (the node's cycle budget).

        With the variant's ``line_check`` (beyond the paper), the straight segment to the goal
        and then to up to ``pls.line_check_candidates`` collision-free candidates, in the
        selection's order of preference, are checked first; the first free one is the step's
        path. Those checks are planning work: their time and checks count in the step's plan,
        also when none is free and RRTConnect plans to the selected candidate.

        With the variant's ``direct_attempt`` (beyond the paper; the config's when
        ``pls.direct_attempt_s`` > 0) the step first plans straight to the goal for up to
        ``pls.direct_attempt_s`` (t_d when 0), before the model is asked anything: a solved
        attempt is a goal step without inference; a failed one is planning work of this step,
        which then goes on as without it (to the goal when its t95 fits, else to a subgoal)."""
        p = pcfg or self.cfg.pls
        limit_s = p.subgoal_time_limit_s if time_limit_s is None else float(time_limit_s)
        v = variant or self.config_variant(p)
        cur = np.asarray(current, dtype=float)
        g = np.asarray(goal, dtype=float)
        first: PlanResult | None = None
        if allow_direct and v.direct_attempt:
            first = self.plan_to(ctx, cur, g, v.shaping, min(p.direct_attempt_s or p.t_d_s, limit_s))
            if first.solved:
                return Step("goal", g, np.nan, np.nan, True, 1, 1, 0.0, first)
            limit_s = max(limit_s - first.time_s, 1e-3)
        st = self._model_step(ctx, cur, g, rng, v, p, allow_direct, avoid, limit_s)
        return st if first is None else replace(st, plan=_added(st.plan, first))

    def _model_step(self, ctx: Context, cur: np.ndarray, g: np.ndarray, rng: np.random.Generator, v: Variant,
                    p: SubgoalConfig, allow_direct: bool, avoid: Sequence[np.ndarray], limit_s: float) -> Step:
        """:meth:`step` once the model is asked: the goal when its t95 fits, else a subgoal."""
        ctx.embedding  # encoded here on first use; its time is the context's encode_s, not this step's
        t0 = time.perf_counter()
        t_goal = float(self.model.t95(ctx.embedding, cur[None], g[None], v.distribution, p.confidence, p.conformal)[0])
        if allow_direct and p.direct_to_goal and t_goal <= p.t_d_s:
            inf = time.perf_counter() - t0
            res = self.plan_to(ctx, cur, g, v.shaping, limit_s, fallback_full_range=True)
            return Step("goal", g, t_goal, 0.0, True, 1, 1, inf, res)
        lines = _LineChecks(ctx.world, self.cfg.planning.resolution_rad)
        if v.line_check and allow_direct and lines.free(cur, g):
            return Step("goal", g, t_goal, 0.0, t_goal <= p.t_d_s, 1, 1, time.perf_counter() - t0 - lines.time_s,
                        lines.result(cur, g))
        cands = np.clip(self.model.sample(ctx.embedding, cur, g, p.batch_size, rng), self.robot.lower, self.robot.upper)
        valid = ctx.world.valid_batch(cands)
        if len(avoid) and p.avoid_failed_rad > 0:
            d = np.linalg.norm(cands[:, None, :] - np.asarray(avoid, dtype=float)[None], axis=2).min(axis=1)
            valid = valid & (d > p.avoid_failed_rad)
        fused = getattr(self.model, "quantiles", None)  # one estimator pass for both ends (geometry model)
        if fused is not None and v.selection in (Selection.GOAL_ORIENTED, Selection.TOTAL_TIME):
            n = len(cands)
            both = np.concatenate([np.repeat(cur[None], n, 0), np.repeat(g[None], n, 0)])
            levels = (p.confidence,) if v.selection is Selection.GOAL_ORIENTED else (p.confidence, 0.5)
            qs = fused(ctx.embedding, both, np.concatenate([cands, cands]), levels, p.conformal)
            ts = qs[0][:n]
            tg = qs[0][n:] if v.selection is Selection.GOAL_ORIENTED else qs[1][:n] + qs[1][n:]
        else:
            ts, tg = self._start_goal_estimates(ctx, v, p, cur, g, cands)
        choice: Choice = select(v.selection, valid, ts, tg, p.t_d_s, rng)
        if v.line_check and choice.found:
            for k in preference_order(v.selection, valid, ts, tg, p.t_d_s, rng)[:p.line_check_candidates]:
                if lines.free(cur, cands[k]):
                    inf = time.perf_counter() - t0 - lines.time_s
                    return Step("subgoal", cands[k], float(ts[k]), float(tg[k]) if tg is not None else np.nan,
                                bool(ts[k] <= p.t_d_s), choice.n_valid, choice.n_fitting, inf,
                                lines.result(cur, cands[k]), cands)
        inf = time.perf_counter() - t0 - lines.time_s
        if not choice.found:
            res = lines.added(PlanResult(PlanStatus.INVALID, reason="no collision-free candidate", time_s=0.0))
            return Step("subgoal", cur, np.nan, np.nan, False, 0, 0, inf, res, cands)
        k = choice.index
        target = cands[k]
        res = lines.added(self.plan_to(ctx, cur, target, v.shaping, subgoal_time_limit(p, float(ts[k]), limit_s)))
        return Step("subgoal", target, float(ts[k]), float(tg[k]) if tg is not None else np.nan, choice.fits,
                    choice.n_valid, choice.n_fitting, inf, res, cands)

    def _start_goal_estimates(self, ctx: Context, v: Variant, p: SubgoalConfig, cur: np.ndarray, g: np.ndarray,
                              cands: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """From-current t95 of every candidate and, as the selection needs it, the goal-to-sample
        t95 (G) or the sum of both predicted medians (T)."""
        ts = self.model.t95(ctx.embedding, np.repeat(cur[None], len(cands), 0), cands, v.distribution,
                            p.confidence, p.conformal)
        tg = None
        if v.selection is Selection.GOAL_ORIENTED:
            tg = self.model.t95(ctx.embedding, np.repeat(g[None], len(cands), 0), cands, v.distribution,
                                p.confidence, p.conformal)
        elif v.selection is Selection.TOTAL_TIME:  # predicted medians of both legs
            both = self.model.t95(ctx.embedding, np.concatenate([np.repeat(cur[None], len(cands), 0),
                                                                 np.repeat(g[None], len(cands), 0)]),
                                  np.concatenate([cands, cands]), v.distribution, 0.5, p.conformal)
            tg = both[:len(cands)] + both[len(cands):]
        return ts, tg

    def config_variant(self, p: SubgoalConfig | None = None) -> Variant:
        """The variant the config describes (what the node runs)."""
        p = p or self.cfg.pls
        return Variant("config", Selection(p.selection), p.distribution, self.cfg.range_shaping.enabled, p.line_check,
                       direct_attempt=p.direct_attempt_s > 0)

    def solve(self, problem: Problem, rng: np.random.Generator, variant: Variant | None = None,
              ctx: Context | None = None) -> PlsResult:
        """Roll out PLS on ``problem`` until the goal is reached or ``max_trials`` generation
        trials are spent. A failed subgoal plan costs its trial and the rollout stays put; a
        failed plan straight to the goal costs no trial but is not retried before the rollout
        has moved (so every loop iteration either spends a trial or moves).

        Beyond the paper, with ``pls.final_fallback_s`` > 0: when the trials are spent, or after
        ``pls.fallback_after_failures`` failed plans in a row, full-range RRTConnect plans from
        where the rollout stands to the goal; its time counts in the path time. When the trials
        ran out (not after failures), ``pls.final_fallback_shaped_s`` > 0 plans range-shaped
        for that long first. With ``pls.shortcut_path`` a path reached through subgoals is
        shortened (:func:`planning.skip_vertices`), and that time counts too; a path of one plan
        is left as RRTConnect returned it."""
        t0 = time.perf_counter()
        ctx = ctx or self.context(problem.scene)
        p = self.cfg.pls
        v = variant or self.config_variant(p)
        cur = np.asarray(problem.start, dtype=float)
        goal = np.asarray(problem.goal, dtype=float)
        if v.selection is None:
            res = self.plan_to(ctx, cur, goal, v.shaping, self.cfg.planning.time_limit_s)
            st = Step("goal", goal, np.nan, np.nan, True, 1, 1, 0.0, res)
            return PlsResult(res.solved, (st,), res.path if res.solved else cur[None], 0, time.perf_counter() - t0)
        steps: list[Step] = []
        path = [cur]
        trials = 0
        reached = False
        direct = True  # a failed plan to the goal is not retried from the same state
        failures = 0  # failed plans in a row
        after_failures = False  # the loop ended on failed plans in a row, not on spent trials
        failed_here: list[np.ndarray] = []  # subgoals that failed from ``cur``
        while trials < p.max_trials:
            st = self.step(ctx, cur, goal, rng, v, allow_direct=direct, avoid=failed_here)
            steps.append(st)
            if st.kind == "subgoal":
                trials += 1
                if not st.solved and st.n_valid:
                    failed_here.append(st.target)
            else:
                direct = st.solved
            failures = 0 if st.solved else failures + 1
            if p.final_fallback_s > 0 and p.fallback_after_failures and failures >= p.fallback_after_failures:
                after_failures = True
                break  # the shaped boxes around here hold no quick solution: fall back now
            if st.solved:
                path.extend(st.plan.path[1:])
                cur = st.target.copy()
                direct = True
                failed_here = []
                if st.kind == "goal" or np.linalg.norm(cur - goal) < 1e-6:
                    reached = True
                    break
        if not reached and p.final_fallback_s > 0:  # beyond the paper: never worse than RRTConnect from here
            # range-shaped first only when the trials ran out: after failed plans in a row the
            # shaped boxes around here are what failed, so the full range it is
            shaped = v.shaping and p.final_fallback_shaped_s > 0 and not after_failures
            res = self.plan_to(ctx, cur, goal, shaped, p.final_fallback_s, fallback_full_range=shaped,
                               shaped_for_s=p.final_fallback_shaped_s)
            steps.append(Step("goal", goal, np.nan, np.nan, False, 1, 0, 0.0, replace(res, planner=FALLBACK_PREFIX + res.planner)))
            if res.solved:
                path.extend(res.path[1:])
                reached = True
        raw = np.array(path)
        enc = ctx.encode_s if any(s.inference_s > 0 for s in steps) else 0.0  # the model was asked
        through_subgoals = sum(s.solved for s in steps) > 1  # one plan's path is RRTConnect's own
        if not (reached and p.shortcut_path and through_subgoals):
            return PlsResult(reached, tuple(steps), raw, trials, time.perf_counter() - t0, encode_s=enc)
        ts = time.perf_counter()
        short = skip_vertices(ctx.world, raw, self.cfg.planning.resolution_rad)
        return PlsResult(reached, tuple(steps), short, trials, time.perf_counter() - t0, raw,
                         time.perf_counter() - ts, encode_s=enc)


def subgoal_time_limit(p: SubgoalConfig, t95_s: float, limit_s: float | None = None) -> float:
    """RRTConnect's budget for a subgoal plan [s]: ``limit_s`` (None: ``subgoal_time_limit_s``),
    or with ``subgoal_limit_t95_factor`` > 0 that many times the subgoal's predicted t95, within
    [``subgoal_limit_min_s``, that limit] (beyond the paper: a plan that has run several times
    its predicted t95 is in the heavy tail, and another subgoal is cheaper)."""
    cap = p.subgoal_time_limit_s if limit_s is None else limit_s
    if p.subgoal_limit_t95_factor <= 0 or not np.isfinite(t95_s):
        return cap
    return float(min(cap, max(p.subgoal_limit_min_s, p.subgoal_limit_t95_factor * t95_s)))


def preference_order(mode: Selection | None, valid: np.ndarray, t95_start: np.ndarray, t95_goal: np.ndarray | None,
                     t_d_s: float, rng: np.random.Generator) -> np.ndarray:
    """Indices of the collision-free candidates, most preferred first, in the spirit of each
    selection: goal-oriented by goal-to-sample t95; best-effort those fitting t_d in random
    order, then the rest by from-current t95; random in random order."""
    idx = np.flatnonzero(np.asarray(valid, dtype=bool))
    if mode in (Selection.GOAL_ORIENTED, Selection.TOTAL_TIME) and t95_goal is not None:
        return idx[np.argsort(np.asarray(t95_goal)[idx], kind="stable")]
    if mode is Selection.BEST_EFFORT:
        ts = np.asarray(t95_start)[idx]
        fit = rng.permutation(idx[ts <= t_d_s])
        rest = idx[ts > t_d_s]
        return np.concatenate([fit, rest[np.argsort(np.asarray(t95_start)[rest], kind="stable")]]).astype(int)
    return rng.permutation(idx)


class _LineChecks:
    """Straight-segment checks of one step, timed and counted as planning work."""

    def __init__(self, world: CollisionWorld, resolution_rad: float):
        self.world = world
        self.resolution_rad = resolution_rad
        self.time_s = 0.0
        self.checks = 0
        self.motions = 0

    def free(self, a: np.ndarray, b: np.ndarray) -> bool:
        t0 = time.perf_counter()
        c0, m0 = self.world.counter.states, self.world.counter.motions
        ok = self.world.motion_valid(a, b, self.resolution_rad)
        self.time_s += time.perf_counter() - t0
        self.checks += self.world.counter.states - c0
        self.motions += self.world.counter.motions - m0
        return ok

    def result(self, a: np.ndarray, b: np.ndarray) -> PlanResult:
        return PlanResult(PlanStatus.SOLVED, np.stack([a, b]), self.time_s, self.checks, self.motions, "line")

    def added(self, res: PlanResult) -> PlanResult:
        if not self.motions:
            return res
        return replace(res, time_s=res.time_s + self.time_s, checks=res.checks + self.checks,
                       motions=res.motions + self.motions, planner=f"line+{res.planner}" if res.planner else "line")


def _added(res: PlanResult, before: PlanResult) -> PlanResult:
    """``res`` with the time, checks and motions of the failed plan ``before`` it added."""
    return replace(res, time_s=res.time_s + before.time_s, checks=res.checks + before.checks,
                   motions=res.motions + before.motions, planner=f"direct+{res.planner}")
