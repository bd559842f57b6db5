"""Motion of the arms over time, without ROS: the other arm's state estimate and constant
velocity extrapolation, and the check of a time-parameterized segment against the other arm's
latest state and its extrapolated motion (what the node runs every cycle).

Times are seconds on one clock (the node's); joint vectors (6,) [rad].
"""

from __future__ import annotations

import math
import threading
import weakref
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..collision import CollisionWorld
from ..robot import NDOF, pose_to_se3
from ..trajectory import Trajectory

__all__ = ["ArmStateEstimator", "Prediction", "MotionCheck", "check_segment", "sample_times", "hold_trajectory",
           "CapsuleKinematics", "arm_capsule_kinematics", "segment_distances", "capsule_distances", "capsule_boxes", "positions_at"]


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


@dataclass(frozen=True)
class MotionCheck:
    """Outcome of :func:`check_segment`. ``t_hit_s``: absolute time of the first predicted
    collision (nan when ok); ``cause``: 'static' (against the scene with the other arm at its
    latest state), 'extrapolated' (against the other arm's predicted motion) or 'limits';
    ``q_hit``: the robot's configuration then; ``states``: states checked."""

    ok: bool
    t_hit_s: float = math.nan
    cause: str = ""
    q_hit: np.ndarray | None = field(default=None, repr=False)
    other_q_hit: np.ndarray | None = field(default=None, repr=False)
    states: int = 0

    def describe(self, now_s: float) -> str:
        if self.ok:
            return "segment clear"
        what = {"static": "the scene and the other arm's latest state",
                "extrapolated": "the other arm's extrapolated motion",
                "limits": "the joint limits"}.get(self.cause, self.cause)
        return f"predicted collision with {what} in {max(0.0, self.t_hit_s - now_s):.2f} s"


def hold_trajectory(q: np.ndarray) -> Trajectory:
    """A one-sample trajectory at rest at ``q``."""
    q = np.asarray(q, dtype=float)
    return Trajectory(np.zeros(1), q[None].copy(), np.zeros((1, len(q))), np.zeros((1, len(q))))


def sample_times(traj: Trajectory, seg_start_s: float, t_from_s: float, tail_s: float,
                 max_dt_s: float, resolution_rad: float, other_speed: float = 0.0) -> np.ndarray:
    """Absolute times at which to check ``traj`` (started at ``seg_start_s``) from ``t_from_s``
    to its end plus ``tail_s`` at rest: steps of at most ``max_dt_s``, and small enough that
    neither the robot nor the other arm moves more than ``resolution_rad`` (L2) between two."""
    end = seg_start_s + traj.duration_s + max(0.0, tail_s)
    start = max(seg_start_s, t_from_s)
    if end <= start:
        return np.array([start])
    vel = np.asarray(traj.velocities, dtype=float)
    v_robot = float(np.max(np.linalg.norm(vel, axis=1))) if len(vel) else 0.0
    speed = max(v_robot, other_speed, 1e-9)
    dt = min(max_dt_s, resolution_rad / speed)
    n = max(1, int(math.ceil((end - start) / dt)))
    return start + (end - start) * np.arange(n + 1) / n


