"""The publish gate: the last checks before a segment goes to the controller.

A segment is published only when it is finite, within the joint and velocity limits, and starts
at the arm's present measured state, and that state is fresh and good.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..trajectory import Trajectory
from .prediction import ArmStateEstimator

__all__ = ["unsafe_reason", "start_deviation", "StartState", "start_state"]


def start_deviation(own: ArmStateEstimator, q: np.ndarray, now_s: float) -> float:
    """How far [rad] the arm is from ``q``: the latest measured state, and that state moved on
    at its measured velocity since (a state up to joint_state_timeout_s old may lag an arm
    still moving, e.g. into a hold); the larger of the two."""
    latest = own.latest()
    if latest is None:
        return math.inf
    q_est = latest[1] + own.velocity() * max(0.0, now_s - own.last_receipt_s)
    return max(float(np.max(np.abs(latest[1] - q))), float(np.max(np.abs(q_est - q))))


def unsafe_reason(traj: Trajectory, q_start: np.ndarray, *, lower: np.ndarray, upper: np.ndarray,
                  velocity_limits: np.ndarray, own: ArmStateEstimator, now_s: float, state_timeout_s: float,
                  bad_input_recent: bool, start_tolerance_rad: float) -> str:
    """Why ``traj`` must not be published now ('' when it may): non-finite values, outside the
    joint limits ``lower``/``upper`` (6,) [rad] or the velocity limits (6,) [rad/s], not
    starting at ``q_start`` and the present measured state (within ``start_tolerance_rad``), or
    that state older than ``state_timeout_s`` or a bad state recent (``bad_input_recent``)."""
    pos, vel = np.asarray(traj.positions, dtype=float), np.asarray(traj.velocities, dtype=float)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(traj.times_s))):
        return "segment holds non-finite values"
    if np.any(pos < lower - 1e-9) or np.any(pos > upper + 1e-9):
        return "segment leaves the joint limits"
    if np.any(np.abs(vel) > velocity_limits * (1 + 1e-6)):
        return "segment exceeds the velocity limits"
    latest = own.latest()
    if latest is None or now_s - own.last_receipt_s > state_timeout_s:
        return "joint states went stale while planning"
    if bad_input_recent:
        return "bad joint states arrived while planning"
    dev = start_deviation(own, pos[0], now_s)
    if dev > start_tolerance_rad or float(np.max(np.abs(pos[0] - q_start))) > 1e-9:
        return f"segment does not start at the measured state ({dev:.3f} rad off)"
    return ""


@dataclass(frozen=True)
class StartState:
    """Where a segment after a hold starts: ``q`` (None: not yet); ``deviation_rad`` from the
    hold; ``hold_why``: the arm did not settle in time, hold it at its measured state."""

    q: np.ndarray | None
    deviation_rad: float
    hold_why: str = ""


def start_state(own: ArmStateEstimator, q_hold: np.ndarray, held_since_s: float, now_s: float,
                tolerance_rad: float, settle_timeout_s: float) -> StartState:
    """A segment after a hold starts at rest at the hold ``q_hold`` once the arm is within
    ``tolerance_rad`` of it. Before that a segment from the hold would be refused (it must start
    at the measured state), and a new hold would only move the target: wait, unless the arm has
    not got there ``settle_timeout_s`` after the hold (held since ``held_since_s``)."""
    dev = start_deviation(own, q_hold, now_s)
    if dev <= tolerance_rad:
        return StartState(q_hold, dev)
    held_s = now_s - held_since_s
    if held_s > settle_timeout_s:
        return StartState(None, dev, f"the arm did not settle into the hold in {held_s:.2f} s ({dev:.3f} rad off): "
                                     "holding at the measured state")
    return StartState(None, dev)
