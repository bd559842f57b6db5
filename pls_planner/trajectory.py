"""Time parameterization of a joint-space waypoint path with ruckig (jerk-limited, time-optimal).

The geometric path was collision-checked as straight joint-space segments, so the trajectory
stays on those segments, except where it blends a corner (below). Every piece of it is a ruckig
profile, so velocity, acceleration and jerk limits hold by construction, and the acceleration is
continuous where two pieces meet (zero there, or the start acceleration).

Straight pieces are computed by ruckig as 1-DoF problems in the path parameter ``s`` [rad] (arc
length in joint space, L2) along the unit direction ``u`` of the segment: ``q(t) = q_k +
s(t) u``. The scalar limits are the tightest per-joint limits projected on the direction
(``v_s = min_j v_j / |u_j|``, same for acceleration and jerk), so every joint respects its
limits and the motion lies exactly on the segment by construction. Consecutive segments with
the same direction are merged, so collinear intermediate waypoints are passed without stopping;
zero-length segments are dropped.

Corners. Without a validity callback, or with ``trajectory.blend_tolerance_rad`` 0, the
trajectory stops (zero velocity and acceleration) at every corner and each segment is one
rest-to-rest move. With a callback, each corner ``q_k`` between the directions ``u_in`` and
``u_out`` is passed at a speed ``v_k`` along the path: the arm leaves the straight line at
``q_k - r_k u_in`` with velocity ``v_k u_in`` and joins the next one at ``q_k + r_k u_out`` with
velocity ``v_k u_out``, both at zero acceleration, by one 6-DoF ruckig state-to-state move (the
blend). ``r_k = v_k T_k / 2``, where ``T_k`` is the shortest jerk-limited time in which every joint
can change its velocity by ``v_k |u_out - u_in|``. The corner speed is the largest (bisection) for
which the blend's samples stay within ``blend_tolerance_rad`` of the polyline, ``r_k`` within half
of each adjacent segment, and the straight piece between two corners can change speed without
leaving its segment (else the faster end slows down). Every blend is sampled at the check
resolution and every returned sample is passed to the callback; a corner whose blend has an
invalid state is passed more slowly (a smaller blend), down to a stop at that corner.

A nonzero start velocity ``v0`` (the arm is moving when the plan starts):

- if ``v0`` (and the start acceleration ``a0``) points along the first segment and the arm can
  come to rest before the segment's end, or, blending, reach the first corner's blend at its
  speed, the first move starts with that state and stays on the first segment;
- otherwise the arm first brakes to rest along ``v0`` (a 1-DoF ruckig velocity-interface
  move, a straight line from ``path[0]``; with an ``a0`` not along ``v0``, a 6-DoF one), then
  returns along that same line to ``path[0]`` (or, when ``v0`` points along the first segment and
  the brake overshoots its end, goes back to ``path[1]``) and follows the path. The brake line is
  the only part off the polyline besides the blends; :attr:`Trajectory.brake_distance_rad` is
  its length, the bound on its deviation. With the default limits, braking one joint from
  1 rad/s moves it 0.15 rad (in 0.3 s). A ``v0`` above the scaled velocity limit is braked with
  the acceleration and jerk limits only (the first samples then exceed the velocity limit: the
  arm already moves that fast).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import ruckig

from .config import TrajectoryConfig
from .errors import ConfigError, NonFiniteError, PlsError, ShapeError
from .robot import NDOF

log = logging.getLogger(__name__)

__all__ = ["Trajectory", "time_parameterize", "max_deviation_from_path", "velocity_bound_s", "ValidFn", "Continuation",
           "continuation"]

ValidFn = Callable[[np.ndarray], np.ndarray]
"""(T, 6) joint states [rad] -> (T,) bool, True where valid (e.g. ``CollisionWorld.valid_batch``)."""

_MIN_SEGMENT_RAD = 1e-9  # shorter segments are dropped as duplicates
_PARALLEL_TOL = 1e-9  # |sin| of the angle below which two directions count as the same
_OK_RESULTS = (ruckig.Result.Working, ruckig.Result.Finished)
_MIN_CORNER_SPEED = 1e-3  # [rad/s] below this a corner is a stop
_REVERSAL_COS = -0.95  # a corner that turns back more sharply than this is a stop
_SCALING_STEPS = 4  # corner-speed guesses that scale with the square root of the deviation bound
_BISECTION_STEPS = 8  # then bisection
_SLOWDOWN = 0.7  # factor on a corner speed whose straight neighbour cannot change speed in time
_SHRINK = 0.5  # factor on a corner speed whose blend has an invalid state
_MAX_SHRINKS = 4  # then the corner stops
_MIN_BLEND_SAMPLES = 16  # checked states of one blend, at least
_DEVIATION_OVERSAMPLING = 4  # the deviation is measured on this many times as many states


@dataclass(frozen=True)
class Trajectory:
    """A sampled joint trajectory.

    ``times_s``: (T,) time from start [s], starts at 0, strictly increasing; ``positions``:
    (T, 6) [rad]; ``velocities``: (T, 6) [rad/s]; ``accelerations``: (T, 6) [rad/s^2].
    ``brake_distance_rad``: length [rad] of the initial brake move along the start velocity,
    a bound on the deviation from the path (0 when no brake move was needed).
    ``blend_deviation_rad``: largest deviation [rad] of a corner blend's checked states from
    the polyline (0: no blend); ``corners``: interior corners of the simplified path;
    ``stops``: those the trajectory stops at; ``checked_states``: states passed to the validity
    callback; ``samples_valid``: whether every checked state was valid (None: no callback;
    False only where a straight piece, i.e. the path itself, has an invalid state);
    ``off_path_s``: the time intervals [s] of the pieces that leave the path's straight segments
    (blends, a brake); elsewhere the trajectory moves along a segment, and a new plan may start
    from its state there (:meth:`state`) with the velocity and acceleration along that segment.
    """

    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    brake_distance_rad: float = field(default=0.0, compare=False)
    blend_deviation_rad: float = field(default=0.0, compare=False)
    corners: int = field(default=0, compare=False)
    stops: int = field(default=0, compare=False)
    checked_states: int = field(default=0, compare=False)
    samples_valid: bool | None = field(default=None, compare=False)
    off_path_s: tuple[tuple[float, float], ...] = field(default=(), compare=False)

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

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (6,) [rad], velocity (6,) [rad/s] and acceleration (6,) [rad/s^2] at time
        ``t`` [s], clamped to [0, duration] and linearly interpolated between samples."""
        pos, vel = self.sample(t)
        times = self.times_s
        if t <= times[0]:
            return pos, vel, self.accelerations[0].copy()
        if t >= times[-1]:
            return pos, vel, self.accelerations[-1].copy()
        i = int(np.searchsorted(times, t, side="right")) - 1
        w = (t - times[i]) / (times[i + 1] - times[i])
        return pos, vel, (1 - w) * self.accelerations[i] + w * self.accelerations[i + 1]

    def retimed(self, factor: float) -> "Trajectory":
        """The same motion run ``factor`` (> 0) times as fast, as a controller's speed scaling
        runs it: times divided by the factor, velocities times it, accelerations times its
        square, :attr:`off_path_s` divided by it; the other fields kept."""
        f = float(factor)
        if not (np.isfinite(f) and f > 0):
            raise ConfigError(f"retiming factor must be a positive number, got {factor!r}")
        return dataclasses.replace(self, times_s=np.asarray(self.times_s) / f, velocities=np.asarray(self.velocities) * f,
                                   accelerations=np.asarray(self.accelerations) * f * f,
                                   off_path_s=tuple((a / f, b / f) for a, b in self.off_path_s))

    def on_path(self, t: float) -> bool:
        """Whether time ``t`` [s] lies outside every interval of :attr:`off_path_s`."""
        return not any(a <= t <= b for a, b in self.off_path_s)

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