class CapsuleKinematics:
    """Batched world coordinates of a robot's collision capsules (the URDF cylinders as
    capsules over the same segment, as :class:`CollisionWorld` checks them).

    :meth:`points` runs the forward kinematics in numpy over the whole batch when every joint is
    a revolute joint about a frame axis (the UR10e's are RZ), else per sample with pinocchio
    (:meth:`points_pinocchio`, the reference the tests compare against)."""

    _AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}

    def __init__(self, robot, base_pose: pin.SE3 | None = None):
        self.model = robot.model
        self.data = robot.model.createData()
        self.joint_ids = np.array([sg.joint_id for sg in robot.segments])
        self.local = np.array([[[*sg.p0, 1.0], [*sg.p1, 1.0]] for sg in robot.segments])  # (S, 2, 4)
        self.radii = np.array([sg.radius for sg in robot.segments])
        self.base = np.asarray(base_pose.homogeneous if base_pose is not None else np.eye(4))
        m = self.model
        shorts = [m.joints[j].shortname() for j in range(1, m.njoints)]
        self._chain = None
        if m.nq == m.nv and all(sh in self._AXES for sh in shorts):
            self._chain = [(j, int(m.parents[j]), np.asarray(m.jointPlacements[j].homogeneous), self._AXES[sh],
                            int(m.idx_qs[j])) for j, sh in zip(range(1, m.njoints), shorts)]

    def points(self, qs: np.ndarray) -> np.ndarray:
        """(N, 6) configurations -> (N, S, 2, 3) capsule axis end points [m]."""
        qs = np.asarray(qs, dtype=float).reshape(-1, self.model.nq)
        if self._chain is None:
            return self.points_pinocchio(qs)
        n = len(qs)
        mats = np.empty((n, self.model.njoints, 4, 4))
        mats[:, 0] = self.base
        for j, parent, placement, axis, iq in self._chain:
            a = mats[:, parent] @ placement  # (N, 4, 4): the joint frame before its rotation
            c, s = np.cos(qs[:, iq])[:, None], np.sin(qs[:, iq])[:, None]
            u, w = [(1, 2), (2, 0), (0, 1)][axis]  # the rotation mixes columns u and w
            out = mats[:, j]
            out[:] = a
            out[:, :, u] = a[:, :, u] * c + a[:, :, w] * s
            out[:, :, w] = a[:, :, w] * c - a[:, :, u] * s
        return np.einsum("nsij,spj->nspi", mats[:, self.joint_ids], self.local)[..., :3]

    def points_pinocchio(self, qs: np.ndarray) -> np.ndarray:
        """:meth:`points` with pinocchio's forward kinematics, one sample at a time."""
        qs = np.asarray(qs, dtype=float).reshape(-1, self.model.nq)
        nj = self.model.njoints
        mats = np.empty((len(qs), nj, 4, 4))
        for k, q in enumerate(qs):
            pin.forwardKinematics(self.model, self.data, q)
            oMi = self.data.oMi
            for j in range(nj):
                mats[k, j] = oMi[j].homogeneous
        world = np.einsum("ij,nsjk->nsik", self.base, mats[:, self.joint_ids])
        return np.einsum("nsij,spj->nspi", world, self.local)[..., :3]


