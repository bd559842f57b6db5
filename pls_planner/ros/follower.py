"""Trajectory following like ros2_control's joint_trajectory_controller, without ROS.

A new trajectory replaces the old one at once. A zero header stamp means "start now"; a
stamp in the future starts it then (the arm keeps its present motion until then is not
modelled: it holds its state). Between the state at receipt and the first point, and between
points, positions are interpolated with cubic Hermite splines when velocities are given
(linearly otherwise); after the last point the arm rests there. Trajectories with missing
joints, non-finite values or non-increasing ``time_from_start`` are rejected, as the
controller does.
"""

from __future__ import annotations

import math
import threading
from typing import Sequence

import numpy as np

__all__ = ["TrajectoryFollower"]


class TrajectoryFollower:
    """``joint_names``: the controlled joints (the order of :meth:`state`); ``q0`` (n,) [rad]."""

    def __init__(self, joint_names: Sequence[str], q0: Sequence[float]):
        self.joint_names = tuple(joint_names)
        q = np.asarray(q0, dtype=float)
        if q.shape != (len(self.joint_names),):
            raise ValueError(f"q0: expected {len(self.joint_names)} values, got shape {q.shape}")
        self._t = np.array([-math.inf])
        self._p = q[None].copy()
        self._v = np.zeros_like(self._p)
        self._lock = threading.Lock()
        self.accepted = 0
        self.rejected = 0

    def set_trajectory(self, now_s: float, joint_names: Sequence[str], times_s: Sequence[float], positions: np.ndarray,
                       velocities: np.ndarray | None = None, stamp_s: float = 0.0) -> str | None:
        """Replace the running trajectory; returns None when accepted, else the reason."""
        names = list(joint_names)
        lookup = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.joint_names if n not in lookup]
        if missing or len(set(names)) != len(names):
            self.rejected += 1
            return f"joint names {names} do not match the controlled joints {list(self.joint_names)}"
        order = [lookup[n] for n in self.joint_names]
        t = np.asarray(times_s, dtype=float).reshape(-1)
        p = np.asarray(positions, dtype=float)
        if len(t) == 0 or p.shape != (len(t), len(names)):
            self.rejected += 1
            return "empty trajectory or positions of the wrong size"
        v = None if velocities is None else np.asarray(velocities, dtype=float)
        if v is not None and v.shape != p.shape:
            v = None
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and (v is None or np.all(np.isfinite(v)))):
            self.rejected += 1
            return "trajectory holds non-finite values"
        if np.any(np.diff(t) <= 0) or t[0] < 0:
            self.rejected += 1
            return "time_from_start must be >= 0 and strictly increasing"
        p = p[:, order]
        if v is not None:
            v = v[:, order]
        else:  # linear segments: slopes as velocities at the knots are not continuous; use zero at ends
            v = np.zeros_like(p)
        start = stamp_s if stamp_s > 0 else now_s
        with self._lock:
            q_now, v_now = self._state_locked(now_s)
            times = start + t
            if times[0] > now_s + 1e-9:
                times = np.concatenate([[now_s], times])
                p = np.vstack([q_now[None], p])
                v = np.vstack([v_now[None], v])
            self._t, self._p, self._v = times, p, v
            self._linear = velocities is None
            self.accepted += 1
        return None

    def _state_locked(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        times = self._t
        if t <= times[0] or len(times) == 1:
            if len(times) == 1 and t >= times[0]:
                return self._p[0].copy(), np.zeros_like(self._p[0])
            return self._p[0].copy(), (self._v[0].copy() if t >= times[0] else np.zeros_like(self._p[0]))
        if t >= times[-1]:
            return self._p[-1].copy(), np.zeros_like(self._p[-1])
        i = int(np.searchsorted(times, t, side="right")) - 1
        h = times[i + 1] - times[i]
        s = (t - times[i]) / h
        p0, p1 = self._p[i], self._p[i + 1]
        if getattr(self, "_linear", False):
            return p0 + s * (p1 - p0), (p1 - p0) / h
        m0, m1 = self._v[i] * h, self._v[i + 1] * h
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        q = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
        d00 = 6 * s**2 - 6 * s
        d10 = 3 * s**2 - 4 * s + 1
        d01 = -6 * s**2 + 6 * s
        d11 = 3 * s**2 - 2 * s
        v = (d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / h
        return q, v

    def shift(self, dt_s: float) -> None:
        """Move the running trajectory's timeline by ``dt_s`` (the clock jumped by that much:
        the arm goes on from where it is, as a controller on its own steady clock would)."""
        with self._lock:
            self._t = self._t + dt_s

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n,) [rad] and velocities (n,) [rad/s] at time ``t`` [s]."""
        with self._lock:
            return self._state_locked(t)

    def end_time(self) -> float:
        with self._lock:
            return float(self._t[-1])
