"""Numerical inverse kinematics of a tool frame pose in the robot base frame (pinocchio).

Damped least squares (Levenberg-Marquardt) on the local frame Jacobian, with the error
``log6(oMf^-1 * oMtarget)`` and its ``Jlog6`` correction, from several seeds: the current
state first, then uniform random configurations (seeded, reproducible). Each converged
configuration is shifted by multiples of 2pi to the equivalent nearest the current state
within the limits (:func:`~pls_planner.robot.wrap_near`), deduplicated (joint-space distance
under ``DUPLICATE_RAD``, each joint modulo 2pi), optionally filtered
by a :class:`~pls_planner.collision.CollisionWorld`, and sorted by joint-space (L2) distance
to the current state. The search stops once ``max_solutions`` distinct valid solutions are
found, so the nearest one is not guaranteed when the current seed does not converge to it.

An unreachable pose is a result (:attr:`IkStatus.UNREACHABLE`), not an exception; a pose
beyond the arm's reach (sum of the link offsets) is rejected without iterating.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .config import IkConfig
from .errors import NonFiniteError, ShapeError
from .robot import NDOF, Robot, wrap_near

if TYPE_CHECKING:
    from .collision import CollisionWorld

log = logging.getLogger(__name__)

DUPLICATE_RAD = 1e-3  # joint-space L2 distance under which two solutions are the same
_MAX_STEP_RAD = 0.6  # largest per-joint change in one iteration [rad]
_POLISH_ITERATIONS = 3  # iterations past the tolerances, to tighten the solution
_STALL_ITERATIONS = 12  # give up a restart when its error has not shrunk 5% in this many


class IkStatus(str, Enum):
    SOLVED = "solved"
    UNREACHABLE = "unreachable"  # no seed converged to the pose
    IN_COLLISION = "in_collision"  # solutions exist, every one of them collides


@dataclass(frozen=True)
class IkResult:
    """Outcome of :func:`solve_ik`. ``solutions``: distinct (6,) configurations [rad] within
    the joint limits, nearest to the current state first (collision-free when a world was
    given; empty unless solved). ``iterations``: DLS iterations spent over all restarts."""

    status: IkStatus
    solutions: tuple[np.ndarray, ...] = ()
    reason: str = ""
    iterations: int = 0

    @property
    def solved(self) -> bool:
        return self.status is IkStatus.SOLVED

    @property
    def best(self) -> np.ndarray | None:
        """The solution nearest the current state, or None."""
        return self.solutions[0] if self.solutions else None


def _target_se3(target: pin.SE3 | np.ndarray) -> pin.SE3:
    if isinstance(target, pin.SE3):
        m = target.homogeneous
    else:
        m = np.asarray(target, dtype=float)
        if m.shape != (4, 4):
            raise ShapeError(f"target: expected a pin.SE3 or a (4, 4) matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise NonFiniteError("target pose must be finite")
    rot = m[:3, :3]
    if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-6 or np.linalg.det(rot) <= 0:
        raise ValueError("target: the rotation part is not a rotation matrix")
    u, _, vt = np.linalg.svd(rot)  # re-orthonormalize the last digits away
    return pin.SE3(u @ vt, m[:3, 3].copy())


def max_reach(robot: Robot, frame: str = "tool0") -> tuple[np.ndarray, float]:
    """(origin (3,), radius [m]) of a ball that contains ``frame``'s origin at every
    configuration: the fixed origin of the chain's first joint and the sum of the offsets from
    there to the frame (triangle inequality)."""
    model = robot.model
    f = model.frames[robot.frame_id(frame)]
    radius = float(np.linalg.norm(f.placement.translation))
    j = int(f.parentJoint)
    if j == 0:
        return f.placement.translation.copy(), radius
    while model.parents[j] != 0:
        radius += float(np.linalg.norm(model.jointPlacements[j].translation))
        j = int(model.parents[j])
    return model.jointPlacements[j].translation.copy(), radius


def _angular_distance(a: np.ndarray, b: np.ndarray) -> float:
    """L2 distance [rad] of ``a - b`` with each joint's difference wrapped to [-pi, pi]: 2pi
    apart counts as the same solution (``wrap_near`` may pick either near a half-turn tie)."""
    d = a - b
    return float(np.linalg.norm(np.arctan2(np.sin(d), np.cos(d))))


def _descend(model: pin.Model, data: pin.Data, fid: int, target: pin.SE3, q: np.ndarray,
             cfg: IkConfig) -> tuple[np.ndarray | None, int, float]:
    """Damped least squares from ``q``. Returns (solution or None, iterations, last position
    error [m])."""
    eye = np.eye(6)
    best = np.inf
    since_best = 0
    pos_err = np.inf
    polish = _POLISH_ITERATIONS
    q_ok = None
    for it in range(1, cfg.max_iterations + 1):
        pin.computeJointJacobians(model, data, q)  # forward kinematics included
        oMf = pin.updateFramePlacement(model, data, fid)
        iMd = oMf.actInv(target)
        err = pin.log6(iMd).vector  # local frame: (v, w)
        pos_err = float(np.linalg.norm(target.translation - oMf.translation))
        rot_err = float(np.linalg.norm(err[3:]))  # angle of oMf^-1 * target's rotation
        if pos_err < cfg.position_tolerance_m and rot_err < cfg.rotation_tolerance_rad:
            q_ok = q  # within tolerance; a few more Gauss-Newton steps make duplicates agree
            polish -= 1
            if polish < 0 or (pos_err < 1e-10 and rot_err < 1e-10):
                return q, it, pos_err
        total = pos_err + 0.1 * rot_err
        if total < 0.95 * best:
            best, since_best = total, 0
        else:
            since_best += 1
            if since_best >= _STALL_ITERATIONS:
                break
        jac = pin.Jlog6(iMd.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL)
        lam = cfg.damping + 1e-3 * float(err @ err)  # more damping far from the target
        dq = jac.T @ np.linalg.solve(jac @ jac.T + lam * eye, err)
        step = np.abs(dq).max()
        if step > _MAX_STEP_RAD:
            dq *= _MAX_STEP_RAD / step
        q = q + dq
    return q_ok, it, pos_err


def solve_ik(robot: Robot, target: pin.SE3 | np.ndarray, current: np.ndarray, cfg: IkConfig,
             world: CollisionWorld | None = None, seed: int = 0, frame: str = "tool0",
             max_solutions: int = 4) -> IkResult:
    """Joint configurations that put ``frame`` at ``target`` (pin.SE3 or (4, 4) matrix [m],
    base frame).

    ``current``: (6,) [rad] the present state (first seed; solutions are wrapped near it and
    sorted by L2 distance to it); ``cfg``: restarts (seeds in all, current included),
    iterations per seed, tolerances [m, rad], damping; ``world``: drop colliding solutions;
    ``seed``: random seeds are reproducible; ``max_solutions``: stop once this many distinct
    (valid) solutions are found. Raises ShapeError / NonFiniteError / JointLimitError on bad
    inputs and ValueError on an unknown frame or a non-rotation target.
    """
    q_now = robot.check_q(current, "current")
    tgt = _target_se3(target)
    fid = robot.frame_id(frame)
    if max_solutions < 1:
        raise ValueError(f"max_solutions must be >= 1, got {max_solutions}")
    center, radius = max_reach(robot, frame)
    dist = float(np.linalg.norm(tgt.translation - center))
    if dist > radius + cfg.position_tolerance_m:
        return IkResult(IkStatus.UNREACHABLE, (), f"target is {dist:.3f} m from the shoulder, "
                        f"beyond the arm's reach of {radius:.3f} m")
    model, data = robot.model, robot.data
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    valid: list[np.ndarray] = []
    iterations = 0
    best_err = np.inf
    for k in range(cfg.restarts):
        q0 = q_now if k == 0 else rng.uniform(-np.pi, np.pi, NDOF)
        q, its, perr = _descend(model, data, fid, tgt, q0.copy(), cfg)
        iterations += its
        best_err = min(best_err, perr)
        if q is None:
            continue
        q = wrap_near(np.arctan2(np.sin(q), np.cos(q)), q_now, robot.lower, robot.upper)
        if not robot.within_limits(q):
            continue
        if any(_angular_distance(q, s) < DUPLICATE_RAD for s in found):
            continue
        found.append(q)
        if world is None or world.is_valid(q):
            valid.append(q)
            if len(valid) >= max_solutions:
                break
    log.debug("ik: %d seeds, %d iterations, %d distinct, %d valid", k + 1, iterations, len(found), len(valid))
    if valid:
        valid.sort(key=lambda s: float(np.linalg.norm(s - q_now)))
        return IkResult(IkStatus.SOLVED, tuple(valid), "", iterations)
    if found:
        return IkResult(IkStatus.IN_COLLISION, (), f"all {len(found)} IK solutions found collide",
                        iterations)
    return IkResult(IkStatus.UNREACHABLE, (), f"no IK solution within tolerance from {k + 1} seeds "
                    f"(smallest position error {best_err:.3g} m)", iterations)
