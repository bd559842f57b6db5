"""The distance-only planning-time model of the Line-S baseline
(:class:`~pls_planner.learning.line_baseline.DistanceTimeModel`), fitted on a dataset's labels."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ...learning.line_baseline import DistanceTimeModel, fit_distance_arrays
from ..data.dataset import read_dataset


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
