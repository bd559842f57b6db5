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
from .planning import path_length
from .robot import NDOF

__all__ = ["shorten", "shorten_report", "ShortenResult"]

_MIN_GAIN_RAD = 1e-6  # a shortcut must save at least this much


@dataclass(frozen=True)
class ShortenResult:
    """``path``: the shortened (N, 6) path; ``length_rad``: before and after; ``shortcuts``:
    tried and taken; ``time_s``: wall time of the whole call, ``cpu_s`` its process CPU time."""

    path: np.ndarray
    length_before_rad: float
    length_rad: float
    tried: int
    taken: int
    time_s: float
    cpu_s: float = 0.0


def _point_at(path: np.ndarray, cum: np.ndarray, s: float) -> tuple[int, np.ndarray]:
    """The edge index ``i`` (path[i] -> path[i+1]) holding arc length ``s`` and the point there."""
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(path) - 2))
    seg = cum[i + 1] - cum[i]
    w = 0.0 if seg <= 0 else (s - cum[i]) / seg
    return i, path[i] + w * (path[i + 1] - path[i])


def _edge_valid(world: CollisionWorld, a: np.ndarray, b: np.ndarray, resolution_rad: float, refine: int) -> bool:
    """The world's motion check of a -> b at ``resolution_rad``, then, when it passes, the
    states between its checked ones (``refine`` times as dense): a shortcut hugs the obstacles
    it cuts past, where a state between two checked ones is the likeliest to collide."""
    if not world.motion_valid(a, b, resolution_rad):
        return False
    if refine <= 1:
        return True
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / resolution_rad)))
    k = np.arange(n * refine)
    k = k[k % refine != 0]  # the states motion_valid did not check
    if not len(k):
        return True
    return bool(world.valid_batch(a + np.outer(k / (n * refine), b - a)).all())


def _skip_vertices(world: CollisionWorld, path: np.ndarray, resolution_rad: float, refine: int) -> np.ndarray:
    """:func:`planning.skip_vertices` with each new edge checked by :func:`_edge_valid`."""
    if len(path) <= 2:
        return path
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not _edge_valid(world, path[i], path[j], resolution_rad, refine):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def shorten_report(world: CollisionWorld, path: np.ndarray, resolution_rad: float, budget_s: float,
                   rng: np.random.Generator, *, max_shortcuts: int = 100, refine: int = 2) -> ShortenResult:
    """:func:`shorten`, with its figures."""
    t0, c0 = time.perf_counter(), time.process_time()
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != NDOF or len(p) < 1:
        raise ShapeError(f"path: expected (N, {NDOF}) waypoints, got shape {p.shape}")
    if not (resolution_rad > 0 and budget_s >= 0 and max_shortcuts >= 0):
        raise ConfigError(f"shorten: needs resolution_rad > 0, budget_s >= 0 and max_shortcuts >= 0, got "
                          f"{resolution_rad!r}, {budget_s!r}, {max_shortcuts!r}")
    before = path_length(p)
    out = _skip_vertices(world, p, resolution_rad, refine)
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
        if not _edge_valid(world, a, b, resolution_rad, refine):
            continue
        if keep_a and not _edge_valid(world, out[i], a, resolution_rad, refine):
            continue
        if keep_b and not _edge_valid(world, b, out[j + 1], resolution_rad, refine):
            continue
        mid = ([a] if keep_a else []) + ([b] if keep_b else [])
        out = np.concatenate([out[: i + 1], np.array(mid).reshape(-1, NDOF), out[j + 1:]])
        taken += 1
    if taken:
        out = _skip_vertices(world, out, resolution_rad, refine)
    return ShortenResult(out, before, path_length(out), tried, taken, time.perf_counter() - t0,
                         time.process_time() - c0)


def shorten(world: CollisionWorld, path: np.ndarray, resolution_rad: float, budget_s: float,
            rng: np.random.Generator, *, max_shortcuts: int = 100, refine: int = 2) -> np.ndarray:
    """``path`` (N, 6) [rad] shortened in ``world``: greedy vertex skipping (as
    :func:`planning.skip_vertices`), then up to ``max_shortcuts`` random shortcuts, each
    between two points drawn uniformly by arc length, taken when shorter and its edge is free
    (``world.motion_valid`` at ``resolution_rad``, then the states between those, ``refine``
    times as dense), while ``budget_s`` [s] of wall time lasts; vertex skipping again after a
    shortcut; the skipping checks its new edges the same way (``refine`` 1: as
    :func:`planning.skip_vertices`). Keeps both ends; every edge of the result is checked.
    ``budget_s`` 0 leaves vertex skipping only."""
    return shorten_report(world, path, resolution_rad, budget_s, rng, max_shortcuts=max_shortcuts, refine=refine).path
