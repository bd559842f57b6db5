"""The no-network proposer of the PLS loop (``Line-S`` in ``pls eval``, ``node.proposer: line`` in
the node): subgoal candidates on and near the straight current->goal segment, planning-time
quantiles from a distance-only model fitted to measured RRTConnect times.

:class:`DistanceTimeModel`: log t = a + b log d (d: joint-space L2 distance [rad]) with the
empirical quantiles of the residuals, failed (time-limited) runs counted as +inf residuals (so a
quantile is conservative where many runs fail). Stored as a small JSON file
(``models/line_distance.json``); fitted in the lab (:mod:`pls_planner.lab.training.line_fit`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, ModelFileError

__all__ = ["DISTANCE_FORMAT", "LEVELS", "DistanceTimeModel", "LineProposer", "default_distance_model_path",
           "load_line_proposer"]

DISTANCE_FORMAT = "pls-distance-time-model"
LEVELS = tuple(round(x, 3) for x in np.linspace(0.05, 0.99, 95))  # residual quantile grid


@dataclass(frozen=True)
class DistanceTimeModel:
    """t_q(d) = exp(a + b log(max(d, d_min)) + r_q). ``levels``/``residual_q``: the residual
    quantile grid (interpolated between levels; +inf where more runs failed than 1 - q)."""

    a: float
    b: float
    d_min_rad: float
    levels: tuple[float, ...]
    residual_q: tuple[float, ...]
    fitted_on: dict

    def residual(self, confidence: float) -> float:
        if not 0.0 < confidence < 1.0:
            raise ConfigError(f"confidence must be in (0, 1), got {confidence!r}")
        lv, rq = np.asarray(self.levels), np.asarray(self.residual_q)
        if confidence <= lv[0]:
            return float(rq[0])
        if confidence >= lv[-1]:
            return float(rq[-1])
        k = int(np.searchsorted(lv, confidence))
        if not (np.isfinite(rq[k - 1]) and np.isfinite(rq[k])):
            return float(rq[k])
        w = (confidence - lv[k - 1]) / (lv[k] - lv[k - 1])
        return float((1 - w) * rq[k - 1] + w * rq[k])

    def quantile(self, from_q: np.ndarray, to_q: np.ndarray, confidence: float = 0.95) -> np.ndarray:
        """(B,) q-quantile of planning time [s] for (B, 6) pairs (or (6,) broadcast)."""
        f, t = np.atleast_2d(np.asarray(from_q, dtype=float)), np.atleast_2d(np.asarray(to_q, dtype=float))
        d = np.maximum(np.linalg.norm(t - f, axis=1), self.d_min_rad)
        return np.exp(self.a + self.b * np.log(d) + self.residual(confidence))

    def to_json(self) -> dict:
        return {"format": DISTANCE_FORMAT, "a": self.a, "b": self.b, "d_min_rad": self.d_min_rad,
                "levels": list(self.levels), "residual_q": [x if math.isfinite(x) else None for x in self.residual_q],
                "fitted_on": self.fitted_on}

    @staticmethod
    def from_json(d: dict, where: str = "distance model") -> "DistanceTimeModel":
        if not isinstance(d, dict) or d.get("format") != DISTANCE_FORMAT:
            raise ModelFileError(f"{where}: not a {DISTANCE_FORMAT} file")
        try:
            rq = tuple(math.inf if x is None else float(x) for x in d["residual_q"])
            return DistanceTimeModel(float(d["a"]), float(d["b"]), float(d["d_min_rad"]),
                                     tuple(float(x) for x in d["levels"]), rq, dict(d.get("fitted_on") or {}))
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"{where}: {exc}") from exc

    @staticmethod
    def load(path: str | Path) -> "DistanceTimeModel":
        p = Path(path)
        if not p.is_file():
            raise ModelFileError(f"distance model {p}: no such file")
        try:
            d = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ModelFileError(f"distance model {p}: not valid JSON: {exc}") from exc
        return DistanceTimeModel.from_json(d, str(p))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))


class LineProposer:
    """Proposals and estimates without a network (:class:`~pls_planner.pls.SubgoalModelLike`).
    ``sample``: a quarter of the batch on the straight start->goal segment (u uniform in
    [0.05, 0.95]), the rest there plus N(0, ``spread_rad``^2) per joint. ``t95``: the distance
    model (the family argument is ignored: one fitted model)."""

    def __init__(self, distance: DistanceTimeModel, lower: np.ndarray, upper: np.ndarray, spread_rad: float = 0.3):
        self.distance = distance
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.spread_rad = float(spread_rad)

    def encode(self, scene: Any) -> None:
        return None

    def sample(self, embedding: Any, start: np.ndarray, goal: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        s, g = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
        u = rng.uniform(0.05, 0.95, size=(n, 1))
        q = s + u * (g - s)
        k = n // 4
        q[k:] += rng.normal(0.0, self.spread_rad, size=(n - k, len(s)))
        return np.clip(q, self.lower, self.upper)

    def t95(self, embedding: Any, from_q: np.ndarray, to_q: np.ndarray, dist: str = "lognormal",
            confidence: float = 0.95, conformal: bool = True) -> np.ndarray:
        return self.distance.quantile(from_q, to_q, confidence)


def default_distance_model_path() -> Path:
    from ..config import share_dir

    return share_dir() / "models" / "line_distance.json"


def load_line_proposer(robot: Any, path: str | Path | None = None) -> LineProposer:
    """The line proposer for ``robot``'s joint limits with the distance model at ``path``
    (None: the shipped one)."""
    return LineProposer(DistanceTimeModel.load(path or default_distance_model_path()), robot.lower, robot.upper)
