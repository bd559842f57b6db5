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


def _ompl_state(values):
    from ompl import base as ob

    space = ob.RealVectorStateSpace(6)
    st = space.allocState()
    for j, v in enumerate(values):
        st[j] = float(v)
    return space, st


def _edges(rng: np.random.Generator, world: CollisionWorld, n: int, step_rad: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` free edges of about ``step_rad`` between free states (for the per-edge figures)."""
    robot = world.robot
    out = []
    while len(out) < n:
        a = rng.uniform(robot.lower, robot.upper)
        b = np.clip(a + rng.normal(0.0, step_rad / np.sqrt(6), 6), robot.lower, robot.upper)
        if world.motion_valid(a, b, 0.05):
            out.append((a, b))
    return out


def bench_collision_backend(cfg: PlsConfig, backend: str, n_states: int = 20000, seed: int = 0) -> dict:
    """The figures of one backend: µs per state check (single, batch, on uniform and free states),
    per state on free edges checked in one call, the Python callback's share (OMPL state ->
    check), and µs per check inside RRTConnect (wall time / checks on solved problems)."""
    from ...planning import _BatchMotionValidator, _validity_checker

    ccfg = replace(cfg.collision, backend=backend)
    robot = load_robot(cfg.robot)
    scene = bench_scene(seed)
    t_build = time.perf_counter()
    world = CollisionWorld(robot, scene, ccfg)
    t_build = time.perf_counter() - t_build
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, (n_states, 6))
    free = qs[world.valid_batch(qs)]
    world.is_valid(qs[0])  # build the broad-phase structure (or load the kernels) before timing
    single_us = _rate(world.is_valid, qs) * 1e6
    single_free_us = _rate(world.is_valid, free) * 1e6
    out: dict = {"backend": backend, "build_s": t_build}
    if backend == "coal":
        out["exhaustive_us"] = _rate(world.is_valid_exhaustive, qs[: n_states // 4]) * 1e6
        out["exhaustive_free_us"] = _rate(world.is_valid_exhaustive, free[: n_states // 4]) * 1e6
    t0, c0 = time.perf_counter(), time.process_time()
    world.collisions_batch(qs)
    batch_us = (time.perf_counter() - t0) / len(qs) * 1e6
    batch_cpu_us = (time.process_time() - c0) / len(qs) * 1e6
    t0, c0 = time.perf_counter(), time.process_time()
    world.collisions_batch(free)
    batch_free_us = (time.perf_counter() - t0) / max(1, len(free)) * 1e6
    batch_free_cpu_us = (time.process_time() - c0) / max(1, len(free)) * 1e6
    # free edges of ~0.5 rad (10 states at 0.05 rad) and ~2 rad (40 states), one call each
    res = cfg.planning.resolution_rad
    edge = {}
    for step in (0.5, 2.0):
        edges = _edges(np.random.default_rng(seed + 1), world, 300, step)
        n0 = world.counter.states
        t0 = time.perf_counter()
        for a, b in edges:
            world.motion_valid(a, b, res)
        dt = time.perf_counter() - t0
        edge[step] = (dt / max(1, world.counter.states - n0) * 1e6, dt / len(edges) * 1e6)
    # the Python callback: an OMPL state through the validity checker and the motion validator
    from ompl import base as ob

    space, st = _ompl_state(free[0])
    check = _validity_checker(world)
    m = min(len(free), 5000)
    sts = []
    for q in free[:m]:
        s_ = space.allocState()
        for j in range(6):
            s_[j] = float(q[j])
        sts.append(s_)
    callback_us = _rate(check, sts) * 1e6
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(check)
    validator = _BatchMotionValidator(si, world, res)
    short = _edges(np.random.default_rng(seed + 2), world, 300, 0.5)
    pairs = [_ompl_state(a)[1:] + _ompl_state(b)[1:] for a, b in short]
    t0 = time.perf_counter()
    for s1, s2 in pairs:
        validator.checkMotion(s1, s2)
    callback_edge_us = (time.perf_counter() - t0) / len(pairs) * 1e6
    # inside the planner: RRTConnect on feasible problems of this scene
    times, checks = 0.0, 0
    solved = 0
    pcfg = replace(cfg.planning, straight_line_first=False, time_limit_s=1.0)
    prng = np.random.default_rng(seed + 3)
    for _ in range(40):
        sg = sample_start_goal(prng, world)
        if sg is None:
            continue
        r = plan(world, sg.start, sg.goal, pcfg)
        if r.solved:
            solved += 1
            times += r.time_s
            checks += r.checks
    out.update({
        "obstacles": len(scene.obstacles), "other_arms": len(scene.other_arms),
        "pairs_world": world.n_world_pairs, "pairs_self": world.n_self_pairs,
        "single_us": single_us, "single_checks_per_s": 1e6 / single_us,
        "single_free_us": single_free_us, "batch_us": batch_us, "batch_free_us": batch_free_us,
        "batch_cpu_us": batch_cpu_us, "batch_free_cpu_us": batch_free_cpu_us,
        "edge_short_us_per_state": edge[0.5][0], "edge_short_us_per_edge": edge[0.5][1],
        "edge_long_us_per_state": edge[2.0][0], "edge_long_us_per_edge": edge[2.0][1],
        "callback_state_us": callback_us, "callback_edge_us": callback_edge_us,
        "in_planner_us_per_check": times / max(1, checks) * 1e6, "planner_problems_solved": solved,
        "free_fraction": len(free) / len(qs),
    })
    return out


def bench_collision(cfg: PlsConfig, n_states: int = 20000, seed: int = 0, backends: Iterable[str] = ("coal",)) -> dict:
    """Returns and logs the figures of each backend (:func:`bench_collision_backend`), measured
    one after the other in this process; with one backend its figures are at the top level."""
    per = {b: bench_collision_backend(cfg, b, n_states, seed) for b in backends}
    first = next(iter(per.values()))
    out = dict(first)
    out["backends"] = per
    return out


_COLLISION_ROWS = (
    ("single_us", "single state, uniform [us]"), ("single_free_us", "single state, free [us]"),
    ("batch_us", "batch, uniform [us/state]"), ("batch_free_us", "batch, free [us/state]"),
    ("batch_cpu_us", "batch, uniform [CPU us/state]"), ("batch_free_cpu_us", "batch, free [CPU us/state]"),
    ("edge_short_us_per_state", "free edge ~0.5 rad [us/state]"), ("edge_short_us_per_edge", "free edge ~0.5 rad [us/edge]"),
    ("edge_long_us_per_state", "free edge ~2 rad [us/state]"), ("edge_long_us_per_edge", "free edge ~2 rad [us/edge]"),
    ("callback_state_us", "OMPL validity callback [us/state]"), ("callback_edge_us", "OMPL checkMotion ~0.5 rad [us/edge]"),
    ("in_planner_us_per_check", "inside RRTConnect [us/check]"), ("build_s", "world construction [s]"),
)


def format_collision(r: dict) -> str:
    per = r.get("backends") or {r.get("backend", "coal"): r}
    names = list(per)
    first = per[names[0]]
    lines = [machine_line(),
             f"scene: {first['obstacles']} obstacles + {first['other_arms']} other arm; "
             f"{first['pairs_world']} robot-world pairs, {first['pairs_self']} self pairs; "
             f"{100 * first['free_fraction']:.0f}% of uniform states free"]
    head = f"{'':38s}" + "".join(f"{n:>10s}" for n in names)
    if "coal" in per and len(names) > 1:
        head += "   coal / " + ", ".join(n for n in names if n != "coal")
    lines.append(head)
    for key, text in _COLLISION_ROWS:
        row = f"{text:38s}" + "".join(f"{per[n][key]:10.3f}" for n in names)
        if "coal" in per and len(names) > 1:
            row += "   " + ", ".join(f"{per['coal'][key] / per[n][key]:.1f}x" for n in names if n != "coal" and per[n][key])
        lines.append(row)
    if "coal" in per:
        c = per["coal"]
        lines.append(f"coal, every pair (no broad phase): {c['exhaustive_us']:.1f} us/check (uniform) | "
                     f"{c['exhaustive_free_us']:.1f} us (free); broad phase {c['exhaustive_free_us'] / c['single_free_us']:.2f}x faster")
    lines.append(f"inside RRTConnect: wall time / checks over {first['planner_problems_solved']} solved problems, "
                 "all overheads included")
    return "\n".join(lines)


def _stats(times: list[float]) -> dict:
    a = np.asarray(times, dtype=float)
    if a.size == 0:
        return {"n": 0, "median_s": math.nan, "p95_s": math.nan, "le_0.05": math.nan, "mean_s": math.nan}
    return {"n": int(a.size), "median_s": float(np.median(a)), "p95_s": float(np.percentile(a, 95)),
            "le_0.05": float(np.mean(a <= 0.05)), "mean_s": float(a.mean())}


PLAN_MODES = ("full_range", "range_shaped")


def bench_plan(problems: Iterable[Problem], cfg: PlsConfig, runs: int = 3, backends: Iterable[str] | None = None,
               modes: Iterable[str] = PLAN_MODES) -> dict:
    """RRTConnect on every valid problem, ``runs`` times, per mode (with and without range
    shaping) and per collision backend (default: the config's), interleaved per problem so all
    see the same machine load. Timeouts count at the budget. Figures per ``backend:mode`` (and,
    for the first backend, per mode)."""
    robot = load_robot(cfg.robot)
    backends = list(backends) if backends else [cfg.collision.backend]
    modes = list(modes)
    keys = [(bk, m) for bk in backends for m in modes]
    rows = {k: [] for k in keys}
    checks = {k: [] for k in keys}
    solved = {k: 0 for k in keys}
    invalid = []
    n = 0
    for prob in problems:
        worlds = {bk: CollisionWorld(robot, prob.scene, replace(cfg.collision, backend=bk)) for bk in backends}
        v = validate_problem(worlds[backends[0]], prob)
        if not v.ok:
            invalid.append(v.reason)
            continue
        n += 1
        for _ in range(runs):
            for bk, mode in keys:
                shaping = cfg.range_shaping if mode == "range_shaped" else None
                res = plan(worlds[bk], prob.start, prob.goal, cfg.planning, shaping=shaping)
                rows[(bk, mode)].append(res.time_s)
                checks[(bk, mode)].append(res.checks)
                solved[(bk, mode)] += int(res.solved)
    out = {"problems": n, "runs": runs, "invalid": invalid, "backends": backends, "modes": modes}
    for k in keys:
        t = np.asarray(rows[k], dtype=float)
        fig = {**_stats(rows[k]), "solved": solved[k] / max(1, len(rows[k])),
               "mean_checks": float(np.mean(checks[k])) if checks[k] else math.nan,
               "checks_per_s": float(np.sum(checks[k]) / t.sum()) if t.size and t.sum() > 0 else math.nan}
        out[f"{k[0]}:{k[1]}"] = fig
        if k[0] == backends[0]:
            out[k[1]] = fig
    return out


def format_plan(r: dict) -> str:
    backends = r.get("backends", ["coal"])
    modes = r.get("modes", list(PLAN_MODES))
    lines = [machine_line(), f"{r['problems']} problems x {r['runs']} runs"
             + (f"; {len(r['invalid'])} invalid problems left out" if r["invalid"] else "")]
    lines.append(f"{'':24s} {'solved':>7s} {'median_s':>9s} {'p95_s':>8s} {'<=0.05s':>8s} {'mean_s':>8s} "
                 f"{'checks':>8s} {'checks/s':>9s}")
    for bk in backends:
        for mode in modes:
            s = r[f"{bk}:{mode}"]
            lines.append(f"{bk + ' ' + mode:24s} {100 * s['solved']:6.1f}% {s['median_s']:9.4f} {s['p95_s']:8.4f} "
                         f"{100 * s['le_0.05']:7.1f}% {s['mean_s']:8.4f} {s['mean_checks']:8.0f} {s['checks_per_s']:9.0f}")
    if set(PLAN_MODES) <= set(modes):
        for bk in backends:
            a, b = r[f"{bk}:full_range"], r[f"{bk}:range_shaped"]
            if b["mean_s"] and not math.isnan(b["mean_s"]):
                lines.append(f"range shaping ({bk}): mean time {a['mean_s'] / b['mean_s']:.2f}x, "
                             f"median {a['median_s'] / b['median_s']:.2f}x, checks {a['mean_checks'] / b['mean_checks']:.2f}x "
                             f"(full range / shaped)")
    if "coal" in backends and len(backends) > 1:
        for bk in backends:
            if bk == "coal":
                continue
            for mode in modes:
                c, f = r[f"coal:{mode}"], r[f"{bk}:{mode}"]
                lines.append(f"{bk} / coal, {mode}: median {f['median_s'] / c['median_s']:.3f}x, "
                             f"p95 {f['p95_s'] / c['p95_s']:.3f}x, mean {f['mean_s'] / c['mean_s']:.3f}x, "
                             f"checks/s {f['checks_per_s'] / c['checks_per_s']:.2f}x, "
                             f"solved {100 * f['solved']:.1f}% vs {100 * c['solved']:.1f}%")
    return "\n".join(lines)




