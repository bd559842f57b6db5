"""Time parameterization of a joint-space waypoint path with ruckig (jerk-limited, time-optimal).

The geometric path was collision-checked as straight joint-space segments, so the trajectory
must stay on those segments. A continuous velocity cannot turn a corner, so the trajectory
stops (zero velocity and acceleration) at every waypoint where the direction changes, and
each segment is one rest-to-rest ruckig move.

Each move is computed by ruckig as a 1-DoF problem in the path parameter ``s`` [rad] (arc
length in joint space, L2) along the unit direction ``u`` of the segment: ``q(t) = q_k +
s(t) u``. The scalar limits are the tightest per-joint limits projected on the direction
(``v_s = min_j v_j / |u_j|``, same for acceleration and jerk), so every joint respects its
limits and the motion lies exactly on the segment by construction. This is the same profile
as a 6-DoF ruckig move with ``Synchronization.Phase``, without relying on ruckig finding a
phase-synchronized solution. Consecutive segments with the same direction are merged, so
collinear intermediate waypoints are passed without stopping; zero-length segments are dropped.

A nonzero start velocity ``v0`` (the arm is moving when the plan starts):

- if ``v0`` points along the first segment and the arm can come to rest before the segment's
  end, the first move starts with that velocity and stays on the first segment;
- otherwise the arm first brakes to rest along ``v0`` (a 1-DoF ruckig velocity-interface
  move, a straight line from ``path[0]``), then returns along that same line to ``path[0]``
  (or, when ``v0`` points along the first segment and the brake overshoots its end, goes back
  to ``path[1]``) and follows the path. The brake line is the only part off the polyline;
  :attr:`Trajectory.brake_distance_rad` is its length, the bound on the deviation. With the
  default limits, braking one joint from 1 rad/s moves it 0.15 rad (in 0.3 s). A ``v0`` above the scaled
  velocity limit is braked with the acceleration and jerk limits only (the first samples then
  exceed the velocity limit: the arm already moves that fast).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import ruckig

from .config import TrajectoryConfig
from .errors import ConfigError, NonFiniteError, PlsError, ShapeError
from .robot import NDOF

log = logging.getLogger(__name__)

_MIN_SEGMENT_RAD = 1e-9  # shorter segments are dropped as duplicates
_PARALLEL_TOL = 1e-9  # |sin| of the angle below which two directions count as the same
_OK_RESULTS = (ruckig.Result.Working, ruckig.Result.Finished)


@dataclass(frozen=True)
class Trajectory:
    """A sampled joint trajectory.

    ``times_s``: (T,) time from start [s], starts at 0, strictly increasing; ``positions``:
    (T, 6) [rad]; ``velocities``: (T, 6) [rad/s]; ``accelerations``: (T, 6) [rad/s^2].
    ``brake_distance_rad``: length [rad] of the initial brake move along the start velocity,
    a bound on the deviation from the path (0 when no brake move was needed).
    """

    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    brake_distance_rad: float = field(default=0.0, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        if t.ndim != 1 or len(t) == 0:
            raise ShapeError(f"times_s: expected a non-empty (T,) array, got shape {t.shape}")
        for name in ("positions", "velocities", "accelerations"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (len(t), NDOF):
                raise ShapeError(f"{name}: expected shape {(len(t), NDOF)}, got {a.shape}")

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return float(self.times_s[-1])

    def __len__(self) -> int:
        return len(self.times_s)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (6,) [rad] and velocity (6,) [rad/s] at time ``t`` [s], clamped to
        [0, duration] and linearly interpolated between samples."""
        if not np.isfinite(t):
            raise NonFiniteError(f"sample time must be finite, got {t}")
        times = self.times_s
        if t <= times[0]:
            return self.positions[0].copy(), self.velocities[0].copy()
        if t >= times[-1]:
            return self.positions[-1].copy(), self.velocities[-1].copy()
        i = int(np.searchsorted(times, t, side="right")) - 1
        w = (t - times[i]) / (times[i + 1] - times[i])
        pos = (1 - w) * self.positions[i] + w * self.positions[i + 1]
        vel = (1 - w) * self.velocities[i] + w * self.velocities[i + 1]
        return pos, vel


@dataclass
class _Move:
    """One straight-line piece: ``q(t) = origin + s(t) * direction`` for t in [0, duration]."""

    origin: np.ndarray  # (6,) [rad]
    direction: np.ndarray  # (6,) unit
    profile: ruckig.Trajectory  # 1-DoF profile of s [rad]

    @property
    def duration(self) -> float:
        return float(self.profile.duration)


def _vector(x, what: str, n: int = NDOF) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ShapeError(f"{what}: expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{what}: must be finite, got {a.tolist()}")
    return a.copy()


