"""``pls bench trajectory``: what shortening and corner blending save in execution time.

Per problem: one range-shaped RRTConnect path with a generous budget, then the execution time of
its time parameterization

- ``raw``: the planner's path, at rest at every corner (the node's segments before blending);
- ``skipped``: after greedy vertex skipping (:func:`planning.skip_vertices`), at rest;
- ``shortened``: after :func:`shortening.shorten`, at rest;
- ``blended``: the shortened path with its corners blended (``trajectory.blend_tolerance_rad``),
  every sample checked against the problem's scene;

and the velocity-only lower bound along the shortened path, the blends' largest deviation, the
states of the blended trajectories found in collision by an independent check (the returned
samples and the straight lines between them at the planning resolution), and the compute time
of shortening and of each parameterization. Ratios are against ``raw`` of the same problem.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from ..collision import CollisionWorld
from ..config import PlsConfig
from ..planning import densify, plan, skip_vertices
from ..robot import Robot
from ..scene import Problem
from ..shortening import shorten_report
from ..trajectory import max_deviation_from_path, time_parameterize, velocity_bound_s

__all__ = ["bench_trajectory", "format_trajectory", "VARIANTS"]

VARIANTS = ("raw", "skipped", "shortened", "blended")


def _collisions(world: CollisionWorld, positions: np.ndarray, resolution_rad: float) -> int:
    """States in collision on the polyline through the samples, at ``resolution_rad``."""
    return int(np.sum(~world.valid_batch(densify(positions, resolution_rad))))


def bench_trajectory(problems: list[Problem], cfg: PlsConfig, *, plan_time_s: float = 5.0,
                     shorten_time_s: float = 0.05, max_shortcuts: int = 100, seed: int = 0,
                     progress: bool = True) -> dict:
    """Figures per problem and medians (module docstring)."""
    robot = Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix)
    vlim = robot.velocity_limits
    res = cfg.planning.resolution_rad
    tcfg = cfg.trajectory
    rest_cfg = replace(tcfg, blend_tolerance_rad=0.0)
    pcfg = replace(cfg.planning, seed=seed or cfg.planning.seed)
    rows = []
    for i, prob in enumerate(tqdm(problems, desc="trajectory", unit="problem", disable=not progress)):
        world = CollisionWorld(robot, prob.scene, cfg.collision)
        pr = plan(world, prob.start, prob.goal, pcfg, shaping=cfg.range_shaping, time_limit_s=plan_time_s)
        if not pr.solved:
            rows.append({"id": prob.id, "solved": False})
            continue
        rng = np.random.default_rng(seed + i)
        t0 = time.perf_counter()
        skipped = skip_vertices(world, pr.path, res)
        skip_s = time.perf_counter() - t0
        sr = shorten_report(world, pr.path, res, shorten_time_s, rng, max_shortcuts=max_shortcuts)
        row = {"id": prob.id, "solved": True, "plan_s": pr.time_s, "waypoints": {}, "length_rad": {},
               "execution_s": {}, "parameterize_s": {}, "skip_s": skip_s, "shorten_s": sr.time_s,
               "shortcuts_taken": sr.taken, "shortcuts_tried": sr.tried}
        for name, path, tc, valid in (("raw", pr.path, rest_cfg, None), ("skipped", skipped, rest_cfg, None),
                                      ("shortened", sr.path, rest_cfg, None),
                                      ("blended", sr.path, tcfg, world.valid_batch)):
            t0 = time.perf_counter()
            traj = time_parameterize(path, vlim, tc, valid=valid, resolution_rad=res)
            row["parameterize_s"][name] = time.perf_counter() - t0
            row["execution_s"][name] = traj.duration_s
            row["waypoints"][name] = len(path)
            row["length_rad"][name] = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
            if name == "blended":
                row["deviation_rad"] = max_deviation_from_path(traj, path)
                row["corners"], row["stops"] = traj.corners, traj.stops
                row["checked_states"] = traj.checked_states
                row["collisions"] = _collisions(world, traj.positions, res)
        row["velocity_bound_s"] = velocity_bound_s(sr.path, vlim)
        rows.append(row)
    return {"problems": len(problems), "rows": rows, "summary": _summary(rows),
            "settings": {"plan_time_s": plan_time_s, "shorten_time_s": shorten_time_s, "max_shortcuts": max_shortcuts,
                         "blend_tolerance_rad": tcfg.blend_tolerance_rad, "seed": seed}}


def _med(xs) -> float:
    return float(np.median(xs)) if len(xs) else float("nan")


def _summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r.get("solved")]
    s: dict = {"solved": len(ok)}
    if not ok:
        return s
    for v in VARIANTS:
        s[v] = {"execution_s_p50": _med([r["execution_s"][v] for r in ok]),
                "ratio_to_raw_p50": _med([r["execution_s"][v] / r["execution_s"]["raw"] for r in ok]),
                "waypoints_p50": _med([r["waypoints"][v] for r in ok]),
                "length_rad_p50": _med([r["length_rad"][v] for r in ok]),
                "parameterize_ms_p50": 1e3 * _med([r["parameterize_s"][v] for r in ok]),
                "parameterize_ms_max": 1e3 * max(r["parameterize_s"][v] for r in ok)}
    s["velocity_bound"] = {"execution_s_p50": _med([r["velocity_bound_s"] for r in ok]),
                           "ratio_to_raw_p50": _med([r["velocity_bound_s"] / r["execution_s"]["raw"] for r in ok])}
    s["blended_vs_shortened_p50"] = _med([r["execution_s"]["blended"] / r["execution_s"]["shortened"] for r in ok])
    s["blended_vs_bound_p50"] = _med([r["execution_s"]["blended"] / r["velocity_bound_s"] for r in ok])
    s["plan_ms_p50"] = 1e3 * _med([r["plan_s"] for r in ok])
    s["skip_ms_p50"] = 1e3 * _med([r["skip_s"] for r in ok])
    s["shorten_ms_p50"] = 1e3 * _med([r["shorten_s"] for r in ok])
    s["shorten_ms_max"] = 1e3 * max(r["shorten_s"] for r in ok)
    s["deviation_rad_max"] = max(r["deviation_rad"] for r in ok)
    s["corners"] = int(sum(r["corners"] for r in ok))
    s["stops"] = int(sum(r["stops"] for r in ok))
    s["collisions"] = int(sum(r["collisions"] for r in ok))
    return s


def format_trajectory(r: dict) -> str:
    s = r["summary"]
    st = r["settings"]
    lines = [f"{s['solved']} of {r['problems']} problems planned (range-shaped RRTConnect, {st['plan_time_s']:g} s "
             f"budget, median {s.get('plan_ms_p50', float('nan')):.0f} ms); shortening budget "
             f"{1e3 * st['shorten_time_s']:.0f} ms / {st['max_shortcuts']} shortcuts; blend tolerance "
             f"{st['blend_tolerance_rad']:g} rad"]
    if not s["solved"]:
        return "\n".join(lines)
    lines.append(f"{'variant':<16}{'exec s p50':>11}{'x raw p50':>10}{'waypts':>8}{'len rad':>9}"
                 f"{'param ms p50':>13}{'max':>8}")
    for v in VARIANTS:
        x = s[v]
        lines.append(f"{v:<16}{x['execution_s_p50']:>11.2f}{x['ratio_to_raw_p50']:>10.2f}{x['waypoints_p50']:>8.0f}"
                     f"{x['length_rad_p50']:>9.2f}{x['parameterize_ms_p50']:>13.1f}{x['parameterize_ms_max']:>8.1f}")
    vb = s["velocity_bound"]
    lines.append(f"{'velocity bound':<16}{vb['execution_s_p50']:>11.2f}{vb['ratio_to_raw_p50']:>10.2f}")
    lines.append(f"blended / shortened p50 {s['blended_vs_shortened_p50']:.2f}; blended / velocity bound p50 "
                 f"{s['blended_vs_bound_p50']:.2f}")
    lines.append(f"shortening: vertex skipping {s['skip_ms_p50']:.1f} ms p50; skipping + shortcuts "
                 f"{s['shorten_ms_p50']:.1f} ms p50, {s['shorten_ms_max']:.1f} ms max")
    lines.append(f"blends: {s['corners'] - s['stops']} of {s['corners']} corners blended, largest deviation "
                 f"{s['deviation_rad_max']:.3f} rad; states in collision (independent check): {s['collisions']}")
    return "\n".join(lines)
