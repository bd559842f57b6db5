"""The distance-only planning-time model of the Line-S baseline
(:class:`~pls_planner.learning.line_proposer.DistanceTimeModel`), fitted on a dataset's labels."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ...errors import ConfigError
from ...learning.line_proposer import LEVELS, DistanceTimeModel
from ..data.dataset import read_dataset


def fit_distance_arrays(dist_rad: np.ndarray, times_s: np.ndarray, solved: np.ndarray, d_min_rad: float = 0.05,
                        fitted_on: dict | None = None) -> DistanceTimeModel:
    """Least squares of log t on log d over the solved runs; residual quantiles over all runs
    (failed runs: +inf)."""
    d = np.maximum(np.asarray(dist_rad, dtype=float), d_min_rad)
    t = np.asarray(times_s, dtype=float)
    ok = np.asarray(solved, dtype=bool) & (t > 0)
    if ok.sum() < 10:
        raise ConfigError(f"a distance model needs >= 10 solved runs, got {int(ok.sum())}")
    x, y = np.log(d[ok]), np.log(t[ok])
    b, a = np.polyfit(x, y, 1)
    res = np.full(d.shape, np.inf)
    res[ok] = y - (a + b * x)
    srt = np.sort(res)  # +inf last; an order statistic, not an interpolation (inf - inf is nan)
    rq = tuple(float(srt[min(srt.size - 1, max(0, math.ceil(q * srt.size) - 1))]) for q in LEVELS)
    return DistanceTimeModel(float(a), float(b), float(d_min_rad), LEVELS, rq,
                             {**(fitted_on or {}), "runs": int(d.size), "solved": int(ok.sum())})


def fit_distance_model(data_dirs: Sequence[str | Path], split: str = "train") -> DistanceTimeModel:
    """Fit on every labelled run of ``split`` in the dataset directories (start, goal and
    sub-path labels alike)."""
    ds, ts, ok = [], [], []
    for dd in data_dirs:
        _, lab = read_dataset(dd, split=split)
        f = np.asarray(lab.column("from_q").to_pylist(), dtype=float)
        t = np.asarray(lab.column("to_q").to_pylist(), dtype=float)
        dist = np.linalg.norm(t - f, axis=1)
        for k, (times, succ) in enumerate(zip(lab.column("times_s").to_pylist(), lab.column("success").to_pylist())):
            ds += [dist[k]] * len(times)
            ts += times
            ok += succ
    return fit_distance_arrays(np.array(ds), np.array(ts), np.array(ok, dtype=bool),
                               fitted_on={"data": [str(d) for d in data_dirs], "split": split})
