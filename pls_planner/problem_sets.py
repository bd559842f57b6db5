"""Seeded problem sets: scenes from :mod:`scene_families`, start/goal pairs kept only when a
planner solves them (so every shipped problem has a solution)."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from .collision import CollisionWorld
from .config import PlsConfig
from .planning import plan
from .robot import Robot
from .scene import Problem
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
    robot = Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix)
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
