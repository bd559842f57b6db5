"""``pls bench trajectory``: what shortening and corner blending save in execution time.

Per problem: one range-shaped RRTConnect path with a generous budget, then the execution time of
its time parameterization

- ``raw``: the planner's path, at rest at every corner (the node's segments before blending);
- ``skipped``: after greedy vertex skipping (:func:`planning.skip_vertices`), at rest;
- ``shortened``: after :func:`shortening.shorten`, at rest;
- ``blended``: the shortened path with its corners blended (``trajectory.blend_tolerance_rad``),
  every sample checked against the problem's scene;
- ``ompl_blended``: the planner's path simplified by OMPL's ``PathSimplifier`` (what MoveIt
  runs), blended;

the velocity-only lower bound along the shortened path, TOPP-RA's time-optimal parameterization
of the blended trajectory's geometry (velocity and acceleration limits, no jerk limit), the
blends' largest deviation, the
states of the blended trajectories found in collision by an independent check (the returned
samples and the straight lines between them at the planning resolution), and the compute time
of shortening and of each parameterization (process CPU time: the machine is shared). Ratios are
against ``raw`` of the same problem.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from ..collision import CollisionWorld
from ..config import PlsConfig
from ..planning import densify, plan, simplify_path, skip_vertices
from ..robot import Robot
from ..scene import Problem
from ..shortening import shorten_report
from ..trajectory import Trajectory, max_deviation_from_path, time_parameterize, velocity_bound_s

__all__ = ["bench_trajectory", "format_trajectory", "VARIANTS"]

VARIANTS = ("raw", "skipped", "shortened", "blended", "ompl_blended")


def _collisions(world: CollisionWorld, x: np.ndarray, path: np.ndarray) -> tuple[int, int]:
    """States ``x`` (T, 6) in collision on the path's straight segments and off them (in a blend
    or brake)."""
    bad = x[~world.valid_batch(x)]
    if not len(bad):
        return 0, 0
    off = np.array([max_deviation_from_path(Trajectory(np.zeros(1), q[None], np.zeros((1, 6)), np.zeros((1, 6))), path)
                    > 1e-9 for q in bad])
    return int((~off).sum()), int(off.sum())


def topp_duration_s(traj: Trajectory, velocity_limits: np.ndarray, acceleration_limit: float) -> float:
    """Duration [s] of TOPP-RA's time-optimal parameterization (velocity and acceleration limits,
    no jerk limit) of the geometric path of ``traj`` (a cubic spline through its samples): what
    the same geometry allows without a jerk limit. NaN when TOPP-RA finds none."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    if len(traj) < 3 or traj.duration_s <= 0:
        return 0.0
    geo = ta.SplineInterpolator(np.asarray(traj.times_s) / traj.duration_s, traj.positions)
    cons = [constraint.JointVelocityConstraint(np.asarray(velocity_limits, dtype=float)),
            constraint.JointAccelerationConstraint(np.full(6, float(acceleration_limit)))]
    inst = algo.TOPPRA(cons, geo, gridpoints=np.linspace(0.0, 1.0, max(100, 2 * len(traj))),
                       parametrizer="ParametrizeConstAccel")
    out = inst.compute_trajectory()
    return float("nan") if out is None else float(out.duration)


