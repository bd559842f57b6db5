"""Path shortening: greedy vertex skipping, then random shortcuts between points on the path's
edges (partial shortcuts: the new edge may start and end inside an edge, not only at vertices),
within a budget. Every edge of the result is checked with the world's motion check as it stands
(the kept part of a cut edge too), so re-checking the path checks the same states. Deterministic given the random generator, as long
as the shortcut count, not the time budget, ends the search.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .collision import CollisionWorld
from .errors import ConfigError, ShapeError
from .planning import path_length, skip_vertices
from .robot import NDOF

__all__ = ["shorten", "shorten_report", "ShortenResult"]

_MIN_GAIN_RAD = 1e-6  # a shortcut must save at least this much


@dataclass(frozen=True)
class ShortenResult:
    """``path``: the shortened (N, 6) path; ``length_rad``: before and after; ``shortcuts``:
    tried and taken; ``time_s``: wall time of the whole call."""

    path: np.ndarray
    length_before_rad: float
    length_rad: float
    tried: int
    taken: int
    time_s: float


def _point_at(path: np.ndarray, cum: np.ndarray, s: float) -> tuple[int, np.ndarray]:
    """The edge index ``i`` (path[i] -> path[i+1]) holding arc length ``s`` and the point there."""
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(path) - 2))
    seg = cum[i + 1] - cum[i]
    w = 0.0 if seg <= 0 else (s - cum[i]) / seg
    return i, path[i] + w * (path[i + 1] - path[i])


def shorten_report(world: CollisionWorld, path: np.ndarray, resolution_rad: float, budget_s: float,
                   rng: np.random.Generator, *, max_shortcuts: int = 100) -> ShortenResult:
    """:func:`shorten`, with its figures."""
    t0 = time.perf_counter()
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != NDOF or len(p) < 1:
        raise ShapeError(f"path: expected (N, {NDOF}) waypoints, got shape {p.shape}")
    if not (resolution_rad > 0 and budget_s >= 0 and max_shortcuts >= 0):
        raise ConfigError(f"shorten: needs resolution_rad > 0, budget_s >= 0 and max_shortcuts >= 0, got "
                          f"{resolution_rad!r}, {budget_s!r}, {max_shortcuts!r}")
    before = path_length(p)
    out = skip_vertices(world, p, resolution_rad)
    tried = taken = 0
    while tried < max_shortcuts and len(out) >= 3 and time.perf_counter() - t0 < budget_s:
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(out, axis=0), axis=1))])
        s1, s2 = np.sort(rng.uniform(0.0, cum[-1], 2))
        i, a = _point_at(out, cum, s1)
        j, b = _point_at(out, cum, s2)
        tried += 1
        if j <= i:  # on one edge: already straight
            continue
        if np.linalg.norm(b - a) > (s2 - s1) - _MIN_GAIN_RAD:
            continue
        keep_a = np.linalg.norm(a - out[i]) > _MIN_GAIN_RAD
        keep_b = np.linalg.norm(b - out[j + 1]) > _MIN_GAIN_RAD
        if not keep_a:
            a = out[i]
        if not keep_b:
            b = out[j + 1]
        # the new edge, and the kept parts of the old ones as edges of their own (their checked
        # states differ from the old edges')
        if not world.motion_valid(a, b, resolution_rad):
            continue
        if keep_a and not world.motion_valid(out[i], a, resolution_rad):
            continue
        if keep_b and not world.motion_valid(b, out[j + 1], resolution_rad):
            continue
        mid = ([a] if keep_a else []) + ([b] if keep_b else [])
        out = np.concatenate([out[: i + 1], np.array(mid).reshape(-1, NDOF), out[j + 1:]])
        taken += 1
    if taken:
        out = skip_vertices(world, out, resolution_rad)
    return ShortenResult(out, before, path_length(out), tried, taken, time.perf_counter() - t0)


def shorten(world: CollisionWorld, path: np.ndarray, resolution_rad: float, budget_s: float,
            rng: np.random.Generator, *, max_shortcuts: int = 100) -> np.ndarray:
    """``path`` (N, 6) [rad] shortened in ``world``: greedy vertex skipping
    (:func:`planning.skip_vertices`), then up to ``max_shortcuts`` random shortcuts, each
    between two points drawn uniformly by arc length, taken when shorter and its edge is free
    (``world.motion_valid`` at ``resolution_rad``), while ``budget_s`` [s] of wall time lasts;
    vertex skipping again after a shortcut. Keeps both ends; every edge of the result is
    checked. ``budget_s`` 0 leaves vertex skipping only."""
    return shorten_report(world, path, resolution_rad, budget_s, rng, max_shortcuts=max_shortcuts).path