class _Profiles:
    """A ruckig trajectory's jerk-constant phases as arrays, evaluated in numpy at many times
    (``at_time`` per sample where a profile has a brake or acceleration pre-phase)."""

    def __init__(self, traj: ruckig.Trajectory):
        self.traj = traj
        self.duration = float(traj.duration)
        prs = traj.profiles
        self.exact = len(prs) == 1 and not any(pr.brake.duration > 0 or pr.accel.duration > 0 for pr in prs[0])
        if self.exact:
            prs = prs[0]
            self.cum = np.cumsum(np.array([pr.t for pr in prs]), axis=1)  # (D, 7) phase ends
            self.p = np.array([pr.p for pr in prs])  # (D, 8)
            self.v = np.array([pr.v for pr in prs])
            self.a = np.array([pr.a for pr in prs])
            self.j = np.array([pr.j for pr in prs])  # (D, 7)

    def states(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations (T, D) at ``times`` (T,) [s], clamped to
        [0, duration]."""
        t = np.clip(np.asarray(times, dtype=float), 0.0, self.duration)
        if not self.exact:
            out = [self.traj.at_time(float(x)) for x in t]
            return tuple(np.array([o[m] for o in out]) for m in range(3))
        i = np.minimum(np.sum(t[:, None, None] >= self.cum[None, :, :], axis=2), 6)  # (T, D)
        d = np.arange(self.cum.shape[0])[None, :]
        start = np.where(i > 0, self.cum[d, np.maximum(i - 1, 0)], 0.0)
        dt = t[:, None] - start
        p0, v0, a0, j = self.p[d, i], self.v[d, i], self.a[d, i], self.j[d, i]
        return (p0 + dt * (v0 + dt * (a0 / 2 + dt * j / 6)), v0 + dt * (a0 + dt * j / 2), a0 + dt * j)


class _Piece(Protocol):
    corner: int  # the corner a blend passes (-1: not a blend)

    @property
    def duration(self) -> float: ...

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def at_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass
class _Move:
    """One straight-line piece: ``q(t) = origin + s(t) * direction`` for t in [0, duration]."""

    origin: np.ndarray  # (6,) [rad]
    direction: np.ndarray  # (6,) unit
    profile: ruckig.Trajectory  # 1-DoF profile of s [rad]
    corner: int = -1

    @property
    def duration(self) -> float:
        return float(self.profile.duration)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, sd, sdd = self.profile.at_time(min(max(t, 0.0), self.duration))
        u = self.direction
        return self.origin + s[0] * u, sd[0] * u, sdd[0] * u

    def at_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, sd, sdd = _cached(self).states(t)
        u = self.direction
        return self.origin + s * u, sd * u, sdd * u


@dataclass
class _Free:
    """A 6-DoF ruckig piece (a corner blend, or a brake with an acceleration off its line)."""

    profile: ruckig.Trajectory
    corner: int = -1

    @property
    def duration(self) -> float:
        return float(self.profile.duration)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, v, a = self.profile.at_time(min(max(t, 0.0), self.duration))
        return np.asarray(q), np.asarray(v), np.asarray(a)

    def states(self, n: int) -> np.ndarray:
        """(n + 1, 6) positions at n + 1 evenly spaced times, both ends included."""
        return _cached(self).states(np.linspace(0.0, self.duration, n + 1))[0]

    def at_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _cached(self).states(t)


def _cached(piece) -> _Profiles:
    if getattr(piece, "_arrays", None) is None:
        piece._arrays = _Profiles(piece.profile)
    return piece._arrays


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
    if not (np.isfinite(cfg.blend_tolerance_rad) and cfg.blend_tolerance_rad >= 0):
        raise ConfigError(f"trajectory.blend_tolerance_rad must be >= 0, got {cfg.blend_tolerance_rad!r}")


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


def _segment_distances(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T,) L2 distance of the states ``x`` (T, 6) to the segment a -> b."""
    d = b - a
    dd = float(d @ d)
    w = np.zeros(len(x)) if dd == 0 else np.clip((x - a) @ d / dd, 0.0, 1.0)
    return np.linalg.norm(x - a - w[:, None] * d, axis=1)


class _Parameterizer:
    def __init__(self, vmax: np.ndarray, amax: float, jmax: float):
        self.vmax = vmax  # (6,) [rad/s]
        self.amax = amax
        self.jmax = jmax
        self.otg = ruckig.Ruckig(1)
        self.otg6 = ruckig.Ruckig(NDOF)

    def scalar_limits(self, u: np.ndarray) -> tuple[float, float, float]:
        """Limits of s along unit direction ``u`` such that every joint stays within its own."""
        au = np.abs(u)
        nz = au > 1e-15
        return (float(np.min(self.vmax[nz] / au[nz])), float(np.min(self.amax / au[nz])),
                float(np.min(self.jmax / au[nz])))

    def _solve(self, inp: ruckig.InputParameter, what: str, dofs: int = 1) -> ruckig.Trajectory:
        traj = ruckig.Trajectory(dofs)
        res = (self.otg if dofs == 1 else self.otg6).calculate(inp, traj)
        if res not in _OK_RESULTS:
            raise PlsError(f"ruckig failed on {what}: {res}")
        return traj

    def line_move(self, length: float, u: np.ndarray, s_dot0: float = 0.0, s_ddot0: float = 0.0,
                  s_dot1: float = 0.0) -> ruckig.Trajectory:
        """Profile of s from (0, s_dot0, s_ddot0) to (length, s_dot1, 0)."""
        v, a, j = self.scalar_limits(u)
        inp = ruckig.InputParameter(1)
        inp.current_position = [0.0]
        inp.current_velocity = [float(s_dot0)]
        inp.current_acceleration = [float(s_ddot0)]
        inp.target_position = [float(length)]
        inp.target_velocity = [float(s_dot1)]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [v]
        inp.max_acceleration = [a]
        inp.max_jerk = [j]
        return self._solve(inp, f"a {length:.4g} rad segment")

    def position_move(self, length: float, u: np.ndarray, s_dot0: float = 0.0, s_ddot0: float = 0.0) -> ruckig.Trajectory:
        """Profile of s from (0, s_dot0, s_ddot0) to (length, 0, 0)."""
        return self.line_move(length, u, s_dot0, s_ddot0)

    def brake(self, speed: float, u: np.ndarray, accel: float = 0.0) -> ruckig.Trajectory:
        """Profile of s from (0, speed, accel) to rest (velocity interface)."""
        v, a, j = self.scalar_limits(u)
        inp = ruckig.InputParameter(1)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.current_position = [0.0]
        inp.current_velocity = [float(speed)]
        inp.current_acceleration = [float(accel)]
        inp.target_velocity = [0.0]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [max(v, float(speed))]
        inp.max_acceleration = [max(a, abs(float(accel)))]
        inp.max_jerk = [j]
        return self._solve(inp, f"braking from {speed:.4g} rad/s")

    def brake6(self, q0: np.ndarray, v0: np.ndarray, a0: np.ndarray) -> ruckig.Trajectory:
        """Per-joint brake from (q0, v0, a0) to rest (velocity interface, 6 DoF)."""
        inp = ruckig.InputParameter(NDOF)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.current_position = q0.tolist()
        inp.current_velocity = v0.tolist()
        inp.current_acceleration = a0.tolist()
        inp.target_velocity = [0.0] * NDOF
        inp.target_acceleration = [0.0] * NDOF
        inp.max_velocity = np.maximum(self.vmax, np.abs(v0)).tolist()
        inp.max_acceleration = np.maximum(self.amax, np.abs(a0)).tolist()
        inp.max_jerk = [self.jmax] * NDOF
        return self._solve(inp, "braking", NDOF)

    def state_move(self, q0: np.ndarray, v0: np.ndarray, q1: np.ndarray, v1: np.ndarray) -> ruckig.Trajectory | None:
        """6-DoF time-synchronized move from (q0, v0, 0) to (q1, v1, 0); None when ruckig finds none."""
        inp = ruckig.InputParameter(NDOF)
        inp.current_position = q0.tolist()
        inp.current_velocity = v0.tolist()
        inp.current_acceleration = [0.0] * NDOF
        inp.target_position = q1.tolist()
        inp.target_velocity = v1.tolist()
        inp.target_acceleration = [0.0] * NDOF
        inp.max_velocity = self.vmax.tolist()
        inp.max_acceleration = [self.amax] * NDOF
        inp.max_jerk = [self.jmax] * NDOF
        traj = ruckig.Trajectory(NDOF)
        try:
            return traj if self.otg6.calculate(inp, traj) in _OK_RESULTS else None
        except ruckig.RuckigError:  # an input at a limit, within floating point
            return None

    def segment(self, q0: np.ndarray, q1: np.ndarray, s_dot0: float = 0.0, s_ddot0: float = 0.0) -> _Move:
        d = q1 - q0
        length = float(np.linalg.norm(d))
        u = d / length
        return _Move(q0, u, self.position_move(length, u, s_dot0, s_ddot0))


def _change_time(dv: np.ndarray, a: float, j: float) -> np.ndarray:
    """Shortest time [s] to change a velocity by ``dv`` from and to zero acceleration with
    acceleration limit ``a`` and jerk limit ``j``."""
    dv = np.abs(dv)
    return np.where(dv <= a * a / j, 2.0 * np.sqrt(dv / j), dv / a + a / j)


class _Blender:
    """Corner speeds and blends of the polyline ``pts`` (M, 6) that starts with speed ``sd0`` and
    acceleration ``sdd0`` along its first segment and ends at rest (see the module docstring)."""

    def __init__(self, par: _Parameterizer, pts: list[np.ndarray], sd0: float, sdd0: float, tol: float,
                 valid: ValidFn, resolution_rad: float):
        self.par = par
        self.P = np.array(pts)
        d = np.diff(self.P, axis=0)
        self.L = np.linalg.norm(d, axis=1)  # (S,)
        self.u = d / self.L[:, None]
        self.M = len(pts)
        self.sd0, self.sdd0 = sd0, sdd0
        self.tol = tol
        self.valid = valid
        self.res = resolution_rad
        self.v = np.zeros(self.M)  # speed along the path at each node
        self.v[0] = sd0
        self.blends: dict[int, tuple[_Free, float, float, np.ndarray]] = {}  # k -> (piece, r, deviation, states)
        self.shrinks = np.zeros(self.M, dtype=int)
        self.verified: dict[int, float] = {}  # corner -> the speed at which its blend's states were valid
        self.checked = 0

    # -- one corner ------------------------------------------------------------------------
    def radius(self, k: int, v: float) -> float:
        dv = v * float(np.max(np.abs(self.u[k] - self.u[k - 1])))  # the largest joint velocity change
        return float(v * _change_time(dv, self.par.amax, self.par.jmax) / 2.0)

    def speed_for_radius(self, k: int, r: float) -> float:
        """The corner speed whose blend radius is ``r`` (the inverse of :meth:`radius`)."""
        c = float(np.max(np.abs(self.u[k] - self.u[k - 1])))
        a, j = self.par.amax, self.par.jmax
        if c <= 0:
            return np.inf
        v = (r * np.sqrt(j / c)) ** (2.0 / 3.0)  # r = v sqrt(v c / j) while v c <= a^2 / j
        if v * c <= a * a / j:
            return float(v)
        # r = v (v c / a + a / j) / 2
        return float((-a / j + np.sqrt((a / j) ** 2 + 8.0 * c * r / a)) / (2.0 * c / a))

    def blend(self, k: int, v: float) -> tuple[_Free, float, float, np.ndarray] | None:
        """The blend of corner ``k`` at speed ``v``: piece, r, deviation from the two segments,
        its states at the check resolution; None when ruckig finds no move."""
        r = self.radius(k, v)
        q = self.P[k]
        u0, u1 = self.u[k - 1], self.u[k]
        prof = self.par.state_move(q - r * u0, v * u0, q + r * u1, v * u1)
        if prof is None:
            return None
        piece = _Free(prof, k)
        n = max(_MIN_BLEND_SAMPLES, int(np.ceil(float(prof.duration) * v / self.res)))
        m = n * _DEVIATION_OVERSAMPLING
        x = piece.states(m)
        arc = float(np.sum(np.linalg.norm(np.diff(x, axis=0), axis=1)))
        if arc > n * self.res:  # checked states at most the resolution apart along the blend
            n = int(np.ceil(arc / self.res))
            m = n * _DEVIATION_OVERSAMPLING
            x = piece.states(m)
        dist = self.corner_distances(k, x)
        i = int(np.argmax(dist))
        dev, t_peak, step = float(dist[i]), i * piece.duration / m, piece.duration / m
        for _ in range(3):  # zoom in on the peak: it is a kink where the nearest segment changes
            ts = np.linspace(max(0.0, t_peak - step), min(piece.duration, t_peak + step), 17)
            d = self.corner_distances(k, piece.at_times(ts)[0])
            j = int(np.argmax(d))
            dev, t_peak, step = max(dev, float(d[j])), float(ts[j]), step / 8
        return piece, r, dev, x[::_DEVIATION_OVERSAMPLING]

    def corner_distances(self, k: int, x: np.ndarray) -> np.ndarray:
        """(T,) distance of the states ``x`` to the two segments at corner ``k``."""
        q = self.P[k]
        return np.minimum(_segment_distances(x, self.P[k - 1], q), _segment_distances(x, q, self.P[k + 1]))

    def corner_speed(self, k: int, v_hi: float | None = None) -> float:
        """Largest corner speed <= ``v_hi`` (None: the limits) whose blend keeps the deviation
        bound and half of each adjacent segment; 0 when there is none."""
        u0, u1 = self.u[k - 1], self.u[k]
        if float(u0 @ u1) < _REVERSAL_COS:
            return 0.0
        cap = min(self.par.scalar_limits(u0)[0], self.par.scalar_limits(u1)[0]) * (1 - 1e-9)
        if v_hi is not None:
            cap = min(cap, v_hi)
        cap = min(cap, self.speed_for_radius(k, 0.5 * min(self.L[k - 1], self.L[k])))
        v, best = cap, None
        for _ in range(_SCALING_STEPS):  # the deviation grows about as the square of the speed
            if v < _MIN_CORNER_SPEED:
                break
            b = self.blend(k, v)
            if b is None:
                break
            if b[2] <= self.tol:
                best = (v, b)
                break
            v *= 0.995 * np.sqrt(self.tol / b[2])
        if best is None:  # bisection below the last speed tried
            lo, hi = 0.0, min(v, cap)
            for _ in range(_BISECTION_STEPS):
                mid = 0.5 * (lo + hi)
                if mid < _MIN_CORNER_SPEED:
                    break
                b = self.blend(k, mid)
                if b is not None and b[2] <= self.tol:
                    lo, best = mid, (mid, b)
                else:
                    hi = mid
        if best is None:
            return 0.0
        self.blends[k] = best[1]
        return best[0]

    def set_speed(self, k: int, v_hi: float) -> None:
        self.blends.pop(k, None)
        self.v[k] = self.corner_speed(k, v_hi) if v_hi >= _MIN_CORNER_SPEED else 0.0

    def r(self, k: int) -> float:
        return self.blends[k][1] if (0 < k < self.M - 1 and self.v[k] > 0) else 0.0

    # -- straight pieces ---------------------------------------------------------------------
    def straight(self, k: int) -> _Move | None:
        """Segment ``k`` from the end of corner k's blend to the start of corner k+1's; None
        when it cannot change speed within that stretch."""
        a, b = self.r(k), self.r(k + 1)
        d = float(self.L[k] - a - b)
        if d < -1e-12:
            return None
        d = max(d, 0.0)
        va, vb = float(self.v[k]), float(self.v[k + 1])
        aa = self.sdd0 if k == 0 else 0.0
        if d <= _MIN_SEGMENT_RAD and abs(va - vb) < 1e-9 and aa == 0.0:
            return _Move(self.P[k] + a * self.u[k], self.u[k], _still())
        try:
            prof = self.par.line_move(d, self.u[k], va, aa, vb)
        except PlsError:
            return None
        ext = prof.position_extrema[0]
        if ext.min < -1e-9 or ext.max > d + 1e-9:
            return None
        return _Move(self.P[k] + a * self.u[k], self.u[k], prof)

    def feasible(self) -> list[_Move] | None:
        """The straight pieces, slowing corners down until each can be driven; None when the
        start state cannot reach the first corner even with that corner a stop."""
        for _ in range(200):
            moves: list[_Move] = []
            for k in range(self.M - 1):
                m = self.straight(k)
                if m is None:
                    ends = [i for i in (k, k + 1) if 0 < i < self.M - 1 and self.v[i] > 0]
                    if not ends:
                        return None
                    i = max(ends, key=lambda i: self.v[i])
                    self.set_speed(i, _SLOWDOWN * self.v[i])
                    break
                moves.append(m)
            else:
                return moves
        return None

    def initial_speeds(self) -> None:
        for k in range(1, self.M - 1):
            self.v[k] = self.corner_speed(k)

    def check_blends(self) -> list[int]:
        """The blended corners whose blend, not checked at its present speed yet, has an invalid
        state (one batched call)."""
        ks = [k for k in range(1, self.M - 1) if self.v[k] > 0 and self.verified.get(k) != self.v[k]]
        if not ks:
            return []
        x = np.concatenate([self.blends[k][3] for k in ks])
        ok = np.asarray(self.valid(x), dtype=bool)
        self.checked += len(x)
        bad, i = [], 0
        for k in ks:
            n = len(self.blends[k][3])
            if ok[i:i + n].all():
                self.verified[k] = float(self.v[k])
            else:
                bad.append(k)
            i += n
        return bad

    def shrink(self, ks: list[int]) -> None:
        for k in ks:
            self.shrinks[k] += 1
            self.set_speed(k, _SHRINK * self.v[k] if self.shrinks[k] < _MAX_SHRINKS else 0.0)

    def settle(self) -> list[_Move] | None:
        """Straight pieces that can be driven and blends whose checked states are all valid:
        slows down and shrinks corners until both hold (each corner shrinks at most
        ``_MAX_SHRINKS`` times, then stops); None as :meth:`feasible`."""
        while True:
            moves = self.feasible()
            if moves is None:
                return None
            bad = self.check_blends()
            if not bad:
                return moves
            self.shrink(bad)

    def pieces(self, moves: list[_Move]) -> list[_Piece]:
        out: list[_Piece] = []
        for k, m in enumerate(moves):
            if k > 0 and self.v[k] > 0:
                out.append(self.blends[k][0])
            if m.duration > 0:
                out.append(m)
        return out


def _still() -> ruckig.Trajectory:
    """A zero-duration 1-DoF profile (no motion)."""
    inp = ruckig.InputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [0.0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [1.0]
    inp.max_acceleration = [1.0]
    inp.max_jerk = [1.0]
    traj = ruckig.Trajectory(1)
    ruckig.Ruckig(1).calculate(inp, traj)
    return traj


@dataclass
class _Plan:
    """The pieces of a trajectory; ``prefix``: those before the blended polyline (a brake and
    the line back), ``blender``: the blended polyline's corners (None: no blends)."""

    pieces: list[_Piece]
    brake_distance: float = 0.0
    blender: _Blender | None = None
    prefix: list[_Piece] = field(default_factory=list)


def _rest_to_rest(par: _Parameterizer, pts: list[np.ndarray]) -> list[_Piece]:
    return [par.segment(a, b) for a, b in zip(pts[:-1], pts[1:]) if np.linalg.norm(b - a) > _MIN_SEGMENT_RAD]


def _follow(par: _Parameterizer, pts: list[np.ndarray], sd0: float, sdd0: float, blend: tuple | None) -> _Plan | None:
    """The polyline ``pts`` from speed ``sd0`` and acceleration ``sdd0`` along its first segment,
    corners blended when ``blend`` = (tol, valid, resolution) is given; None when the start
    state cannot be followed along the first segment."""
    if blend is None or len(pts) < 3:
        if len(pts) < 2:
            return _Plan([]) if sd0 == 0 and sdd0 == 0 else None
        first = par.segment(pts[0], pts[1], sd0, sdd0)
        if sd0 != 0 or sdd0 != 0:
            ext = first.profile.position_extrema[0]
            if ext.min < -1e-12 or ext.max > float(np.linalg.norm(pts[1] - pts[0])) + 1e-9:
                return None  # it would overshoot the segment's end
        return _Plan([first] + _rest_to_rest(par, pts[1:]))
    tol, valid, res = blend
    b = _Blender(par, pts, sd0, sdd0, tol, valid, res)
    b.initial_speeds()
    moves = b.settle()
    if moves is None:
        return None
    return _Plan(b.pieces(moves), blender=b)


def _start(par: _Parameterizer, pts: list[np.ndarray], v0: np.ndarray, a0: np.ndarray, blend: tuple | None) -> _Plan:
    """The pieces from the start state (pts[0], v0, a0) through ``pts``."""
    speed = float(np.linalg.norm(v0))
    if speed == 0 and not np.any(a0):
        return _follow(par, pts, 0.0, 0.0, blend)
    along_first = len(pts) >= 2 and _same_direction(pts[1] - pts[0], v0 if speed > 0 else a0)
    if along_first:
        u0 = (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
        a_along = float(a0 @ u0)
        if np.linalg.norm(a0 - a_along * u0) <= 1e-9 * max(1.0, float(np.linalg.norm(a0))):
            plan = _follow(par, pts, float(v0 @ u0), a_along, blend)
            if plan is not None:
                return plan
    if speed == 0:  # at rest with an acceleration that cannot be followed along the first segment
        u_v = a0 / np.linalg.norm(a0)
    else:
        u_v = v0 / speed
    if np.linalg.norm(a0 - float(a0 @ u_v) * u_v) <= 1e-9 * max(1.0, float(np.linalg.norm(a0))):
        prof = par.brake(speed, u_v, float(a0 @ u_v))
        s_b = float(prof.at_time(prof.duration)[0][0])
        q_b = pts[0] + s_b * u_v
        brake: _Piece = _Move(pts[0], u_v, prof)
        dist = abs(s_b)
        if prof.position_extrema[0].max > s_b + 1e-12 or prof.position_extrema[0].min < min(0.0, s_b) - 1e-12:
            dist = max(abs(prof.position_extrema[0].max), abs(prof.position_extrema[0].min))
    else:  # an acceleration off the brake line: per-joint brake, a short curve
        prof = par.brake6(pts[0], v0, a0)
        brake = _Free(prof)
        xs = brake.states(64)
        q_b = xs[-1]
        dist = float(np.max(np.linalg.norm(xs - pts[0], axis=1)))
        along_first = False
    log.debug("start velocity %.3g rad/s: braking %.3g rad off the path", speed, dist)
    # back along the brake line: to path[1] when it lies on it, else to path[0]
    rest = _simplify(np.array([q_b] + (pts[1:] if along_first else pts)))
    if len(rest) >= 2:
        tail = _follow(par, rest[1:], 0.0, 0.0, blend) if len(rest) >= 3 else _Plan([])
        back = par.segment(rest[0], rest[1])
        return _Plan([brake, back] + tail.pieces, dist, tail.blender, [brake, back])
    return _Plan([brake], dist, None, [brake])


def time_parameterize(path: np.ndarray, velocity_limits: np.ndarray, cfg: TrajectoryConfig,
                      start_velocity: np.ndarray | None = None,
                      sample_waypoints: bool = False, *, start_acceleration: np.ndarray | None = None,
                      valid: ValidFn | None = None, resolution_rad: float = 0.05) -> Trajectory:
    """Jerk-limited trajectory along ``path``.

    ``path``: (N, 6) joint waypoints [rad], N >= 1, ``path[0]`` the current state;
    ``velocity_limits``: (6,) [rad/s], scaled by ``cfg.velocity_scale``; acceleration and jerk
    limits from ``cfg`` [rad/s^2, rad/s^3], the same for every joint; ``start_velocity`` and
    ``start_acceleration``: (6,) [rad/s, rad/s^2] at ``path[0]`` (None: zero); along the first
    segment they are followed on the path, else the arm brakes first (module docstring).
    ``valid``: (T, 6) -> (T,) bool, True where a state is valid; with it and
    ``cfg.blend_tolerance_rad`` > 0 corners are blended (module docstring), each blend's states
    ``resolution_rad`` [rad] apart and every returned sample are passed to it; without it the
    trajectory stops at every corner. Samples every ``cfg.sample_period_s`` plus the exact
    final point (at rest at ``path[-1]``); ``sample_waypoints`` adds a sample where each piece
    starts (each stop, each blend's ends) so that linear interpolation between samples follows
    the polyline exactly along its straight pieces. Raises :class:`ShapeError` /
    :class:`NonFiniteError` on bad inputs and :class:`ConfigError` on non-positive limits.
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
    if not (np.isfinite(resolution_rad) and resolution_rad > 0):
        raise ConfigError(f"resolution_rad must be positive, got {resolution_rad!r}")
    v0 = np.zeros(NDOF) if start_velocity is None else _vector(start_velocity, "start_velocity")
    a0 = np.zeros(NDOF) if start_acceleration is None else _vector(start_acceleration, "start_acceleration")
    par = _Parameterizer(vlim * cfg.velocity_scale, float(cfg.acceleration_limit_rad_s2),
                         float(cfg.jerk_limit_rad_s3))
    if np.any(np.abs(v0) > vlim * (1 + 1e-6)):
        log.warning("start velocity %s exceeds the velocity limits %s", v0.tolist(), vlim.tolist())
    blend = (float(cfg.blend_tolerance_rad), valid, float(resolution_rad)) \
        if valid is not None and cfg.blend_tolerance_rad > 0 else None
    pts = _simplify(p)
    corners = max(0, len(pts) - 2)
    plan = _start(par, pts, v0, a0, blend)
    moves = [m for m in plan.pieces if m.duration > 0]
    if not moves:
        return Trajectory(np.zeros(1), p[:1].copy(), np.zeros((1, NDOF)), np.zeros((1, NDOF)), corners=corners,
                          stops=corners)
    b = plan.blender
    checked = 0
    ok: bool | None = None
    while True:  # ends: each round shrinks a blend, and a corner shrunk _MAX_SHRINKS times stops
        times, pos, vel, acc, starts, idx = _sample(moves, cfg, sample_waypoints)
        pos[0], vel[0], acc[0] = p[0], v0, a0
        pos[-1], vel[-1], acc[-1] = p[-1], 0.0, 0.0
        if valid is None:
            break
        okv = np.asarray(valid(pos), dtype=bool)
        checked = len(pos) + (b.checked if b is not None else 0)
        bad_blends = sorted({moves[i].corner for i in idx[~okv] if moves[i].corner > 0})
        if b is None or not bad_blends:
            ok = bool(okv.all())
            if not ok:
                log.warning("%d of %d trajectory samples are invalid on the path's straight segments",
                            int((~okv).sum()), len(okv))
            break
        b.shrink(bad_blends)  # a sample between the checked blend states: shrink that blend too
        tail = b.settle()
        if tail is None:  # a slower corner only eases its neighbours
            raise PlsError("corner blends: no feasible speeds after shrinking a blend")
        moves = [m for m in plan.prefix + b.pieces(tail) if m.duration > 0]
    stops = corners - (0 if b is None else int(np.sum(b.v[1:-1] > 0)))
    dev = 0.0 if b is None else max([b.blends[k][2] for k in range(1, b.M - 1) if b.v[k] > 0] + [0.0])
    log.debug("trajectory: %d waypoints -> %d pieces, %.3f s, %d samples, %d of %d corners blended",
              len(p), len(moves), times[-1], len(times), corners - stops, corners)
    off = tuple((float(starts[i]), float(starts[i + 1])) for i, m in enumerate(moves)
                if isinstance(m, _Free) or any(m is x for x in plan.prefix))
    return Trajectory(times, pos, vel, acc, plan.brake_distance, dev, corners, stops, checked, ok, off)


def _sample(moves: list[_Piece], cfg: TrajectoryConfig, sample_waypoints: bool):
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
    for k in np.unique(idx):
        sel = idx == k
        pos[sel], vel[sel], acc[sel] = moves[k].at_times(times[sel] - starts[k])
    return times, pos, vel, acc, starts, idx


def velocity_bound_s(path: np.ndarray, velocity_limits: np.ndarray) -> float:
    """The velocity-only lower bound [s] of the time along the polyline ``path`` (N, 6): each
    segment at the largest speed its direction allows (infinite acceleration)."""
    p = np.asarray(path, dtype=float)
    vlim = _vector(velocity_limits, "velocity_limits")
    if len(p) < 2:
        return 0.0
    d = np.abs(np.diff(p, axis=0))
    return float(np.sum(np.max(d / vlim, axis=1)))


@dataclass(frozen=True)
class Continuation:
    """Where a new plan can take over a running trajectory: at ``t_s`` [s] (its own time axis)
    the arm is at ``q`` moving with ``v`` and ``a`` along the segment ``path[index - 1] ->
    path[index]``; a new path ``[q, path[index], ...]`` started with ``start_velocity=v,
    start_acceleration=a`` continues it without a stop."""

    t_s: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    index: int


def continuation(traj: Trajectory, path: np.ndarray, t_min_s: float) -> Continuation | None:
    """The first sample of ``traj`` (parameterized along ``path`` (N, 6)) at or after
    ``t_min_s`` [s] that moves along one of the path's straight segments, outside its blends and
    brake (:attr:`Trajectory.off_path_s`); None when there is none before its end (the arm is
    then in its last blend or on the final approach; a new plan starts at the end)."""
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != NDOF or len(p) < 2:
        raise ShapeError(f"path: expected (N >= 2, {NDOF}) waypoints, got shape {p.shape}")
    a, d = p[:-1], np.diff(p, axis=0)
    dd = np.einsum("sj,sj->s", d, d)
    for i in np.flatnonzero(traj.times_s >= t_min_s):
        t = float(traj.times_s[i])
        if i == len(traj) - 1 or not traj.on_path(t):
            continue
        q, v, acc = traj.positions[i], traj.velocities[i], traj.accelerations[i]
        if not np.any(v):
            continue
        w = np.einsum("sj,sj->s", q - a, d) / np.where(dd > 0, dd, 1.0)
        dist = np.linalg.norm(q - a - np.clip(w, 0, 1)[:, None] * d, axis=1)
        ok = np.flatnonzero((dd > 0) & (dist < 1e-9) & (w < 1 - 1e-9) & (d @ v > 0))
        if len(ok):
            return Continuation(t, q.copy(), v.copy(), acc.copy(), int(ok[0]) + 1)
    return None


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