def bench_trajectory(problems: list[Problem], cfg: PlsConfig, *, plan_time_s: float = 5.0,
                     shorten_time_s: float = 10.0, max_shortcuts: int = 20, seed: int = 0,
                     ompl: bool = True, ompl_time_s: float = 0.1, topp: bool = True, progress: bool = True) -> dict:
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
        c0 = time.process_time()
        skipped = skip_vertices(world, pr.path, res)
        skip_s = time.process_time() - c0
        sr = shorten_report(world, pr.path, res, shorten_time_s, rng, max_shortcuts=max_shortcuts)
        c0, w0 = time.process_time(), time.perf_counter()
        simplified = simplify_path(world, pr.path, res, ompl_time_s) if ompl else None
        ompl_cpu_s, ompl_wall_s = time.process_time() - c0, time.perf_counter() - w0
        row = {"id": prob.id, "solved": True, "plan_s": pr.time_s, "waypoints": {}, "length_rad": {},
               "execution_s": {}, "parameterize_s": {}, "collisions": {}, "skip_s": skip_s, "shorten_s": sr.time_s,
               "shorten_cpu_s": sr.cpu_s, "shortcuts_taken": sr.taken, "shortcuts_tried": sr.tried}
        variants = [("raw", pr.path, rest_cfg, None), ("skipped", skipped, rest_cfg, None),
                    ("shortened", sr.path, rest_cfg, None), ("blended", sr.path, tcfg, world.valid_batch)]
        if ompl:
            variants.append(("ompl_blended", simplified, tcfg, world.valid_batch))
            row.update(ompl_cpu_s=ompl_cpu_s, ompl_wall_s=ompl_wall_s, ompl_path_valid=world.path_valid(simplified, res))
        for name, path, tc, valid in variants:
            c0 = time.process_time()
            traj = time_parameterize(path, vlim, tc, valid=valid, resolution_rad=res)
            row["parameterize_s"][name] = time.process_time() - c0
            row["execution_s"][name] = traj.duration_s
            row["waypoints"][name] = len(path)
            row["length_rad"][name] = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
            row["collisions"][name] = _collisions(world, densify(traj.positions, res), path)
            row.setdefault("invalid_samples", {})[name] = _collisions(world, traj.positions, path)
            if name == "blended":
                if topp:
                    row["topp_same_geometry_s"] = topp_duration_s(traj, vlim * tc.velocity_scale,
                                                                  tc.acceleration_limit_rad_s2)
                row["deviation_rad"] = max_deviation_from_path(traj, path)
                row["corners"], row["stops"] = traj.corners, traj.stops
                row["checked_states"] = traj.checked_states
        row["velocity_bound_s"] = velocity_bound_s(sr.path, vlim)
        rows.append(row)
    return {"problems": len(problems), "rows": rows, "summary": _summary(rows, ompl, topp),
            "settings": {"plan_time_s": plan_time_s, "shorten_time_s": shorten_time_s, "max_shortcuts": max_shortcuts,
                         "ompl_time_s": ompl_time_s,
                         "blend_tolerance_rad": tcfg.blend_tolerance_rad, "seed": seed}}


def _med(xs) -> float:
    return float(np.median(xs)) if len(xs) else float("nan")


