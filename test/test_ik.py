"""Numerical IK: recovers FK poses, nearest solution first, unreachable and colliding poses."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest

from pls_planner.collision import CollisionWorld
from pls_planner.config import IkConfig
from pls_planner.errors import JointLimitError, NonFiniteError, ShapeError
from pls_planner.ik import DUPLICATE_RAD, IkResult, IkStatus, max_reach, solve_ik
from pls_planner.robot import Robot, wrap_near
from pls_planner.scene import Obstacle, Scene

CFG = IkConfig()


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot()


def pose_error(robot: Robot, q: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(position error [m], rotation error [rad]) of tool0 at ``q`` against ``target`` (4, 4)."""
    m = robot.fk(q)
    return (float(np.linalg.norm(m[:3, 3] - target[:3, 3])),
            float(np.linalg.norm(pin.log3(m[:3, :3].T @ target[:3, :3]))))


def well_conditioned(robot: Robot, rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """``n`` random configurations away from singularities (distinct IK branches)."""
    out = []
    fid = robot.frame_id("tool0")
    while len(out) < n:
        q = rng.uniform(-np.pi, np.pi, 6)
        pin.computeJointJacobians(robot.model, robot.data, q)
        jac = pin.getFrameJacobian(robot.model, robot.data, fid, pin.LOCAL_WORLD_ALIGNED)
        if np.linalg.svd(jac, compute_uv=False).min() > 0.08:
            out.append(q)
    return out


def test_recovers_fk_pose(robot):
    rng = np.random.default_rng(0)
    for q in well_conditioned(robot, rng, 12):
        target = robot.fk(q)
        current = np.clip(q + rng.normal(0, 0.1, 6), robot.lower, robot.upper)
        res = solve_ik(robot, target, current, CFG, seed=1)
        assert res.status is IkStatus.SOLVED, res.reason
        assert res.solved and res.best is not None
        for s in res.solutions:
            assert s.shape == (6,)
            assert robot.within_limits(s)
            pos, rot = pose_error(robot, s, target)
            assert pos < CFG.position_tolerance_m
            assert rot < CFG.rotation_tolerance_rad
            # each solution is the 2pi-equivalent nearest the current state
            np.testing.assert_allclose(s, wrap_near(s, current, robot.lower, robot.upper), atol=1e-12)
        # nearest first, sorted, distinct
        d = [np.linalg.norm(s - current) for s in res.solutions]
        assert d == sorted(d)
        qw = wrap_near(q, current, robot.lower, robot.upper)
        assert d[0] <= np.linalg.norm(qw - current) + 1e-6
        np.testing.assert_allclose(res.best, qw, atol=1e-4)
        for i in range(len(res.solutions)):
            for j in range(i):
                assert np.linalg.norm(res.solutions[i] - res.solutions[j]) >= DUPLICATE_RAD


def test_several_branches_found_and_sorted(robot):
    q = well_conditioned(robot, np.random.default_rng(1), 1)[0]
    target = robot.fk(q)
    res = solve_ik(robot, target, q, CFG, seed=0, max_solutions=8)
    assert res.solved
    assert len(res.solutions) >= 4  # a UR has up to 8 branches for a generic pose
    np.testing.assert_allclose(res.best, q, atol=1e-6)
    d = [np.linalg.norm(s - q) for s in res.solutions]
    assert d == sorted(d) and d[1] > 0.1
    # early stop: asking for fewer stops sooner
    few = solve_ik(robot, target, q, CFG, seed=0, max_solutions=1)
    assert len(few.solutions) == 1
    assert few.iterations < res.iterations
    np.testing.assert_allclose(few.best, q, atol=1e-6)


def test_solution_wrapped_near_current(robot):
    q = well_conditioned(robot, np.random.default_rng(2), 1)[0]
    current = q.copy()
    current[0] += 2 * np.pi if q[0] < 0 else -2 * np.pi  # same pose, one turn away
    current[5] += 2 * np.pi if q[5] < 0 else -2 * np.pi
    res = solve_ik(robot, robot.fk(q), current, CFG)
    assert res.solved
    np.testing.assert_allclose(res.best, current, atol=1e-6)


def test_se3_and_matrix_targets_agree_and_are_deterministic(robot):
    q = well_conditioned(robot, np.random.default_rng(3), 1)[0]
    m = robot.fk(q)
    cur = np.zeros(6)
    a = solve_ik(robot, m, cur, CFG, seed=5)
    b = solve_ik(robot, pin.SE3(m), cur, CFG, seed=5)
    assert a.solved and b.solved
    assert len(a.solutions) == len(b.solutions)
    for x, y in zip(a.solutions, b.solutions):
        np.testing.assert_allclose(x, y, atol=1e-12)


def test_unreachable_far_pose(robot):
    target = np.eye(4)
    target[:3, 3] = [3.0, 0.0, 0.5]
    t0 = time.perf_counter()
    res = solve_ik(robot, target, np.zeros(6), CFG)
    assert time.perf_counter() - t0 < 0.5
    assert res.status is IkStatus.UNREACHABLE
    assert res.solutions == () and res.best is None
    assert "reach" in res.reason


def test_unreachable_within_the_reach_ball(robot):
    # 1 cm inside the ball bound (1.447 m), straight up: beyond the real arm's 1.364 m reach
    # from the shoulder (found by sampling and local search), so only the iterations reject it
    center, radius = max_reach(robot)
    target = np.eye(4)
    target[:3, 3] = center + [0.0, 0.0, radius - 0.01]
    res = solve_ik(robot, target, np.zeros(6), IkConfig(restarts=8))
    assert res.status is IkStatus.UNREACHABLE
    assert res.iterations > 0
    assert "seeds" in res.reason


def test_reach_ball_contains_every_configuration(robot):
    center, radius = max_reach(robot)
    rng = np.random.default_rng(4)
    d = [np.linalg.norm(robot.fk(q)[:3, 3] - center) for q in rng.uniform(-np.pi, np.pi, (300, 6))]
    assert max(d) <= radius
    assert max(d) > 0.8 * radius  # not a uselessly loose bound


def test_target_inside_a_box_is_in_collision(robot):
    q = well_conditioned(robot, np.random.default_rng(5), 1)[0]
    target = robot.fk(q)
    x, y, z = target[:3, 3]
    box = Obstacle("box", pose=(x, y, z, 0.0, 0.0, 0.0, 1.0), size=(0.3, 0.3, 0.3))
    world = CollisionWorld(robot, Scene(obstacles=(box,)))
    free = solve_ik(robot, target, q, CFG)
    assert free.solved  # reachable without the box
    res = solve_ik(robot, target, q, CFG, world=world)
    assert res.status is IkStatus.IN_COLLISION
    assert res.solutions == () and res.best is None
    assert "collide" in res.reason


def test_colliding_branches_are_dropped(robot):
    q = well_conditioned(robot, np.random.default_rng(6), 1)[0]
    target = robot.fk(q)
    every = solve_ik(robot, target, q, CFG, max_solutions=8)
    assert len(every.solutions) >= 2
    # a ball at the elbow of the nearest branch
    elbow = robot.link_poses(every.best)[3].translation
    ball = Obstacle("sphere", pose=(*elbow, 0.0, 0.0, 0.0, 1.0), radius=0.08)
    world = CollisionWorld(robot, Scene(obstacles=(ball,)))
    assert not world.is_valid(every.best)
    res = solve_ik(robot, target, q, CFG, world=world, max_solutions=8)
    for s in res.solutions:
        assert world.is_valid(s)
    assert all(np.linalg.norm(s - every.best) > 1e-3 for s in res.solutions)
    if any(world.is_valid(s) for s in every.solutions):
        assert res.status is IkStatus.SOLVED
    else:
        assert res.status is IkStatus.IN_COLLISION


def test_bad_inputs_raise(robot):
    target = robot.fk(np.zeros(6))
    with pytest.raises(ShapeError):
        solve_ik(robot, target, np.zeros(5), CFG)
    with pytest.raises(NonFiniteError):
        solve_ik(robot, target, np.r_[np.zeros(5), np.nan], CFG)
    with pytest.raises(JointLimitError):
        solve_ik(robot, target, np.r_[np.zeros(5), 7.0], CFG)
    with pytest.raises(ShapeError):
        solve_ik(robot, target[:3], np.zeros(6), CFG)
    bad = target.copy()
    bad[0, 3] = np.nan
    with pytest.raises(NonFiniteError):
        solve_ik(robot, bad, np.zeros(6), CFG)
    skew = target.copy()
    skew[:3, :3] *= 2.0
    with pytest.raises(ValueError):
        solve_ik(robot, skew, np.zeros(6), CFG)
    with pytest.raises(ValueError):
        solve_ik(robot, target, np.zeros(6), CFG, frame="no_such_frame")


def test_result_best_of_empty():
    assert IkResult(IkStatus.UNREACHABLE).best is None


def test_fast_for_reachable_poses(robot):
    rng = np.random.default_rng(7)
    qs = well_conditioned(robot, rng, 10)
    times = []
    for i, q in enumerate(qs):
        current = np.clip(q + rng.normal(0, 0.3, 6), robot.lower, robot.upper)
        t0 = time.perf_counter()
        res = solve_ik(robot, robot.fk(q), current, CFG, seed=i)
        times.append(time.perf_counter() - t0)
        assert res.solved
    assert np.median(times) < 0.1  # ~2 ms here; generous for slow CI machines
