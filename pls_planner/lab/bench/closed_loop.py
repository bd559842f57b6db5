"""``pls bench closed-loop``: the node's cycle (:class:`PlannerCore`) in closed loop on the
simulated clock (:func:`closed_loop.run_closed_loop_simulated`) on any problem file: the
problem's scene is the static world, a second arm of the scene stands still at its ``q`` (its
joint states fed as the other arm's), the goal is given at once.

Modes: ``pls`` (the shipped model), ``line`` (the no-network Line proposer, as ``Line-S`` in
``pls eval``), ``rrtconnect`` (the node's fallback); each also with ``-stop`` (the cycle that
stops at every corner and plans each step from rest, :func:`two_arm_bench.stop_and_go`), and
``pls@MODEL_DIR`` (PLS with that model: several models side by side in one run).
Every mode runs the same problems and runs, interleaved, so that they see the same load.

Per run: reached within ``duration_s``; time to goal (from the goal to the first recorded state
within the goal tolerance) split into moving (joint speed above ``MOVING_RAD_S``) and waiting;
stops before the goal (intervals at rest away from the goal after the arm first moved);
collisions with the scene and the standing arm (every recorded state, 4 ms, no padding) and the
smallest clearance. Per problem a reference execution time: the fastest of three RRTConnect
paths (2 s each at most), each shortened (:func:`shortening.shorten`, 0.3 s) and
time-parameterized with its corners blended (:func:`trajectory.time_parameterize`), the same
limits.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...collision import CollisionWorld
from ...config import PlsConfig
from ...planning import plan
from ...replan.cycle import PlannerCore
from ...replan.settings import NodeSettings
from ...robot import Robot
from ...scene import Problem, Scene
from ...shortening import shorten
from ...sim.closed_loop import SimClock, collisions_over_time, run_closed_loop_simulated
from ...trajectory import time_parameterize
from .two_arm import STOP, stop_and_go

__all__ = ["MODES", "bench_closed_loop", "run_problem", "reference_time", "format_closed_loop"]

log = logging.getLogger(__name__)
CORE_LOG = logging.getLogger("pls_planner.closed_loop.core")
MODES = ("pls", "line", "rrtconnect")
MODEL_SEP = "@"  # pls@MODEL_DIR: PLS with that model instead of pls.model_dir
GOAL_TOL_RAD = 0.011  # goal_tolerance_rad plus the follower's interpolation (as pls bench two-arm)
MOVING_RAD_S = 0.02  # joint speed (L2) above which the arm counts as moving
REFERENCE_PLAN_S = 2.0  # each of REFERENCE_TRIES RRTConnect plans (full range), shortened for REFERENCE_SHORTEN_S
REFERENCE_SHORTEN_S = 0.3
REFERENCE_TRIES = 3


class StandingArm:
    """The scene's second arm, standing at ``q``: the other arm's script (``at(t)`` -> q, v)."""

    def __init__(self, q: Sequence[float]):
        self.q = np.asarray(q, dtype=float)
        self.t0_s = 0.0
        self.duration_s = 0.0

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), np.zeros(6)


def reference_time(robot: Robot, cfg: PlsConfig, prob: Problem, seed: int = 0) -> float:
    """The reference execution time [s] of ``prob`` (see the module docstring); nan when no
    path is found within ``REFERENCE_PLAN_S``."""
    world = CollisionWorld(robot, prob.scene, cfg.collision)
    res_rad = cfg.planning.resolution_rad
    rng = np.random.default_rng(seed)
    best = math.nan
    for _ in range(REFERENCE_TRIES):
        res = plan(world, prob.start, prob.goal, cfg.planning, time_limit_s=REFERENCE_PLAN_S)
        if not res.solved:
            continue
        path = shorten(world, res.path, res_rad, REFERENCE_SHORTEN_S, rng, max_shortcuts=400)
        traj = time_parameterize(path, robot.velocity_limits, cfg.trajectory, valid=world.valid_batch,
                                 resolution_rad=res_rad)
        if traj.samples_valid is not False and not traj.duration_s >= best:
            best = float(traj.duration_s)
    return best


def _base(mode: str) -> str:
    """The mode without its ``-stop`` and its ``@MODEL_DIR``: one of :data:`MODES`."""
    return mode.removesuffix(STOP).split(MODEL_SEP)[0]


def _settings_for(prob: Problem, settings: NodeSettings, mode: str, seed: int) -> NodeSettings:
    base = _base(mode)
    arms = prob.scene.other_arms
    s = replace(settings, fallback_rrtconnect=(base == "rrtconnect"), proposer="line" if base == "line" else "model",
                other_arm_enabled=bool(arms), goal_timeout_s=0.0, seed=seed % (2**31 - 1))
    if arms:
        s = replace(s, other_arm_base_pose=tuple(arms[0].base_pose))
    return stop_and_go(s) if mode.endswith(STOP) else s


def run_problem(prob: Problem, robot: Robot, cfg: PlsConfig, settings: NodeSettings, models: dict[str, Any],
                mode: str, seed: int, duration_s: float = 30.0) -> dict[str, Any]:
    """One closed-loop run of ``prob`` in ``mode``; returns its row."""
    base = _base(mode)
    if base not in MODES:
        raise ValueError(f"mode must be one of {MODES} (each also with {STOP!r}; pls also as pls@MODEL_DIR), "
                         f"got {mode!r}")
    s = _settings_for(prob, settings, mode, seed)
    static = Scene(prob.scene.obstacles, ())
    # the standing arm is the core's other arm (from its joint states), not part of the static scene
    clock = SimClock()
    model = models.get(mode.removesuffix(STOP))
    core = PlannerCore(robot, cfg, s, tuple(static.obstacles), model=model, clock=clock, logger=CORE_LOG)
    script = StandingArm(prob.scene.other_arms[0].q) if prob.scene.other_arms else None
    start, goal = np.asarray(prob.start, dtype=float), np.asarray(prob.goal, dtype=float)
    t_wall = time.perf_counter()
    lg = run_closed_loop_simulated(core, start, goal, script, duration_s, settle_s=0.3)
    wall_s = time.perf_counter() - t_wall
    times, own = np.asarray(lg.times), np.asarray(lg.own_q)
    other = np.asarray(lg.other_q) if script is not None else None
    arm_base = tuple(prob.scene.other_arms[0].base_pose) if script is not None else None
    ev = collisions_over_time(robot, prob.scene.obstacles, times, own, other,
                              **({"other_base": arm_base} if arm_base else {}), clearance_every=5)
    err = np.max(np.abs(own - goal), axis=1)
    near = np.flatnonzero(err <= GOAL_TOL_RAD)
    reached = bool(core.goal_reached and len(near) and err[-1] <= GOAL_TOL_RAD)
    t_goal = float(times[near[0]]) if reached else float(times[-1])
    speed = np.r_[0.0, np.linalg.norm(np.diff(own, axis=0), axis=1) / np.maximum(np.diff(times), 1e-9)]
    until = times <= t_goal
    dt = np.r_[0.0, np.diff(times)]
    moving_mask = (speed > MOVING_RAD_S) & until
    moving_s = float(np.sum(dt[moving_mask]))
    # stops before the goal: rest intervals away from the goal after the arm first moved
    stops = 0
    if moving_mask.any():
        first = int(np.argmax(moving_mask))
        rest = (~(speed > MOVING_RAD_S)) & until & (err > GOAL_TOL_RAD)
        rest[:first] = False
        stops = int(np.sum(rest[1:] & ~rest[:-1]))
    return {
        "problem": prob.id, "mode": mode, "seed": seed, "reached_goal": reached,
        "time_to_goal_s": round(t_goal, 3) if reached else math.nan,
        "moving_s": round(moving_s, 3), "waiting_s": round(t_goal - moving_s, 3),
        "stops": stops, "collision_samples": int(ev["collisions"]),
        "min_clearance_m": round(float(ev["min_clearance_m"]), 4),
        "segments": len(lg.segments), "holds": len(lg.holds), "wall_s": round(wall_s, 2),
        "last_message": lg.messages[-1] if lg.messages else "",
    }


def _pct(a: Sequence[float], q: float) -> float:
    a = np.asarray([x for x in a if math.isfinite(x)], dtype=float)
    return float(np.percentile(a, q)) if a.size else math.nan


def _paired(rows_a: list[dict], rows_b: list[dict], rng: np.random.Generator) -> dict[str, Any]:
    """Geometric mean of the paired time-to-goal ratios a / b over the runs both reached, with a
    bootstrap 90% CI."""
    b_by = {(r["problem"], r["seed"]): r for r in rows_b}
    logs = [math.log(r["time_to_goal_s"] / b["time_to_goal_s"]) for r in rows_a
            if (b := b_by.get((r["problem"], r["seed"]))) and r["reached_goal"] and b["reached_goal"]
            and b["time_to_goal_s"] > 0 and r["time_to_goal_s"] > 0]
    if not logs:
        return {"ratio": math.nan, "ci90": [math.nan, math.nan], "runs": 0}
    x = np.asarray(logs)
    boot = np.exp(rng.choice(x, (2000, len(x))).mean(axis=1))
    return {"ratio": round(float(np.exp(x.mean())), 3),
            "ci90": [round(float(np.percentile(boot, 5)), 3), round(float(np.percentile(boot, 95)), 3)],
            "runs": len(x)}


def summarize(rows: dict[str, list[dict]], refs: dict[str, float]) -> dict[str, Any]:
    """The JSON of ``pls bench closed-loop`` (the issue's keys) from the runs' rows."""
    out: dict[str, Any] = {"modes": {}}
    for m, rs in rows.items():
        ttg = [r["time_to_goal_s"] for r in rs if r["reached_goal"]]
        out["modes"][m] = {
            "runs": len(rs),
            "reached_pct": round(100.0 * sum(r["reached_goal"] for r in rs) / max(1, len(rs)), 1),
            "time_to_goal_s_p50": round(_pct(ttg, 50), 3), "time_to_goal_s_mean": round(float(np.mean(ttg)), 3)
            if ttg else math.nan, "time_to_goal_s_p90": round(_pct(ttg, 90), 3),
            "moving_s_p50": round(_pct([r["moving_s"] for r in rs if r["reached_goal"]], 50), 3),
            "waiting_s_p50": round(_pct([r["waiting_s"] for r in rs if r["reached_goal"]], 50), 3),
            "stops_per_goal_p50": _pct([r["stops"] for r in rs if r["reached_goal"]], 50),
            "collisions": int(sum(r["collision_samples"] > 0 for r in rs)),
            "min_clearance_m": round(min((r["min_clearance_m"] for r in rs), default=math.nan), 4),
        }
    ref = [v for v in refs.values() if math.isfinite(v)]
    out["reference_s_p50"] = round(_pct(ref, 50), 3)
    out["ratio_to_reference_p50"] = {}
    for m, rs in rows.items():
        per_problem: dict[str, list[float]] = {}
        for r in rs:
            if r["reached_goal"] and math.isfinite(refs.get(r["problem"], math.nan)):
                per_problem.setdefault(r["problem"], []).append(r["time_to_goal_s"])
        ratios = [float(np.median(v)) / refs[p] for p, v in per_problem.items()]
        out["ratio_to_reference_p50"][m] = round(_pct(ratios, 50), 3)
    rng = np.random.default_rng(0)
    out["paired"] = {f"{a}_vs_{b}": _paired(rows[a], rows[b], rng) for i, a in enumerate(rows)
                     for b in list(rows)[i + 1:]}
    return out


def bench_closed_loop(problems: Sequence[Problem], cfg: PlsConfig, settings: NodeSettings,
                      modes: Sequence[str] = MODES, runs: int = 3, seed: int = 0, duration_s: float = 30.0,
                      out: str | Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Every problem ``runs`` times in every mode (seed ``seed + run``), interleaved."""
    from tqdm import tqdm

    from ...planner import Planner

    bases = {m.removesuffix(STOP) for m in modes}
    front = Planner.from_config(cfg, model="pls" in bases)
    robot = front.robot
    models: dict[str, Any] = {}
    if "pls" in bases:
        models["pls"] = front.model
    for b in sorted(bases):  # pls@DIR: that model directory
        if _base(b) == "pls" and MODEL_SEP in b:
            models[b] = Planner.from_config(cfg, model=b.split(MODEL_SEP, 1)[1]).model
    t0 = time.perf_counter()
    refs = {p.id: reference_time(robot, cfg, p, seed) for p in tqdm(problems, desc="references", disable=not progress)}
    rows: dict[str, list[dict]] = {m: [] for m in modes}
    bar = tqdm(total=len(problems) * runs, desc="closed-loop runs", unit="run", disable=not progress)
    for k in range(runs):
        for p in problems:
            for m in modes:
                rows[m].append(run_problem(p, robot, cfg, settings, models, m, seed + k, duration_s))
            bar.update(1)
            bar.set_postfix({m: f"{sum(r['reached_goal'] for r in rows[m])}/{len(rows[m])}" for m in modes})
    bar.close()
    summary = summarize(rows, refs)
    summary.update({"problems": len(problems), "runs": runs, "seed": seed, "duration_s": duration_s,
                    "wall_s": round(time.perf_counter() - t0, 1), "reference_s": refs,
                    "clock": "simulated: idle time between cycles skipped, compute time at the wall-clock rate",
                    "cycle_period_s": settings.cycle_period_s, "plan_budget_s": settings.plan_budget_s})
    if out is not None:
        import csv
        import json

        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
        allr = [r for m in rows for r in rows[m]]
        with (d / "runs.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(allr[0]))
            w.writeheader()
            w.writerows(allr)
    return summary


def format_closed_loop(summary: dict[str, Any]) -> str:
    """The tables ``pls bench closed-loop`` prints."""
    lines = [f"{summary.get('problems', '?')} problems x {summary.get('runs', '?')} runs, "
             f"{summary.get('duration_s', 30):.0f} s each at most; clock: {summary.get('clock', '')}",
             f"reference execution time per problem (best of {REFERENCE_TRIES} RRTConnect paths, shortened, "
             f"corners blended): p50 {summary['reference_s_p50']:.2f} s"]
    refs = summary.get("reference_s", {})
    if refs:
        lines.append("  " + ", ".join(f"{p} {v:.2f}" for p, v in refs.items()))
    lines.append(f"{'mode':16s} {'reached':>8s} {'ttg_p50':>8s} {'ttg_mean':>8s} {'ttg_p90':>8s} {'moving':>7s} "
                 f"{'waiting':>7s} {'stops':>5s} {'coll':>4s} {'clear_min':>9s} {'/ref':>6s}")
    for m, f in summary["modes"].items():
        lines.append(f"{m:16s} {f['reached_pct']:7.1f}% {f['time_to_goal_s_p50']:7.2f}s {f['time_to_goal_s_mean']:7.2f}s "
                     f"{f['time_to_goal_s_p90']:7.2f}s {f['moving_s_p50']:6.2f}s {f['waiting_s_p50']:6.2f}s "
                     f"{f['stops_per_goal_p50']:5.1f} {f['collisions']:4d} {f['min_clearance_m']:8.3f}m "
                     f"{summary['ratio_to_reference_p50'][m]:5.2f}x")
    for k, v in summary["paired"].items():
        lines.append(f"paired time to goal {k.replace('_vs_', ' / ')}: {v['ratio']:.3f} "
                     f"(90% CI {v['ci90'][0]:.3f}-{v['ci90'][1]:.3f}, {v['runs']} runs)")
    return "\n".join(lines)