def _summary(rows: list[dict], ompl: bool, topp: bool = False) -> dict:
    ok = [r for r in rows if r.get("solved")]
    s: dict = {"solved": len(ok)}
    if not ok:
        return s
    for v in VARIANTS if ompl else VARIANTS[:-1]:
        s[v] = {"execution_s_p50": _med([r["execution_s"][v] for r in ok]),
                "ratio_to_raw_p50": _med([r["execution_s"][v] / r["execution_s"]["raw"] for r in ok]),
                "waypoints_p50": _med([r["waypoints"][v] for r in ok]),
                "length_rad_p50": _med([r["length_rad"][v] for r in ok]),
                "parameterize_ms_p50": 1e3 * _med([r["parameterize_s"][v] for r in ok]),
                "parameterize_ms_max": 1e3 * max(r["parameterize_s"][v] for r in ok),
                "collisions_on_path": int(sum(r["collisions"][v][0] for r in ok)),
                "collisions_off_path": int(sum(r["collisions"][v][1] for r in ok)),
                "problems_with_collisions": int(sum(sum(r["collisions"][v]) > 0 for r in ok)),
                "invalid_samples_on_path": int(sum(r["invalid_samples"][v][0] for r in ok)),
                "invalid_samples_off_path": int(sum(r["invalid_samples"][v][1] for r in ok))}
    s["velocity_bound"] = {"execution_s_p50": _med([r["velocity_bound_s"] for r in ok]),
                           "ratio_to_raw_p50": _med([r["velocity_bound_s"] / r["execution_s"]["raw"] for r in ok])}
    s["blended_vs_shortened_p50"] = _med([r["execution_s"]["blended"] / r["execution_s"]["shortened"] for r in ok])
    s["blended_vs_bound_p50"] = _med([r["execution_s"]["blended"] / r["velocity_bound_s"] for r in ok])
    if topp:
        good = [r for r in ok if np.isfinite(r["topp_same_geometry_s"]) and r["topp_same_geometry_s"] > 0]
        s["topp_same_geometry"] = {"execution_s_p50": _med([r["topp_same_geometry_s"] for r in good]),
                                   "ratio_to_raw_p50": _med([r["topp_same_geometry_s"] / r["execution_s"]["raw"]
                                                             for r in good]),
                                   "problems": len(good)}
        s["blended_vs_topp_p50"] = _med([r["execution_s"]["blended"] / r["topp_same_geometry_s"] for r in good])
    s["plan_ms_p50"] = 1e3 * _med([r["plan_s"] for r in ok])
    s["skip_ms_p50"] = 1e3 * _med([r["skip_s"] for r in ok])
    s["shorten_ms_p50"] = 1e3 * _med([r["shorten_s"] for r in ok])
    s["shorten_ms_max"] = 1e3 * max(r["shorten_s"] for r in ok)
    s["shorten_cpu_ms_p50"] = 1e3 * _med([r["shorten_cpu_s"] for r in ok])
    if ompl:
        s["ompl_cpu_ms_p50"] = 1e3 * _med([r["ompl_cpu_s"] for r in ok])
        s["ompl_wall_ms_max"] = 1e3 * max(r["ompl_wall_s"] for r in ok)
        s["ompl_invalid_paths"] = int(sum(not r["ompl_path_valid"] for r in ok))
    s["deviation_rad_max"] = max(r["deviation_rad"] for r in ok)
    s["corners"] = int(sum(r["corners"] for r in ok))
    s["stops"] = int(sum(r["stops"] for r in ok))
    # what blending is answerable for: states off the path in collision, returned samples in collision
    s["blend_collisions"] = s["blended"]["collisions_off_path"] + s["blended"]["invalid_samples_off_path"]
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
                 f"{'param ms p50':>13}{'max':>8}{'coll on/off path':>18}{'bad samples on/off':>20}")
    for v in VARIANTS:
        if v not in s:
            continue
        x = s[v]
        lines.append(f"{v:<16}{x['execution_s_p50']:>11.2f}{x['ratio_to_raw_p50']:>10.2f}{x['waypoints_p50']:>8.0f}"
                     f"{x['length_rad_p50']:>9.2f}{x['parameterize_ms_p50']:>13.1f}{x['parameterize_ms_max']:>8.1f}"
                     f"{x['collisions_on_path']:>10d}/{x['collisions_off_path']:d} ({x['problems_with_collisions']})"
                     f"{x['invalid_samples_on_path']:>16d}/{x['invalid_samples_off_path']:d}")
    vb = s["velocity_bound"]
    lines.append(f"{'velocity bound':<16}{vb['execution_s_p50']:>11.2f}{vb['ratio_to_raw_p50']:>10.2f}")
    if "topp_same_geometry" in s:
        tp = s["topp_same_geometry"]
        lines.append(f"{'TOPP-RA, same':<16}{tp['execution_s_p50']:>11.2f}{tp['ratio_to_raw_p50']:>10.2f}"
                     f"   (the blended geometry, velocity and acceleration limits, no jerk limit)")
    lines.append(f"blended / shortened p50 {s['blended_vs_shortened_p50']:.2f}; blended / velocity bound p50 "
                 f"{s['blended_vs_bound_p50']:.2f}" + (f"; blended / TOPP-RA same geometry p50 "
                                                      f"{s['blended_vs_topp_p50']:.2f}" if "blended_vs_topp_p50" in s else ""))
    lines.append(f"shortening (CPU): vertex skipping {s['skip_ms_p50']:.1f} ms p50; skipping + shortcuts "
                 f"{s['shorten_cpu_ms_p50']:.1f} ms p50 (wall {s['shorten_ms_p50']:.1f} p50, {s['shorten_ms_max']:.1f} max)")
    if "ompl_cpu_ms_p50" in s:
        lines.append(f"OMPL's simplifier ({1e3 * st['ompl_time_s']:.0f} ms budget): {s['ompl_cpu_ms_p50']:.0f} ms CPU p50, "
                     f"{s['ompl_wall_ms_max']:.0f} ms wall max, {s['ompl_invalid_paths']} paths failing the re-check")
    lines.append(f"blends: {s['corners'] - s['stops']} of {s['corners']} corners blended, largest deviation "
                 f"{s['deviation_rad_max']:.3f} rad")
    lines.append("coll: states in collision on the line through consecutive samples at the planning "
                 "resolution, on / off the path's straight segments (problems); bad samples: returned "
                 "samples in collision, on / off the path")
    return "\n".join(lines)