def _check_cfg(cfg: TrajectoryConfig) -> None:
    for name in ("acceleration_limit_rad_s2", "jerk_limit_rad_s3", "sample_period_s"):
        v = getattr(cfg, name)
        if not (np.isfinite(v) and v > 0):
            raise ConfigError(f"trajectory.{name} must be a positive number, got {v!r}")
    if not (0 < cfg.velocity_scale <= 1.0):
        raise ConfigError(f"trajectory.velocity_scale must be in (0, 1], got {cfg.velocity_scale!r}")


def _simplify(path: np.ndarray) -> list[np.ndarray]:
    """Drop zero-length segments and merge consecutive segments of the same direction."""
    pts = [path[0]]
    for q in path[1:]:
        if np.linalg.norm(q - pts[-1]) > _MIN_SEGMENT_RAD:
            pts.append(q)
    out = [pts[0]]
    for q in pts[1:]:
        if len(out) >= 2 and _same_direction(out[-1] - out[-2], q - out[-1]):
            out[-1] = q  # the dropped point lies on the straight segment out[-2] -> q
        else:
            out.append(q)
    return out


def _same_direction(d0: np.ndarray, d1: np.ndarray) -> bool:
    n0, n1 = np.linalg.norm(d0), np.linalg.norm(d1)
    if n0 == 0 or n1 == 0:
        return False
    u0, u1 = d0 / n0, d1 / n1
    return float(u0 @ u1) > 0 and float(np.linalg.norm(u1 - (u0 @ u1) * u0)) < _PARALLEL_TOL


class _Parameterizer:
    def __init__(self, vmax: np.ndarray, amax: float, jmax: float):
        self.vmax = vmax  # (6,) [rad/s]
        self.amax = amax
        self.jmax = jmax
        self.otg = ruckig.Ruckig(1)

    def scalar_limits(self, u: np.ndarray) -> tuple[float, float, float]:
        """Limits of s along unit direction ``u`` such that every joint stays within its own."""
        au = np.abs(u)
        nz = au > 1e-15
        return (float(np.min(self.vmax[nz] / au[nz])), float(np.min(self.amax / au[nz])),
                float(np.min(self.jmax / au[nz])))

    def _solve(self, inp: ruckig.InputParameter, what: str) -> ruckig.Trajectory:
        traj = ruckig.Trajectory(1)
        res = self.otg.calculate(inp, traj)
        if res not in _OK_RESULTS:
            raise PlsError(f"ruckig failed on {what}: {res}")
        return traj

    def position_move(self, length: float, u: np.ndarray, s_dot0: float = 0.0) -> ruckig.Trajectory:
        """Profile of s from (0, s_dot0, 0) to (length, 0, 0)."""
        v, a, j = self.scalar_limits(u)
        inp = ruckig.InputParameter(1)
        inp.current_position = [0.0]
        inp.current_velocity = [float(s_dot0)]
        inp.current_acceleration = [0.0]
        inp.target_position = [float(length)]
        inp.target_velocity = [0.0]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [v]
        inp.max_acceleration = [a]
        inp.max_jerk = [j]
        return self._solve(inp, f"a {length:.4g} rad segment")

    def brake(self, speed: float, u: np.ndarray) -> ruckig.Trajectory:
        """Profile of s from (0, speed, 0) to rest (velocity interface)."""
        v, a, j = self.scalar_limits(u)
        inp = ruckig.InputParameter(1)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.current_position = [0.0]
        inp.current_velocity = [float(speed)]
        inp.current_acceleration = [0.0]
        inp.target_velocity = [0.0]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [max(v, float(speed))]
        inp.max_acceleration = [a]
        inp.max_jerk = [j]
        return self._solve(inp, f"braking from {speed:.4g} rad/s")

    def segment(self, q0: np.ndarray, q1: np.ndarray, s_dot0: float = 0.0) -> _Move:
        d = q1 - q0
        length = float(np.linalg.norm(d))
        u = d / length
        return _Move(q0, u, self.position_move(length, u, s_dot0))


