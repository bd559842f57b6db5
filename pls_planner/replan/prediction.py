"""The other arm's (and our own) state estimate and its extrapolation, without ROS: an
:class:`ArmStateEstimator` per arm turns timestamped joint states into a :class:`Prediction`
(constant velocity, braked at the joint limits, capped by the velocity limits).

Times are seconds on one clock (the node's); joint vectors (6,) [rad].
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..robot import NDOF

__all__ = ["ArmStateEstimator", "Prediction"]


@dataclass(frozen=True)
class Prediction:
    """Extrapolation of an arm from its latest state ``q`` at ``t_ref``: constant joint velocity
    ``v``, ``q(t) = q + v (t - t_ref)``; with an acceleration ``a`` (n,) [rad/s^2] each joint
    moves at constant acceleration, a joint that brakes stops where its velocity reaches zero
    (it does not turn back), one that speeds up does so up to ``v_max`` (n,) [rad/s] and goes on
    at that speed. The time offset is capped at ``horizon_s`` (0: no cap) and the result
    clipped to [lower, upper]."""

    t_ref: float
    q: np.ndarray
    v: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    horizon_s: float = 0.0
    a: np.ndarray | None = None
    v_max: np.ndarray | None = None

    @property
    def speed(self) -> float:
        """Joint-space L2 speed [rad/s]: now, or with an acceleration the larger of now and
        0.5 s on (what the checks sample their time steps for)."""
        v = float(np.linalg.norm(self.v))
        if self.a is None:
            return v
        return max(v, float(np.linalg.norm(self._motion(np.array([0.5]))[1][0])))

    @property
    def moving(self) -> bool:
        return float(np.linalg.norm(self.v)) > 1e-6 or (self.a is not None and float(np.linalg.norm(self.a)) > 1e-6)

    def _motion(self, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) time offsets -> (N, n) displacements and (N, n) velocities then."""
        if self.a is None:
            return dt[:, None] * self.v[None, :], np.broadcast_to(self.v[None, :], (len(dt), len(self.v)))
        v, a = self.v[None, :], self.a[None, :]
        safe_a = np.where(np.abs(a) > 1e-12, a, 1.0)
        braking = (a * v < 0)
        # time each joint moves at constant acceleration: to a stop (braking) or to v_max
        t_acc = np.full(a.shape, np.inf)
        t_acc = np.where(braking, -v / safe_a, t_acc)
        if self.v_max is not None:
            vm = np.broadcast_to(self.v_max[None, :], a.shape)
            to_cap = np.where(np.abs(a) > 1e-12, (np.sign(a) * vm - v) / safe_a, np.inf)
            t_acc = np.where(~braking, np.maximum(0.0, to_cap), t_acc)
        t1 = np.minimum(dt[:, None], t_acc)
        v1 = v + a * t1  # the velocity at dt: zero once stopped, the capped speed once there
        v1 = np.where(braking & (dt[:, None] >= t_acc), 0.0, v1)
        return v * t1 + 0.5 * a * t1 * t1 + v1 * np.maximum(0.0, dt[:, None] - t1), v1

    def at(self, t: float) -> np.ndarray:
        return self.at_many(np.array([float(t)]))[0]

    def at_many(self, t: np.ndarray) -> np.ndarray:
        """(N,) times -> (N, n) predicted configurations."""
        dt = np.maximum(0.0, np.atleast_1d(np.asarray(t, dtype=float)) - self.t_ref)
        if self.horizon_s > 0:
            dt = np.minimum(dt, self.horizon_s)
        q = self.q[None, :] + self._motion(dt)[0]
        if self.lower is not None and self.upper is not None:
            q = np.clip(q, self.lower, self.upper)
        return q

    @staticmethod
    def static(q: np.ndarray, t_ref: float = 0.0) -> "Prediction":
        return Prediction(t_ref, np.asarray(q, dtype=float), np.zeros(len(q)))