def segment_distances(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Distance between segments [a0, a1] and [b0, b1] (broadcast over leading axes, last axis 3)."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    eps = 1e-12
    denom = a * e - b * b
    sc = np.where(denom > eps, np.clip((b * f - c * e) / np.where(denom > eps, denom, 1.0), 0.0, 1.0), 0.0)
    tc = np.where(e > eps, (b * sc + f) / np.where(e > eps, e, 1.0), 0.0)
    safe_a = np.where(a > eps, a, 1.0)
    lo, hi = tc < 0.0, tc > 1.0
    sc = np.where(lo, np.clip(-c / safe_a, 0.0, 1.0), np.where(hi, np.clip((b - c) / safe_a, 0.0, 1.0), sc))
    sc = np.where(a > eps, sc, 0.0)
    tc = np.clip(tc, 0.0, 1.0)
    p = a0 + d1 * sc[..., None]
    q = b0 + d2 * tc[..., None]
    return np.linalg.norm(p - q, axis=-1)


def capsule_boxes(p: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding boxes of capsule sets ``p`` (N, S, 2, 3) with radii ``r`` (S,):
    (N, 3) lower and upper corners."""
    flat = p.reshape(len(p), -1, 3)
    return flat.min(axis=1) - r.max(), flat.max(axis=1) + r.max()


def capsule_distances(pa: np.ndarray, ra: np.ndarray, pb: np.ndarray, rb: np.ndarray,
                      cutoff: float | None = None, b_index: np.ndarray | None = None,
                      boxes: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
    """Smallest surface distance [m] between two sets of capsules per sample: ``pa`` (N, S, 2, 3)
    with radii ``ra`` (S,), ``pb`` (N, T, 2, 3) with ``rb`` (T,) -> (N,) (negative: overlap).
    ``b_index`` (N,): sample k is ``pa[k]`` against ``pb[b_index[k]]`` (``pb`` then holds any
    number of sets). ``cutoff``: a broad phase, per sample (the arms' bounding boxes, ``boxes`` =
    (lo_a, hi_a, lo_b, hi_b) from :func:`capsule_boxes` when precomputed, b's indexed like
    ``pb``) then per capsule pair (each bounded by a sphere): only pairs within ``cutoff`` get
    their exact distance, so a sample gets its exact distance when that is <= ``cutoff``, else a
    lower bound > ``cutoff``."""
    n = len(pa)
    bi = np.arange(n) if b_index is None else np.asarray(b_index)
    if cutoff is None:
        qb = pb[bi]
        a0, a1 = pa[:, :, None, 0], pa[:, :, None, 1]  # (n, S, 1, 3)
        b0, b1 = qb[:, None, :, 0], qb[:, None, :, 1]  # (n, 1, T, 3)
        d = segment_distances(a0, a1, b0, b1) - ra[None, :, None] - rb[None, None, :]
        return d.reshape(n, -1).min(axis=1)
    lo_a, hi_a, lo_b, hi_b = boxes if boxes is not None else (*capsule_boxes(pa, ra), *capsule_boxes(pb, rb))
    lo_b, hi_b = lo_b[bi], hi_b[bi]
    out = np.linalg.norm(np.maximum(0.0, np.maximum(lo_a - hi_b, lo_b - hi_a)), axis=1)
    near = np.flatnonzero(out <= cutoff)
    if not near.size:
        return out
    qa, qb = pa[near], pb[bi[near]]
    ca, cb = 0.5 * (qa[:, :, 0] + qa[:, :, 1]), 0.5 * (qb[:, :, 0] + qb[:, :, 1])  # (m, S, 3), (m, T, 3)
    rad_a = 0.5 * np.linalg.norm(qa[:, :, 1] - qa[:, :, 0], axis=-1) + ra  # (m, S) bounding spheres
    rad_b = 0.5 * np.linalg.norm(qb[:, :, 1] - qb[:, :, 0], axis=-1) + rb
    diff = ca[:, :, None, :] - cb[:, None, :, :]
    lower = np.sqrt(np.einsum("nstk,nstk->nst", diff, diff)) - rad_a[:, :, None] - rad_b[:, None, :]  # (m, S, T)
    k, i, j = np.nonzero(lower <= cutoff)
    if k.size:
        lower[k, i, j] = segment_distances(qa[k, i, 0], qa[k, i, 1], qb[k, j, 0], qb[k, j, 1]) - ra[i] - rb[j]
    out[near] = lower.reshape(len(near), -1).min(axis=1)
    return out


_KIN_CACHE: "weakref.WeakKeyDictionary[CollisionWorld, dict]" = weakref.WeakKeyDictionary()
_KIN_LOCK = threading.Lock()


def arm_capsule_kinematics(world: CollisionWorld, arm: int) -> tuple[CapsuleKinematics, CapsuleKinematics]:
    """Capsule kinematics of our arm and of other arm ``arm`` (same URDF, at its base pose) of
    ``world``, built once per world and thread (pinocchio Data is not thread-safe)."""
    key = (arm, threading.get_ident())
    with _KIN_LOCK:
        per_world = _KIN_CACHE.setdefault(world, {})
        kin = per_world.get(key)
        if kin is None:
            base = pose_to_se3(world.scene.other_arms[arm].base_pose)
            kin = (CapsuleKinematics(world.robot), CapsuleKinematics(world.robot, base))
            per_world[key] = kin
    return kin


def positions_at(traj: Trajectory, t: np.ndarray) -> np.ndarray:
    """(N,) times [s] from the trajectory's start -> (N, 6) positions, as :meth:`Trajectory.sample`
    gives them one at a time (clamped, linear between samples)."""
    times = np.asarray(traj.times_s, dtype=float)
    pos = np.asarray(traj.positions, dtype=float)
    t = np.asarray(t, dtype=float)
    if len(times) == 1:
        return np.repeat(pos[:1], len(t), axis=0)
    tc = np.clip(t, times[0], times[-1])
    i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, len(times) - 2)
    w = ((tc - times[i]) / (times[i + 1] - times[i]))[:, None]
    return (1 - w) * pos[i] + w * pos[i + 1]


def check_segment(world: CollisionWorld, traj: Trajectory, seg_start_s: float, t_from_s: float,
                  prediction: Prediction | None, *, arm: int = 0, tail_s: float = 0.0, max_dt_s: float = 0.05,
                  resolution_rad: float = 0.05, time_margin_s: float = 0.0, margin_growth: float = 0.0,
                  check_static: bool = True) -> MotionCheck:
    """Check the rest of segment ``traj`` (started at absolute time ``seg_start_s``), from
    ``t_from_s`` to its end plus ``tail_s`` (the robot at rest at the end), densely in time:

    1. every state against the scene with the other arm at its latest state (``world`` as it is);
       without ``check_static`` (re-checking a segment already checked against the static
       scene and itself) only against the other arm's latest state, with capsules when the world
       uses them (cause 'static' either way);
    2. when the other arm moves, every state at time t against the other arm at
       ``prediction.at(t)``, and with a time margin m(t) = ``time_margin_s`` + ``margin_growth``
       (t - ``t_from_s``) > 0 also at t - m, t - m/2, t + m/2 and t + m: the robot late or early
       by up to m (command latency) and the other arm faster or slower than its present velocity
       along its extrapolated path (it accelerates), an uncertainty growing with the horizon.

    ``world`` is left with the other arm at ``prediction.q`` (its latest state). Returns the first
    predicted collision in time order.
    """
    times = sample_times(traj, seg_start_s, t_from_s, tail_s, max_dt_s, resolution_rad,
                         prediction.speed if prediction is not None else 0.0)
    qs = positions_at(traj, times - seg_start_s)
    robot = world.robot
    in_limits = np.all((qs >= robot.lower - 1e-9) & (qs <= robot.upper + 1e-9), axis=1)
    first_bad = None
    cause = ""
    if not in_limits.all():
        first_bad, cause = int(np.argmin(in_limits)), "limits"
    has_arm = prediction is not None and len(world.scene.other_arms) > arm
    if has_arm and not np.array_equal(np.asarray(world.scene.other_arms[arm].q, dtype=float), prediction.q):
        world.set_other_arm_q(arm, prediction.q)  # (placing it rebuilds the broad phase: only when it moved)
    capsules = has_arm and world.cfg.use_capsules
    pa = None
    if check_static or not capsules:
        hits = world.collisions_batch(qs)
    else:
        own_kin, other_kin = arm_capsule_kinematics(world, arm)
        pa = own_kin.points(qs)
        pb = other_kin.points(prediction.q[None])
        pad = getattr(world, "other_padding_m", world.cfg.padding_m)
        d = capsule_distances(pa, own_kin.radii, pb, other_kin.radii, cutoff=pad, b_index=np.zeros(len(qs), dtype=int))
        hits = d < pad
    if hits.any():
        k = int(np.argmax(hits))
        if first_bad is None or k < first_bad:
            first_bad, cause = k, "static"
    states = len(qs)
    other_hit = None
    if has_arm and prediction.moving:
        use_margin = time_margin_s > 0 or margin_growth > 0
        stop = first_bad if first_bad is not None else len(qs)
        if stop > 0 and world.cfg.use_capsules:
            # capsules in numpy: our arm at t against the other arm at t + j m(t), j in offsets;
            # the other arm's capsules are computed once on a time grid covering every window
            own_kin, other_kin = arm_capsule_kinematics(world, arm)
            pa = own_kin.points(qs[:stop]) if pa is None else pa[:stop]
            m = time_margin_s + margin_growth * np.maximum(0.0, times[:stop] - t_from_s)
            offsets = np.array([0.0, -1.0, 1.0, -0.5, 0.5]) if use_margin else np.array([0.0])
            t_lo, t_hi = float(times[0] - m.max()), float(times[stop - 1] + m.max())
            dt_grid = min(max_dt_s, resolution_rad / max(prediction.speed, 1e-9), 0.02)
            n_grid = max(2, int(math.ceil((t_hi - t_lo) / dt_grid)) + 1)
            grid = np.linspace(t_lo, t_hi, n_grid)
            q_grid = prediction.at_many(grid)
            pb = other_kin.points(q_grid)
            states += stop + n_grid
            first = stop
            boxes = (*capsule_boxes(pa, own_kin.radii), *capsule_boxes(pb, other_kin.radii))
            pad = getattr(world, "other_padding_m", world.cfg.padding_m)
            for j in offsets:
                idx = np.clip(np.rint((times[:stop] + j * m - t_lo) / (grid[1] - grid[0])).astype(int), 0, n_grid - 1)
                d = capsule_distances(pa, own_kin.radii, pb, other_kin.radii, cutoff=pad, b_index=idx, boxes=boxes)
                bad = np.flatnonzero(d < pad)
                if bad.size and bad[0] < first:
                    first, other_hit = int(bad[0]), q_grid[idx[int(bad[0])]]
            if first < stop:
                first_bad, cause = first, "extrapolated"
        else:
            try:
                for k in range(stop):
                    hit = False
                    m = time_margin_s + margin_growth * max(0.0, times[k] - t_from_s)
                    offsets = (0.0, -m, m, -0.5 * m, 0.5 * m) if use_margin and m > 0 else (0.0,)
                    for off in offsets:
                        q_other = prediction.at(times[k] + off)
                        world.set_other_arm_q(arm, q_other)
                        states += 1
                        if world.collides(qs[k]):
                            hit = True
                            break
                    if hit:
                        first_bad, cause, other_hit = k, "extrapolated", q_other
                        break
            finally:
                world.set_other_arm_q(arm, prediction.q)
    if first_bad is None:
        return MotionCheck(True, states=states)
    return MotionCheck(False, float(times[first_bad]), cause, qs[first_bad].copy(), other_hit, states)
