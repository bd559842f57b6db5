"""How good are the generated subgoal candidates? Held-out figures for the model card (III-B, III-D).

On held-out requests of one or more datasets, for each request (its scene, start and goal):

- draw a batch of candidates from each sampler: ``cvae`` (the model's prior samples, as PLS
  draws them), ``straight`` (uniform points on the straight start-goal segment, the baseline
  the CVAE has to beat) and ``box`` (uniform in the range-shaped box around start and goal);
- the fraction of candidates that are collision-free;
- plan with RRTConnect from the start to ``measured`` collision-free candidates drawn at random,
  and to the one that goal-oriented selection with the model's t95 picks, ``runs`` times each,
  with the deployed range shaping: the fraction of measured runs <= ``t_d_s`` (0.05 s);
- for the selected candidates, the coverage P(t <= predicted t95) of the deployed estimator
  on these measured plans, which are off the dataset's waypoints.

``evaluate_candidates`` returns plain data; ``pls models evaluate`` prints it and writes JSON.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...collision import CollisionWorld
from ...config import PlsConfig
from ..data.dataset import read_dataset, scene_of
from ...errors import ConfigError
from ...planning import plan, shaped_bounds
from ...selection import Selection, select

log = logging.getLogger(__name__)

SAMPLERS = ("cvae", "straight", "box")


def _samples(sampler: str, model: Any, emb: Any, start: np.ndarray, goal: np.ndarray, n: int, cfg: PlsConfig,
             lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if sampler == "cvae":
        q = model.sample(emb, start, goal, n, rng)
    elif sampler == "straight":
        u = rng.uniform(0.0, 1.0, size=(n, 1))
        q = start + u * (goal - start)
    elif sampler == "box":
        lo, hi = shaped_bounds(start, goal, cfg.range_shaping.padding_rad, lower, upper)
        q = rng.uniform(lo, hi, size=(n, len(start)))
    else:
        raise ValueError(f"unknown sampler {sampler!r}; known: {SAMPLERS}")
    return np.clip(q, lower, upper)


def _runs(world: CollisionWorld, start: np.ndarray, target: np.ndarray, cfg: PlsConfig, runs: int,
          time_limit_s: float) -> list[float]:
    """Wall times of ``runs`` RRTConnect plans [s]; a failed run counts as +inf."""
    shaping = cfg.range_shaping if cfg.range_shaping.enabled else None
    out = []
    for _ in range(runs):
        r = plan(world, start, target, cfg.planning, shaping=shaping, time_limit_s=time_limit_s)
        out.append(r.time_s if r.solved else math.inf)
    return out


def evaluate_candidates(model: Any, data_dirs: Sequence[str | Path], cfg: PlsConfig, robot: Any, *,
                        split: str = "test", requests: int = 40, candidates: int = 64, measured: int = 4,
                        runs: int = 3, time_limit_s: float = 0.25, seed: int = 0,
                        samplers: Sequence[str] = SAMPLERS, progress: bool = True) -> dict[str, Any]:
    """See the module docstring. ``requests``: per dataset directory, drawn at random (seeded)
    from its ``split``."""
    if requests < 1 or candidates < 1 or runs < 1 or measured < 0:
        raise ConfigError("requests, candidates and runs must be >= 1, measured >= 0")
    for s in samplers:
        if s not in SAMPLERS:
            raise ConfigError(f"unknown sampler {s!r}; known: {list(SAMPLERS)}")
    p = cfg.pls
    rng = np.random.default_rng(seed)
    rows: list[tuple[str, dict]] = []
    for d in data_dirs:
        req, _ = read_dataset(d, split=split)
        if req.num_rows == 0:
            raise ConfigError(f"{d}: no requests in split {split!r}")
        picked = rng.choice(req.num_rows, size=min(requests, req.num_rows), replace=False)
        rows += [(str(d), req.slice(int(i), 1).to_pylist()[0]) for i in sorted(picked)]
    keys = ("valid", "random_runs", "selected_runs", "selected_hit", "selected_fits")
    acc: dict[str, dict[str, list]] = {s: {k: [] for k in keys} for s in samplers}
    per_dir: dict[str, dict[str, dict[str, list]]] = {}
    it = rows
    if progress:
        from tqdm import tqdm

        it = tqdm(rows, desc="candidates", unit="req")
    for d, row in it:
        scene = scene_of(row)
        world = CollisionWorld(robot, scene, cfg.collision)
        start = np.asarray(row["start"], dtype=float)
        goal = np.asarray(row["goal"], dtype=float)
        emb = model.encode(scene)
        for s in samplers:
            q = _samples(s, model, emb, start, goal, candidates, cfg, robot.lower, robot.upper, rng)
            valid = world.valid_batch(q)
            ts = model.t95(emb, np.repeat(start[None], len(q), 0), q, p.distribution, p.confidence, p.conformal)
            tg = model.t95(emb, np.repeat(goal[None], len(q), 0), q, p.distribution, p.confidence, p.conformal)
            rec = per_dir.setdefault(d, {}).setdefault(s, {k: [] for k in keys})
            new: dict[str, list] = {k: [] for k in keys}
            new["valid"].append(float(np.mean(valid)))
            for k in rng.permutation(np.flatnonzero(valid))[:measured]:
                new["random_runs"] += _runs(world, start, q[k], cfg, runs, time_limit_s)
            ch = select(Selection.GOAL_ORIENTED, valid, ts, tg, p.t_d_s, rng)
            if ch.found:
                t = _runs(world, start, q[ch.index], cfg, runs, time_limit_s)
                new["selected_runs"] += t
                new["selected_hit"] += [x <= ts[ch.index] for x in t]
                new["selected_fits"].append(ch.fits)
            for k in keys:
                acc[s][k] += new[k]
                rec[k] += new[k]

    def summarize(a: dict[str, list]) -> dict[str, Any]:
        le = lambda xs: float(np.mean(np.asarray(xs) <= p.t_d_s)) if xs else math.nan  # noqa: E731
        out = {"collision_free": float(np.mean(a["valid"])) if a["valid"] else math.nan,
               f"random_le_{p.t_d_s:g}": le(a["random_runs"]), "random_runs": len(a["random_runs"]),
               f"selected_le_{p.t_d_s:g}": le(a["selected_runs"]), "selected_runs": len(a["selected_runs"])}
        out["selected_coverage_t95"] = float(np.mean(a["selected_hit"])) if a["selected_hit"] else math.nan
        out["selected_fit_t_d"] = float(np.mean(a["selected_fits"])) if a["selected_fits"] else math.nan
        return out

    return {"split": split, "requests": len(rows), "candidates": candidates, "measured_per_request": measured,
            "runs": runs, "time_limit_s": time_limit_s, "t_d_s": p.t_d_s, "distribution": p.distribution,
            "confidence": p.confidence, "range_shaping": cfg.range_shaping.enabled, "seed": seed,
            "samplers": {s: summarize(acc[s]) for s in samplers},
            "by_dataset": {d: {s: summarize(v) for s, v in by.items()} for d, by in per_dir.items()}}


def format_candidates(r: dict[str, Any]) -> str:
    td = f"{r['t_d_s']:g}"
    lines = [f"{r['requests']} held-out requests ({r['split']}), {r['candidates']} candidates each; "
             f"{r['runs']} RRTConnect runs per measured candidate (range shaping {'on' if r['range_shaping'] else 'off'})",
             f"{'sampler':9s} {'collision-free':>14s} {'random <= ' + td + ' s':>16s} {'selected <= ' + td + ' s':>18s} "
             f"{'P(t <= t95)':>12s}"]
    for name, by in [("all", r["samplers"])] + list(r["by_dataset"].items()):
        lines.append(f"[{name}]")
        for s, m in by.items():
            lines.append(f"{s:9s} {m['collision_free']:14.3f} {m[f'random_le_{td}']:16.3f} "
                         f"{m[f'selected_le_{td}']:18.3f} {m.get('selected_coverage_t95', math.nan):12.3f}")
    return "\n".join(lines)
