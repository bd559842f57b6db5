"""The check of a time-parameterized segment against the other arm's latest state and its
extrapolated motion, without ROS (what the node runs every cycle): capsule kinematics of both
arms, segment distances, and :func:`check_segment`.

Times are seconds on one clock (the node's); joint vectors (6,) [rad].
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import pinocchio as pin

from ..collision import CollisionWorld
from ..robot import pose_to_se3
from ..trajectory import Trajectory
from .following import MIN_SCALING, scaled_trajectory
from .prediction import Prediction

__all__ = ["Cause", "MotionCheck", "CheckParams", "check_segment", "sample_times", "hold_trajectory",
           "CapsuleKinematics", "arm_capsule_kinematics", "segment_distances", "capsule_distances", "capsule_boxes", "positions_at"]


class Cause(StrEnum):
    """Why a segment check failed: against the scene with the other arm at its latest state
    (``static``), against the other arm's extrapolated motion (``extrapolated``), or the joint
    limits (``limits``)."""

    STATIC = "static"
    EXTRAPOLATED = "extrapolated"
    LIMITS = "limits"

    @property
    def sentence(self) -> str:
        return {Cause.STATIC: "the scene and the other arm's latest state",
                Cause.EXTRAPOLATED: "the other arm's extrapolated motion",
                Cause.LIMITS: "the joint limits"}[self]


@dataclass(frozen=True)
class MotionCheck:
    """Outcome of :func:`check_segment`. ``t_hit_s``: absolute time of the first predicted
    collision (nan when ok); ``cause``: 'static' (against the scene with the other arm at its
    latest state), 'extrapolated' (against the other arm's predicted motion) or 'limits';
    ``q_hit``: the robot's configuration then; ``states``: states checked."""

    ok: bool
    t_hit_s: float = math.nan
    cause: Cause | str = ""
    q_hit: np.ndarray | None = field(default=None, repr=False)
    other_q_hit: np.ndarray | None = field(default=None, repr=False)
    states: int = 0

    def describe(self, now_s: float) -> str:
        if self.ok:
            return "segment clear"
        what = Cause(self.cause).sentence if self.cause in set(Cause) else self.cause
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
    """Batched world coordinates of a robot's collision capsules (``segments``, default
    :attr:`Robot.segments`, as :class:`CollisionWorld` checks them).

    :meth:`points` runs the forward kinematics in numpy over the whole batch when every joint is
    a revolute joint about a frame axis (the UR10e's are RZ), else per sample with pinocchio
    (:meth:`points_pinocchio`, the reference the tests compare against)."""

    _AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}

    def __init__(self, robot, base_pose: pin.SE3 | None = None, segments=None):
        segments = robot.segments if segments is None else segments
        self.model = robot.model
        self.data = robot.model.createData()
        self.joint_ids = np.array([sg.joint_id for sg in segments])
        self.local = np.array([[[*sg.p0, 1.0], [*sg.p1, 1.0]] for sg in segments])  # (S, 2, 4)
        self.radii = np.array([sg.radius for sg in segments])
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
            kin = (CapsuleKinematics(world.robot, segments=world.segments),
                   CapsuleKinematics(world.robot, base, segments=world.robot.arm_segments))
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
        first_bad, cause = int(np.argmin(in_limits)), Cause.LIMITS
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
            first_bad, cause = k, Cause.STATIC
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
                first_bad, cause = first, Cause.EXTRAPOLATED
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
                        first_bad, cause, other_hit = k, Cause.EXTRAPOLATED, q_other
                        break
            finally:
                world.set_other_arm_q(arm, prediction.q)
    if first_bad is None:
        return MotionCheck(True, states=states)
    return MotionCheck(False, float(times[first_bad]), cause, qs[first_bad].copy(), other_hit, states)


@dataclass(frozen=True)
class CheckParams:
    """How the cycle checks a segment over time (the node's ``check.*`` parameters): the rest at
    the end ``tail_s`` [s], at most ``max_dt_s`` [s] between checked states, states at most
    ``resolution_rad`` [rad] apart, a time margin ``time_margin_s`` [s] growing by
    ``margin_growth`` [s/s] of look-ahead; ``scaling``: the controller's speed scaling
    (:class:`~.following.SpeedScaling`), whose timeline the segments follow."""

    tail_s: float
    max_dt_s: float
    resolution_rad: float
    time_margin_s: float
    margin_growth: float
    scaling: Any = None

    def check(self, world: CollisionWorld, traj: Trajectory, start_s: float, from_s: float,
              pred: Prediction | None, tail_s: float | None = None, check_static: bool = True) -> MotionCheck:
        """:func:`check_segment` with these parameters (``tail_s``: instead of :attr:`tail_s`) on
        the timeline the speed scaling implies: slowed down by the present factor from where the
        controller has got to; paused, the arm standing there (for the rest of the segment's
        nominal time plus the tail)."""
        tail = self.tail_s if tail_s is None else tail_s
        sc = self.scaling
        if sc is not None and sc.scaled:
            tau = sc.progress(start_s, from_s)
            f = sc.factor()
            if f < MIN_SCALING:
                tail += max(0.0, traj.duration_s - tau)
                traj, start_s = hold_trajectory(traj.sample(tau)[0]), from_s
            else:
                traj, start_s = scaled_trajectory(traj, tau, f, from_s)
        return check_segment(world, traj, start_s, from_s, pred, tail_s=tail, max_dt_s=self.max_dt_s,
                             resolution_rad=self.resolution_rad, time_margin_s=self.time_margin_s,
                             margin_growth=self.margin_growth, check_static=check_static)
