"""``pls bench two-arm``: the node's cycle (:class:`PlannerCore`) in closed loop on randomized
two-arm scenarios (paper IV-B), PLS against the RRTConnect fallback, without ROS.

Run ``i`` uses scenario seed ``seed + i`` (:func:`scenario.random_scenario`: our start and goal,
the other arm's sweep, its speed and timing); every mode runs the same scenarios, interleaved
per run so that they see the same machine load. Each run is
:func:`closed_loop.run_closed_loop_simulated`: simulated time that skips the waiting between
cycles but not the cycles' compute time (see that module). Per run: goal reached, time to goal
(from the goal message to the first recorded state within the goal tolerance), collisions of
our arm with the table and the other arm's actual motion at every recorded state (every 4 ms,
no padding), the smallest clearance to the other arm, and every cycle's compute time
(``perf_counter`` inside :meth:`PlannerCore.cycle`).

Writes ``OUT/summary.json``, ``OUT/runs.csv`` (one row per run and mode), ``OUT/cycles.csv``
(every cycle) and ``OUT/two_arm.png`` (cycle time CDFs, time to goal).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...config import PlsConfig, read_parameters
from ...robot import Robot
from ...sim.closed_loop import SimClock, collisions_over_time, run_closed_loop_simulated
from ...replan.cycle import PlannerCore
from ...replan.settings import NodeSettings, flatten, settings_from
from ...sim import scenario as sc

__all__ = ["MODES", "bench_two_arm", "run_scenario", "format_two_arm", "node_settings", "load_model"]

log = logging.getLogger(__name__)
CORE_LOG = logging.getLogger("pls_planner.two_arm.core")  # the cores' own messages (holds, replans)
MODES = ("pls", "rrtconnect")
STOP = "-stop"  # a mode's suffix: the cycle that stops at every corner and subgoal (see :func:`stop_and_go`)


def stop_and_go(settings: NodeSettings) -> NodeSettings:
    """``settings`` with the stop-and-go cycle: no shortening, a stop at every corner, each step
    planned only once the arm rests, one plan budget per cycle."""
    return replace(settings, shorten_segments=False, blend_corners=False, plan_ahead_s=0.0,
                   wait_budget_max_s=settings.plan_budget_s)
GOAL_TOL_RAD = 0.011  # the demo's: goal_tolerance_rad plus the follower's interpolation


def node_settings(config: str | None = None) -> NodeSettings:
    """The ``node:`` block of the parameter file as :class:`NodeSettings` (as the node reads it)."""
    return settings_from(flatten({"node": read_parameters(config).get("node", {})}))


def load_model(cfg: PlsConfig) -> Any:
    """The model of ``cfg.pls.model_dir``, loaded by the front door."""
    from ...planner import Planner

    return Planner.from_config(cfg).model


def run_scenario(scn: sc.TwoArmScenario, robot: Robot, cfg: PlsConfig, settings: NodeSettings, model: Any,
                 mode: str, duration_s: float = 30.0) -> tuple[dict[str, Any], list[tuple[float, bool]]]:
    """One closed-loop run of ``scn`` in ``mode`` ('pls' | 'rrtconnect'). Returns the run's row and
    its cycles as (cycle_s, planned)."""
    base = mode.removesuffix(STOP)
    if base not in MODES:
        raise ValueError(f"mode must be one of {MODES} (each also with {STOP!r}), got {mode!r}")
    s = replace(settings, fallback_rrtconnect=(base == "rrtconnect"), seed=int(scn.seed) % (2**31 - 1),
                other_arm_base_pose=tuple(sc.OTHER_BASE_POSE), other_arm_enabled=True)
    if mode.endswith(STOP):
        s = stop_and_go(s)
    clock = SimClock()
    core = PlannerCore(robot, cfg, s, (sc.TABLE,), model=model if base == "pls" else None, clock=clock,
                       logger=CORE_LOG)
    t_wall = time.perf_counter()
    lg = run_closed_loop_simulated(core, scn.start, scn.goal, scn.script, duration_s, goal_at_s=scn.goal_at_s,
                                   settle_s=0.5)
    wall_s = time.perf_counter() - t_wall
    times = np.asarray(lg.times)
    own = np.asarray(lg.own_q)
    other = np.asarray(lg.other_q)
    ev = collisions_over_time(robot, (sc.TABLE,), times, own, other, clearance_every=5)
    err = np.max(np.abs(own - scn.goal), axis=1)
    near = np.flatnonzero((err <= GOAL_TOL_RAD) & (times >= scn.goal_at_s))
    reached = bool(core.goal_reached and len(near) and err[-1] <= GOAL_TOL_RAD)
    cyc = np.asarray(lg.cycle_s) * 1e3
    row = {
        "seed": scn.seed, "mode": mode, "reached_goal": reached,
        "time_to_goal_s": round(float(times[near[0]] - scn.goal_at_s), 3) if reached else math.nan,
        "collision_samples": int(ev["collisions"]),
        "collision_events": _events(robot, times, own, other) if ev["collisions"] else 0,
        "min_clearance_other_m": round(ev["min_clearance_other_m"], 4),
        "min_clearance_m": round(ev["min_clearance_m"], 4),
        "cycles": len(cyc), "planning_cycles": int(sum(lg.cycle_planned)),
        "cycle_ms_p50": round(float(np.percentile(cyc, 50)), 2), "cycle_ms_p95": round(float(np.percentile(cyc, 95)), 2),
        "cycle_ms_max": round(float(cyc.max()), 2),
        "segments": len(lg.segments), "holds": len(lg.holds), "sim_s": round(float(times[-1]), 2),
        "wall_s": round(wall_s, 2), "other_t0_s": round(scn.script.t0_s, 2),
        "other_duration_s": round(scn.script.duration_s, 2), "last_message": lg.messages[-1] if lg.messages else "",
    }
    return row, list(zip(lg.cycle_s, lg.cycle_planned))


def _events(robot: Robot, times: np.ndarray, own: np.ndarray, other: np.ndarray) -> int:
    """Contact events (onsets of collision, table or other arm, no padding)."""
    from ...collision import CollisionWorld
    from ...config import CollisionConfig
    from ...scene import OtherArm, Scene

    w = CollisionWorld(robot, Scene((sc.TABLE,), (OtherArm(sc.OTHER_BASE_POSE, tuple(other[0])),)),
                       CollisionConfig(padding_m=0.0, backend="coal"))
    hits = np.zeros(len(times), dtype=bool)
    for k, (qa, qb) in enumerate(zip(own, other)):
        w.set_other_arm_q(0, qb)
        hits[k] = w.collides(qa)
    return int(np.sum(hits[1:] & ~hits[:-1]) + hits[0])


def _pct(a: Sequence[float], q: float) -> float:
    a = np.asarray([x for x in a if math.isfinite(x)], dtype=float)
    return float(np.percentile(a, q)) if a.size else math.nan


def _mode_summary(rows: list[dict], cycles: list[tuple[float, bool]]) -> dict[str, Any]:
    ms = np.asarray([c for c, _p in cycles]) * 1e3
    planned = np.asarray([c for c, p in cycles if p]) * 1e3
    ttg = [r["time_to_goal_s"] for r in rows if r["reached_goal"]]
    clear = [r["min_clearance_other_m"] for r in rows]
    return {
        "runs": len(rows),
        "goals_reached_pct": round(100.0 * sum(r["reached_goal"] for r in rows) / max(1, len(rows)), 1),
        "runs_with_collision": sum(r["collision_samples"] > 0 for r in rows),
        "collision_events": int(sum(r["collision_events"] for r in rows)),
        "collision_samples": int(sum(r["collision_samples"] for r in rows)),
        "time_to_goal_s_p50": round(_pct(ttg, 50), 2), "time_to_goal_s_p95": round(_pct(ttg, 95), 2),
        "min_clearance_other_m": round(float(min(clear)), 4) if clear else math.nan,
        "min_clearance_other_m_p5": round(_pct(clear, 5), 4),
        "cycles": int(ms.size), "cycle_ms_p50": round(_pct(ms, 50), 2), "cycle_ms_p95": round(_pct(ms, 95), 2),
        "cycle_ms_p99": round(_pct(ms, 99), 2), "cycle_ms_max": round(float(ms.max()), 2) if ms.size else math.nan,
        "cycles_over_period_pct": None,
        "planning_cycles": int(planned.size), "planning_cycle_ms_p50": round(_pct(planned, 50), 2),
        "planning_cycle_ms_p95": round(_pct(planned, 95), 2),
        "failed_seeds": [r["seed"] for r in rows if not r["reached_goal"] or r["collision_samples"]],
    }


def bench_two_arm(runs: int, seed: int, cfg: PlsConfig, settings: NodeSettings, modes: Sequence[str] = MODES,
                  out: str | Path | None = None, model: Any = None, duration_s: float = 30.0,
                  progress: bool = True) -> dict[str, Any]:
    """Run ``runs`` scenarios (seeds ``seed`` .. ``seed + runs - 1``) in every mode of ``modes``;
    returns the summary ({'modes': {mode: figures}, ...}) and writes it, the per-run CSV, the
    cycle CSV and the plot into ``out`` when given. ``model``: a loaded model or a model
    directory (None: ``pls.model_dir`` when a mode is ``pls``)."""
    from tqdm import tqdm

    from ...planner import Planner

    front = Planner.from_config(cfg, model=model if model is not None
                                else any(m.removesuffix(STOP) == "pls" for m in modes))
    robot, model = front.robot, front.model
    rows: dict[str, list[dict]] = {m: [] for m in modes}
    cycles: dict[str, list[tuple[float, bool]]] = {m: [] for m in modes}
    t0 = time.perf_counter()
    bar = tqdm(range(seed, seed + runs), desc="two-arm runs", unit="run", disable=not progress)
    for s in bar:
        scn = sc.random_scenario(s, robot, trajectory_cfg=cfg.trajectory)
        for m in modes:
            row, cyc = run_scenario(scn, robot, cfg, settings, model, m, duration_s)
            row.update({k: v for k, v in scn.describe().items() if k in ("start", "goal")})
            rows[m].append(row)
            cycles[m].extend(cyc)
        bar.set_postfix({m: f"{sum(r['reached_goal'] for r in rows[m])}/{len(rows[m])}" for m in modes})
    summary: dict[str, Any] = {
        "runs": runs, "seed": seed, "modes": {}, "wall_s": round(time.perf_counter() - t0, 1),
        "cycle_period_s": settings.cycle_period_s, "plan_budget_s": getattr(settings, "plan_budget_s", None),
        "clock": "simulated: idle time between cycles skipped, compute time at the wall-clock rate",
        "machine": _machine(),
    }
    for m in modes:
        s_m = _mode_summary(rows[m], cycles[m])
        ms = np.asarray([c for c, _p in cycles[m]])
        s_m["cycles_over_period_pct"] = round(100.0 * float(np.mean(ms > settings.cycle_period_s)), 2) if ms.size else None
        summary["modes"][m] = s_m
    if out is not None:
        write_outputs(Path(out), summary, rows, cycles)
    return summary


def _machine() -> str:
    import os

    return f"{os.cpu_count()} cores (affinity {len(os.sched_getaffinity(0))})"


def write_outputs(out: Path, summary: dict, rows: dict[str, list[dict]], cycles: dict[str, list]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    all_rows = [r for m in rows for r in rows[m]]
    if all_rows:
        keys = list(all_rows[0].keys())
        with open(out / "runs.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            for r in all_rows:
                w.writerow({k: (json.dumps(v) if isinstance(v, list) else v) for k, v in r.items()})
    with open(out / "cycles.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["mode", "cycle_ms", "planned"])
        for m, cyc in cycles.items():
            for c, p in cyc:
                w.writerow([m, round(c * 1e3, 3), int(p)])
    plot(out / "two_arm.png", summary, rows, cycles)
    summary["outputs"] = [str(out / n) for n in ("summary.json", "runs.csv", "cycles.csv", "two_arm.png")]


def plot(png: Path, summary: dict, rows: dict[str, list[dict]], cycles: dict[str, list]) -> None:
    """Left: CDF of the cycle time per mode (all cycles, and planning cycles), log x, with the
    30 ms target and the cycle period; right: time to goal per mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {"pls": "#1f77b4", "rrtconnect": "#d62728"}
    for m, cyc in cycles.items():
        for planned_only, ls in ((False, "-"), (True, ":")):
            ms = np.sort([c * 1e3 for c, p in cyc if p or not planned_only])
            if ms.size:
                ax.plot(ms, np.arange(1, ms.size + 1) / ms.size, ls, color=colors.get(m), drawstyle="steps-post",
                        label=f"{m}: {'planning cycles' if planned_only else 'all cycles'} (n={ms.size})")
    ax.axvline(30.0, color="k", lw=0.8, ls="--", label="target p95 30 ms")
    ax.axhline(0.95, color="gray", lw=0.6)
    ax.axvline(summary["cycle_period_s"] * 1e3, color="gray", lw=0.8, ls="-.", label="cycle period")
    ax.set_xscale("log")
    ax.set_xlabel("cycle compute time [ms]")
    ax.set_ylabel("fraction of cycles")
    ax.set_title("cycle time CDF")
    ax.legend(fontsize=7, loc="lower right")
    data, labels = [], []
    for m, rs in rows.items():
        t = [r["time_to_goal_s"] for r in rs if r["reached_goal"]]
        data.append(t if t else [math.nan])
        f = summary["modes"][m]
        labels.append(f"{m}\nreached {f['goals_reached_pct']:.0f}%, collisions {f['runs_with_collision']}")
    bx.boxplot(data, showfliers=True)
    bx.set_xticks(range(1, len(labels) + 1), labels)
    for i, d in enumerate(data, start=1):
        bx.plot(np.full(len(d), i) + np.random.default_rng(i).uniform(-0.12, 0.12, len(d)), d, ".", alpha=0.35,
                color="k", ms=3)
    bx.set_ylabel("time to goal [s]")
    bx.set_title(f"{summary['runs']} randomized two-arm runs, seeds {summary['seed']}..{summary['seed'] + summary['runs'] - 1}")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def format_two_arm(summary: dict) -> str:
    """The table that ``pls bench two-arm`` prints, with ratios against the RRTConnect baseline."""
    lines = [f"machine: {summary['machine']}; {summary['runs']} runs, seeds {summary['seed']}.."
             f"{summary['seed'] + summary['runs'] - 1}; cycle period {summary['cycle_period_s'] * 1e3:.0f} ms, "
             f"plan budget {summary['plan_budget_s']} s; clock: {summary['clock']}",
             f"{'mode':11s} {'reached':>8s} {'coll.runs':>9s} {'events':>6s} {'ttg_p50':>8s} {'ttg_p95':>8s} "
             f"{'clear_min':>9s} {'cyc_p50':>8s} {'cyc_p95':>8s} {'cyc_p99':>8s} {'cyc_max':>8s} {'>period':>7s} "
             f"{'plan_p95':>8s}"]
    for m, f in summary["modes"].items():
        lines.append(f"{m:11s} {f['goals_reached_pct']:7.1f}% {f['runs_with_collision']:9d} {f['collision_events']:6d} "
                     f"{f['time_to_goal_s_p50']:7.2f}s {f['time_to_goal_s_p95']:7.2f}s {f['min_clearance_other_m']:8.3f}m "
                     f"{f['cycle_ms_p50']:6.1f}ms {f['cycle_ms_p95']:6.1f}ms {f['cycle_ms_p99']:6.1f}ms "
                     f"{f['cycle_ms_max']:6.1f}ms {f['cycles_over_period_pct']:6.2f}% {f['planning_cycle_ms_p95']:6.1f}ms")
    modes = summary["modes"]
    if "pls" in modes and "rrtconnect" in modes:
        a, b = modes["pls"], modes["rrtconnect"]
        lines.append(f"pls / rrtconnect: cycle p95 {_ratio(a['cycle_ms_p95'], b['cycle_ms_p95'])}, "
                     f"cycle max {_ratio(a['cycle_ms_max'], b['cycle_ms_max'])}, "
                     f"time to goal p50 {_ratio(a['time_to_goal_s_p50'], b['time_to_goal_s_p50'])}")
    for m in modes:
        if m + STOP in modes:
            a, b = modes[m], modes[m + STOP]
            lines.append(f"{m} / {m}{STOP}: time to goal p50 {_ratio(a['time_to_goal_s_p50'], b['time_to_goal_s_p50'])}")
    for m, f in modes.items():
        if f["failed_seeds"]:
            lines.append(f"{m}: not reached or collided: seeds {f['failed_seeds']}")
    lines.append("targets: cycle p95 <= 30 ms, 0 collisions, >= 98% goals reached")
    return "\n".join(lines)


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}x" if b and math.isfinite(a) and math.isfinite(b) else "n/a"
