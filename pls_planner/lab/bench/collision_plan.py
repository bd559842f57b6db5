"""Benchmarks that print numbers and ratios against a baseline measured in the same run.

- :func:`bench_collision`: state checks per second for the UR10e with 10 obstacles and one
  other arm (single states, pooled batches, and the cost per check inside RRTConnect).
- :func:`bench_plan`: RRTConnect on a problem file with and without range shaping.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import replace
from typing import Iterable

import numpy as np

from ...collision import CollisionWorld, validate_problem
from ...config import PlsConfig
from ...planning import plan
from ...robots import load_robot
from ...scene import OtherArm, Problem, Scene
from ..data.scene_families import bench_scene, sample_start_goal

log = logging.getLogger(__name__)


def machine_line() -> str:
    return f"machine: {os.cpu_count()} cores (affinity {len(os.sched_getaffinity(0))}), numpy {np.__version__}"


def _rate(fn, items) -> float:
    t0 = time.perf_counter()
    for it in items:
        fn(it)
    return (time.perf_counter() - t0) / max(1, len(items))


def bench_collision(cfg: PlsConfig, n_states: int = 20000, seed: int = 0) -> dict:
    """Returns and logs: µs per state check (single, pooled batch), on uniform and on free
    states, and µs per check inside RRTConnect (wall time / checks on solved problems)."""
    robot = load_robot(cfg.robot)
    scene = bench_scene(seed)
    world = CollisionWorld(robot, scene, cfg.collision)
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, (n_states, 6))
    free = qs[world.valid_batch(qs)]
    world.is_valid(qs[0])  # build the broad-phase structure before timing
    single_us = _rate(world.is_valid, qs) * 1e6
    single_free_us = _rate(world.is_valid, free) * 1e6
    exhaustive_us = _rate(world.is_valid_exhaustive, qs[: n_states // 4]) * 1e6
    exhaustive_free_us = _rate(world.is_valid_exhaustive, free[: n_states // 4]) * 1e6
    t0 = time.perf_counter()
    world.collisions_batch(qs)
    batch_us = (time.perf_counter() - t0) / len(qs) * 1e6
    t0 = time.perf_counter()
    world.collisions_batch(free)
    batch_free_us = (time.perf_counter() - t0) / max(1, len(free)) * 1e6
    # inside the planner: RRTConnect on feasible problems of this scene
    times, checks = 0.0, 0
    solved = 0
    pcfg = replace(cfg.planning, straight_line_first=False, time_limit_s=1.0)
    for _ in range(40):
        sg = sample_start_goal(rng, world)
        if sg is None:
            continue
        res = plan(world, sg.start, sg.goal, pcfg)
        if res.solved:
            solved += 1
            times += res.time_s
            checks += res.checks
    in_planner_us = times / max(1, checks) * 1e6
    out = {
        "obstacles": len(scene.obstacles), "other_arms": len(scene.other_arms),
        "pairs_world": world.n_world_pairs, "pairs_self": world.n_self_pairs,
        "single_us": single_us, "single_checks_per_s": 1e6 / single_us,
        "single_free_us": single_free_us, "exhaustive_us": exhaustive_us, "exhaustive_free_us": exhaustive_free_us,
        "batch_us": batch_us, "batch_free_us": batch_free_us,
        "in_planner_us_per_check": in_planner_us, "planner_problems_solved": solved,
        "free_fraction": len(free) / len(qs),
    }
    return out


def format_collision(r: dict) -> str:
    lines = [machine_line(),
             f"scene: {r['obstacles']} obstacles + {r['other_arms']} other arm; "
             f"{r['pairs_world']} robot-world pairs, {r['pairs_self']} self pairs; "
             f"{100 * r['free_fraction']:.0f}% of uniform states free",
             f"single state, broad phase : {r['single_us']:6.1f} us/check = {1e3 / r['single_us']:5.1f}k checks/s (uniform states)"
             f" | {r['single_free_us']:5.1f} us = {1e3 / r['single_free_us']:5.1f}k/s (free states)",
             f"single state, every pair  : {r['exhaustive_us']:6.1f} us/check (uniform) | {r['exhaustive_free_us']:5.1f} us (free)"
             f"   baseline: broad phase is {r['exhaustive_free_us'] / r['single_free_us']:.2f}x faster on free states",
             f"pooled batch, 1 thread    : {r['batch_us']:6.1f} us/state (uniform) | {r['batch_free_us']:5.1f} us (free)"
             f" = {r['single_free_us'] / r['batch_free_us']:.2f}x faster than single",
             f"inside RRTConnect         : {r['in_planner_us_per_check']:6.1f} us/check (wall time / checks over "
             f"{r['planner_problems_solved']} solved problems, all overheads included)"]
    return "\n".join(lines)


def _stats(times: list[float]) -> dict:
    a = np.asarray(times, dtype=float)
    if a.size == 0:
        return {"n": 0, "median_s": math.nan, "p95_s": math.nan, "le_0.05": math.nan, "mean_s": math.nan}
    return {"n": int(a.size), "median_s": float(np.median(a)), "p95_s": float(np.percentile(a, 95)),
            "le_0.05": float(np.mean(a <= 0.05)), "mean_s": float(a.mean())}


def bench_plan(problems: Iterable[Problem], cfg: PlsConfig, runs: int = 3) -> dict:
    """RRTConnect on every valid problem, ``runs`` times, with and without range shaping,
    interleaved per problem so both see the same machine load. Timeouts count at the budget."""
    robot = load_robot(cfg.robot)
    rows = {"full_range": [], "range_shaped": []}
    checks = {"full_range": [], "range_shaped": []}
    solved = {"full_range": 0, "range_shaped": 0}
    invalid = []
    n = 0
    for prob in problems:
        world = CollisionWorld(robot, prob.scene, cfg.collision)
        v = validate_problem(world, prob)
        if not v.ok:
            invalid.append(v.reason)
            continue
        n += 1
        for _ in range(runs):
            for key, shaping in (("full_range", None), ("range_shaped", cfg.range_shaping)):
                res = plan(world, prob.start, prob.goal, cfg.planning, shaping=shaping)
                rows[key].append(res.time_s)
                checks[key].append(res.checks)
                solved[key] += int(res.solved)
    out = {"problems": n, "runs": runs, "invalid": invalid}
    for key in rows:
        out[key] = {**_stats(rows[key]), "solved": solved[key] / max(1, len(rows[key])),
                    "mean_checks": float(np.mean(checks[key])) if checks[key] else math.nan}
    return out


def format_plan(r: dict) -> str:
    lines = [machine_line(), f"{r['problems']} problems x {r['runs']} runs"
             + (f"; {len(r['invalid'])} invalid problems left out" if r["invalid"] else "")]
    lines.append(f"{'':14s} {'solved':>7s} {'median_s':>9s} {'p95_s':>8s} {'<=0.05s':>8s} {'mean_s':>8s} {'checks':>8s}")
    for key in ("full_range", "range_shaped"):
        s = r[key]
        lines.append(f"{key:14s} {100 * s['solved']:6.1f}% {s['median_s']:9.4f} {s['p95_s']:8.4f} "
                     f"{100 * s['le_0.05']:7.1f}% {s['mean_s']:8.4f} {s['mean_checks']:8.0f}")
    a, b = r["full_range"], r["range_shaped"]
    if b["mean_s"] and not math.isnan(b["mean_s"]):
        lines.append(f"range shaping: mean time {a['mean_s'] / b['mean_s']:.2f}x, "
                     f"median {a['median_s'] / b['median_s']:.2f}x, checks {a['mean_checks'] / b['mean_checks']:.2f}x "
                     f"(full range / shaped)")
    return "\n".join(lines)



