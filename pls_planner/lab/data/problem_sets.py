"""Seeded problem sets: scenes from :mod:`scene_families`, start/goal pairs kept only when a
planner solves them (so every shipped problem has a solution)."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from ...collision import CollisionWorld
from ...config import PlsConfig
from ...errors import ConfigError
from ...planning import path_length, plan, skip_vertices
from ...robots import load_robot
from ...scene import Problem
from .scene_families import make_scene, sample_start_goal

log = logging.getLogger(__name__)


def generate_problems(family: str, count: int, seed: int, cfg: PlsConfig, *, prefix: str = "p",
                      solve_time_limit_s: float = 2.0, min_distance_rad: float = 1.5,
                      reject_straight: bool = True, progress: bool = True) -> list[Problem]:
    """``count`` problems of ``family``, deterministic for ``seed``: one scene per problem,
    start/goal uniform over the full joint range, kept when RRTConnect solves it within
    ``solve_time_limit_s`` (feasibility filter; the paper's requests all had a solution).
    ``reject_straight``: drop pairs whose straight joint-space line is free (trivial problems)."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    robot = load_robot(cfg.robot)
    pcfg = replace(cfg.planning, time_limit_s=solve_time_limit_s)
    out: list[Problem] = []
    attempts = 0
    bar = tqdm(total=count, desc=f"problems {family}", disable=not progress, unit="problem")
    while len(out) < count:
        scene_seed = seed * 1_000_003 + attempts
        attempts += 1
        rng = np.random.default_rng(scene_seed)
        scene = make_scene(family, rng, robot)
        world = CollisionWorld(robot, scene, cfg.collision)
        sg = sample_start_goal(rng, world, min_distance_rad=min_distance_rad)
        if sg is None:
            continue
        if reject_straight and world.motion_valid(sg.start, sg.goal, pcfg.resolution_rad):
            continue
        res = plan(world, sg.start, sg.goal, pcfg)
        if not res.solved:
            continue
        out.append(Problem(f"{prefix}{len(out):03d}", scene, tuple(map(float, sg.start)), tuple(map(float, sg.goal)),
                           meta={"family": family, "scene_seed": scene_seed, "rrt_time_s": round(res.time_s, 4)}))
        bar.update(1)
    bar.close()
    log.info("%d problems from %d attempts", len(out), attempts)
    return out


def generate_hard_problems(count: int, seed: int, cfg: PlsConfig, *, prefix: str = "h", runs: int = 5,
                           min_time_s: float = 0.05, solve_time_limit_s: float = 5.0, shaped_too: bool = True,
                           progress: bool = True, max_attempts: int = 100000) -> list[Problem]:
    """Hard problems as in the paper (IV-A): every one of ``runs`` full-range RRTConnect runs
    solves it and takes >= ``min_time_s``. Searched for deliberately: the tool reaches into a
    compartment of one shelf at the start and into another shelf's compartment at the goal
    (narrow passages and wide joint travel), sometimes beside a second arm. ``shaped_too``: the
    range-shaped RRTConnect runs must all take >= ``min_time_s`` as well, so that range shaping
    alone (paper III-E) does not make the problem easy."""
    from .scene_families import reach_scene, sample_reach_start_goal

    robot = load_robot(cfg.robot)
    pcfg = replace(cfg.planning, time_limit_s=solve_time_limit_s)
    out: list[Problem] = []
    bar = tqdm(total=count, desc="hard problems", disable=not progress, unit="problem")
    attempts = 0
    while len(out) < count and attempts < max_attempts:
        scene_seed = seed * 1_000_003 + attempts
        attempts += 1
        rng = np.random.default_rng(scene_seed)
        scene, slots_a, slots_b = reach_scene(rng, robot)
        world = CollisionWorld(robot, scene, cfg.collision)
        sg = sample_reach_start_goal(rng, world, slots_a, slots_b, cfg.ik)
        if sg is None:
            continue
        qs = [sg.start, sg.goal]
        if world.motion_valid(qs[0], qs[1], pcfg.resolution_rad):
            continue
        times, shaped = [], []
        for _ in range(runs):
            res = plan(world, qs[0], qs[1], pcfg)
            if not res.solved or res.time_s < min_time_s:
                break
            times.append(res.time_s)
            if shaped_too:
                res = plan(world, qs[0], qs[1], pcfg, shaping=cfg.range_shaping)
                if res.solved and res.time_s < min_time_s:
                    break
                shaped.append(res.time_s)
        if len(times) < runs or (shaped_too and len(shaped) < runs):
            continue
        out.append(Problem(f"{prefix}{len(out):03d}", scene, tuple(map(float, qs[0])), tuple(map(float, qs[1])),
                           meta={"family": "shelf_reach", "scene_seed": scene_seed,
                                 "rrt_times_s": [round(t, 4) for t in times],
                                 "rrt_shaped_times_s": [round(t, 4) for t in shaped]}))
        bar.update(1)
    bar.close()
    log.info("%d hard problems from %d attempts", len(out), attempts)
    return out


def add_references(problems: list[Problem], cfg: PlsConfig, *, time_limit_s: float = 10.0, runs: int = 3,
                   progress: bool = True) -> list[Problem]:
    """Each problem with a stored reference path length in ``meta["reference"]``: the shortest
    of ``runs`` runs of the reference optimal planner (``planning.reference_planner``, BIT*),
    each ``time_limit_s`` over the full range, before and after the greedy vertex skipping PLS
    paths get (:func:`planning.skip_vertices`). ``pls eval`` compares against the stored value,
    so the length ratio no longer moves with the machine's load between runs. A problem no run
    solves gets ``path_length_rad: null``. BIT*'s pruning does not watch the budget: a run can
    take several times ``time_limit_s`` (``max_run_s`` records the longest)."""
    if not (time_limit_s > 0 and runs >= 1):
        raise ConfigError(f"a reference needs time_limit_s > 0 and runs >= 1, got {time_limit_s!r} and {runs!r}")
    robot = load_robot(cfg.robot)
    pcfg = cfg.planning
    out: list[Problem] = []
    for prob in tqdm(problems, desc="references", unit="problem", disable=not progress):
        world = CollisionWorld(robot, prob.scene, cfg.collision)
        raw, short, times = [], [], []
        for _ in range(runs):
            res = plan(world, prob.start, prob.goal, pcfg, planner=pcfg.reference_planner, time_limit_s=time_limit_s)
            times.append(res.time_s)
            if res.solved:
                raw.append(res.path_length_rad)
                short.append(path_length(skip_vertices(world, res.path, pcfg.resolution_rad)))
        ref = {"planner": pcfg.reference_planner, "time_limit_s": time_limit_s, "runs": runs,
               "solved_runs": len(raw), "max_run_s": round(max(times), 2), "path_length_rad": round(min(raw), 4) if raw else None,
               "shortcut_path_length_rad": round(min(short), 4) if short else None}
        out.append(replace(prob, meta={**prob.meta, "reference": ref}))
    return out


def stored_reference_length(prob: Problem) -> float | None:
    """The problem's stored reference length [rad] (see :func:`add_references`): the shortcut
    one, as PLS paths are compared after their shortcut; None when not stored or not solved."""
    ref = prob.meta.get("reference") if isinstance(prob.meta, dict) else None
    if not isinstance(ref, dict):
        return None
    v = ref.get("shortcut_path_length_rad")
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 else None


def generate_detour_problems(count: int, seed: int, cfg: PlsConfig, *, prefix: str = "d", runs: int = 3,
                             min_median_s: float = 0.3, max_median_s: float = 3.0, solve_time_limit_s: float = 6.0,
                             min_line_blocked: float = 0.2, progress: bool = True,
                             max_attempts: int = 100000, kinds: tuple[str, ...] | None = None,
                             min_median_checks: int = 0, ik_cfg=None) -> list[Problem]:
    """Problems of the ``detour`` family (:func:`scene_families.detour_scene`): start and goal
    reach into enclosed places (deep shelf compartments, behind a narrow window), the straight
    start-goal segment collides on at least ``min_line_blocked`` of its middle 60%, and the median
    of ``runs`` full-range RRTConnect runs lies in [``min_median_s``, ``max_median_s``] with every
    run solved within ``solve_time_limit_s``. Different seeds give disjoint scenes (held-out and
    training splits). ``kinds``: the detour kinds drawn (default ``DETOUR_KINDS``);
    ``min_median_checks``: also the median of the runs' collision checks must reach it (a hardness
    independent of the collision backend and the machine's load); ``ik_cfg``: the IK of the draws
    (default ``cfg.ik``)."""
    from .scene_families import ALL_DETOUR_KINDS, DETOUR_KINDS, sample_detour_pair

    bad = [k for k in kinds or () if k not in ALL_DETOUR_KINDS]
    if bad:
        raise ConfigError(f"detour kinds {bad} unknown; known: {list(ALL_DETOUR_KINDS)}")

    robot = load_robot(cfg.robot)
    pcfg = replace(cfg.planning, time_limit_s=solve_time_limit_s)
    out: list[Problem] = []
    bar = tqdm(total=count, desc="detour problems", disable=not progress, unit="problem")
    attempts = 0
    while len(out) < count and attempts < max_attempts:
        scene_seed = seed * 1_000_003 + attempts
        attempts += 1
        drawn = sample_detour_pair(np.random.default_rng(scene_seed), robot, cfg.collision, ik_cfg or cfg.ik,
                                   tuple(kinds or DETOUR_KINDS))
        if drawn is None:
            continue
        scene, world, start, goal, kind, blocked = drawn
        if blocked < min_line_blocked:
            continue
        times, checks = [], []
        for k in range(runs):
            res = plan(world, start, goal, pcfg)
            if not res.solved or (k == 0 and (res.time_s < 0.5 * min_median_s or res.checks < 0.5 * min_median_checks)):
                break
            times.append(res.time_s)
            checks.append(res.checks)
        if len(times) < runs or not (min_median_s <= float(np.median(times)) <= max_median_s):
            continue
        if float(np.median(checks)) < min_median_checks:
            continue
        out.append(Problem(f"{prefix}{len(out):03d}", scene, tuple(map(float, start)), tuple(map(float, goal)),
                           meta={"family": "detour", "kind": kind, "scene_seed": scene_seed,
                                 "line_blocked": round(blocked, 3), "rrt_times_s": [round(t, 4) for t in times],
                                 "rrt_checks": [int(c) for c in checks], "collision_backend": cfg.collision.backend}))
        bar.update(1)
    bar.close()
    log.info("%d detour problems from %d attempts", len(out), attempts)
    return out
