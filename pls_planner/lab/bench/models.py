"""Timing of the deployed model on one core (``pls bench models --model models/NAME``).

Two figures, each the median over ``repeats`` calls after a warm-up:

- scene encoding: voxelization (:class:`~.encoding.VoxelEncoder`, numpy) of the benchmark scene
  (table, 9 clutter primitives, one other UR10e) and of seeded scenes of every family; and the
  embedding network on those voxels;
- a batch of ``n`` (64) candidates with their start -> candidate and goal -> candidate t95
  (:meth:`~.inference.SubgoalModel.propose`), the scene encoding excluded.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ...learning.inference import SubgoalModel


def _median_ms(fn: Callable[[], Any], repeats: int, warmup: int = 5) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e3)


def bench_models(model_dir: str | Path, n: int = 64, repeats: int = 200, threads: int = 1, seed: int = 0,
                 backend: str = "auto") -> dict[str, Any]:
    """Median milliseconds: ``voxelize_ms`` (benchmark scene), ``voxelize_families_ms`` (mean and
    max over seeded scenes of each family), ``embed_ms``, ``encode_ms`` (both), and
    ``propose_ms`` (n candidates + 2n t95). ``backend``: see :meth:`SubgoalModel.load`."""
    from ..data.scene_families import FAMILIES, bench_scene, make_scene

    model = SubgoalModel.load(model_dir, backend=backend)
    model.set_threads(threads)
    scene = bench_scene(seed)
    vox = model.voxelize(scene)
    r: dict[str, Any] = {"model": str(model_dir), "backend": model.backend, "threads": threads, "n": n,
                         "repeats": repeats, "cpu": os.cpu_count()}
    r["voxelize_ms"] = _median_ms(lambda: model.voxelize(scene), repeats)
    r["embed_ms"] = _median_ms(lambda: model.encode_voxels(vox), repeats)
    r["encode_ms"] = _median_ms(lambda: model.encode(scene), repeats)
    rng = np.random.default_rng(seed)
    fam = {}
    for family in FAMILIES[:-1]:
        scenes = [make_scene(family, rng, model.robot) for _ in range(10)]
        per = [_median_ms(lambda s=s: model.voxelize(s), max(5, repeats // 10), warmup=1) for s in scenes]
        fam[family] = {"mean_ms": float(np.mean(per)), "max_ms": float(np.max(per))}
    r["voxelize_families_ms"] = fam
    emb = model.encode(scene)
    start = np.array([0.3, -1.2, 1.4, -1.7, -1.57, 0.0])
    goal = np.array([-1.9, -1.6, 1.9, -1.9, -1.57, 1.0])
    gen = np.random.default_rng(seed)
    r["propose_ms"] = _median_ms(lambda: model.propose(emb, start, goal, n, rng=gen), repeats)
    r["sample_ms"] = _median_ms(lambda: model.sample(emb, start, goal, n, rng=gen), repeats)
    cand = model.sample(emb, start, goal, n, rng=gen)
    r["t95_ms"] = _median_ms(lambda: model.t95(emb, start, cand), repeats)
    return r


def format_bench(r: dict[str, Any]) -> str:
    fam = ", ".join(f"{k} {v['mean_ms']:.2f} (max {v['max_ms']:.2f})" for k, v in r["voxelize_families_ms"].items())
    return "\n".join([
        f"model {r['model']} in {r['backend']}, {r['threads']} thread(s), {r['cpu']} cores, median of {r['repeats']} calls",
        f"scene encoding:   {r['encode_ms']:.3f} ms  (voxelize {r['voxelize_ms']:.3f} ms + embedding net "
        f"{r['embed_ms']:.3f} ms; benchmark scene, 10 obstacles + 1 other arm)",
        f"  voxelize by family [ms]: {fam}",
        f"{r['n']} candidates + t95 from start and to goal: {r['propose_ms']:.3f} ms  "
        f"(sample {r['sample_ms']:.3f} ms, one t95 batch {r['t95_ms']:.3f} ms)",
    ])