class ArmStateEstimator:
    """Latest joint state of an arm and its joint velocity, estimated by a least-squares line
    through the positions of the last ``window_s`` seconds (at least the last two states).

    Each sample carries its header stamp and its receipt time. Velocities use the header stamps
    when they are usable (non-zero, increasing, within ``max_clock_offset_s`` of the receipt
    clock), else the receipt times. Thread-safe.
    """

    def __init__(self, window_s: float = 0.1, max_samples: int = 64, max_clock_offset_s: float = 1.0,
                 use_reported_velocity: bool = False):
        self.window_s = float(window_s)
        self.max_clock_offset_s = float(max_clock_offset_s)
        self.use_reported_velocity = use_reported_velocity
        self._buf: deque[tuple[float, np.ndarray]] = deque(maxlen=max_samples)
        self._recv_s = math.nan
        self._reported_v: np.ndarray | None = None
        self._lock = threading.Lock()

    def reset(self) -> None:
        with self._lock:
            self._buf.clear()
            self._recv_s = math.nan
            self._reported_v = None

    def update(self, recv_s: float, q: np.ndarray, stamp_s: float = 0.0, v: np.ndarray | None = None) -> None:
        q = np.asarray(q, dtype=float).copy()
        t = recv_s
        if stamp_s > 0 and abs(stamp_s - recv_s) <= self.max_clock_offset_s:
            t = stamp_s
        with self._lock:
            if self._buf and t <= self._buf[-1][0]:
                if t == self._buf[-1][0]:
                    self._buf[-1] = (t, q)  # same stamp: keep the newer positions
                    self._recv_s = recv_s
                    return
                self._buf.clear()  # time went backwards (a bag restarted): start over
            self._buf.append((t, q))
            self._recv_s = recv_s
            self._reported_v = None if v is None else np.asarray(v, dtype=float).copy()

    @property
    def has_state(self) -> bool:
        with self._lock:
            return bool(self._buf)

    @property
    def samples(self) -> int:
        """States kept (since the last :meth:`reset`, at most ``max_samples``)."""
        with self._lock:
            return len(self._buf)

    @property
    def last_receipt_s(self) -> float:
        with self._lock:
            return self._recv_s

    def latest(self) -> tuple[float, np.ndarray] | None:
        with self._lock:
            return (self._buf[-1][0], self._buf[-1][1].copy()) if self._buf else None

    def velocity(self) -> np.ndarray:
        """(n,) [rad/s]; zero with fewer than two states."""
        with self._lock:
            return self._velocity_locked()

    def _velocity_locked(self) -> np.ndarray:
        if not self._buf:
            return np.zeros(NDOF)
        if self.use_reported_velocity and self._reported_v is not None:
            return self._reported_v.copy()
        if len(self._buf) < 2:
            return np.zeros_like(self._buf[-1][1])
        pts = self._window_locked()
        if len(pts) < 2:
            pts = list(self._buf)[-2:]
        ts = np.array([p[0] for p in pts])
        qs = np.array([p[1] for p in pts])
        tc = ts - ts.mean()
        den = float(tc @ tc)
        if den <= 0:
            return np.zeros(qs.shape[1])
        return (tc @ (qs - qs.mean(axis=0))) / den

    def _window_locked(self) -> list[tuple[float, np.ndarray]]:
        """The states of the last ``window_s`` seconds (from the latest one back)."""
        t_last = self._buf[-1][0]
        return [(t, q) for t, q in self._buf if t >= t_last - self.window_s]

    def _quadratic_locked(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Velocity at the latest state and acceleration, from a least-squares parabola through
        the positions of the last ``window_s`` seconds (None with fewer than 4 states there)."""
        pts = self._window_locked()
        if len(pts) < 4:
            return None
        ts = np.array([p[0] for p in pts]) - pts[-1][0]
        qs = np.array([p[1] for p in pts])
        A = np.stack([np.ones_like(ts), ts, 0.5 * ts * ts], axis=1)
        if np.linalg.matrix_rank(A) < 3:
            return None
        coef, *_ = np.linalg.lstsq(A, qs, rcond=None)
        return coef[1], coef[2]

    def prediction(self, lower: np.ndarray | None = None, upper: np.ndarray | None = None,
                   horizon_s: float = 0.0, stationary: bool = False, max_acceleration: float = 0.0,
                   v_max: np.ndarray | None = None) -> Prediction | None:
        """The extrapolation from the latest state (None without a state): constant velocity,
        or with ``max_acceleration`` > 0 [rad/s^2] constant acceleration (a parabola fitted over
        the window, each joint's acceleration clipped to that, velocities to ``v_max``; see
        :class:`Prediction`). ``stationary``: zero velocity (a stale arm assumed standing)."""
        with self._lock:
            if not self._buf:
                return None
            t, q = self._buf[-1]  # t: the header stamp when usable (on the node's clock), else receipt
            if stationary:
                return Prediction(t, q.copy(), np.zeros_like(q), lower, upper, horizon_s)
            fit = self._quadratic_locked() if max_acceleration > 0 else None
            if fit is None:
                return Prediction(t, q.copy(), self._velocity_locked(), lower, upper, horizon_s)
            v, a = fit
            if v_max is not None:
                v = np.clip(v, -v_max, v_max)
            a = np.clip(a, -max_acceleration, max_acceleration)
            return Prediction(t, q.copy(), v, lower, upper, horizon_s, a, None if v_max is None else np.asarray(v_max, dtype=float))