def _at(move: _Move, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s, sd, sdd = move.profile.at_time(min(max(t, 0.0), move.duration))
    u = move.direction
    return move.origin + s[0] * u, sd[0] * u, sdd[0] * u


def time_parameterize(path: np.ndarray, velocity_limits: np.ndarray, cfg: TrajectoryConfig,
                      start_velocity: np.ndarray | None = None,
                      sample_waypoints: bool = False) -> Trajectory:
    """Jerk-limited trajectory through every waypoint of ``path``.

    ``path``: (N, 6) joint waypoints [rad], N >= 1, ``path[0]`` the current state;
    ``velocity_limits``: (6,) [rad/s], scaled by ``cfg.velocity_scale``; acceleration and jerk
    limits from ``cfg`` [rad/s^2, rad/s^3], the same for every joint; ``start_velocity``: (6,)
    [rad/s] at ``path[0]`` (None: zero). Samples every ``cfg.sample_period_s`` plus the exact
    final point (at rest at ``path[-1]``); ``sample_waypoints`` adds a sample at each stop so
    that linear interpolation between samples follows the polyline exactly. Raises
    :class:`ShapeError` / :class:`NonFiniteError` on bad inputs and :class:`ConfigError` on
    non-positive limits.
    """
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != NDOF or len(p) < 1:
        raise ShapeError(f"path: expected (N, {NDOF}) waypoints with N >= 1, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise NonFiniteError("path: waypoints must be finite")
    vlim = _vector(velocity_limits, "velocity_limits")
    if np.any(vlim <= 0):
        raise ConfigError(f"velocity_limits must be positive, got {vlim.tolist()}")
    _check_cfg(cfg)
    v0 = np.zeros(NDOF) if start_velocity is None else _vector(start_velocity, "start_velocity")
    par = _Parameterizer(vlim * cfg.velocity_scale, float(cfg.acceleration_limit_rad_s2),
                         float(cfg.jerk_limit_rad_s3))

    pts = _simplify(p)
    moves: list[_Move] = []
    brake_distance = 0.0
    speed = float(np.linalg.norm(v0))
    if np.any(np.abs(v0) > vlim * (1 + 1e-6)):
        log.warning("start velocity %s exceeds the velocity limits %s", v0.tolist(), vlim.tolist())
    if speed > 0:
        u_v = v0 / speed
        along_first = len(pts) >= 2 and _same_direction(pts[1] - pts[0], v0)
        first = None
        if along_first:
            u0 = (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
            first = par.segment(pts[0], pts[1], float(v0 @ u0))
            ext = first.profile.position_extrema[0]
            length = float(np.linalg.norm(pts[1] - pts[0]))
            if ext.min < -1e-12 or ext.max > length + 1e-9:
                first = None  # it would overshoot the segment's end: brake instead
        if first is not None:
            moves.append(first)
            rest = pts[1:]
        else:
            prof = par.brake(speed, u_v)
            s_b = float(prof.at_time(prof.duration)[0][0])
            q_b = pts[0] + s_b * u_v
            moves.append(_Move(pts[0], u_v, prof))
            brake_distance = s_b
            log.debug("start velocity %.3g rad/s: braking %.3g rad off the path", speed, s_b)
            # back along the brake line: to path[1] when it lies on it, else to path[0]
            rest = _simplify(np.array([q_b] + (pts[1:] if along_first else pts)))
    else:
        rest = pts
    for a, b in zip(rest[:-1], rest[1:]):
        if np.linalg.norm(b - a) > _MIN_SEGMENT_RAD:
            moves.append(par.segment(a, b))

    if not moves:
        return Trajectory(np.zeros(1), p[:1].copy(), np.zeros((1, NDOF)), np.zeros((1, NDOF)))
    starts = np.concatenate([[0.0], np.cumsum([m.duration for m in moves])])
    total = float(starts[-1])
    dt = float(cfg.sample_period_s)
    n = int(np.floor(total / dt))
    times = np.arange(n + 1) * dt
    times = times[times < total - 1e-9]
    if sample_waypoints:
        times = np.union1d(times, starts[1:-1])
        times = times[np.concatenate([[True], np.diff(times) > 1e-9])]
        times = times[times < total - 1e-9]
    times = np.append(times, total)
    idx = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(moves) - 1)
    pos = np.empty((len(times), NDOF))
    vel = np.empty_like(pos)
    acc = np.empty_like(pos)
    for i, (t, k) in enumerate(zip(times, idx)):
        pos[i], vel[i], acc[i] = _at(moves[k], t - starts[k])
    pos[0], vel[0] = p[0], v0
    pos[-1], vel[-1], acc[-1] = p[-1], 0.0, 0.0
    log.debug("trajectory: %d waypoints -> %d moves, %.3f s, %d samples", len(p), len(moves), total, len(times))
    return Trajectory(times, pos, vel, acc, brake_distance)


def max_deviation_from_path(traj: Trajectory, path: np.ndarray) -> float:
    """Largest joint-space (L2) distance [rad] of any sample of ``traj`` to the polyline
    ``path`` (N, 6)."""
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != NDOF or len(p) < 1:
        raise ShapeError(f"path: expected (N, {NDOF}) waypoints, got shape {p.shape}")
    x = np.asarray(traj.positions, dtype=float)
    if len(p) == 1:
        return float(np.max(np.linalg.norm(x - p[0], axis=1)))
    a, d = p[:-1], np.diff(p, axis=0)  # (S, 6)
    dd = np.einsum("sj,sj->s", d, d)
    rel = x[:, None, :] - a[None, :, :]  # (T, S, 6)
    w = np.einsum("tsj,sj->ts", rel, d) / np.where(dd > 0, dd, 1.0)
    w = np.clip(np.where(dd > 0, w, 0.0), 0.0, 1.0)
    dist = np.linalg.norm(rel - w[..., None] * d[None], axis=2)  # (T, S)
    return float(np.max(np.min(dist, axis=1)))
