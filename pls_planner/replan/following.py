"""The controller's timeline and whether the arm follows it, without ROS.

UR's ``scaled_joint_trajectory_controller`` advances a trajectory's time at the speed scaling
factor the robot reports (the teach pendant's speed slider times the robot's own slow-down; 0
while the program is paused or the robot is stopped). ur_robot_driver publishes that factor on
``/speed_scaling_state_broadcaster/speed_scaling`` (std_msgs/Float64) in percent (0-100).

- :class:`SpeedScaling`: the factor over time; how far a segment started at ``t0`` has got along
  its own time axis at ``t`` (the integral of the factor).
- :func:`scaled_trajectory`: a segment re-timed on the timeline the present factor implies, for
  the segment checks over time.
- :class:`FollowingMonitor`: whether the measured state follows the commanded segment: it is
  compared with the segment's states over ``lag_s`` of the scaled timeline up to where the
  timeline was when the state was measured (the arm may lag by the command latency); off by more
  than ``tolerance_rad`` for ``timeout_s`` means the arm does not follow (inactive controller,
  protective stop, a program that is not running).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..trajectory import Trajectory

__all__ = ["SpeedScaling", "scaled_trajectory", "FollowingMonitor", "FollowingVerdict", "MIN_SCALING"]

MIN_SCALING = 0.02  # below this factor a segment is treated as paused where it is


class SpeedScaling:
    """The controller's speed scaling factor in [0, 1] over time (1 until told otherwise).
    ``update`` may be called from any thread."""

    def __init__(self, history: int = 2000):
        self._changes: deque[tuple[float, float]] = deque(maxlen=history)  # (since when, factor)
        self._lock = threading.Lock()
        self.updates = 0

    def update(self, t_s: float, factor: float) -> None:
        f = float(factor)
        if not math.isfinite(f) or f < 0.0:
            raise ValueError(f"speed scaling must be a finite value >= 0, got {factor!r}")
        f = min(f, 1.0)
        with self._lock:
            self.updates += 1
            if self._changes and abs(self._changes[-1][1] - f) < 1e-9:
                return
            if self._changes and t_s < self._changes[-1][0]:
                t_s = self._changes[-1][0]  # a clock that went back: keep the history ordered
            self._changes.append((float(t_s), f))

    def factor(self, t_s: float | None = None) -> float:
        """The factor in force at ``t_s`` (None: the latest)."""
        with self._lock:
            if not self._changes:
                return 1.0
            if t_s is None:
                return self._changes[-1][1]
            f = 1.0
            for t, v in self._changes:
                if t > t_s:
                    break
                f = v
            return f

    @property
    def scaled(self) -> bool:
        """The factor has been below 1 at some time in the kept history."""
        with self._lock:
            return any(v < 1.0 - 1e-9 for _t, v in self._changes)

    def progress(self, t0_s: float, t1_s: float) -> float:
        """Segment time [s] a controller advances between ``t0_s`` and ``t1_s``: the integral of
        the factor (``t1_s - t0_s`` when unscaled)."""
        if t1_s <= t0_s:
            return 0.0
        with self._lock:
            changes = list(self._changes)
        if not changes:
            return t1_s - t0_s
        total, f, t = 0.0, 1.0, t0_s
        for tc, v in changes:
            if tc <= t0_s:
                f = v
                continue
            if tc >= t1_s:
                break
            total += f * (tc - t)
            t, f = tc, v
        return total + f * (t1_s - t)


def scaled_trajectory(traj: Trajectory, progress_s: float, factor: float, now_s: float) -> tuple[Trajectory, float]:
    """``traj`` as it runs from now on when ``progress_s`` of it is done and the factor stays at
    ``factor`` (>= :data:`MIN_SCALING`): times divided by the factor, velocities times it,
    accelerations times its square; returned with the absolute start time that puts
    ``progress_s`` at ``now_s``."""
    f = max(float(factor), MIN_SCALING)
    if abs(f - 1.0) < 1e-9:
        return traj, now_s - progress_s
    out = Trajectory(np.asarray(traj.times_s) / f, traj.positions, np.asarray(traj.velocities) * f,
                     np.asarray(traj.accelerations) * f * f, traj.brake_distance_rad)
    return out, now_s - progress_s / f


@dataclass(frozen=True)
class FollowingVerdict:
    """``error_rad``: how far the measured state is from the segment's states over the last
    ``lag_s`` of its timeline (inf-norm); ``off_for_s``: how long it has been beyond the
    tolerance; ``following``: False once that lasted ``timeout_s``."""

    following: bool
    error_rad: float
    off_for_s: float


class FollowingMonitor:
    """See the module docstring. One segment at a time: :meth:`start` when one is commanded,
    :meth:`check` each cycle while it runs."""

    def __init__(self, tolerance_rad: float, timeout_s: float, lag_s: float):
        self.tolerance_rad = tolerance_rad
        self.timeout_s = timeout_s
        self.lag_s = lag_s
        self._off_since: float | None = None

    def start(self) -> None:
        self._off_since = None

    def error(self, traj: Trajectory, progress_s: float, q: np.ndarray) -> float:
        """Distance [rad, inf-norm] of ``q`` from the segment's states in [progress - lag, progress]."""
        hi = min(progress_s, traj.duration_s)
        lo = max(0.0, hi - self.lag_s)
        ts = np.linspace(lo, hi, max(2, int(math.ceil((hi - lo) / 0.01)) + 1))
        qs = np.stack([traj.sample(float(t))[0] for t in ts])
        return float(np.min(np.max(np.abs(qs - np.asarray(q, dtype=float)), axis=1)))

    def check(self, traj: Trajectory, progress_s: float, q: np.ndarray, now_s: float) -> FollowingVerdict:
        err = self.error(traj, progress_s, q)
        if err <= self.tolerance_rad:
            self._off_since = None
            return FollowingVerdict(True, err, 0.0)
        if self._off_since is None:
            self._off_since = now_s
        off = now_s - self._off_since
        return FollowingVerdict(off < self.timeout_s, err, off)
